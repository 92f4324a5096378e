"""The coupled flow block's preconditioner with its frequency systems in one thread and in two, interleaved in one
process (so the machine's load hits both alike): build (Jacobian + factorizations), one apply, one jvp, and one
Newton-step linear solve J Δq = −R to 1e-3 at a saved coupled state.

    .venv/bin/python benchmarks/precond_threads.py --state benchmarks/out/flutter_point/state_inter_M0.83_medium_n3_0.5.npz

The thread count is read per call from TSAERO_SOLVER_THREADS (tsaero.solvers.jacobian.solver_threads). Prints the
medians of --repeats rounds and writes summary.json.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from precond_precision import state_arguments, system_at_state
from tsaero.aeroelastic.newton import CoupledProblem
from tsaero.io.results import jsonable
from tsaero.solvers.krylov import fgmres


def main(argv=None):
    ap = state_arguments(argparse.ArgumentParser())
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--applies", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/out/precond_threads")
    args = ap.parse_args(argv)
    system, x, n = system_at_state(args)
    problem = CoupledProblem(system)
    r, J = problem.residual(x), problem.linearize(x)
    fgmres(J, -r, problem.preconditioner(x), rtol=0.5, maxiter=2)  # compiles everything before the clock runs
    v = np.random.default_rng(0).standard_normal(x.size)
    threads = [int(t) for t in args.threads.split(",")]
    times = {t: dict(build_s=[], apply_s=[], jvp_s=[], solve_s=[], gmres=[]) for t in threads}
    for _ in range(args.repeats):
        for t in threads:
            os.environ["TSAERO_SOLVER_THREADS"] = str(t)
            t0 = time.perf_counter()
            P = problem.preconditioner(x)
            times[t]["build_s"].append(time.perf_counter() - t0)
            for _ in range(args.applies):
                t0 = time.perf_counter()
                P(v)
                times[t]["apply_s"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                J(v)
                times[t]["jvp_s"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            kr = fgmres(J, -r, P, 1e-3, restart=30, maxiter=300)
            times[t]["solve_s"].append(time.perf_counter() - t0)
            times[t]["gmres"].append(kr.iterations)
    rows = [dict(threads=t, **{k: float(np.median(vs)) for k, vs in times[t].items()}) for t in threads]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(dict(state=args.state, case=args.case, mesh=args.mesh,
                                                               mach=args.mach, instances=n, rows=rows)), indent=1))
    print(f"{args.case} M = {args.mach}, {args.mesh}, n = {n}: medians of {args.repeats} rounds")
    print(f"{'threads':>7} {'build s':>8} {'apply ms':>9} {'jvp ms':>7} {'solve s':>8} {'GMRES':>6}")
    for row in rows:
        print(f"{row['threads']:>7} {row['build_s']:>8.2f} {1e3 * row['apply_s']:>9.1f} {1e3 * row['jvp_s']:>7.1f} "
              f"{row['solve_s']:>8.2f} {row['gmres']:>6.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
