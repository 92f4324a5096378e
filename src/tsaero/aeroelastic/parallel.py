"""Sweeps on a Dask distributed cluster: the independent units of a sweep run on the cluster's workers.

A flutter boundary is continuation in Mach, so its points are not independent; contiguous Mach *segments* are:
each segment starts cold (the sequenced, Mach-continued first start of `tsaero.aeroelastic.sweeps`) and continues
point to point inside itself. Each worker runs one segment at a time with one BLAS and one XLA thread, writes every
point to the same checkpoint folder as the serial run (so a rerun, serial or parallel, resumes from it) and streams
its progress to ``segment_<k>.log`` there. With a remote scheduler the checkpoint folder must be on a file system
the workers share.

`dask.distributed` is an optional dependency (``pip install tsaero[cluster]``), imported only here.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time
from pathlib import Path

import numpy as np

from ..io.results import log_appender
from .system import AeroelasticState, AeroelasticSystem

# One thread of each kind per worker process: the workers share the machine's cores.
WORKER_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "TSAERO_SOLVER_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
}


def split_segments(keys, n_segments: int):
    """Contiguous, nearly equal segments of `keys` (at most `n_segments`, none empty)."""
    keys = list(keys)
    if not isinstance(n_segments, (int, np.integer)) or n_segments < 1:
        raise ValueError(f"workers: must be a positive integer, got {n_segments!r}")
    n = min(int(n_segments), len(keys))
    bounds = np.linspace(0, len(keys), n + 1).round().astype(int)
    return [keys[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def _portable(solver):
    """The solver without its progress callback (a closure over the driver's console cannot travel to a worker;
    each worker logs to its own file instead)."""
    return dataclasses.replace(solver, callback=None) if getattr(solver, "callback", None) is not None else solver


def _worker_solver(solver, progress):
    """The solver as a worker runs it: its Newton steps go to the worker's own log."""
    return dataclasses.replace(solver, callback=lambda h: progress(
        f"    Newton {h['step']:3d}  ‖R‖ {h['residual']:.3e}  GMRES {h['gmres']:3d}  V_f {h['vf']:.5f}  {h['time']:.1f} s"))


def _host_states(recs):
    """The records with their states as NumPy arrays (what travels back from a worker)."""
    for r in recs:
        if r.get("state") is not None:
            r["state"] = AeroelasticState(*(np.asarray(v) for v in r["state"]))
    return recs


def _boundary_segment(system: AeroelasticSystem, machs, solver, checkpoint_dir, vf, omega_ratio, flow_rtol,
                      warm_start, log_path, arclength=None):
    """One Mach segment of a flutter boundary, run on a worker; its records with host (NumPy) states."""
    from .sweeps import flutter_boundary

    progress = log_appender(log_path)
    return _host_states(flutter_boundary(system, machs, solver=_worker_solver(solver, progress),
                                         checkpoint_dir=checkpoint_dir, vf=vf, omega_ratio=omega_ratio,
                                         flow_rtol=flow_rtol, progress=progress, warm_start=warm_start,
                                         arclength=arclength))


def cluster_client(workers: int | None = None, scheduler: str | None = None):
    """A `dask.distributed.Client`: on an existing scheduler at `scheduler`, or on a new local cluster of
    `workers` single-threaded worker processes. Returns (client, close) with close() shutting down what we started."""
    if (workers is None) == (scheduler is None):
        raise ValueError("workers / scheduler: give exactly one (a worker count for a local cluster, or a scheduler address)")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("workers / scheduler: sweeps on a cluster need dask.distributed "
                          "(pip install 'tsaero[cluster]')") from None
    if scheduler is not None:
        client = Client(scheduler)
        return client, client.close
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers: must be a positive integer, got {workers!r}")
    cache = os.environ.get("TSAERO_JAX_CACHE")
    env = dict(WORKER_ENV, **({"TSAERO_JAX_CACHE": cache} if cache else {}))
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None,
                           env=env, silence_logs=logging.ERROR)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, close


def run_on_cluster(make_tasks, checkpoint_dir, n_points: int, workers: int | None = None,
                   scheduler: str | None = None, progress=None):
    """Run the tasks ``make_tasks(n_workers)`` returns — (function, args) pairs, each an independent unit writing
    its points under `checkpoint_dir` — on a Dask cluster (`cluster_client`; n_workers: the local cluster's size
    or the scheduler's current worker count); their results in task order. While they run, the points written so
    far (every ``point_*.json`` below the folder) and an ETA go to `progress`."""
    client, close = cluster_client(workers, scheduler)  # validates the worker count before anything is written
    ck = Path(checkpoint_dir)
    try:
        ck.mkdir(parents=True, exist_ok=True)
        n_workers = int(workers) if scheduler is None else max(1, len(client.scheduler_info()["workers"]))
        futures = [client.submit(fn, *fargs, pure=False) for fn, fargs in make_tasks(n_workers)]
        _watch(futures, ck, n_points, progress)
        return client.gather(futures)
    finally:
        close()


def parallel_flutter_boundary(system: AeroelasticSystem, machs, solver, checkpoint_dir, workers: int | None = None,
                              scheduler: str | None = None, vf=None, omega_ratio=None, flow_rtol: float = 1e-6,
                              warm_start: str = "two-level", progress=None, arclength: dict | None = None):
    """`tsaero.aeroelastic.sweeps.flutter_boundary` split in contiguous Mach segments over a Dask cluster (one
    segment per worker); the records of all segments in Mach order. `checkpoint_dir` is required: it is where the
    workers write their points and logs, and what the progress display counts."""
    if checkpoint_dir is None:
        raise ValueError("out: a sweep on a cluster needs a results folder (its checkpoint folder holds the points)")
    ck = Path(checkpoint_dir)
    machs = [float(m) for m in machs]
    solver = _portable(solver)

    def tasks(n_workers):
        return [(_boundary_segment, (system, seg, solver, ck, vf, omega_ratio, flow_rtol, warm_start,
                                     ck / f"segment_{k}.log", arclength))
                for k, seg in enumerate(split_segments(machs, n_workers))]

    results = run_on_cluster(tasks, ck, len(machs), workers, scheduler, progress)
    from .sweeps import Checkpoint

    Checkpoint(ck).rewrite_table()
    return [r for seg in results for r in seg]


def _lco_harmonic(system: AeroelasticSystem, amplitudes_deg, solver, checkpoint_dir, vf, omega_ratio, log_path,
                  predictor="secant"):
    """One harmonic count's LCO curve, run on a worker (a cold start: no lower-H solution to start from)."""
    from .sweeps import lco_curve

    progress = log_appender(log_path)
    return _host_states(lco_curve(system, amplitudes_deg, solver=_worker_solver(solver, progress),
                                  checkpoint_dir=checkpoint_dir, vf=vf, omega_ratio=omega_ratio, progress=progress,
                                  predictor=predictor))


def parallel_lco(systems: dict, amplitudes_deg, solver, checkpoint_root, workers: int | None = None,
                 scheduler: str | None = None, vf=None, omega_ratio=None, progress=None, predictor: str = "secant"):
    """The LCO curves of several harmonic counts at once, one per task ({H: system} → {H: records}; ``solver``: one
    for all or {H: solver}); each curve
    cold-starts (the serial run starts H + 1 from H's first point instead) and checkpoints in ``<root>/H<h>/``."""
    if checkpoint_root is None:
        raise ValueError("out: a sweep on a cluster needs a results folder (its checkpoint folder holds the points)")
    root = Path(checkpoint_root)
    Hs = sorted(systems)
    solvers = {H: _portable(solver[H] if isinstance(solver, dict) else solver) for H in Hs}
    tasks = [(_lco_harmonic, (systems[H], list(amplitudes_deg), solvers[H], root / f"H{H}", vf, omega_ratio,
                              root / f"H{H}.log", predictor)) for H in Hs]
    results = run_on_cluster(lambda n_workers: tasks, root, len(Hs) * len(amplitudes_deg), workers, scheduler,
                             progress)
    return dict(zip(Hs, results))


def _watch(futures, checkpoint_dir: Path, n_points: int, progress):
    """Points finished so far (their JSON files in the checkpoint folder) with an ETA, until every segment is done."""
    from dask.distributed import wait

    if progress is None:
        wait(futures)
        return
    start = time.perf_counter()
    before = len(list(checkpoint_dir.rglob("point_*.json")))
    shown = None
    while True:
        finished = sum(f.done() for f in futures)
        points = len(list(checkpoint_dir.rglob("point_*.json")))
        if (points, finished) != shown:
            new, elapsed = points - before, time.perf_counter() - start
            eta = f", ETA {elapsed / new * max(n_points - points, 0):.0f} s" if 0 < new and points < n_points else ""
            progress(f"cluster: {points}/{n_points} points written, {finished}/{len(futures)} segments done, "
                     f"{elapsed:.0f} s{eta}")
            shown = (points, finished)
        if finished == len(futures):
            return
        time.sleep(1.0)
