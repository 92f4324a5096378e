"""`flutter`, `flutter_boundary` and `lco` (thesis §6.1.2–6.1.4): the coupled Newton–Krylov analyses of a typical
section, from the case to the results folder, with the warm-start orchestration of §3.2."""
from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import checks
from ..aeroelastic.newton import CoupledNewtonKrylov
from ..aeroelastic.sweeps import (
    PREDICTORS,
    check_arclength_options,
    check_warm_start,
    first_start,
    lco_curve,
    point_record,
    read_start_state,
    solve_after_two_level,
    solve_point,
    two_level_warm_start,
)
from ..aeroelastic.sweeps import flutter_boundary as _boundary
from ..aeroelastic.system import AeroelasticSystem, build_system, system_loads
from ..flow.problem import flow_wall_cp
from ..flow.solve import check_time_coupling
from ..io import ResultsFolder
from ..problem import ProblemDefinition
from ..timespectral import instance_times, trigonometric_interpolation
from . import plots
from .flow import wall_x, write_flow_files
from .result import Result, compare, progress_printer, resolve_case

# The round-off floor of ‖R‖ of the coupled RANS-SA system, above the Euler one (CoupledNewtonKrylov.atol, 1e-13):
# measured on the tiny RANS grid (Isogai M = 0.70, Thomas M = 0.80 at 1°, n = 3) the line search stalled at
# 1.2e-13 … 2.5e-13 (a rtol·‖R₀‖ target of 6e-14 unreachable); the coarse Isogai M = 0.70 point ended at 2.5e-13.
VISCOUS_COUPLED_ATOL = 1e-12


def coupled_solver(precond: str = "direct", rtol: float = 1e-10, max_steps: int = 40, refresh_every: int = 10,
                   diagonal_correction: float = 0.0, progress=None, flow_precision: str | None = None,
                   flow_corrections: int = 0, model: str = "euler", flow_block: str = "spectral",
                   refresh_krylov_iterations: int | None = None,
                   refresh_krylov_rate: float | None = None, forcing_max: float | None = None) -> CoupledNewtonKrylov:
    """The coupled solver from user settings (`CoupledNewtonKrylov` validates them; the checks here only name the
    fields by their command-line options where those differ); ``model``: a viscous one gets the RANS round-off
    floor `VISCOUS_COUPLED_ATOL` as its absolute tolerance."""
    checks.number(diagonal_correction, "diag_corr", 0.0, open_low=False)
    checks.number(rtol, "rtol", 0.0)
    checks.integer(refresh_every, "flow_refresh", 1)
    cb = None
    if progress is not None:
        cb = lambda h: progress(  # noqa: E731
            f"    Newton {h['step']:3d}  ‖R‖ {h['residual']:.3e}  GMRES {h['gmres']:3d}  θ {h['step_length']:.3f}  "
            f"V_f {h['vf']:.5f}  ω/ω_α {h['omega_ratio']:.5f}  {h['time']:.1f} s")
    extra = {} if model == "euler" else dict(atol=VISCOUS_COUPLED_ATOL)
    if refresh_krylov_iterations is not None:
        extra["refresh_krylov_iterations"] = checks.integer(refresh_krylov_iterations, "refresh_krylov_iterations", 1)
    if refresh_krylov_rate is not None:
        extra["refresh_krylov_rate"] = checks.positive(refresh_krylov_rate, "refresh_krylov_rate")
    if forcing_max is not None:
        extra["forcing_max"] = forcing_max  # CoupledNewtonKrylov checks the range
    extra["flow_time_coupling"] = check_time_coupling(flow_block, "flow_block")
    return CoupledNewtonKrylov(rtol=rtol, precond=precond, diagonal_correction=diagonal_correction,
                               max_steps=max_steps, refresh_every=refresh_every, callback=cb,
                               flow_precision=flow_precision, flow_corrections=flow_corrections, **extra)


def _system(case, mach, mesh, instances, amplitude_deg, model: str = "euler",
            reynolds: float | None = None, shape=None) -> AeroelasticSystem:
    """The coupled system of a case; ``model`` "rans"/"laminar" at ``reynolds`` per chord (default: the case's),
    held fixed as V_f changes (`tsaero.cases.Case.reynolds`); ``shape`` a `ShapeDesign`'s grid."""
    checks.odd_instances(instances)
    checks.positive(amplitude_deg, "amplitude_deg")
    if mach is not None:
        checks.mach(mach)
    definition = ProblemDefinition.from_case(case, mach, mesh, model=model, reynolds=reynolds, shape=shape)
    return build_system(case.section, definition, instances, np.radians(amplitude_deg))


def _model_fields(system: AeroelasticSystem) -> dict:
    d = system.definition
    return dict(model=d.model, reynolds=d.reynolds if d.viscous else None)


def _start_checks(vf, omega_ratio):
    if vf is not None:
        checks.positive(vf, "vf")
    if omega_ratio is not None:
        checks.positive(omega_ratio, "omega_ratio")


def _model_reference(case, model: str = "euler") -> dict:
    """The thesis's references of a model: the case's own (Euler), or for the viscous models its RANS-SA ones
    (reference["viscous"]; none for a case without them)."""
    return case.reference if model == "euler" else case.reference.get("viscous", {})


def _thesis_vf(case, mach, model: str = "euler") -> list:
    """The thesis's V_f at this Mach number, from `_model_reference`."""
    refs = _model_reference(case, model)
    ref = refs.get("vf", {}).get(f"{mach:.2f}")
    label = f"V_f at M = {mach:.2f}" + ("" if model == "euler" else f" ({model})")
    return [compare(label, None, ref, refs.get("source", ""))] if ref else []


def write_motion(rf: ResultsFolder, system: AeroelasticSystem, q, title: str):
    """The motion found: α and h/b over one period, the C_l–α loop, C_p per instance, and the flow per instance."""
    n, om = system.n, float(q.omega_ratio)
    motion = system.motion(q)
    loads = np.asarray(system_loads(system, q))
    tau_i = instance_times(n, om)
    tau = np.linspace(0.0, 2 * np.pi / om, 241)
    u = trigonometric_interpolation(np.stack([np.asarray(q.alpha), np.asarray(q.plunge_b)], 1), om, tau)
    loads_fine = trigonometric_interpolation(loads, om, tau)
    alpha_i = np.degrees(np.asarray(q.alpha))
    rf.csv("motion.csv", ["tau", "alpha_deg", "plunge_b", "cl", "cd", "cm"],
           [(tau[k], np.degrees(u[k, 0]), u[k, 1], *loads_fine[k]) for k in range(len(tau))])
    plots.motion(rf.path("motion.png"), tau, np.degrees(u[:, 0]), u[:, 1], tau_i, alpha_i, np.asarray(q.plunge_b), title)
    plots.load_loops(rf.path("cl_alpha_loop.png"), np.degrees(u[:, 0]), loads_fine, alpha_i, loads, "interpolant", title)
    x, _ = wall_x(system.flow)
    cp = np.asarray(flow_wall_cp(system.flow, jnp.asarray(q.flow), motion))
    plots.surface_cp(rf.path("cp_instances.png"), x, cp, title, labels=[f"instance {k}" for k in range(n)])
    write_flow_files(rf, system.flow, jnp.asarray(q.flow), motion)


def flutter(case="isogai", mach: float | None = None, mesh: str = "coarse", amplitude_deg: float | None = None,
            instances: int = 3, precond="direct", vf: float | None = None, omega_ratio: float | None = None,
            warm_start_from: float | None = None, warm_start: str = "two-level", rtol: float = 1e-10,
            max_steps: int = 40, refresh_every: int = 10, diagonal_correction: float = 0.0,
            flow_precision: str | None = None, flow_corrections: int = 0, out=None,
            progress=None, model: str = "euler", reynolds: float | None = None, design=None) -> Result:
    """One flutter/LCO point of a typical-section case by coupled Newton–Krylov (ch. 3, §6.1.4).

    The start: the user's (V_f, ω/ω_α), else the linear estimate (carried up in Mach and through the coarser
    nested grids: `first_start`); with ``warm_start_from`` = M₀ the point at M₀ is solved first and the requested
    Mach warm-started from it (§3.2; "two-level" through the next coarser grid first). ``precond`` may be a list:
    the same start is then solved with each preconditioner (the Fig. 6.15 comparison). ``design``: an optimized
    section (an `optimize` results folder or its design.json; its shape on every grid level of the start, its
    mean angle in place of the case's), e.g. its small-amplitude flutter speed; no thesis number then.
    """
    from .design import design_case, design_reference, design_root_check

    progress = progress_printer(progress)
    case = resolve_case(case, "section")
    case, shape, design_record = design_case(case, design)
    reference = design_reference(design)
    preconds = [precond] if isinstance(precond, str) else list(precond)
    amp = case.amplitude_deg if amplitude_deg is None else amplitude_deg
    target = _system(case, mach, mesh, instances, amp, model, reynolds, shape)
    _start_checks(vf, omega_ratio)
    check_warm_start(warm_start)
    solvers = {pc: coupled_solver(pc, rtol, max_steps, refresh_every, diagonal_correction, progress, flow_precision,
                                    flow_corrections, model) for pc in preconds}
    solver = solvers[preconds[0]]
    t0 = time.perf_counter()
    summary = dict(analysis="flutter", case=case.name, airfoil=case.airfoil, alpha_mean_deg=case.alpha_mean_deg,
                   mesh=mesh, grid=[target.flow.grid.ni, target.flow.grid.nj], mach=target.mach, amplitude_deg=amp,
                   instances=instances, warm_start=warm_start if warm_start_from is not None else None,
                   design=design_record, **_model_fields(target))
    if warm_start_from is not None:
        prev = target.at(mach=checks.mach(warm_start_from, "warm_start_from"))
        q0, info = first_start(prev, vf, omega_ratio, solver, progress)
        if progress:
            progress(f"warm-start point M = {warm_start_from}")
        sol_prev, _ = solve_point(prev, q0, solver, progress=progress)
        summary["warm_start_point"] = point_record(prev, sol_prev, dict(start=info))
        if not sol_prev.converged and progress:
            progress(f"the warm-start point M = {warm_start_from} did not converge: {sol_prev.message}")
        start, info = sol_prev.value, dict(method=f"warm start from M = {warm_start_from} (§3.2)")
        if warm_start == "two-level":
            start, tl = two_level_warm_start(start, target, solver, progress=progress)
            info = dict(tl, method=f"{info['method']}, {tl['method']}")
    elif shape is None:
        start, info = first_start(target, vf, omega_ratio, solver, progress)
    else:
        start, info = _design_start(target, shape, vf, omega_ratio, solver, progress)
    runs, sols, problem = {}, {}, solver.problem(target)
    solve = solve_after_two_level if warm_start_from is not None and warm_start == "two-level" else solve_point
    if info.get("design_continuation"):  # a converged state of this very system: no flow-only solve first
        solve = partial(solve_point, flow_first=False)
    for pc in preconds:
        if progress:
            progress(f"M = {target.mach}: precond {pc}")
        sols[pc], _ = solve(target, start, solvers[pc], problem=problem, progress=progress)
        runs[pc] = point_record(target, sols[pc], dict(start=info, precond=pc))
        if progress:
            r = runs[pc]
            progress(f"  {pc}: {r['message']}; V_f = {r['vf']:.5f}, ω/ω_α = {r['omega_ratio']:.5f}, "
                     f"{r['newton_steps']} steps, {r['gmres_total']} GMRES, {r['wall_time_s']:.1f} s")
    main = runs[preconds[0]]
    summary.update(vf=main["vf"], omega_ratio=main["omega_ratio"], reduced_frequency=main["reduced_frequency"],
                   converged=main["converged"], message=main["message"], newton_steps=main["newton_steps"],
                   gmres_total=main["gmres_total"], wall_time_s=time.perf_counter() - t0, point=main,
                   preconditioners={k: {kk: v[kk] for kk in ("converged", "vf", "omega_ratio", "newton_steps",
                                                             "gmres_total", "orders", "wall_time_s", "newton_time_s",
                                                             "history")} for k, v in runs.items()})
    check = design_root_check(reference, target.mach, mesh, amp, instances, main["vf"]) if main["converged"] else None
    if check is not None:
        summary["design_check"] = check
        _warn_other_root(check, main["vf"], progress)
    summary.update(comparison=[] if shape is not None else [dict(r, ours=main["vf"])
                                                           for r in _thesis_vf(case, target.mach, model)],
                   reference=case.reference)
    q = sols[preconds[0]].value
    if out is not None:
        title = f"{case.name}, M = {target.mach}, {mesh}, n = {instances}, |α₁| = {amp}°"
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("convergence.csv", ["precond", "step", "residual", "gmres", "step_length", "vf", "omega_ratio",
                                       "time_s"],
                   [(k, h["step"], h["residual"], h["gmres"], h["step_length"], h["vf"], h["omega_ratio"], h["time"])
                    for k, v in runs.items() for h in v["history"]])
            plots.convergence(rf.path("convergence.png"), {k: v["history"] for k, v in runs.items()}, title)
            write_motion(rf, target, q, f"{title}: V_f = {main['vf']:.4f}, ω/ω_α = {main['omega_ratio']:.4f}")
    return Result(summary, main["history"], q)


def _warn_other_root(check: dict, vf: float, progress):
    """Say so where a point of an optimized section is not the optimizer's own root (`design_root_check`)."""
    if not check["same_root"] and progress:
        progress(f"warning: V_f {vf:.6f} is not the optimizer's {check['optimizer_vf']:.6f} at the same set-up "
                 f"(relative difference {check['relative_difference']:.1e}): the start reached another root of this "
                 "system; start from the optimize run's optimized_state.npz (`lco --design --start-from`) for its own")


def _design_start(target: AeroelasticSystem, shape, vf, omega_ratio, solver, progress):
    """The start of an optimized section's point: the cold start with its shape on every level (`first_start`);
    where a level fails — an optimized shape on the tiny grid can (the coarse supercritical max-vf optimum did, on
    the way to its medium point) — the baseline section's point on the target grid, carried to the design by the
    design continuation of the optimizer (`LCODesign.solve` from Δx = 0)."""
    from ..aeroelastic.design import DesignFailure, LCODesign
    from ..solvers.solution import SolverError

    try:
        return first_start(target, vf, omega_ratio, solver, progress)
    except SolverError as exc:
        if progress:
            progress(f"  the cold start of the design failed ({exc}); the baseline section's point first, then the "
                     "design continuation from it")
        cold = str(exc)
    base = target.at(shape=None)  # the same system on the baseline section's grid
    q0, info = first_start(base, vf, omega_ratio, solver, progress)
    sol, _ = solve_point(base, q0, solver, progress=progress)
    if not sol.converged:
        raise SolverError(f"the design's cold start failed ({cold}), and so did the baseline section's point: "
                          f"{sol.message}", sol.history)
    x = np.r_[np.asarray(shape.displacements, dtype=float), shape.dalpha_deg]
    try:
        q, stats = LCODesign(base, shape.box(), solver).solve(x, sol.value, start_x=np.zeros_like(x))
    except DesignFailure as exc:
        raise SolverError(f"the design's cold start failed ({cold}), and so did the design continuation from the "
                          f"baseline section's point: {exc}", exc.history) from None
    method = f"baseline point, then the design continuation ({stats.get('method', '')}); its cold start failed: {cold}"
    return q, dict(info, design_continuation=True, method=method)


def flutter_boundary(case="isogai", machs=(0.70, 0.72), mesh: str = "coarse", amplitude_deg: float | None = None,
                     instances: int = 3, precond: str = "direct", vf: float | None = None,
                     omega_ratio: float | None = None, warm_start: str = "two-level", rtol: float = 1e-10,
                     max_steps: int = 40, refresh_every: int = 10, diagonal_correction: float = 0.0,
                     flow_precision: str | None = None, flow_corrections: int = 0, out=None,
                     progress=None, workers: int | None = None, scheduler: str | None = None, model: str = "euler",
                     reynolds: float | None = None, arclength: dict | None = None) -> Result:
    """V_f over ascending Mach numbers at a small amplitude (the transonic dip, §6.1.3); each point is written to
    ``<out>.checkpoint/`` as it finishes and a rerun resumes from there. ``arclength``: the step controls of the
    "arclength" warm start (`tsaero.aeroelastic.sweeps.check_arclength_options`). With ``workers`` (a local Dask
    cluster of that many single-threaded processes) or ``scheduler`` (an existing cluster's address) the Mach list
    is split in contiguous segments, one per worker, each cold-started (`tsaero.aeroelastic.parallel`); same
    checkpoints."""
    ck = Path(str(out).rstrip("/") + ".checkpoint") if out is not None else None
    progress = progress_printer(progress, None if ck is None else ck / "progress.log")
    case = resolve_case(case, "section")
    machs = [checks.mach(float(m)) for m in machs]
    amp = case.boundary_amplitude_deg if amplitude_deg is None else amplitude_deg
    system = _system(case, machs[0], mesh, instances, amp, model, reynolds)
    _start_checks(vf, omega_ratio)
    arclength = check_arclength_options(arclength)
    solver = coupled_solver(precond, rtol, max_steps, refresh_every, diagonal_correction, progress, flow_precision,
                            flow_corrections, model)
    t0 = time.perf_counter()
    if workers is not None or scheduler is not None:
        from ..aeroelastic.parallel import parallel_flutter_boundary

        check_warm_start(warm_start)
        recs = parallel_flutter_boundary(system, machs, solver, ck, workers=workers, scheduler=scheduler, vf=vf,
                                         omega_ratio=omega_ratio, warm_start=warm_start, progress=progress,
                                         arclength=arclength)
    else:
        recs = _boundary(system, machs, solver=solver, checkpoint_dir=ck, vf=vf, omega_ratio=omega_ratio,
                         progress=progress, warm_start=warm_start, arclength=arclength)
    ok = [r for r in recs if r["converged"]]
    best = min(ok, key=lambda r: r["vf"]) if ok else None
    summary = dict(analysis="flutter-boundary", case=case.name, mesh=mesh, grid=[system.flow.grid.ni, system.flow.grid.nj],
                   amplitude_deg=amp, instances=instances, precond=precond, machs=machs, warm_start=warm_start,
                   arclength=arclength or None,
                   workers=workers, scheduler=scheduler, **_model_fields(system), converged=len(ok) == len(recs),
                   n_converged=len(ok),
                   min_vf=best["vf"] if best else None, min_vf_mach=best["mach"] if best else None,
                   points=[{k: v for k, v in r.items() if k not in ("history", "state")} for r in recs],
                   comparison=[dict(row, ours=r["vf"]) for r in ok for row in _thesis_vf(case, r["mach"], model)],
                   reference=case.reference,
                   checkpoint=None if ck is None else str(ck), wall_time_s=time.perf_counter() - t0)
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("flutter_boundary.csv", ["mach", "vf", "omega_ratio", "reduced_frequency", "converged",
                                            "newton_steps", "gmres_total", "wall_time_s"],
                   [(r["mach"], r["vf"], r["omega_ratio"], r["reduced_frequency"], r["converged"], r["newton_steps"],
                     r["gmres_total"], r["wall_time_s"]) for r in recs])
            plots.flutter_boundary(rf.path("flutter_boundary.png"), recs, _model_reference(case, model),
                                   f"{case.name}, {mesh}, n = {instances}, |α₁| = {amp}°" + (
                                       "" if model == "euler" else f", {model}"))
    return Result(summary, recs)


# An LCO curve's flow block is the instance-mean Jacobian corrected by one stationary step with each instance's
# own (`corrected_circulant_solver`). Thomas, medium, H = 1, from the secant start, pseudo-transient from CFL 100:
# at 3.10° → 3.25° 14 steps / 895 GMRES / 122.6 s without, 10 / 367 / 79.0 s with; at 0.40° → 0.55° 9 / 153 /
# 25.5 s against 8 / 119 / 25.4 s (benchmarks/README.md "The 21-point medium curve, second pass").
LCO_FLOW_CORRECTIONS = 1
# Up to this many instances an LCO curve's flow block is the "full" first-order time-spectral Jacobian (each
# instance's own Jacobian, one sparse LU of all instances; `FlowSystem`), factorized in single precision, kept
# over a point and passed on to the next. Thomas, medium, n = 3, one amplitude step from the secant start,
# pseudo-transient from CFL 100 (benchmarks/README.md "The full first-order flow block"): 3.10° → 3.25° 82.3 s
# (367 GMRES) with the corrected mean block, 31.2 s (154) with the full one carried from 3.10°; 0.55° → 0.70° 37.0 s
# → 21.7 s. Its fill grows as n², its factorization as n³: at n = 7 (Thomas, coarse, from 2.5° to 2.75° and 3.0°) its
# Newton solves took 66 / 37 s in single precision against 37 / 25 s for the corrected mean in double, with fewer
# GMRES iterations (benchmarks/lco_large_amplitude.py --flow-block spectral,full), so above n = 3 the latter
# on small grids. On the medium grid the corrected mean weakens with the amplitude where the full block does not
# (Thomas, n = 5: 2.25° → 2.5° 335 s against 137 s; at 3.0° it stalled at the GMRES cap where the full block
# converged in 86 s), and the whole H = 3 curve (n = 7, 0.25°–3.0°, 12 points) converged with the full block; so
# above n = 3 the full block where one instance has at least LCO_FULL_BLOCK_MIN_UNKNOWNS unknowns (the medium
# Euler grid) and all instances together at most LCO_FULL_BLOCK_MAX_UNKNOWNS (medium at n = 7: the H = 3 curve
# peaked at 11.4 GB resident; a fine grid at n = 5 would factorize 1e6 unknowns at once).
LCO_FULL_BLOCK_MAX_INSTANCES = 3
LCO_FULL_BLOCK_MIN_UNKNOWNS = 4 * 192 * 64
LCO_FULL_BLOCK_MAX_UNKNOWNS = 7 * 4 * 192 * 64
LCO_FLOW_BLOCKS = ("spectral", "full")
# The block is rebuilt once a linear solve takes more than 15 GMRES iterations per order: measured along the curve a
# fresh block takes 5–10, one carried over four points 18–46, and Newton stalls on the loose directions it gives.
LCO_FULL_BLOCK = dict(flow_precision="single", refresh_every=20, refresh_krylov_iterations=60, refresh_krylov_rate=15.0)
# The loosest Eisenstat–Walker forcing term of an optimized section's solve with n ≥ 5 instances (`lco --design`,
# the optimizer's harmonic check), against CoupledNewtonKrylov's 0.5: where the residual stalls, choice 2 sets
# η ≈ γ = 0.9, capped at the maximum, and a loose direction keeps it stalled. The coarse supercritical optimum's
# n = 5 on medium from its n = 3 state (double factors, pseudo-transient after the line search failed): with 0.5
# 60 steps, ‖R‖ 1e-5 … 2e-7 at θ = 1, not converged (587 s); with 0.1 converged in 29 steps to 5e-13, V_f 1.06839
# (coarse n = 5: 1.067793; session 42, benchmarks/README.md).
DESIGN_HARMONIC_FORCING_MAX = 0.1


def lco_flow_block(instances: int, flow_block: str | None = None, unknowns: int | None = None) -> str:
    """The flow block of an LCO curve with ``instances`` time instances of ``unknowns`` flow unknowns each:
    ``flow_block`` where given, else "full" up to LCO_FULL_BLOCK_MAX_INSTANCES and, above, where ``unknowns`` lies
    in [LCO_FULL_BLOCK_MIN_UNKNOWNS, LCO_FULL_BLOCK_MAX_UNKNOWNS / instances]; "spectral" (with
    LCO_FLOW_CORRECTIONS) otherwise."""
    if flow_block is not None:
        return checks.one_of(flow_block, LCO_FLOW_BLOCKS, "flow_block")
    if instances <= LCO_FULL_BLOCK_MAX_INSTANCES:
        return "full"
    large = unknowns is not None and LCO_FULL_BLOCK_MIN_UNKNOWNS <= unknowns <= LCO_FULL_BLOCK_MAX_UNKNOWNS / instances
    return "full" if large else "spectral"


def _lco_start(start_from, system: AeroelasticSystem):
    """(the saved state or None, its label) for `lco`'s ``start_from``, checked against the system's grid."""
    if start_from is None:
        return None, None
    start_from, label = read_start_state(start_from)
    cells = tuple(np.shape(start_from.flow)[1:])
    if cells != tuple(system.flow.shape[1:]):
        raise ValueError(f"start_from: the state's flow has cells {cells}, this grid {tuple(system.flow.shape[1:])} "
                         f"(a state of the same mesh level)")
    return start_from, "state" if label is None else label


def lco(case="thomas-lco", mach: float | None = None, amplitudes_deg=(0.5,), harmonics=(1,), mesh: str = "coarse",
        precond: str = "direct", vf: float | None = None, omega_ratio: float | None = None, rtol: float = 1e-10,
        max_steps: int = 40, refresh_every: int | None = None, diagonal_correction: float = 0.0,
        flow_precision: str | None = None, flow_corrections: int = LCO_FLOW_CORRECTIONS, out=None,
        progress=None, workers: int | None = None, scheduler: str | None = None, model: str = "euler",
        reynolds: float | None = None, predictor: str = "secant", flow_block: str | None = None, design=None,
        start_from=None) -> Result:
    """LCO curves |α₁|–V_f by continuation in amplitude (§6.1.2), one per harmonic count H (n = 2H + 1); a higher
    H starts from the first converged point of the lower one; ``predictor``: the start of each continued point
    (`tsaero.aeroelastic.sweeps.amplitude_predictor`). Checkpoints in ``<out>.checkpoint/H<h>/``.

    ``design``: an optimized section (`ShapeDesign`, or an `optimize` results folder / design.json, whose mean angle
    replaces the case's), e.g. to see whether the LCO its optimizer raised is supercritical — the amplitude growing
    with V_f — or lies on a branch that folds back to a larger LCO at a lower speed. ``start_from``: a converged
    state (an `AeroelasticState` or its .npz: a sweep point, optimize's accepted_state.npz) on the same grid, as the
    first curve's start, resampled to its instances and rescaled to the first amplitude; its V_f and ω̄ replace
    the linear estimate, which an optimized section's need not be near. With
    ``workers`` / ``scheduler`` (a Dask cluster, `tsaero.aeroelastic.parallel`) the harmonic counts run at once,
    each from its own cold start. ``flow_block`` (`lco_flow_block`; None: by the instance count) with, for "full",
    the settings LCO_FULL_BLOCK where ``flow_precision`` / ``refresh_every`` are None (else `default_precision` / 10);
    ``flow_corrections`` applies to the "spectral" block."""
    progress = progress_printer(progress, None if out is None else Path(str(out).rstrip("/") + ".checkpoint") / "progress.log")
    case = resolve_case(case, "section")
    amps = [checks.positive(float(a), "amplitude_deg") for a in amplitudes_deg]
    Hs = sorted(checks.integer(h, "harmonics", 1) for h in harmonics)
    _start_checks(vf, omega_ratio)
    checks.one_of(predictor, PREDICTORS, "predictor")
    from .design import design_case, design_reference, design_root_check

    case, shape, design_record = design_case(case, design)
    systems = {H: _system(case, mach, mesh, 2 * H + 1, amps[0], model, reynolds, shape) for H in Hs}
    start, start_label = _lco_start(start_from, systems[Hs[0]])
    if start is not None and (workers is not None or scheduler is not None):
        raise ValueError("start_from: a saved start is for the serial sweep (workers/scheduler start each harmonic "
                         "count cold)")

    def solver_for(H):
        block = lco_flow_block(2 * H + 1, flow_block, int(np.prod(systems[H].flow.shape[1:])))
        settings = dict(LCO_FULL_BLOCK) if block == "full" else {}  # else coupled_solver's defaults
        settings.update({k: v for k, v in (("refresh_every", refresh_every), ("flow_precision", flow_precision))
                         if v is not None})
        if design is not None and H >= 2:
            settings["forcing_max"] = DESIGN_HARMONIC_FORCING_MAX
        return coupled_solver(precond, rtol, max_steps, diagonal_correction=diagonal_correction, progress=progress,
                              flow_corrections=flow_corrections, model=model, flow_block=block, **settings)

    solvers = {H: solver_for(H) for H in Hs}  # before any curve: a bad flow_block is named first
    t0 = time.perf_counter()
    curves, system = {}, None
    if workers is not None or scheduler is not None:
        from ..aeroelastic.parallel import parallel_lco

        root = Path(str(out).rstrip("/") + ".checkpoint") if out is not None else None
        curves = parallel_lco(systems, amps, solvers, root, workers=workers, scheduler=scheduler, vf=vf,
                              omega_ratio=omega_ratio, progress=progress, predictor=predictor)
        system = systems[Hs[-1]]
    else:
        for H in Hs:
            system = systems[H]
            ck = Path(str(out).rstrip("/") + f".checkpoint/H{H}") if out is not None else None
            recs = lco_curve(system, amps, solver=solvers[H], checkpoint_dir=ck, vf=vf, omega_ratio=omega_ratio,
                             start_state=start, progress=progress, predictor=predictor)
            curves[H] = recs
            first_ok = next((r for r in recs if r["converged"]), None)
            if first_ok is not None:
                start = first_ok["state"]
    summary = dict(analysis="lco", case=case.name, mesh=mesh, grid=[system.flow.grid.ni, system.flow.grid.nj],
                   mach=system.mach, alpha_mean_deg=case.alpha_mean_deg, design=design_record,
                   start_from=start_label, amplitudes_deg=amps, harmonics=Hs, precond=precond, predictor=predictor,
                   flow_block={str(H): solvers[H].flow_time_coupling for H in Hs},
                   **_model_fields(system), workers=workers, scheduler=scheduler,
                   converged=all(r["converged"] for rs in curves.values() for r in rs),
                   curves={str(H): [{k: v for k, v in r.items() if k not in ("history", "state")} for r in rs]
                           for H, rs in curves.items()},
                   comparison=[], reference=case.reference, wall_time_s=time.perf_counter() - t0)
    reference = design_reference(design)
    for H, rs in curves.items():
        for r in rs:
            check = (design_root_check(reference, systems[H].mach, mesh, r["amplitude_deg"], 2 * H + 1, r["vf"])
                     if r["converged"] else None)
            if check is not None:
                summary.setdefault("design_check", []).append(dict(check, harmonics=H, amplitude_deg=r["amplitude_deg"]))
                _warn_other_root(check, r["vf"], progress)
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("lco.csv", ["harmonics", "instances", "amplitude_deg", "vf", "omega_ratio", "plunge_b_amplitude",
                               "converged", "newton_steps", "gmres_total", "wall_time_s"],
                   [(H, r["instances"], r["amplitude_deg"], r["vf"], r["omega_ratio"], r["plunge_b_amplitude"],
                     r["converged"], r["newton_steps"], r["gmres_total"], r["wall_time_s"]) for H, rs in curves.items()
                    for r in rs])
            plots.lco_curves(rf.path("lco_alpha_vf.png"), rf.path("lco_omega_vf.png"), curves,
                             f"{case.name}, M = {system.mach}, {mesh}")
            last = next((r for r in reversed(curves[Hs[-1]]) if r["converged"]), None)
            if last is not None:
                write_motion(rf, system.at(amplitude=np.radians(last["amplitude_deg"])), last["state"],
                             f"{case.name}, M = {system.mach}, {mesh}, H = {Hs[-1]}: |α₁| = {last['amplitude_deg']}°, "
                             f"V_f = {last['vf']:.4f}")
    return Result(summary, [r for rs in curves.values() for r in rs])
