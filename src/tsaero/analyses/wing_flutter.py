"""`wing_flutter`, `wing_flutter_boundary`: the coupled time-spectral flutter point of a wing with a modal
structure (thesis §6.2.2: AGARD 445.6 weakened model 3), beside Yates's experiment.

A point is solved level by level over the nested wing grids: on the start level the steady flow, then (unless a
start is given) the k-method on the CFD's generalized aerodynamic matrices (`linear_flutter_estimate`) for
(V_f, ω̄) and the modal ratios, a flow-only time-spectral solve at that motion, and the coupled Newton–Krylov
solve; on each finer level the flow state is injected, converged flow-only at the coarser level's motion, and
the coupled system solved again. A boundary is a sequence of such points; an LCO curve continues in the
first mode's amplitude from the previous solution (§6.2.3).
"""
from __future__ import annotations

import csv
import json
import time
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..aeroelastic.motion import magnitude_phase
from ..aeroelastic.newton import CoupledNewtonKrylov
from ..aeroelastic.sweeps import Checkpoint
from ..aeroelastic.wing import (
    WingAeroelasticState,
    WingAeroelasticSystem,
    first_mode_motion,
    harmonic_modal_motion,
    initial_wing_state,
    linear_flutter_estimate,
)
from ..cases import WING_CASES
from ..flow.solve import solve_flow
from ..flow.wing import steady_wing_motion
from ..io import ResultsFolder, write_vts
from ..io.results import atomic_file, jsonable
from ..mesh.wing import WING_MESH_LEVELS
from ..problem import WingProblemDefinition
from ..solvers.newton import NewtonKrylov
from ..solvers.solution import Solution, SolverError
from ..structure.modal import SLUG_FT3_KG_M3, TABLE_6_10_DENSITIES, agard445_modal
from . import plots
from .flow import flow_solver
from .result import Result, compare, progress_printer
from .wing import CP_STATIONS, _level_chain, prolong_cells3d, station_cp, wing_fields

# The round-off floor of the wing's coupled ‖R‖ (5.7e-13 measured on the tiny grid, n = 5; the airfoil's is
# 5e-14): a warm-started LCO point's rtol·‖R₀‖ can lie below it. The floor is a 2-norm of per-unknown round-off,
# so it grows as the square root of the unknowns: coarse, n = 5, |η̄₁| = 0.1 ended at 1.8e-12, 3.2× the tiny
# level's with 8× the cells (√8 = 2.8). WING_ATOL holds up to WING_ATOL_UNKNOWNS (the coarse grid at n = 5) and
# grows as √(unknowns) above (`wing_atol`): 4.4e-12 on the medium grid at n = 3.
WING_ATOL = 2e-12
WING_ATOL_UNKNOWNS = 48 * 32 * 12 * 5 * 5


def wing_atol(system: WingAeroelasticSystem) -> float:
    """The absolute tolerance of a coupled wing solve: WING_ATOL, × √(unknowns / WING_ATOL_UNKNOWNS) above it."""
    unknowns = int(np.prod(system.flow.shape))
    return WING_ATOL * max(1.0, float(np.sqrt(unknowns / WING_ATOL_UNKNOWNS)))


# The far field's inflow/outflow choice of an aeroelastic wing point, blended over |u_n| < 1e-3 c∞
# (`WingFlowConditions.farfield_blend`): with the hard switch the medium flow-only solve at M = 0.499 held ‖R‖ at
# 4.5e-10 for 6 steps and the coarse 3-mode one at M = 0.954 at 3.0e-7 for 46 (spanwise far-field cells where
# u_n ≈ 0); blended, both converge, and the coarse 4-mode point at 0.954 moves by < 1e-5 (0.32640 / 0.41632
# against 0.32640 / 0.41631). The steady and forced wing commands keep the switch (their verified numbers).
WING_FARFIELD_BLEND = 1e-3


def yates_flutter() -> dict:
    """Yates's experimental flutter points {Mach: dict(mu, vf, omega_ratio)} (tsaero/data/agard445_yates_flutter.csv,
    a copy of shared/reference/agard445/yates_experimental_flutter.csv; its header names the sources)."""
    text = resources.files("tsaero.data").joinpath("agard445_yates_flutter.csv").read_text()
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    return {float(r["Mach"]): dict(mu=float(r["mu"]), vf=float(r["Vf"]), omega_ratio=float(r["freq_ratio"]))
            for r in rows}


def flutter_density(mach: float) -> tuple:
    """ρ∞ (slug/ft³) of thesis Table 6.10 at a listed Mach number, else linearly interpolated between them
    (returns (density, how))."""
    ms = np.array(sorted(TABLE_6_10_DENSITIES))
    checks.number(mach, "mach", float(ms[0]), float(ms[-1]), open_low=False, open_high=False)
    for m in ms:
        if abs(mach - m) < 1e-9:
            return TABLE_6_10_DENSITIES[float(m)], "thesis Table 6.10"
    return float(np.interp(mach, ms, [TABLE_6_10_DENSITIES[float(m)] for m in ms])), \
        "interpolated linearly in M between thesis Table 6.10's densities"


GAS_CONSTANT_AIR = 287.05  # J/(kg K)


def freestream_at_flutter(system: WingAeroelasticSystem, vf: float) -> dict:
    """The dimensional free stream V_f implies (§2.3.5): U∞ = V_f √μ ω_α b, a∞ = U∞/M, T∞ = a∞²/(γR), with the
    case's ρ∞ (μ = m₀/(ρ∞V₀)) p∞ = ρ∞RT∞; the dimensionless flow itself depends on M and k only."""
    st = system.structure
    rho = st.mass_kg / (system.mass_ratio * st.frustum_volume_m3)
    U = vf * np.sqrt(system.mass_ratio) * st.omega_alpha * st.semichord_m
    a = U / float(system.mach)
    gamma = system.flow.cond.gamma
    T = a * a / (gamma * GAS_CONSTANT_AIR)
    return dict(U_m_s=U, a_m_s=a, T_K=T, p_Pa=rho * GAS_CONSTANT_AIR * T, rho_kg_m3=rho,
                dynamic_pressure_Pa=0.5 * rho * U * U)


def wing_system(case: str, mach: float, mesh: str, modes: int, n: int, amplitude: float,
                density_slug_ft3: float | None = None,
                farfield_blend: float = WING_FARFIELD_BLEND) -> WingAeroelasticSystem:
    checks.one_of(case, WING_CASES, "case")
    checks.one_of(modes, (1, 2, 3, 4, 5), "modes")
    rho = flutter_density(mach)[0] if density_slug_ft3 is None else checks.positive(density_slug_ft3, "density")
    structure = agard445_modal(modes)
    mu = structure.mass_ratio(rho * SLUG_FT3_KG_M3)
    return WingAeroelasticSystem(structure, WingProblemDefinition(case, mach, mesh, farfield_blend=farfield_blend), n, mu,
                                 amplitude)


# A flow-only attempt whose residual has not fallen by 10 % in this many steps at large CFL ends as stalled: the
# coarse wing at M = 0.954 with 3 modes held ‖R‖ = 3.00e-7 (from 6.4e-3) to four digits from step 8 to step 54
# at CFL 1e6–8e11 (a run with the step lines; an earlier one ended its 60 steps unconverged), and the CFL 5 retry
# did not converge in 100 steps more.
FLOW_ONLY_STALL_STEPS = 10

# The flow-only solve's relative tolerance before a level's coupled solve: on the first level (from the k-method's
# motion) to 1e-8; on a finer level, from the injected state, to 1e-3 only — there the coupled solve starts from
# the coarser level's V_f and ω, and its residual (6.8e-4 on coarse at M = 0.954) is far above what the flow-only
# steps past 1e-3 remove. Coarse M = 0.954 from the saved tiny level (one core): 1e-8 flow-only 8 steps 94 s +
# coupled 4 steps 76 s; 1e-3 flow-only 6 steps 44 s + coupled 4 steps 88 s, the same V_f to 1e-10; the medium
# stage at 0.954: 10 + 4 steps, 3 443 s → 7 + 5 steps, 2 392 s (benchmarks/README.md).
FLOW_ONLY_RTOL = 1e-8
FLOW_ONLY_RTOL_INJECTED = 1e-3


def _flow_only(system, q0, s, rtol, progress, steady=None):
    """The flow at the start's fixed motion, from q0 at CFL 50; if that stalls (seen on the coarse wing at
    M = 1.072 from the injected tiny state), again from q0 at CFL 5, then from this level's own steady flow
    (``steady()``) at CFL 50. The attempts are in ``stats["attempts"]`` of the returned solution."""
    attempts = [("injected state, CFL 50", lambda: q0, 50.0, 60), ("injected state, CFL 5", lambda: q0, 5.0, 100)]
    if steady is not None:
        attempts.append(("this level's steady flow, CFL 50", steady, 50.0, 60))
    tried = []
    for label, start, cfl, steps in attempts:
        if progress is not None:  # each step as it ends: a coarse attempt can take tens of minutes
            progress(f"  flow-only from the {label}:")
        sol = solve_flow(system.flow, system.motion(s), q0=start(),
                         solver=flow_solver(rtol, progress, max_steps=steps, cfl_initial=cfl, stall_steps=FLOW_ONLY_STALL_STEPS))
        tried.append(dict(start=label, converged=sol.converged, steps=len(sol.history) - 1,
                          wall_time_s=sol.stats["wall_time"], message=sol.message))
        if progress is not None:
            progress(f"  flow-only from the {label}: {'converged' if sol.converged else 'NOT converged'} in "
                     f"{len(sol.history) - 1} steps, {sol.stats['wall_time']:.0f} s")
        if sol.converged:
            break
    sol.stats["attempts"] = tried
    return sol


def _steady_level_flow(sysl):
    """The steady flow (n = 1, from free stream) of a level, broadcast to its instances."""
    f1 = sysl.definition.time_spectral(1)
    steady = solve_flow(f1, steady_wing_motion(f1.grid), solver=NewtonKrylov(rtol=1e-9, max_steps=60))
    if not steady.converged:
        raise SolverError(f"wing flutter: the steady flow on {sysl.definition.mesh} did not converge: "
                          f"{steady.message}", steady.history)
    return steady.value, jnp.broadcast_to(jnp.asarray(steady.value), sysl.flow.shape)


# the level checkpoint's points.csv (`solve_wing_point`)
WING_LEVEL_FIELDS = ["key", "level", "stage", "vf", "omega_ratio", "converged", "newton_steps", "flow_only_steps",
                     "wall_time_s"]


def _level_settings(system: WingAeroelasticSystem, start_level, start, rtol) -> dict:
    """What a saved level of a point must have been solved with for a rerun to take it (`solve_wing_point`)."""
    d = system.definition
    return dict(case=d.wing, mach=float(d.mach), modes=system.r, instances=system.n, amplitude_eta1=system.amplitude,
                mass_ratio=float(system.mass_ratio), farfield_blend=d.farfield_blend, start_level=start_level,
                start=None if start is None else [float(start["vf"]), float(start["omega_ratio"])], rtol=rtol)


def solve_wing_point(system: WingAeroelasticSystem, start_level: str | None = "tiny", start=None, rtol=1e-9,
                     max_steps: int = 30, progress=None, checkpoint: Checkpoint | None = None):
    """The coupled solution on system's level, through the nested levels from `start_level`. ``start``: None (the
    k-method estimate on the start level) or dict(vf, omega_ratio, eta_b) from a neighbouring point. Returns
    (Solution of the last level, stages, estimate or None).

    ``checkpoint``: each level's converged flow-only state and coupled solution are written there as they finish
    (keys ``<level>-flow-only``, ``<level>``), and a rerun with the same settings (`_level_settings`) starts
    after the last one found — a medium point spends most of an hour in its last level's flow-only solve, which
    an interrupted run then does not repeat."""
    chain = _level_chain(start_level, system.definition.mesh)
    stages, estimate, s_prev, sol = [], None, None, None
    settings = _level_settings(system, start_level, start, rtol)

    def saved(key):
        rec = None if checkpoint is None else checkpoint.record(key)
        q = checkpoint.state(key) if _converged_with(rec, settings) else None
        return (rec, q) if q is not None else (None, None)

    for lvl in chain:
        sysl = system.at(mesh=lvl)
        t0 = time.perf_counter()
        rec, q = saved(lvl)
        if q is not None:
            stages.append(dict(rec["stage_record"], resumed=True))  # its wall_time_s is the earlier run's
            estimate = _resumed_estimate(rec.get("estimate")) or estimate
            sol, s_prev = Solution(q, True, rec["stage_record"]["message"], rec.get("history", [])), q
            if progress is not None:
                progress(f"level {lvl}: already done, V_f {float(q.vf):.5f}, ω/ω_α {float(q.omega_ratio):.5f} "
                         f"(resumed from {checkpoint.folder})")
            continue
        if progress is not None:
            g = sysl.flow.grid
            progress(f"level {lvl} ({g.ni}×{g.nj}×{g.nk} cells, n={system.n}, {system.r} modes)")
        fo_rec, s = saved(f"{lvl}-flow-only")
        if s is not None:
            estimate = _resumed_estimate(fo_rec.get("estimate")) or estimate
            fo_steps, fo_attempts = fo_rec["flow_only_steps"], fo_rec["flow_only_attempts"]
            t0 -= fo_rec["wall_time_s"]  # the level's wall time includes the earlier run's flow-only solve
            if progress is not None:
                progress(f"  flow-only: already done ({fo_steps} steps; resumed from {checkpoint.folder})")
        else:
            s, steady_start, estimate = _level_start(system, sysl, s_prev, start, estimate, progress)
            fo = _flow_only(sysl, s.flow, s, FLOW_ONLY_RTOL if s_prev is None else FLOW_ONLY_RTOL_INJECTED, progress,
                            steady_start)
            if not fo.converged:
                stages.append(dict(level=lvl, converged=False, message=f"flow-only: {fo.message}",
                                   flow_only_attempts=fo.stats["attempts"]))
                return fo, stages, estimate
            s = s._replace(flow=jnp.asarray(fo.value))
            fo_steps, fo_attempts = len(fo.history) - 1, fo.stats["attempts"]
            if checkpoint is not None:
                checkpoint.write(f"{lvl}-flow-only", dict(settings, level=lvl, stage="flow-only", converged=True,
                                                          flow_only_steps=fo_steps, flow_only_attempts=fo_attempts,
                                                          estimate=_saved_estimate(estimate),
                                                          wall_time_s=time.perf_counter() - t0), s)
        cb = None
        if progress is not None:
            cb = lambda h: progress(f"  Newton {h['step']:2d}  residual {h['residual']:.3e}  V_f {h.get('vf', 0):.5f}  "  # noqa: E731
                                    f"ω/ω_α {h.get('omega_ratio', 0):.5f}  GMRES {h['gmres']}  t {h['time']:.0f} s")
        sol = CoupledNewtonKrylov(rtol=rtol, atol=wing_atol(sysl), max_steps=max_steps, callback=cb).solve(sysl, s)
        stages.append(dict(level=lvl, converged=sol.converged, message=sol.message, newton_steps=len(sol.history) - 1,
                           gmres_total=sol.stats.get("gmres_total"), flow_only_steps=fo_steps,
                           flow_only_attempts=fo_attempts, flow_only_resumed=fo_rec is not None,
                           vf=float(sol.value.vf), omega_ratio=float(sol.value.omega_ratio),
                           wall_time_s=time.perf_counter() - t0))
        if not sol.converged:
            return sol, stages, estimate
        if checkpoint is not None:
            checkpoint.write(lvl, dict(settings, level=lvl, stage="coupled", converged=True, vf=stages[-1]["vf"],
                                       omega_ratio=stages[-1]["omega_ratio"],
                                       newton_steps=stages[-1]["newton_steps"], flow_only_steps=fo_steps,
                                       stage_record=stages[-1], estimate=_saved_estimate(estimate),
                                       history=sol.history, wall_time_s=stages[-1]["wall_time_s"]), sol.value)
        s_prev = sol.value
    return sol, stages, estimate


def _level_start(system, sysl, s_prev, start, estimate, progress):
    """A level's starting state before its flow-only solve: on the first level the steady flow with the k-method
    estimate (or ``start``), on a finer one the coarser level's solution injected. Returns (state, the steady-flow
    fallback of `_flow_only` or None, estimate)."""
    if s_prev is not None:
        s = initial_wing_state(sysl, float(s_prev.vf), float(s_prev.omega_ratio), eta_b=np.asarray(s_prev.eta_b),
                               flow_state=prolong_cells3d(s_prev.flow))
        return s, (lambda: _steady_level_flow(sysl)[1]), estimate
    steady_value, q_flow = _steady_level_flow(sysl)
    if start is None:
        if progress is not None:
            progress("  k-method on the CFD's generalized aerodynamic matrices")
        estimate = linear_flutter_estimate(sysl, steady_value[0], progress=progress)
        vf, om = estimate["vf"], estimate["omega_ratio"]
        eta = harmonic_modal_motion(system.n, system.amplitude, estimate["modal_ratio"], system.phase)
        if progress is not None:
            progress(f"  estimate: V_f = {vf:.4f}, ω/ω_α = {om:.4f}, k = {estimate['k']:.4f}")
    else:
        vf, om = float(start["vf"]), float(start["omega_ratio"])
        eta = first_mode_motion(system.n, system.r, system.amplitude, system.phase) \
            if start.get("eta_b") is None else np.asarray(start["eta_b"])
    return initial_wing_state(sysl, vf, om, eta_b=eta, flow_state=q_flow), None, estimate


def _saved_estimate(estimate):
    """The k-method estimate as a checkpoint record keeps it (JSON): its numbers and the scan's eigenvalues as
    [re, im] pairs; not the modal ratios, which only start the first level."""
    if estimate is None:
        return None
    saved = {k: v for k, v in estimate.items() if k not in ("scan", "modal_ratio")}
    saved["scan"] = [dict(row, eigenvalues=[[z.real, z.imag] for z in row["eigenvalues"]])
                     for row in estimate.get("scan", [])]
    return saved


def _resumed_estimate(saved):
    """The estimate of a checkpoint record (`_saved_estimate`), its scan's eigenvalues complex again."""
    if saved is None:
        return None
    return dict(saved, scan=[dict(row, eigenvalues=[complex(re, im) for re, im in row["eigenvalues"]])
                             for row in saved.get("scan", [])])


def _point_summary(system, sol, stages, estimate, mach, wall, density_given: bool = False):
    s = sol.value
    st = system.structure
    vf, om = float(s.vf), float(s.omega_ratio)
    mags = [magnitude_phase(jnp.asarray(e)) for e in np.asarray(s.eta_b)]
    yates = yates_flutter()
    ref = next((v for m, v in yates.items() if abs(m - mach) < 1e-9), None)
    comparison = []
    if ref is not None:
        comparison = [compare(f"V_f ({system.definition.mesh}, {system.r} modes)", vf, ref["vf"],
                              "Yates AGARD-R-765 experiment"),
                      compare("ω/ω_α", om, ref["omega_ratio"], "Yates AGARD-R-765 experiment")]
    return dict(analysis="wing-flutter", case=system.definition.wing, mach=mach, mesh=system.definition.mesh,
                modes=system.r, instances=system.n, amplitude_eta1=system.amplitude, mass_ratio=system.mass_ratio,
                vf=vf, omega_ratio=om, reduced_frequency=om / (vf * np.sqrt(system.mass_ratio)),
                flutter_frequency_rad_s=om * st.omega_alpha,
                flutter_speed_m_s=vf * np.sqrt(system.mass_ratio) * st.omega_alpha * st.semichord_m,
                freestream=freestream_at_flutter(system, vf),
                omega_alpha_rad_s=st.omega_alpha, modal_first_harmonic=[dict(mode=m + 1, magnitude=float(a),
                                                                              phase_rad=float(p))
                                                                         for m, (a, p) in enumerate(mags)],
                converged=sol.converged, message=sol.message, stages=stages,
                estimate=None if estimate is None else {k: v for k, v in estimate.items()
                                                        if k not in ("scan", "modal_ratio")},
                structure=dict(frequencies_rad_s=list(st.frequencies_rad_s), mass_kg=st.mass_kg,
                               frustum_volume_m3=st.frustum_volume_m3, ref_area_m2=st.ref_area_m2,
                               semichord_m=st.semichord_m, fit_rms=list(st.fit_rms), fit_max=list(st.fit_max)),
                density_source="given" if density_given else flutter_density(mach)[1],
                yates=ref, comparison=comparison,
                note="Yates's V_f uses the measured ω_α = 239.3 rad/s, ours ω₂ = 239.80 rad/s of the mode table",
                wall_time_s=wall)


def wing_flutter(case: str = "agard445.6", mach: float = 0.499, mesh: str = "coarse", modes: int = 4, n: int = 3,
                 amplitude: float = 0.01, start_level: str | None = "tiny", vf: float | None = None,
                 omega_ratio: float | None = None, rtol: float = 1e-9, max_steps: int = 30,
                 density_slug_ft3: float | None = None, farfield_blend: float = WING_FARFIELD_BLEND, out=None,
                 progress=None, log: bool = True) -> Result:
    """One coupled time-spectral flutter point of the AGARD 445.6 wing (thesis §6.2.2) with `modes` modes, n
    instances and the first mode's magnitude |η̄₁| = `amplitude`; writes the results folder `out` if given, and
    (``log``) every progress message as it comes to ``<out>.checkpoint/progress.log``."""
    progress = progress_printer(progress, _progress_log(out) if log else None)
    checks.one_of(mesh, WING_MESH_LEVELS, "mesh")
    checks.positive(amplitude, "amplitude")
    if (vf is None) != (omega_ratio is None):
        raise ValueError("vf, omega_ratio: give both starting values or neither (the k-method estimate)")
    system = wing_system(case, mach, mesh, modes, n, amplitude, density_slug_ft3, farfield_blend)
    t0 = time.perf_counter()
    start = None if vf is None else dict(vf=vf, omega_ratio=omega_ratio)
    sol, stages, estimate = solve_wing_point(system, start_level, start, rtol, max_steps, progress,
                                             checkpoint=_level_checkpoint(out))
    if not stages or not stages[-1].get("converged") or "vf" not in stages[-1]:
        summary = dict(analysis="wing-flutter", case=case, mach=mach, mesh=mesh, modes=modes, converged=False,
                       message=stages[-1]["message"] if stages else sol.message, stages=stages,
                       wall_time_s=time.perf_counter() - t0)
        if out is not None:
            with ResultsFolder(out) as rf:
                rf.json("summary.json", summary)
        return Result(summary, sol.history, None)
    summary = _point_summary(system, sol, stages, estimate, mach, time.perf_counter() - t0,
                             density_given=density_slug_ft3 is not None)
    summary.update(rtol=rtol, farfield_blend=farfield_blend,
                   resumed_levels=[s["level"] for s in stages if s.get("resumed")],
                   levels_wall_time_s=sum(s.get("wall_time_s", 0.0) for s in stages))
    if out is not None:
        write_point_folder(out, system, sol, summary, estimate)
    return Result(summary, sol.history, sol.value)


def write_point_folder(out, system: WingAeroelasticSystem, sol, summary, estimate=None):
    """summary.json, the Newton history, the modal motion per instance, the wall C_p per instance, one VTK file per
    instance (ParaView) and the plots of the modes and their fits."""
    s = sol.value
    sysl = system.at(mesh=summary["mesh"])
    motion = jax.jit(sysl.motion)(s)
    cp = np.asarray(jax.jit(lambda ss: sysl.flow.wall_cp(ss.flow, sysl.motion(ss)))(s))
    with ResultsFolder(out) as rf:
        rf.json("summary.json", summary)
        rf.csv("residual_history.csv", ["step", "residual", "vf", "omega_ratio", "gmres_iterations"],
               [(e["step"], e["residual"], e.get("vf"), e.get("omega_ratio"), e["gmres"]) for e in sol.history])
        eta = np.asarray(s.eta_b)
        rf.csv("modal_motion.csv", ["instance"] + [f"eta_b_mode{m + 1}" for m in range(system.r)],
               [(i, *eta[:, i]) for i in range(system.n)])
        nodes = np.asarray(sysl.flow.nodes(motion))[:, :, 0]
        rf.csv("wall_cp.csv", ["instance", "i", "k", "x", "y", "z", "cp"],
               [(t, i, k, *nodes[t, i, k], cp[t, i, k]) for t in range(system.n) for i in range(cp.shape[1])
                for k in range(cp.shape[2])])
        if estimate is not None:
            rf.csv("k_method_scan.csv", ["k"] + [f"re_branch{j + 1}" for j in range(system.r)]
                   + [f"im_branch{j + 1}" for j in range(system.r)],
                   [(row["k"], *[z.real for z in row["eigenvalues"]], *[z.imag for z in row["eigenvalues"]])
                    for row in estimate["scan"]])
        for t in range(system.n):
            write_vts(rf.path(f"flow_instance{t}.vts"), *wing_fields(sysl.flow, s.flow, motion, t))
            rows = station_cp(sysl.flow, cp[t], CP_STATIONS)
            plots.wing_cp_stations(rf.path(f"cp_stations_instance{t}.png"), rows, {}, CP_STATIONS,
                                   f"{summary['case']} M={summary['mach']} {summary['mesh']}: instance {t + 1}/"
                                   f"{system.n}, V_f = {summary['vf']:.4f}, |η̄₁| = {summary['amplitude_eta1']:g}")
        plots.mode_fits(rf.path("mode_shapes.png"), system.structure)


def wing_flutter_boundary(case: str = "agard445.6", machs=(0.499, 0.678, 0.901, 0.954), mesh: str = "coarse",
                          modes: int = 4, n: int = 3, amplitude: float = 0.01, start_level: str | None = "tiny",
                          rtol: float = 1e-9, max_steps: int = 30, farfield_blend: float = WING_FARFIELD_BLEND, out=None,
                          progress=None) -> Result:
    """The flutter boundary V_f(M), ω/ω_α(M) (§6.2.2, Fig. 6.20). Each point starts from its own k-method estimate
    on the start level (the experiment's Mach steps, up to 0.18, are wide for a continuation, and a point then
    does not depend on its neighbour); each is written as it finishes: <out>/M<mach>/ and points.csv, and a rerun
    takes a point whose folder holds a converged one of the same settings; the progress messages go to
    <out>.checkpoint/progress.log."""
    progress = progress_printer(progress, _progress_log(out))
    machs = [checks.number(float(m), "mach", 0.0, 5.0) for m in machs]
    if not machs:
        raise ValueError("mach: a flutter boundary needs at least one Mach number")
    if any(b <= a for a, b in zip(machs, machs[1:])):
        raise ValueError(f"mach: the boundary's Mach numbers must increase, got {machs}")
    for m in machs:
        flutter_density(m)
    t0 = time.perf_counter()
    points = []
    for j, m in enumerate(machs):
        if progress is not None:
            progress(f"point {j + 1}/{len(machs)}: M = {m}")
        folder = None if out is None else Path(f"{out}/M{m:.3f}")
        done = _finished_point(folder, dict(case=case, mach=m, mesh=mesh, modes=modes, instances=n,
                                            amplitude_eta1=amplitude, rtol=rtol, farfield_blend=farfield_blend))
        if done is not None:
            if progress is not None:
                progress(f"  already done: V_f {done['vf']:.5f}, ω/ω_α {done['omega_ratio']:.5f} ({folder})")
            points.append(done)
        else:
            points.append(wing_flutter(case, m, mesh, modes, n, amplitude, start_level, rtol=rtol, max_steps=max_steps,
                                       farfield_blend=farfield_blend, out=folder, progress=progress, log=False).summary)
        if out is not None:
            _write_boundary(out, case, mesh, modes, points, time.perf_counter() - t0)
    return Result(_boundary_summary(case, mesh, modes, points, time.perf_counter() - t0), [], None)


def wing_lco(case: str = "agard445.6", mach: float = 0.954, amplitudes=(0.01, 0.03, 0.05, 0.07, 0.1),
             mesh: str = "coarse", modes: int = 4, n: int = 5, start_level: str | None = "tiny", rtol: float = 1e-9,
             max_steps: int = 30, farfield_blend: float = WING_FARFIELD_BLEND, out=None, progress=None) -> Result:
    """LCO continuation in the first mode's magnitude |η̄₁| (§6.2.3, Figs. 6.27–6.29): the first amplitude as a
    flutter point, each next one from the previous solution with η̄ scaled to the new magnitude (flow-only, then
    coupled). V_f rising with the amplitude is a supercritical LCO branch, falling a subcritical one.

    Each converged point goes to ``<out>.checkpoint/`` (its record and state) as it finishes; a rerun with the same
    case, Mach number, level, modes, instances and rtol takes the points found there and continues after the last
    (``wall_time_s`` is this run's; ``resumed_points`` says how many it took); the progress messages, Newton steps
    included, to its progress.log as they come."""
    progress = progress_printer(progress, _progress_log(out))
    amplitudes = [checks.positive(float(a), "amplitude") for a in amplitudes]
    if not amplitudes:
        raise ValueError("amplitude: an LCO curve needs at least one amplitude")
    if any(b <= a for a, b in zip(amplitudes, amplitudes[1:])):
        raise ValueError(f"amplitude: the LCO amplitudes must increase, got {amplitudes}")
    t0 = time.perf_counter()
    system = wing_system(case, mach, mesh, modes, n, amplitudes[0], farfield_blend=farfield_blend)
    settings = dict(case=case, mach=mach, mesh=mesh, modes=modes, instances=n, rtol=rtol, farfield_blend=farfield_blend)
    ck = None if out is None else Checkpoint(str(out).rstrip("/") + ".checkpoint", WingAeroelasticState,
                                             WING_LCO_FIELDS)
    title = f"{case} M={mach} {mesh}, {modes} modes, n={n}"
    points, prev, stages, resumed = [], None, None, 0
    for a in amplitudes:
        if points and not points[-1]["converged"]:
            break
        key = f"eta{a:.6g}"
        rec = None if ck is None else ck.record(key)
        done = _converged_with(rec, dict(settings, amplitude=a))
        if done and (q := ck.state(key)) is not None:
            points.append({k: rec[k] for k in ("amplitude", "converged", "vf", "omega_ratio", "newton_steps")})
            prev, resumed = q, resumed + 1
            if progress is not None:
                progress(f"amplitude |η̄₁| = {a}: already done, V_f {rec['vf']:.5f} (resumed from {ck.folder})")
            if out is not None and not (Path(out) / key / "summary.json").exists():  # its folder from the saved state
                _write_lco_point(Path(out) / key, system.at(amplitude=a), Solution(q, True, rec.get("message", "")), [],
                                 rec.get("wall_time_s", 0.0))
            continue
        tp = time.perf_counter()
        if prev is None:
            sol, stages, _ = solve_wing_point(system.at(amplitude=a), start_level, None, rtol, max_steps, progress,
                                              checkpoint=_level_checkpoint(out))
            if not stages or "vf" not in stages[-1]:
                # a level's flow-only solve failed: sol is that solve's, its value a flow state, not a coupled one
                point = dict(amplitude=a, converged=False, message=stages[-1]["message"] if stages else sol.message)
            else:
                point = dict(amplitude=a, converged=sol.converged, vf=float(sol.value.vf),
                             omega_ratio=float(sol.value.omega_ratio), newton_steps=len(sol.history) - 1,
                             message=sol.message)
        else:
            point, sol = _continued_lco_point(system.at(amplitude=a), prev, points[-1]["amplitude"], rtol, max_steps,
                                              progress)
        points.append(point)
        if ck is not None:
            ck.write(key, dict(point, **settings, wall_time_s=time.perf_counter() - tp),
                     sol.value if point["converged"] else None)
        if point["converged"]:
            prev = sol.value
            if out is not None:
                _write_lco_point(Path(out) / key, system.at(amplitude=a), sol, stages if len(points) == 1 else [],
                                 time.perf_counter() - tp)
        if out is not None:
            _write_sweep(out, dict(analysis="wing-lco", case=case, mach=mach, points=points, finished=False),
                         *_lco_table(points), lambda path: plots.wing_lco(path, points, title))
    ok = [p for p in points if p["converged"]]
    trend, turns = _lco_branch(ok)
    summary = dict(analysis="wing-lco", case=case, mach=mach, mesh=mesh, modes=modes, instances=n, points=points,
                   n_converged=len(ok), branch=trend, turning_between=turns, converged=len(ok) == len(amplitudes),
                   resumed_points=resumed, first_point_stages=stages, wall_time_s=time.perf_counter() - t0,
                   checkpoint=None if ck is None else str(ck.folder))
    if out is not None:
        _write_sweep(out, summary, *_lco_table(points), lambda path: plots.wing_lco(path, points, title))
    return Result(summary, [], None)


def _lco_branch(points):
    """The LCO branch from the converged points in order of amplitude: "supercritical" where V_f rises from the
    smallest amplitude to the next (the LCO exists above the flutter speed and grows with it), "subcritical" where
    it falls; and the pairs of amplitudes between which dV_f/d|η̄₁| changes sign (the branch turns there)."""
    if len(points) < 2:
        return None, []
    slopes = [b["vf"] - a["vf"] for a, b in zip(points, points[1:])]
    turns = [[points[k]["amplitude"], points[k + 2]["amplitude"]] for k in range(len(slopes) - 1)
             if slopes[k] * slopes[k + 1] < 0]
    return ("supercritical" if slopes[0] > 0 else "subcritical"), turns


# the wing LCO checkpoint's points.csv
WING_LCO_FIELDS = ["key", "mach", "amplitude", "instances", "modes", "vf", "omega_ratio", "converged", "newton_steps",
                   "wall_time_s"]


def _continued_lco_point(sys_a: WingAeroelasticSystem, prev, prev_amplitude: float, rtol, max_steps, progress):
    """The LCO point at sys_a's amplitude from the previous point's solution, its η̄ rescaled to the new magnitude:
    the flow-only solve at that motion, then the coupled solve. Returns (point record, Solution)."""
    a = sys_a.amplitude
    if progress is not None:
        progress(f"amplitude |η̄₁| = {a}")
    s = prev._replace(eta_b=jnp.asarray(prev.eta_b) * (a / prev_amplitude))
    fo = _flow_only(sys_a, s.flow, s, 1e-8, progress)
    if not fo.converged:
        return dict(amplitude=a, converged=False, message=f"flow-only: {fo.message}"), fo
    cb = None if progress is None else (lambda h: progress(f"  Newton {h['step']:2d}  residual "  # noqa: E731
                                                           f"{h['residual']:.3e}  V_f {h.get('vf', 0):.5f}"))
    sol = CoupledNewtonKrylov(rtol=rtol, atol=wing_atol(sys_a), max_steps=max_steps, callback=cb).solve(
        sys_a, s._replace(flow=jnp.asarray(fo.value)))
    return dict(amplitude=a, converged=sol.converged, vf=float(sol.value.vf), omega_ratio=float(sol.value.omega_ratio),
                newton_steps=len(sol.history) - 1, message=sol.message), sol


def _write_lco_point(folder, system: WingAeroelasticSystem, sol, stages, wall):
    """An LCO point's folder, as a flutter point's (`write_point_folder`: summary, modal motion, wall C_p and a VTK
    file per instance)."""
    summary = dict(_point_summary(system, sol, stages, None, system.definition.mach, wall), analysis="wing-lco-point")
    write_point_folder(folder, system, sol, summary)


def _finished_point(folder, settings: dict):
    """The summary of a converged flutter point in ``folder`` whose settings are ``settings``, else None."""
    path = None if folder is None else Path(folder) / "summary.json"
    if path is None or not path.exists():
        return None
    summary = json.loads(path.read_text())
    return summary if _converged_with(summary, settings) else None


def _converged_with(record, settings: dict) -> bool:
    """Whether a point's record (read back from JSON) is a converged one made with exactly these settings: what a
    rerun may take instead of solving the point again."""
    return (record is not None and bool(record.get("converged"))
            and all(record.get(k) == v for k, v in jsonable(settings).items()))


def _level_checkpoint(out) -> Checkpoint | None:
    """Where a wing point keeps its finished levels (`solve_wing_point`): <out>.checkpoint/levels/."""
    return None if out is None else Checkpoint(Path(str(out).rstrip("/") + ".checkpoint") / "levels",
                                               WingAeroelasticState, WING_LEVEL_FIELDS)


def _progress_log(out):
    """Where a wing command streams its progress messages: beside its results folder, in <out>.checkpoint/ (the
    folder a `ResultsFolder` replaces as a whole cannot hold a log that grows while it runs)."""
    return None if out is None else Path(str(out).rstrip("/") + ".checkpoint") / "progress.log"


def _lco_table(points):
    return (["amplitude_eta1", "converged", "vf", "omega_ratio", "newton_steps"],
            [(p["amplitude"], p["converged"], p.get("vf"), p.get("omega_ratio"), p.get("newton_steps"))
             for p in points])


def _write_sweep(out, summary, header, rows, plot):
    """A sweep's summary.json, points.csv and plot, each replaced atomically as points finish (the points' own
    folders beside them stay)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_file(out / "summary.json") as f:
        f.write(json.dumps(jsonable(summary), indent=2))
    with atomic_file(out / "points.csv", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([jsonable(v) for v in r] for r in rows)
    plot(out / "sweep.png")


def _boundary_summary(case, mesh, modes, points, wall):
    yates = yates_flutter()
    comparison = []
    for p in points:
        ref = next((v for mm, v in yates.items() if abs(mm - p["mach"]) < 1e-9), None)
        if ref is not None and p.get("converged"):
            comparison.append(compare(f"V_f M={p['mach']}", p["vf"], ref["vf"], "Yates experiment"))
            comparison.append(compare(f"ω/ω_α M={p['mach']}", p["omega_ratio"], ref["omega_ratio"],
                                      "Yates experiment"))
    return dict(analysis="wing-flutter-boundary", case=case, mesh=mesh, modes=modes,
                n_converged=sum(bool(p.get("converged")) for p in points),
                points=[{k: p.get(k) for k in ("mach", "converged", "vf", "omega_ratio", "wall_time_s", "message")}
                        for p in points],
                converged=all(p.get("converged") for p in points), comparison=comparison, wall_time_s=wall)


def _write_boundary(out, case, mesh, modes, points, wall):
    _write_sweep(out, _boundary_summary(case, mesh, modes, points, wall),
                 ["mach", "converged", "vf", "omega_ratio", "wall_time_s"],
                 [(p["mach"], p.get("converged"), p.get("vf"), p.get("omega_ratio"), p.get("wall_time_s"))
                  for p in points],
                 lambda path: plots.wing_boundary(path, points, yates_flutter(), f"{case} {mesh}, {modes} modes"))
