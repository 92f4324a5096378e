"""`forced_time_accurate` and `simulate`: the time-accurate reference (BDF2 dual time; Newmark-β coupled to it)
marching the problem the time-spectral analyses solve (built from the same `ProblemDefinition`)."""
from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import checks
from ..aeroelastic.motion import magnitude_phase
from ..aeroelastic.sweeps import read_start_state
from ..aeroelastic.system import AeroelasticState
from ..io import ResultsFolder
from ..io.results import atomic_file, jsonable
from ..problem import ProblemDefinition
from ..timeaccurate.coupled import AeroelasticMarcher, analyse_response
from ..timeaccurate.dualtime import DualTimeStepper, StepRecord, step_solver
from ..timespectral import spectral_derivative_matrix, trigonometric_interpolation
from . import plots
from .flow import forced_case, forced_reference, periodic_loads, solve_forced, steady_start
from .result import Result, compare, resolve_case

# Written to a log file (no terminal), the march prints one line at every twentieth of its steps instead of a bar
# that rich would show only when it ends
MARCH_LOG_LINES = 20


@contextlib.contextmanager
def _stop_on_sigterm():
    """A list whose first item turns True when SIGTERM (`kill`, a batch scheduler's time limit) arrives inside the
    block; the march ends after the step it is in, so its history and checkpoint stay whole. A march started in
    the background, where the shell has SIGINT ignored, can so still be ended with its results written. Only the
    main thread may set a handler (a Dask worker's task runs in another): elsewhere the flag never turns."""
    stop = [False]
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def request_stop(signum, frame):
        stop[0] = True

    previous = signal.signal(signal.SIGTERM, request_stop)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGTERM, previous)


def _march(n_steps, label, progress, step, done: int = 0):
    """Run `step(k)` (returning a status text) for k = done + 1 … n_steps under a rich progress bar if `progress`
    (plain lines with the elapsed time and an estimate of the rest where stderr is not a terminal); Ctrl-C, or
    SIGTERM after the step it arrives in, ends the march early (the results so far are kept). Returns whether it
    was interrupted."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    plain = bool(progress) and not console.is_terminal
    every, t0 = max(1, (n_steps - done) // MARCH_LOG_LINES), time.perf_counter()
    with _stop_on_sigterm() as stop, Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"), console=console, disable=not progress or plain) as bar:
        task = bar.add_task(label, total=n_steps, completed=done, info="")
        try:
            for k in range(done + 1, n_steps + 1):
                info = step(k)
                bar.update(task, advance=1, info=info)
                if plain and ((k - done) % every == 0 or k == n_steps):
                    spent = time.perf_counter() - t0
                    console.print(f"{label}: step {k}/{n_steps}, {spent:.0f} s, ≈ "
                                  f"{spent / (k - done) * (n_steps - k):.0f} s to go, {info}", highlight=False,
                                  markup=False)
                if stop[0]:
                    console.print(f"{label}: stopped by SIGTERM after step {k}/{n_steps}", highlight=False,
                                  markup=False)
                    return True
        except KeyboardInterrupt:
            return True
    return False


MARCH_CHECKPOINT = "march.npz"
# `simulate` saves its march every this many steps (a quarter of a pitch period at the default Δτ = 0.08)
SIMULATE_CHECKPOINT_STEPS = 20
_RECORD_FIELDS = ("t", "alpha", "plunge_c", "loads", "converged", "newton", "residual0", "residual", "order")
_STAT_FIELDS = ("factorizations", "t_factor", "newton", "steps", "wall_time", "retries")


def march_checkpoint(out, resume: bool):
    """(the march's checkpoint file <out>.checkpoint/march.npz or None without ``out``, whether to resume from
    it); ``resume`` without ``out`` is refused."""
    if resume and out is None:
        raise ValueError("resume: needs out (the march is checkpointed in <out>.checkpoint/)")
    if out is None:
        return None, False
    ck = Path(str(out).rstrip("/") + ".checkpoint") / MARCH_CHECKPOINT
    return ck, resume and ck.exists()


def save_march(path, key: dict, stepper: DualTimeStepper, extra: dict):
    """The march so far — the BDF history (two flows and positions, the last step's size), time, every step's
    record, the stepper's counters, the run's defining parameters `key` and the start's results `extra` — as one
    .npz, atomically."""
    recs = stepper.records
    arrays = {f"rec_{f}": np.array([getattr(r, f) for r in recs]) for f in _RECORD_FIELDS}
    if not recs:
        arrays["rec_loads"] = np.zeros((0, 3))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path, "wb") as f:
        np.savez(f, key=json.dumps(key, sort_keys=True), extra=json.dumps(jsonable(extra)),
                 stats=json.dumps({k: stepper.stats.get(k, 0) for k in _STAT_FIELDS}),
                 q_hist=np.stack([np.asarray(q) for q in stepper.q_hist]), a_hist=np.array(stepper.a_hist),
                 h_hist=np.array(stepper.h_hist), t=np.array(stepper.t), dt_prev=np.array(stepper.dt_prev), **arrays)


def load_march(path, key: dict, stepper: DualTimeStepper) -> dict:
    """Put a march saved by `save_march` back into `stepper` (history, time, records, counters); return its
    `extra`. A checkpoint written for other parameters is refused, naming them (``periods`` may grow)."""
    d = np.load(path)
    saved = json.loads(str(d["key"]))
    differ = sorted(k for k in set(saved) | set(key) if saved.get(k) != key.get(k))
    if differ:
        raise ValueError(f"resume: {path} was written for " + ", ".join(f"{k}={saved.get(k)!r}" for k in differ)
                         + "; this run asks " + ", ".join(f"{k}={key.get(k)!r}" for k in differ))
    stepper.q_hist = [jnp.asarray(q) for q in d["q_hist"]]
    stepper.a_hist, stepper.h_hist = [float(a) for a in d["a_hist"]], [float(h) for h in d["h_hist"]]
    stepper.t = float(d["t"])
    stepper.dt_prev = float(d["dt_prev"]) if "dt_prev" in d else stepper.dt
    cols = [d[f"rec_{f}"] for f in _RECORD_FIELDS]
    stepper.records = [StepRecord(float(t), float(a), float(h), np.asarray(L), bool(c), int(nw), float(r0), float(r),
                                  int(o)) for t, a, h, L, c, nw, r0, r, o in zip(*cols, strict=True)]
    stepper.stats.update(json.loads(str(d["stats"])))
    return json.loads(str(d["extra"]))


def forced_time_accurate(case="ct6", mesh: str = "coarse", steps_per_period: int = 64, periods: int = 6,
                         alpha_amplitude_deg: float | None = None, gcl: bool = False, step_rtol: float = 1e-6,
                         reuse_preconditioner: int = 8, start: str = "steady", start_harmonics: int = 3, out=None,
                         progress=False, model: str = "euler", reynolds: float | None = None,
                         resume: bool = False) -> Result:
    """Forced pitching, time accurate: α = α_m + α₁ sin(ωt) by BDF2 from one of two starts.

    ``start="steady"``: the steady flow at α_m, released at t = 0 (first step BDF1) — the thesis's procedure,
    whose start-up transient takes several periods to leave. ``start="time-spectral"``: the periodic
    time-spectral solution with ``start_harmonics`` harmonics on the same mesh, its interpolant (eq. 2.38) at
    t = 0 and t = −Δt as the BDF2 history; the march then only has to remove the (small) difference between the
    two discretizations in time, which the per-period change of max Cl shows.

    ``model`` "rans" / "laminar" at ``reynolds`` (default: the case's): the BDF2 step of `TimeAccurateRansFlow`
    on the RANS O-grid (the Table 6.4 reference), compared with Table 6.4's TA column.

    With ``out`` the march is checkpointed in ``<out>.checkpoint/march.npz`` every N/8 steps; ``resume``
    continues from there (the start is not recomputed), also to more ``periods`` than the first run asked.
    """
    case = forced_case(case, alpha_amplitude_deg)
    checks.one_of(start, ("steady", "time-spectral"), "start")
    N = checks.integer(steps_per_period, "steps_per_period", 4)
    checks.integer(periods, "periods", 1)
    ck, resuming = march_checkpoint(out, resume)
    t_start = time.perf_counter()
    definition = ProblemDefinition.from_case(case, mesh=mesh, gcl=gcl, model=model, reynolds=reynolds)
    flow = definition.time_accurate()
    f = case.forcing
    a1, w = np.radians(f.alpha_amplitude_deg), f.omega_flow(definition.mach)
    dt = 2 * np.pi / w / N
    stepper = DualTimeStepper(flow, dt, solver=step_solver(step_rtol), reuse_preconditioner=reuse_preconditioner)
    key = dict(case=case.name, alpha_amplitude_deg=f.alpha_amplitude_deg, mesh=mesh, steps_per_period=N, gcl=gcl,
               step_rtol=step_rtol, reuse_preconditioner=reuse_preconditioner, start=start,
               start_harmonics=start_harmonics if start == "time-spectral" else None, model=model,
               reynolds=definition.reynolds if definition.viscous else None)
    if resuming:
        extra = load_march(ck, key, stepper)
    else:
        extra = dict(start_maxima=None)
        if start == "steady":
            st0 = steady_start(definition)
            stepper.start(st0.value[0], 0.0, 0.0)
        else:
            st0, ts_flow, ts_motion = solve_forced(case, mesh, start_harmonics, gcl=gcl, model=model,
                                                   reynolds=reynolds)
            _, _, ts_fine = periodic_loads(ts_flow, jnp.asarray(st0.value), ts_motion)
            extra["start_maxima"] = dict(max_cl=float(ts_fine[:, 0].max()), max_cm=float(ts_fine[:, 2].max()))
            q_prev = trigonometric_interpolation(np.asarray(st0.value), w, [-dt])[0]
            stepper.start(st0.value[0], 0.0, 0.0, previous=(q_prev, a1 * np.sin(-w * dt), 0.0))
        extra.update(start_converged=bool(st0.converged), start_wall_time_s=time.perf_counter() - t_start,
                     loads0=stepper.loads(stepper.q, 0.0, 0.0))
    resumed_from = len(stepper.records)
    start_maxima, loads0 = extra["start_maxima"], np.asarray(extra["loads0"])

    def checkpoint():
        if ck is not None:
            save_march(ck, key, stepper, extra)

    every = max(1, N // 8)
    if not resuming:
        checkpoint()  # the start alone is worth keeping: on medium RANS it is a quarter of an hour

    def step(k):
        rec = stepper.step(a1 * np.sin(w * k * dt))
        if k % every == 0:
            checkpoint()
        return f"Cl {rec.loads[0]:+.4f} Newton {rec.newton}"

    interrupted = _march(N * periods, f"{case.name} {mesh} N={N}", progress, step, done=min(resumed_from, N * periods))
    if len(stepper.records) % every:  # the steps since the last periodic save
        checkpoint()
    recs = stepper.records
    t = np.array([0.0] + [r.t for r in recs])
    alpha = case.alpha_mean_deg + np.degrees(np.array([0.0] + [r.alpha for r in recs]))
    L = np.vstack([loads0] + [r.loads for r in recs])
    done = len(recs) // N
    per_period = [dict(period=p + 1, max_cl=float(L[p * N + 1 : (p + 1) * N + 1, 0].max()),
                       max_cm=float(L[p * N + 1 : (p + 1) * N + 1, 2].max()),
                       min_cl=float(L[p * N + 1 : (p + 1) * N + 1, 0].min())) for p in range(done)]
    last = slice(len(t) - N, len(t)) if done else slice(0, len(t))
    change = (abs(per_period[-1]["max_cl"] - per_period[-2]["max_cl"]) / abs(per_period[-1]["max_cl"])
              if len(per_period) >= 2 else None)
    summary = dict(
        analysis="forced-time-accurate", case=case.name, airfoil=case.airfoil, mach=definition.mach,
        alpha_mean_deg=case.alpha_mean_deg, alpha_amplitude_deg=f.alpha_amplitude_deg,
        reduced_frequency=f.reduced_frequency, mesh=mesh, grid=[flow.grid.ni, flow.grid.nj],
        scheme="BDF2 (BDF1 first step), dual time / Newton–Krylov", gcl=gcl, steps_per_period=N, periods=periods,
        periods_done=done, dt=dt, step_rtol=step_rtol, reuse_preconditioner=reuse_preconditioner,
        max_cl=float(L[last, 0].max()), max_cm=float(L[last, 2].max()), last_period_max_cl_change=change,
        per_period=per_period,
        converged=bool(stepper.all_converged and not interrupted and done == periods),
        steps_converged=int(sum(r.converged for r in recs)), steps=len(recs), interrupted=interrupted,
        newton_per_step=float(np.mean([r.newton for r in recs])) if recs else None,
        factorizations=stepper.stats["factorizations"], start=start,
        start_harmonics=start_harmonics if start == "time-spectral" else None,
        start_converged=extra["start_converged"], start_wall_time_s=extra["start_wall_time_s"],
        wall_time_s=time.perf_counter() - t_start, resumed_from_step=resumed_from if resume else None,
        checkpoint=None if ck is None else str(ck),
        wall_time_per_period_s=stepper.stats["wall_time"] / max(len(recs) / N, 1e-300))
    summary.update(model=model, reynolds=definition.reynolds if definition.viscous else None)
    if start_maxima is not None:
        # The start is itself a result: TS(h) against this march on the same grid, the Table 6.4 comparison.
        summary.update(start_max_cl=start_maxima["max_cl"], start_max_cm=start_maxima["max_cm"],
                       start_vs_ta_pct=dict(max_cl=100 * (start_maxima["max_cl"] / summary["max_cl"] - 1),
                                            max_cm=100 * (start_maxima["max_cm"] / summary["max_cm"] - 1)))
    summary.update(comparison=forced_reference(case, mesh, "TA", summary, model), reference=case.reference)
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("history.csv", ["step", "t", "alpha_deg", "cl", "cd", "cm", "newton", "residual0", "residual",
                                   "converged"],
                   [(0, 0.0, alpha[0], *L[0], 0, 0.0, 0.0, True)]
                   + [(k + 1, r.t, alpha[k + 1], *r.loads, r.newton, r.residual0, r.residual, r.converged)
                      for k, r in enumerate(recs)])
            rf.csv("loop.csv", ["t", "alpha_deg", "cl", "cd", "cm"], [(t[i], alpha[i], *L[i]) for i in range(len(t))[last]])
            plots.load_loops(rf.path("loops.png"), alpha[last], L[last], None, None, f"TA N={N}, last period",
                             f"{case.name} M={definition.mach} k={f.reduced_frequency} {mesh}, time accurate: "
                             f"max Cl={summary['max_cl']:.5f}, max Cm={summary['max_cm']:.5f}")
            plots.histories(rf.path("history.png"), t * w / (2 * np.pi), [(alpha, "α (deg)"), (L[:, 0], "Cl"),
                                                                        (L[:, 2], "Cm")], "t / T", None)
    return Result(summary, [r.__dict__ for r in recs], stepper.q)


def periodic_start(state: AeroelasticState, flow_shape, dtau: float):
    """Initial data of a march from a time-spectral aeroelastic state q = (V_f, ω̄, hⁿ, αⁿ, ζⁿ) (eq. 3.2).

    Returns (flow at τ = 0, u(0) = (h/b, α), du/dτ(0), (flow, u) at τ = −Δτ, info). The instances sit at
    τ_i = 2π i/(ω̄ n); values between them come from the trigonometric interpolant (eq. 2.38).
    """
    om = float(np.asarray(state.omega_ratio))
    zeta = np.asarray(state.flow)
    if zeta.ndim != 4 or tuple(zeta.shape[1:]) != tuple(flow_shape):
        raise ValueError(f"start_state: its flow has shape {zeta.shape[1:]}, the mesh needs {tuple(flow_shape)} "
                         "(was it solved on another mesh?)")
    u_inst = np.stack([np.asarray(state.plunge_b), np.asarray(state.alpha)], axis=1)  # (n, 2)
    D = np.asarray(spectral_derivative_matrix(len(u_inst), om))
    u_prev = trigonometric_interpolation(u_inst, om, [-dtau])[0]
    q_prev = trigonometric_interpolation(zeta, om, [-dtau])[0]
    mag, _ = magnitude_phase(jnp.asarray(state.alpha))
    info = dict(method="time-spectral", vf=float(np.asarray(state.vf)), omega_ratio=om, instances=len(u_inst),
                alpha1_deg=float(np.degrees(float(mag))))
    return jnp.asarray(zeta[0]), u_inst[0], (D @ u_inst)[0], (jnp.asarray(q_prev), u_prev), info


def simulate(case="thomas-lco", mach: float | None = None, vf: float | None = None, mesh: str = "coarse",
             dtau: float = 0.08, periods: float = 60, alpha0_deg: float = 0.5, start_from=None,
             step_rtol: float = 1e-6, coupling_tol: float = 1e-8, reuse_preconditioner: int = 8, gcl: bool = False,
             design=None, out=None, progress=False, model: str = "euler", reynolds: float | None = None,
             resume: bool = False) -> Result:
    """Free response of a typical-section case for `periods` pitch natural periods 2π/ω_α; Δτ = ω_α Δt.

    ``model`` "rans" / "laminar" at ``reynolds`` per chord (default: the case's, held fixed: `tsaero.cases`): the
    RANS-SA dual-time step (`TimeAccurateRansFlow`), loads with the moving wall's friction.

    Start: from α(0) = α₀ at rest with the flow steady at α₀; or, with ``start_from`` (an `AeroelasticState` of
    the time-spectral system or the .npz file of one, e.g. an LCO point saved by `lco`), from that periodic motion:
    section position and velocity from its interpolant at τ = 0 (velocity = D(ω̄)·u, eq. 2.30), the flow at τ = 0
    and τ = −Δτ as the BDF2 history; its V_f is the default `vf`. The march then shows whether, and how fast, the
    time-accurate motion leaves the time-spectral one. ``design``: a shape design (`ShapeDesign`, or the
    design.json an `optimize` run writes, whose mean angle then replaces the case's) marched on its own grid.

    With ``out`` the march is checkpointed in ``<out>.checkpoint/march.npz`` every `SIMULATE_CHECKPOINT_STEPS`
    steps (a medium march of hard steps runs for hours); ``resume`` continues from there, also to more
    ``periods``. A checkpoint of other parameters (V_f, mesh, Δτ, the design, the start, ...) is refused.
    """
    ck, resuming = march_checkpoint(out, resume)
    case = resolve_case(case, "section")
    from .design import design_case

    case, shape, design_record = design_case(case, design)
    section = case.section
    state, label = read_start_state(start_from)
    if vf is None and state is not None:
        vf = float(state.vf)
    if vf is None:
        raise ValueError("vf: give the speed index V_f (> 0), or start_from a state that carries one")
    checks.positive(vf, "vf")
    checks.positive(dtau, "dt")
    checks.positive(periods, "periods")
    checks.number(alpha0_deg, "alpha0")
    t_start = time.perf_counter()
    definition = ProblemDefinition.from_case(case, mach, mesh, gcl=gcl, shape=shape, model=model, reynolds=reynolds)
    flow = definition.time_accurate()
    a0 = np.radians(alpha0_deg)
    m = AeroelasticMarcher(section, flow, definition.mach, vf, dtau, coupling_tol=coupling_tol,
                           stepper_kwargs=dict(solver=step_solver(step_rtol), reuse_preconditioner=reuse_preconditioner))
    key = dict(case=case.name, mach=definition.mach, vf=vf, mesh=mesh, dtau=dtau, step_rtol=step_rtol,
               coupling_tol=coupling_tol, reuse_preconditioner=reuse_preconditioner, gcl=gcl, model=model,
               reynolds=definition.reynolds if definition.viscous else None, design=design_record,
               alpha_mean_deg=case.alpha_mean_deg, start=label if state is not None else f"rest {alpha0_deg}")
    key = json.loads(json.dumps(jsonable(key)))  # as a checkpoint reads it back
    if resuming:
        extra = load_march(ck, key, m.stepper)
        m.restore(extra["marcher"])
        start_info = extra["start_info"]
    else:
        start_info = dict(method="rest", alpha0_deg=alpha0_deg)
        if state is None:
            m.start(steady_start(definition, a0).value[0], (0.0, a0))
        else:
            q0, u0, v0, prev, start_info = periodic_start(state, flow.shape, dtau)
            start_info["source"] = label
            m.start(q0, u0, v0, previous=prev)
    resumed_from = len(m.history.tau) - 1

    def checkpoint():
        if ck is not None:
            save_march(ck, key, m.stepper, dict(marcher=m.snapshot(), start_info=start_info))

    def step(k):
        H = m.step()
        if k % SIMULATE_CHECKPOINT_STEPS == 0:
            checkpoint()
        return f"α {np.degrees(H.alpha[-1]):+.3f}° sub {H.subiterations[-1]}"

    n_steps = int(np.ceil(periods * 2 * np.pi / dtau))
    interrupted = _march(n_steps, f"{case.name} M={definition.mach} Vf={vf} {mesh}", progress, step,
                         done=min(resumed_from, n_steps))
    if (len(m.history.tau) - 1) % SIMULATE_CHECKPOINT_STEPS:
        checkpoint()
    H = m.history.arrays()
    resp, resp_h = analyse_response(H["tau"], H["alpha"]), analyse_response(H["tau"], H["plunge_b"])
    ref = case.reference.get("simulate", {})
    summary = dict(
        analysis="simulate", case=case.name, airfoil=case.airfoil, alpha_mean_deg=case.alpha_mean_deg,
        design=design_record,
        mach=definition.mach, vf=vf, mesh=mesh, grid=[flow.grid.ni, flow.grid.nj], model=model,
        reynolds=definition.reynolds if definition.viscous else None,
        structure={k: getattr(section, k) for k in ("a", "x_alpha", "r_alpha2", "omega_h_ratio", "mu", "omega_alpha_rad_s")},
        integrator="Newmark-β average acceleration (β=1/4, γ=1/2), strongly coupled sub-iterations; flow BDF2 dual time",
        dtau=dtau, dt_s=dtau / section.omega_alpha_rad_s, dt_flow=m.dt_flow, omega_alpha_flow=m.omega_alpha_flow,
        periods=periods, periods_marched=float((H["tau"][-1] - H["tau"][0]) / (2 * np.pi)),
        steps=len(H["tau"]) - 1, alpha0_deg=alpha0_deg if state is None else None, start=start_info,
        state=resp["state"], periodic=resp["periodic"], alpha1_deg=resp["alpha1_deg"],
        frequency_ratio=resp["frequency_ratio"], growth_rate=resp["growth_rate"], damping=resp["damping"],
        peak_spread=resp.get("peak_spread"),
        plunge=dict(state=resp_h["state"], plunge_b_1=None if resp_h["alpha1_deg"] is None
                    else float(np.radians(resp_h["alpha1_deg"]))),
        peaks=dict(tau=resp["peak_tau"], alpha_deg=resp["peak_alpha_deg"]),
        comparison=[compare(f"|α₁| (deg) at V_f = {ref['vf']}", resp["alpha1_deg"], ref["alpha1_deg"], ref["source"])]
        if ref and abs(vf - ref["vf"]) < 1e-3 else [], reference=case.reference,
        coupling_converged_steps=int(np.sum(H["coupling_converged"][1:])),
        flow_converged_steps=int(np.sum(H["flow_converged"][1:])),
        converged=bool(np.all(H["coupling_converged"]) and np.all(H["flow_converged"])),
        mean_subiterations=float(np.mean(H["subiterations"][1:])) if len(H["tau"]) > 1 else None,
        halved_steps=m.halved_steps,
        interrupted=interrupted, wall_time_s=time.perf_counter() - t_start,
        # the steps' own time over every run of a resumed march (checkpointed with the stepper's counters)
        march_wall_time_s=float(m.stepper.stats["wall_time"]),
        resumed_from_step=resumed_from if resume else None, checkpoint=None if ck is None else str(ck))
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("history.csv", ["tau", "t_s", "plunge_b", "alpha_deg", "cl", "cm", "subiterations",
                                   "coupling_converged", "flow_converged", "newton"],
                   [(H["tau"][i], H["tau"][i] / section.omega_alpha_rad_s, H["plunge_b"][i], np.degrees(H["alpha"][i]),
                     H["cl"][i], H["cm"][i], H["subiterations"][i], H["coupling_converged"][i], H["flow_converged"][i],
                     H["newton"][i]) for i in range(len(H["tau"]))])
            a1 = "—" if summary["alpha1_deg"] is None else f"{summary['alpha1_deg']:.3f}°"
            fr = "—" if summary["frequency_ratio"] is None else f"{summary['frequency_ratio']:.4f}"
            plots.histories(rf.path("history.png"), H["tau"], [(np.degrees(H["alpha"]), "α (deg)"),
                                                               (H["plunge_b"], "h/b"), (H["cl"], "Cl"), (H["cm"], "Cm")],
                            "ω_α t", f"{case.name} M={definition.mach} V_f={vf:.4f} {mesh}: {resp['state']}, "
                                     f"|α₁|={a1}, ω/ω_α={fr}")
            plots.envelope(rf.path("envelope.png"), resp["peak_tau"], resp["peak_alpha_deg"], resp["growth_rate"])
    return Result(summary, [dict(zip(H, vals)) for vals in zip(*H.values())], m.stepper.q)
