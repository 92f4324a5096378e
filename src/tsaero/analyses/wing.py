"""`steady_wing`: the steady Euler solution of a wing (ONERA M6, AGARD 445.6) from its problem definition, with
its loads, sectional lift, C_p at the experiment's span stations and a ParaView file.

The solve is the one Newton–Krylov driver in pseudo time on the O-H grid (`tsaero.flow.wing`), preconditioned by
the coloured first-order Jacobian; the default stand-in for its inverse is restricted additive Schwarz over
spanwise slabs (`tsaero.solvers.jacobian.schwarz_factorization`), whose fill stays that of a slab as the grid
grows, where the global sparse LU's does not (benchmarks/README.md). Optionally sequenced: converged on a coarser
nested level first, the state injected into the children cells.
"""
from __future__ import annotations

import csv
import time
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..flow.gas import primitive
from ..flow.solve import LOCAL_SOLVERS, WING_FLOW_PRECISION, WING_LOCAL_SOLVER, FlowSystem, solve_flow
from ..flow.wing import TimeSpectralWingFlow, WingMotion, modal_motion, steady_wing_motion
from ..io import ResultsFolder, write_vts
from ..mesh.wing import WING_MESH_LEVELS, get_wing
from ..problem import WingProblemDefinition
from ..solvers.newton import NewtonKrylov
from ..structure.modal import agard445_modal, surface_modes, volume_modes
from ..timespectral import first_harmonic, instance_times, trigonometric_interpolation
from . import plots
from .result import Result, compare, progress_printer

# Published inviscid (Euler) coefficients of ONERA M6 at M = 0.8395, α = 3.06° (shared/reference/onera_m6/
# published_euler.txt, entry 1: SU2's inviscid tutorial, read from its convergence plot, ±0.0003).
PUBLISHED = {"onera-m6": dict(mach=0.8395, alpha_deg=3.06, CL=0.2865, CD=0.0117,
                              source="SU2 inviscid ONERA M6 tutorial (read from its plot, ±0.0003)")}
# Schmitt & Charpin test 2308 stations η = y/b (the sixth is 0.96: shared/reference/onera_m6/ORIGIN.md).
M6_STATIONS = (0.20, 0.44, 0.65, 0.80, 0.90, 0.96, 0.99)
DEFAULT_PRECONDITIONER = WING_LOCAL_SOLVER
CP_STATIONS = (0.2, 0.5, 0.8, 0.95)  # span fractions η = y/b of the C_p plots per instance (Figs. 6.21–6.23)


def prolong_cells3d(q):
    """Inject a coarse wing-grid state (…, ni, nj, nk) onto the next finer nested grid: each cell fills its 2×2×2
    children."""
    q = jnp.asarray(q)
    for ax in (-3, -2, -1):
        q = jnp.repeat(q, 2, axis=ax)
    return q


def wall_face_centres(nodes):
    """Centres (ni, nk, 3) of the j = 0 faces of a wing grid's nodes (ni, nj+1, nk+1, 3), i periodic."""
    w = np.asarray(nodes)[:, 0]
    wn = np.roll(w, -1, axis=0)
    return 0.25 * (w[:, :-1] + w[:, 1:] + wn[:, :-1] + wn[:, 1:])


def station_cp(flow: TimeSpectralWingFlow, cp, stations):
    """C_p of the wall faces (ni, nk) interpolated linearly in y to the span stations η = y/b.

    Returns rows (η, x/c, z/c, surface, C_p), x/c and z/c in the local chord from the local leading edge; the
    surface is the sign of z of the (symmetric, untwisted) section.
    """
    pf = flow.grid.wing.planform
    centres = wall_face_centres(flow.grid.nodes)  # (ni, nk, 3)
    y_layer = centres[:, :, 1].mean(axis=0)
    rows = []
    for eta in stations:
        checks.number(eta, "station", 0.0, 1.0, open_high=False)
        y = eta * pf.semi_span
        k = int(np.clip(np.searchsorted(y_layer, y) - 1, 0, len(y_layer) - 2))
        t = float(np.clip((y - y_layer[k]) / (y_layer[k + 1] - y_layer[k]), 0.0, 1.0))
        # chord fractions of each layer first (a station outside the layers takes the nearest one's)
        xc, zc = [], []
        for kk in (k, k + 1):
            c, xle = float(pf.chord(y_layer[kk])), float(pf.leading_edge(y_layer[kk]))
            xc.append((centres[:, kk, 0] - xle) / c)
            zc.append(centres[:, kk, 2] / c)
        x = (1 - t) * xc[0] + t * xc[1]
        z = (1 - t) * zc[0] + t * zc[1]
        p = (1 - t) * cp[:, k] + t * cp[:, k + 1]
        for xi, zi, pi in zip(x, z, p):
            rows.append((float(eta), float(xi), float(zi), "upper" if zi >= 0 else "lower", float(pi)))
    return rows


def experimental_cp():
    """Schmitt & Charpin test 2308 taps {η: array of (x/c, C_p)} (tsaero/data/onera_m6_cp_test2308.csv, a copy of
    shared/reference/onera_m6/schmitt_charpin_cp.csv: its ORIGIN.md gives the source; station 6 is η = 0.96)."""
    text = resources.files("tsaero.data").joinpath("onera_m6_cp_test2308.csv").read_text()
    out = {}
    for r in csv.DictReader(line for line in text.splitlines() if not line.startswith("#")):
        out.setdefault(round(float(r["station_eta"]), 2), []).append((float(r["x_over_c"]), float(r["cp"])))
    return {k: np.array(v) for k, v in out.items()}


def wing_fields(flow: TimeSpectralWingFlow, q, motion: WingMotion, k: int = 0):
    """(nodes, cell fields) of instance k for the VTK file."""
    nodes = np.asarray(flow.nodes(motion))[k]
    g = flow.cond.gamma
    rho, u, v, w, p = (np.asarray(a) for a in primitive(np.asarray(q[k]), g))
    return nodes, dict(density=rho, velocity=np.stack([u, v, w], -1), pressure=p,
                       mach=np.sqrt(u * u + v * v + w * w) / np.sqrt(g * p / rho),
                       cp=(p - 1 / g) / (0.5 * flow.cond.mach**2))


def _level_chain(start_level: str | None, level: str):
    L = WING_MESH_LEVELS
    start = level if start_level is None else start_level
    if start not in L:
        raise ValueError(f"start_level: unknown wing level {start!r}; allowed: {', '.join(L)}")
    if L.index(start) > L.index(level):
        raise ValueError(f"start_level: {start!r} is finer than the mesh {level!r}")
    return L[L.index(start): L.index(level) + 1]


# One compilation per grid level and instance count (the flow problem is a pytree argument, not a closure).
_mean_loads = jax.jit(lambda flow, u, motion: flow.loads(u.reshape(flow.shape), motion).mean(axis=0))

_steady_post = jax.jit(lambda flow, q, motion: (flow.loads(q, motion)[0], flow.sectional_cl(q, motion)[0],
                                                flow.wall_cp(q, motion)[0]))
_forced_post = jax.jit(lambda flow, q, motion, shapes, q_ref: (
    flow.loads(q, motion), flow.sectional_cl(q, motion), flow.wall_cp(q, motion),
    flow.generalized_forces(q, motion, shapes) / q_ref))

RESIDUAL_HISTORY_COLUMNS = ["step", "residual", "cfl", "gmres_iterations", "CL", "CD", "CM"]


def _residual_history_rows(history):
    """The rows of residual_history.csv (RESIDUAL_HISTORY_COLUMNS) from a level loop's Newton history."""
    return [(e["step"], e["residual"], e["cfl"], e["gmres"], e["CL"], e["CD"], e["CM"]) for e in history]


def solve_wing_levels(definition: WingProblemDefinition, n: int, motion_of, start_level: str | None, rtol: float,
                      coarse_rtol: float, refined_cfl: float, max_steps: int, precond: str,
                      precond_options: dict | None, seed_batch: int, progress):
    """The time-spectral wing flow with n instances, grid-sequenced from ``start_level`` up to the definition's
    mesh: each coarser level converged to ``coarse_rtol``, the finer one started from its injected state at CFL
    ``refined_cfl``; ``motion_of(flow)`` gives each level's `WingMotion`. A level that does not converge ends the
    sequence (its solution is what comes back, flagged). Returns (solution, flow, motion, stages, options)."""
    checks.number(rtol, "rtol", 0.0, 1.0)
    checks.integer(seed_batch, "seed_batch", 1)
    checks.one_of(precond, LOCAL_SOLVERS, "precond")
    options = dict(DEFAULT_PRECONDITIONER[1]) if precond == "schwarz" and precond_options is None else \
        dict(precond_options or {})
    q, stages = None, []
    for lvl in _level_chain(start_level, definition.mesh):
        flow = definition.at(mesh=lvl).time_spectral(n)
        motion = motion_of(flow)
        system = FlowSystem(flow, motion, seed_batch=seed_batch, local_solver=precond, local_options=options,
                            precision=WING_FLOW_PRECISION if precond == "schwarz" else None)
        # The loads at every Newton step (instance means) go into the history: whether C_L has settled is what a
        # user reads off a solve that stalls short of its tolerance.
        system.monitor = lambda u, r, flow=flow, motion=motion: dict(zip(
            ("CL", "CD", "CM"), (float(v) for v in _mean_loads(flow, jnp.asarray(u), motion))))
        cb = None
        if progress is not None:
            progress(f"level {lvl} ({flow.grid.ni}×{flow.grid.nj}×{flow.grid.nk} cells, n = {n})")
            cb = lambda h: progress(f"  step {h['step']:3d}  residual {h['residual']:.3e}  CFL {h['cfl']:.1e}  "  # noqa: E731
                                    f"GMRES {h['gmres']} (linear {h['linear_residual']:.1e})  "
                                    f"λ {h['step_length']:.2g}  C_L {h['CL']:.5f}  t {h['time']:.0f} s")
        solver = NewtonKrylov(rtol=rtol if lvl == definition.mesh else coarse_rtol, max_steps=max_steps, callback=cb,
                              cfl_initial=5.0 if q is None else refined_cfl)
        sol = solve_flow(flow, motion, q0=None if q is None else prolong_cells3d(q), solver=solver, system=system)
        h = sol.history
        stages.append(dict(level=lvl, converged=sol.converged, steps=len(h) - 1, message=sol.message,
                           orders=float(np.log10(h[0]["residual"] / h[-1]["residual"])),
                           wall_time_s=sol.stats["wall_time"], factorizations=sol.stats["factorizations"],
                           gmres_total=sol.stats["gmres_total"]))
        if not sol.converged:
            break
        q = sol.value
    return sol, flow, motion, stages, options


def steady_wing(wing: str = "onera-m6", mach: float = 0.8395, alpha_deg: float = 3.06, mesh: str = "coarse",
                rtol: float = 1e-10, max_steps: int = 80, precond: str = "schwarz", precond_options: dict | None = None,
                start_level: str | None = None, coarse_rtol: float = 1e-6, refined_cfl: float = 50.0,
                seed_batch: int = 8, out=None, progress=None) -> Result:
    """Steady Euler solution of a wing (n = 1) on the O-H grid `mesh`; writes the results folder `out` if given.

    ``precond``: the stand-in for the first-order Jacobian's inverse, "schwarz" (default; ``precond_options``
    width, overlap, sweeps), "lu" (the global sparse LU) or "ilu". ``start_level``: converge on that coarser
    nested level first (to ``coarse_rtol``), then on each finer one from the injected state, starting its pseudo
    time at CFL ``refined_cfl`` (the 2-D solver's `REFINED_CFL`; a converged injected flow needs no slow start).
    ``seed_batch``: colour seeds per vmapped jvp of the Jacobian build (memory against speed).
    """
    progress = progress_printer(progress)
    definition = WingProblemDefinition(get_wing(wing).name, mach, mesh, alpha_deg)
    t0 = time.perf_counter()
    sol, flow, motion, stages, options = solve_wing_levels(
        definition, 1, lambda flow: steady_wing_motion(flow.grid), start_level, rtol, coarse_rtol, refined_cfl,
        max_steps, precond, precond_options, seed_batch, progress)
    q = jnp.asarray(sol.value)
    loads, cl_sec, cp = (np.asarray(a) for a in _steady_post(flow, q, motion))
    cl, cd, cm = (float(v) for v in loads)
    h = sol.history
    pf = flow.grid.wing.planform
    ref = PUBLISHED.get(definition.wing)
    comparison = []
    if ref and np.isclose(mach, ref["mach"]) and np.isclose(alpha_deg, ref["alpha_deg"]):
        comparison = [compare(f"C_L ({mesh})", cl, ref["CL"], ref["source"]),
                      compare(f"C_D ({mesh})", cd, ref["CD"], ref["source"])]
    # a stage that did not converge ends the sequence: what follows is that level's flow
    summary = dict(analysis="steady-wing", wing=definition.wing, mach=mach, alpha_deg=alpha_deg, mesh=mesh,
                   solved_level=stages[-1]["level"],
                   grid_cells=[flow.grid.ni, flow.grid.nj, flow.grid.nk], cells=flow.grid.cells,
                   CL=cl, CD=cd, CM=cm, cl=cl, cd=cd, cm=cm,
                   reference=dict(area_root_chords2=pf.area, mean_aerodynamic_chord=pf.mean_aerodynamic_chord,
                                  moment_reference=list(definition.moment_ref), semi_span=pf.semi_span),
                   preconditioner=dict(name=precond, **options), converged=sol.converged, message=sol.message,
                   orders_of_reduction=float(np.log10(h[0]["residual"] / h[-1]["residual"])),
                   residual_history=[e["residual"] for e in h], CL_history=[e["CL"] for e in h],
                   stages=stages, comparison=comparison,
                   published=ref, wall_time_s=time.perf_counter() - t0)
    if out is not None:
        ys = flow.span_stations()
        chords = pf.chord(ys)
        stations = M6_STATIONS
        rows = station_cp(flow, cp, stations)
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            dy = np.diff(flow.grid.span_nodes)
            rf.csv("sectional_loads.csv", ["k", "y", "eta", "dy", "chord", "cl", "on_wing"],
                   [(k, ys[k], ys[k] / pf.semi_span, dy[k], chords[k], cl_sec[k], bool(ys[k] <= pf.semi_span))
                    for k in range(len(ys))])
            rf.csv("cp_stations.csv", ["station_eta", "x_over_c", "z_over_c", "surface", "cp"], rows)
            rf.csv("residual_history.csv", RESIDUAL_HISTORY_COLUMNS, _residual_history_rows(h))
            rf.csv("wall_cp.csv", ["i", "k", "x", "y", "z", "cp"], _wall_rows(flow, cp))
            write_vts(rf.path("flow.vts"), *wing_fields(flow, q, motion))
            exp = experimental_cp() if definition.wing == "onera-m6" else {}
            plots.wing_cp_stations(rf.path("cp_stations.png"), rows, exp, stations,
                                   f"{definition.wing} M={mach} α={alpha_deg}° {mesh} "
                                   f"({flow.grid.ni}×{flow.grid.nj}×{flow.grid.nk}): C_L={cl:.4f} C_D={cd:.5f}")
    return Result(summary, h, q)


# The wings with a structural mode table (forced modal motion, the modal structure).
MODAL_WINGS = ("agard445.6",)


def forced_wing(wing: str = "agard445.6", mach: float = 0.954, alpha_deg: float = 0.0, mode: int = 1,
                amplitude: float = 0.01, reduced_frequency: float = 0.1, harmonics: int = 1, mesh: str = "coarse",
                mode_file=None, rtol: float = 1e-10, max_steps: int = 80, precond: str = "schwarz",
                precond_options: dict | None = None, start_level: str | None = None, coarse_rtol: float = 1e-6,
                refined_cfl: float = 50.0, seed_batch: int = 8, out=None, progress=None) -> Result:
    """Time-spectral Euler flow about a wing oscillating in one structural mode (n = 2h + 1 instances).

    The motion is η̄ = η/b = ``amplitude``·sin ωtⁿ of mode ``mode`` (1-based; the polynomial fit of the mode table,
    eq. 6.5, transferred to the grid by eqs. 2.50–2.51), at the reduced frequency k = ωb/U∞ (b the root semichord),
    so ω c_r/a∞ = k M c_r/b. Reports the loads and the generalized forces f̄_m (eq. 2.55 over q∞S_ref) of every
    mode per instance, and their first harmonic per unit first harmonic of η̄ — at small amplitude the column
    `mode` of the generalized aerodynamic matrix Â(k) the flutter estimate uses. ``mode_file``: a mode table in
    the NASA format (default the packaged AGARD 445.6 weakened model 3 table)."""
    progress = progress_printer(progress)
    name = get_wing(wing).name
    checks.one_of(name, MODAL_WINGS, "wing")
    checks.one_of(mode, (1, 2, 3, 4, 5), "mode")
    checks.number(amplitude, "amplitude", 0.0, 1.0)
    checks.number(reduced_frequency, "reduced_frequency", 0.0, 10.0)
    checks.integer(harmonics, "harmonics", 1)
    n = 2 * harmonics + 1
    structure = agard445_modal(5, mode_file=None if mode_file is None else str(mode_file))
    omega_flow = reduced_frequency * mach / structure.semichord_chords
    definition = WingProblemDefinition(name, mach, mesh, alpha_deg)

    def motion_of(flow):
        shape = volume_modes(structure, flow.grid.wing.planform, np.asarray(flow.grid.nodes))[mode - 1]
        return modal_motion(n, omega_flow, shape, amplitude)

    t0 = time.perf_counter()
    sol, flow, motion, stages, options = solve_wing_levels(
        definition, n, motion_of, start_level, rtol, coarse_rtol, refined_cfl, max_steps, precond, precond_options,
        seed_batch, progress)
    q = jnp.asarray(sol.value)
    shapes = jnp.asarray(surface_modes(structure, flow.grid.wing.planform, np.asarray(flow.grid.nodes)))
    q_ref = 0.5 * mach**2 * flow.grid.wing.planform.area
    loads, cl_sec, cp, gaf = (np.asarray(a) for a in _forced_post(flow, q, motion, shapes, q_ref))
    eta = amplitude * np.sin(instance_times(n, 1.0))
    gaf_per_eta = first_harmonic(gaf, n) / first_harmonic(eta, n)
    h = sol.history
    t_fine = np.linspace(0.0, 2.0 * np.pi, 121)
    loads_fine = trigonometric_interpolation(loads, 1.0, t_fine)
    summary = dict(analysis="forced-wing", wing=name, mach=mach, alpha_deg=alpha_deg, mesh=mesh,
                   solved_level=stages[-1]["level"], grid_cells=[flow.grid.ni, flow.grid.nj, flow.grid.nk],
                   cells=flow.grid.cells, mode=mode, mode_frequency_rad_s=structure.frequencies_rad_s[mode - 1],
                   amplitude_eta_b=amplitude, reduced_frequency=reduced_frequency,
                   omega_flow=omega_flow, harmonics=harmonics, instances=n,
                   mode_file="tsaero/data/agard445_modes.dat" if mode_file is None else str(mode_file),
                   eta_b=eta.tolist(), CL=loads[:, 0].tolist(), CD=loads[:, 1].tolist(), CM=loads[:, 2].tolist(),
                   max_CL=float(loads_fine[:, 0].max()), min_CL=float(loads_fine[:, 0].min()),
                   generalized_forces=gaf.tolist(),
                   gaf_first_harmonic_per_eta=dict(real=gaf_per_eta.real.tolist(), imag=gaf_per_eta.imag.tolist()),
                   preconditioner=dict(name=precond, **options), converged=sol.converged, message=sol.message,
                   orders_of_reduction=float(np.log10(h[0]["residual"] / h[-1]["residual"])),
                   residual_history=[e["residual"] for e in h], stages=stages, wall_time_s=time.perf_counter() - t0)
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("instances.csv", ["instance", "t_over_period", "eta_b", "CL", "CD", "CM"]
                   + [f"gaf_mode{m + 1}" for m in range(gaf.shape[1])],
                   [(t, t / n, eta[t], *loads[t], *gaf[t]) for t in range(n)])
            ys = flow.span_stations()
            rf.csv("sectional_loads.csv", ["instance", "k", "y", "eta", "cl"],
                   [(t, k, ys[k], ys[k] / flow.grid.wing.planform.semi_span, cl_sec[t, k]) for t in range(n)
                    for k in range(len(ys))])
            rf.csv("residual_history.csv", RESIDUAL_HISTORY_COLUMNS, _residual_history_rows(h))
            nodes = np.asarray(flow.nodes(motion))[:, :, 0]
            rf.csv("wall_cp.csv", ["instance", "i", "k", "x", "y", "z", "cp"],
                   [(t, i, k, *nodes[t, i, k], cp[t, i, k]) for t in range(n) for i in range(cp.shape[1])
                    for k in range(cp.shape[2])])
            for t in range(n):
                write_vts(rf.path(f"flow_instance{t}.vts"), *wing_fields(flow, q, motion, t))
                plots.wing_cp_stations(rf.path(f"cp_stations_instance{t}.png"), station_cp(flow, cp[t], CP_STATIONS),
                                       {}, CP_STATIONS, f"{name} M={mach} {mesh}: mode {mode}, η̄ = {eta[t]:+.4f} "
                                       f"(instance {t + 1}/{n}, k = {reduced_frequency})")
            plots.mode_fits(rf.path("mode_shapes.png"), structure)
    return Result(summary, h, q)


def _wall_rows(flow, cp):
    c = wall_face_centres(flow.grid.nodes)
    return [(i, k, *c[i, k], cp[i, k]) for i in range(c.shape[0]) for k in range(c.shape[1])]
