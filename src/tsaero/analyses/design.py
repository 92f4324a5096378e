"""`adjoint` (thesis §7.1.1–7.1.2): the coupled-adjoint gradients of V_f, mean C_l and mean C_d with respect to
FFD shape variables and the angle of attack at a converged LCO point, their check against finite differences of
converged coupled solves (Table 7.2), and the adjoint's cost beside the primal's (Table 7.1)."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..aeroelastic.adjoint import FUNCTIONALS
from ..aeroelastic.design import DesignFailure, LCODesign
from ..geometry.ffd import FFD_LATTICES, FFDBox
from ..io import ResultsFolder
from ..io.results import atomic_file, jsonable, log_appender
from ..mesh import cell_areas
from . import plots
from .aeroelastic import DESIGN_HARMONIC_FORCING_MAX, LCO_FLOW_BLOCKS, LCO_FULL_BLOCK, _system, coupled_solver, flutter
from .result import Result, progress_printer, resolve_case

ADJOINT_REFERENCE = dict(
    source="thesis Tables 7.1–7.2 (medium Euler mesh, Thomas section of Table 6.7, M = 0.825, 0.1°, n = 3, "
           "8 FFD points + AOA; Intel i7-4790, two cores)",
    primal_time_s=84.99, adjoint_time_s=dict(vf=262.89, cl_mean=244.00), adjoint_iterations=dict(vf=110, cl_mean=104),
    fd_relative_error_range=[1e-6, 1.55e-3])


def parse_functions(functions) -> tuple[str, ...]:
    names = tuple(f.strip() for f in (functions.split(",") if isinstance(functions, str) else functions) if f.strip())
    if not names:
        raise ValueError(f"functions: give at least one of {', '.join(FUNCTIONALS)}")
    for n in names:
        checks.one_of(n, FUNCTIONALS, "functions")
    return names


def parse_steps(steps) -> list[float]:
    vals = [float(s) for s in (steps.split(",") if isinstance(steps, str) else steps)]
    for h in vals:
        checks.number(h, "verify_fd", 0.0, 1e-2)
    return vals


def ffd_box(n_points: int, tie_edges: bool = False, lattice: str = "box") -> FFDBox:
    """The FFD lattice of `n_points` control points (two rows) around the unit-chord section: "box" (Bernstein
    basis over a ±0.1 c rectangle) or "body-fitted" (cubic B-splines, rows 0.01 c off the surface; Fig. 7.3)."""
    checks.integer(n_points, "ffd", 4)
    if n_points % 2:
        raise ValueError(f"ffd: the lattice has a lower and an upper row, so the number of points must be even, got {n_points}")
    checks.one_of(lattice, FFD_LATTICES, "ffd_lattice")
    return FFDBox(n_chord=n_points // 2, tie_edges=tie_edges, lattice=lattice)


def finite_difference_check(design: LCODesign, x, q, names, steps, progress=None) -> dict:
    """Central differences of converged coupled solves, each warm-started from q and seeded with the primal's
    flow preconditioner block: {name: (n_vars, n_steps) derivative estimates}, plus the solves' statistics."""
    fd = {n: np.full((design.n_vars, len(steps)), np.nan) for n in names}
    solves, t0 = [], time.perf_counter()
    block = design.problem.last_flow_block
    for k in range(design.n_vars):
        for j, h in enumerate(steps):
            vals = {}
            for sgn in (1, -1):
                xp = np.array(x, dtype=float)
                xp[k] += sgn * h
                design.problem.last_flow_block = block
                try:
                    qp, info = design.solve(xp, q)
                except DesignFailure as exc:
                    solves.append(dict(variable=design.names[k], step=h, sign=sgn, converged=False, message=str(exc)))
                    vals = None
                    break
                solves.append(dict(variable=design.names[k], step=h, sign=sgn, converged=True,
                                   newton_steps=info["newton_steps"], wall_time_s=info["wall_time_s"]))
                vals[sgn] = design.functions(xp, qp)
            if vals is not None:
                for n in names:
                    fd[n][k, j] = (vals[1][n] - vals[-1][n]) / (2 * h)
        if progress:
            progress(f"  FD {design.names[k]}: " + ", ".join(f"{n} {fd[n][k, np.argmin(np.abs(np.log10(steps)))]:.8g}"
                                                           for n in names) + f"  ({time.perf_counter() - t0:.0f} s)")
    return dict(values=fd, solves=solves, wall_time_s=time.perf_counter() - t0)


def _fd_rows(design, grads, fd, steps):
    rows = {}
    for name, g in grads.items():
        rows[name] = []
        for k, var in enumerate(design.names):
            est = fd[name][k]
            err = np.abs(est - g[k]) / max(abs(g[k]), 1e-300)
            j = int(np.nanargmin(err)) if np.any(np.isfinite(err)) else None
            rows[name].append(dict(variable=var, adjoint=float(g[k]),
                                   fd=None if j is None else float(est[j]),
                                   relative_error=None if j is None else float(err[j]),
                                   best_step=None if j is None else steps[j],
                                   errors={f"{h:g}": (None if not np.isfinite(e) else float(e)) for h, e in zip(steps, err)}))
    return rows


def adjoint(case="thomas-lco", mach: float | None = 0.825, mesh: str = "medium", amplitude_deg: float = 0.1,
            instances: int = 3, functions=("vf", "cl_mean"), ffd: int = 8, verify_fd=None, rtol: float = 1e-8,
            primal_rtol: float = 1e-10, warm_start_from: float | None = None, start_from=None, out=None,
            progress=None, ffd_lattice: str = "box") -> Result:
    """Coupled-adjoint gradients at one LCO point (eqs. 4.3, 4.6, 4.11, 4.14) and, with ``verify_fd`` (a list of
    steps), their check against central differences of converged coupled solves (Table 7.2)."""
    progress = progress_printer(progress)
    names = parse_functions(functions)
    steps = None if verify_fd is None else parse_steps(verify_fd)
    checks.number(rtol, "rtol", 0.0, 1e-2)
    case = resolve_case(case, "section")
    box = ffd_box(ffd, lattice=ffd_lattice)
    if start_from is None:
        primal = flutter(case, mach=mach, mesh=mesh, amplitude_deg=amplitude_deg, instances=instances,
                         rtol=primal_rtol, warm_start_from=warm_start_from, progress=progress)
        primal_rec = dict(converged=primal.converged, message=primal.message, vf=primal["vf"],
                          wall_time_s=primal["wall_time_s"], newton_time_s=primal["point"]["newton_time_s"],
                          newton_steps=primal["newton_steps"], gmres_total=primal["gmres_total"])
        start, mach = primal.solution, primal["mach"]
    else:
        start, primal_rec = _saved_point(start_from)
    system = _system(case, mach, mesh, instances, amplitude_deg)
    summary = dict(analysis="adjoint", case=case.name, mach=system.mach, mesh=mesh,
                   grid=[system.flow.grid.ni, system.flow.grid.nj], amplitude_deg=amplitude_deg, instances=instances,
                   ffd_points=ffd, ffd_lattice=ffd_lattice, functions=list(names), variables=None, converged=False,
                   reference=ADJOINT_REFERENCE,
                   comparison=[], primal=primal_rec)
    if not primal_rec["converged"]:
        summary["message"] = f"primal not converged: {primal_rec['message']}"
        return Result(summary, [])
    design = LCODesign(system, box, coupled_solver(rtol=primal_rtol))
    x = np.zeros(design.n_vars)
    summary["variables"] = design.names
    # The primal's last flow block is not at hand (flutter's own problem object, or a saved state); one re-solve
    # (0–1 Newton steps) from its solution on this design's problem leaves one, as an optimizer iteration would.
    try:
        q, info = design.solve(x, start)
    except DesignFailure as exc:
        summary["message"] = f"the start does not converge on this problem: {exc}"
        return Result(summary, exc.history)
    summary["primal"]["resolve"] = {k: info[k] for k in ("newton_steps", "wall_time_s")}
    t0 = time.perf_counter()
    try:
        grads, recs = design.gradients(x, q, names, rtol=rtol)
    except DesignFailure as exc:
        summary["message"] = str(exc)
        return Result(summary, exc.history)
    t_adj = time.perf_counter() - t0
    funcs = design.functions(x, q)
    summary.update(functions_values={n: funcs[n] for n in ("vf", "cl_mean", "cd_mean", "area")},
                   gradients={n: dict(zip(design.names, map(float, g))) for n, g in grads.items()},
                   adjoint={n: {k: v for k, v in r.items() if k != "history"} for n, r in recs.items()},
                   adjoint_wall_time_s=t_adj,
                   adjoint_to_primal={k: t_adj / primal_rec[t] for k, t in (("analysis", "wall_time_s"),
                                                                               ("coupled_newton", "newton_time_s"))
                                      if primal_rec.get(t)},
                   converged=True, message="adjoint converged")
    for n in names:
        r = recs[n]
        ref_it = ADJOINT_REFERENCE["adjoint_iterations"].get(n)
        summary["comparison"].append(dict(quantity=f"adjoint GMRES iterations ({n})", ours=float(r["iterations"]),
                                          thesis=None if ref_it is None else float(ref_it), source="Table 7.1"))
    if progress:
        done = ", ".join(f"{n} {recs[n]['iterations']} GMRES, {recs[n]['wall_time_s']:.1f} s" for n in names)
        progress(f"adjoint: {done} (primal {primal_rec.get('wall_time_s')} s, its coupled Newton solve "
                 f"{primal_rec.get('newton_time_s')} s)")
    if steps is not None:
        fd = finite_difference_check(design, x, q, names, steps, progress)
        rows = _fd_rows(design, grads, fd["values"], steps)
        errs = [r["relative_error"] for rs in rows.values() for r in rs]
        summary["fd_check"] = dict(steps=steps, rows=rows, wall_time_s=fd["wall_time_s"], solves=fd["solves"],
                                   max_relative_error=None if None in errs else max(errs))
        summary["converged"] = None not in errs
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            fd_rows = summary["fd_check"]["rows"] if steps is not None else {}
            rf.csv("gradients.csv", ["function", "variable", "adjoint", "fd", "relative_error", "best_step"],
                   [(n, var, g, *((r["fd"], r["relative_error"], r["best_step"]) if r else (None,) * 3))
                    for n in names for k, (var, g) in enumerate(summary["gradients"][n].items())
                    for r in [fd_rows[n][k] if n in fd_rows else None]])
            rf.csv("adjoint_history.csv", ["function", "iteration", "relative_residual"],
                   [(n, h["iteration"], h["residual"] / recs[n]["history"][0]["residual"]) for n in names
                    for h in recs[n]["history"]])
            plots.adjoint_convergence(rf.path("adjoint_convergence.png"), {n: recs[n]["history"] for n in names},
                                      f"{case.name}, M = {summary['mach']}, {mesh}, n = {instances}, "
                                      f"|α₁| = {amplitude_deg}°: coupled adjoint (Fig. 7.1)")
    return Result(summary, [dict(function=n, **h) for n in names for h in recs[n]["history"]], q)



def _saved_point(path):
    from ..aeroelastic.sweeps import read_start_state

    path = Path(path)
    state, _ = read_start_state(path)
    rec_path = path.with_suffix(".json")
    rec = json.loads(rec_path.read_text()) if rec_path.is_file() else {}
    keys = ("converged", "message", "vf", "wall_time_s", "newton_time_s", "newton_steps", "gmres_total")
    return state, dict({k: rec.get(k) for k in keys}, converged=rec.get("converged", True), source=str(path))


def load_design(design):
    """(ShapeDesign, mean angle of attack in deg or None) from a `ShapeDesign` or an optimize run's design.json."""
    from ..problem import ShapeDesign

    if isinstance(design, ShapeDesign):
        return design, None
    path, d = _read_design_file(design)
    try:
        shape = ShapeDesign(int(d["ffd_points"]), bool(d["tie_edges"]), tuple(float(v) for v in d["displacements"]),
                            float(d["dalpha_deg"]), d.get("ffd_lattice", "box"))
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"design: {str(path)!r} is not a design file written by optimize ({exc})") from None
    return shape, d.get("alpha_mean_deg")


def _read_design_file(design) -> tuple[Path, dict]:
    """(path, contents) of an optimize results folder's design.json, or of the design.json given."""
    path = Path(design)
    if path.is_dir():
        path = path / "design.json"
    try:
        return path, json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"design: {str(path)!r} is not a design file written by optimize ({exc})") from None


# a point of a design at the optimizer's own set-up is the optimizer's root where V_f agrees to this (its analyses
# converge to rtol 1e-10: `flutter --design` of the medium pass-4 design gave 1.2106469571064 against 1.2106469571075)
DESIGN_ROOT_RTOL = 1e-6


def design_reference(design) -> dict | None:
    """What an optimize run's design.json says of its own point — V_f at (mach, mesh, amplitude_deg, instances),
    and its case (None where the file does not name it) — or None: a `ShapeDesign`, or a file that does not say
    all of the first five (written before they were recorded)."""
    from ..problem import ShapeDesign

    if design is None or isinstance(design, ShapeDesign):
        return None
    _, d = _read_design_file(design)
    keys = ("vf", "mach", "mesh", "amplitude_deg", "instances")
    return {k: d[k] for k in keys} | {"case": d.get("case")} if all(d.get(k) is not None for k in keys) else None


def design_root_check(reference: dict | None, mach: float, mesh: str, amplitude_deg: float, instances: int,
                      vf: float) -> dict | None:
    """Whether a converged point of an optimized section is the optimizer's own root: at the optimizer's set-up
    (the same Mach number, grid, amplitude and instance count) its V_f within DESIGN_ROOT_RTOL of the recorded
    one. A cold start of an optimized shape can converge to another root of the same system (the medium pass-4
    design: V_f 0.56 against 1.21 on one VM, benchmarks/README.md "Session 44"). None where there is no reference
    or the set-up differs (another n or amplitude has its own V_f)."""
    if reference is None:
        return None
    same = (abs(float(reference["mach"]) - float(mach)) < 1e-12 and reference["mesh"] == mesh
            and abs(float(reference["amplitude_deg"]) - float(amplitude_deg)) < 1e-12
            and int(reference["instances"]) == int(instances))
    if not same:
        return None
    rel = abs(float(vf) - float(reference["vf"])) / abs(float(reference["vf"]))
    return dict(optimizer_vf=float(reference["vf"]), relative_difference=rel, same_root=bool(rel <= DESIGN_ROOT_RTOL))


def design_case(case, design):
    """(case, ShapeDesign or None, the summary's design record or None) for an analysis of an optimized section:
    the case with the design's mean angle of attack (design.json's) in place of its own."""
    if design is None:
        return case, None, None
    shape, alpha_mean = load_design(design)
    if alpha_mean is not None:
        case = dataclasses.replace(case, alpha_mean_deg=float(alpha_mean))
    record = dict(ffd_points=shape.ffd_points, tie_edges=shape.tie_edges, ffd_lattice=shape.ffd_lattice,
                  displacements=list(shape.displacements), dalpha_deg=shape.dalpha_deg,
                  source=None if not isinstance(design, (str, Path)) else str(design))
    return case, shape, record


def gradient_table(summary: dict) -> str:
    """The Table 7.2 layout: variable, adjoint, FD, relative error, best step (per functional)."""
    out = []
    rows = summary.get("fd_check", {}).get("rows")
    for name in summary.get("functions", []):
        if name not in summary.get("gradients", {}):
            continue
        out.append(f"d{name}/dx" + ("" if rows else " (no FD check: --verify-fd)"))
        out.append(f"  {'variable':<10} {'adjoint':>16} {'FD':>16} {'rel. error':>11} {'h_opt':>7}")
        for var, g in summary["gradients"][name].items():
            r = next((r for r in rows[name] if r["variable"] == var), None) if rows else None
            if r is None or r["fd"] is None:
                out.append(f"  {var:<10} {g:>16.9g} {'—':>16} {'—':>11} {'—':>7}")
            else:
                out.append(f"  {var:<10} {g:>16.9g} {r['fd']:>16.9g} {r['relative_error']:>11.2e} {r['best_step']:>7.0e}")
    return "\n".join(out)


OPTIMIZATION_PROBLEMS = ("max-vf", "min-cd")
OPTIMIZE_REFERENCE = dict(source="thesis §7.1.3, Tables 7.3–7.4 (Isogai section, M = 0.85, AOA 3.77°, 1°, n = 3, "
                                 "medium Euler mesh, 16 FFD points, SNOPT with a 1e-5 step cap, > 500 iterations)",
                          vf_baseline=0.61702, vf_optimized=0.85823, cl_mean=0.30003, area_ratio=1.00657)
FFD_BOUND = 0.01  # |Δy| ≤ 0.01 c (Table 7.3)
ALPHA_RANGE_DEG = (0.0, 10.0)
# Newton steps a design analysis may take inside the optimizer: the line search, the pseudo-transient solve and
# the 2-substep design continuation fit (the longest converged analysis of the coarse n = 3 and n = 5 max-vf
# runs took 72 steps but one, 207 through the 4-substep continuation); the whole chain took up to ≈ 470
ANALYSIS_STEPS = 160


# Optionally, before the first pass the angle alone moves the mean lift onto its target (`_trim_lift`): the move
# limits start at 0.1° in α and double per pass, so a baseline 0.2 off in C̄_l spent three of the coarse min-cd
# run's twelve passes on trimming. But the trimmed angle can be a worse start: on the coarse max-vf set-up it took
# V_f from 0.651 to 0.569 (α 1.99°), and the optimizer, which without it keeps α near 3.5° and sheds the lift by
# the shape, needed more passes from there (benchmarks/README.md).
TRIM_CL_TOL = 2e-3
TRIM_MAX_STEP_DEG = 1.0
TRIM_MAX_STEPS = 6


def _start_design(source, box: FFDBox, ffd: int, alpha_mean_deg: float) -> np.ndarray:
    """The design x (FFD y in chords, Δα in deg about `alpha_mean_deg`) of an optimize run's design.json, checked
    against this run's lattice."""
    shape, alpha_file = load_design(source)
    if (shape.ffd_points, shape.tie_edges, shape.ffd_lattice) != (ffd, box.tie_edges, box.lattice):
        raise ValueError(f"start_design: {str(source)!r} is a design of {shape.ffd_points} FFD points "
                         f"({shape.ffd_lattice}{', edges tied' if shape.tie_edges else ''}); this run has {ffd} "
                         f"({box.lattice}, edges tied)")
    x = np.r_[shape.displacements, shape.dalpha_deg + (alpha_mean_deg if alpha_file is None else alpha_file)
              - alpha_mean_deg]
    if np.any(np.abs(x[:-1]) > FFD_BOUND * (1 + 1e-9)) or not ALPHA_RANGE_DEG[0] <= alpha_mean_deg + x[-1] <= ALPHA_RANGE_DEG[1]:
        raise ValueError(f"start_design: {str(source)!r} lies outside the design box (|Δy| ≤ {FFD_BOUND} c, "
                         f"{ALPHA_RANGE_DEG[0]}° ≤ α ≤ {ALPHA_RANGE_DEG[1]}°)")
    return x


def _start_design_states(source, system, branch_system=None):
    """The converged states an optimize results folder saved for its optimum (optimized_state.npz, and with a
    supercritical constraint its checkpoint's accepted_branch_state.npz), each prolonged to the grid of `system`
    (the nested grids: a coarser run's optimum starts a finer one, grid sequencing of the design); (None, None)
    where there is none, or it is of another instance count or of a finer grid."""
    from ..aeroelastic.sweeps import load_state, prolong_state, resampled_start

    folder = Path(source)
    folder = folder if folder.is_dir() else folder.parent
    path = folder / "optimized_state.npz"
    if not path.is_file():
        return None, None
    shape = system.flow.shape  # (n, nvar, ni, nj)

    def on_this_grid(q):
        if q.flow.shape[:2] != shape[:2]:
            return None
        while q.flow.shape[2] < shape[2]:
            q = prolong_state(q)
        return q if q.flow.shape == shape else None

    q = on_this_grid(load_state(path, field="start_design"))
    if q is None or branch_system is None:
        return q, None
    b = Path(str(folder).rstrip("/") + ".checkpoint") / "accepted_branch_state.npz"
    qb = on_this_grid(load_state(b, field="start_design")) if b.is_file() else None
    if qb is None:
        qb = resampled_start(q, shape[0], float(branch_system.amplitude))
    return q, qb


def _check_checkpoint_settings(ck: Path, settings: dict):
    """Refuse to resume another optimization's checkpoint (its settings.json, written by the fresh run)."""
    path = ck / "settings.json"
    if not path.exists():
        return
    old = json.loads(path.read_text())
    old.setdefault("ffd_lattice", "box")  # written before the body-fitted lattice existed
    for k, v in jsonable(settings).items():
        if k in old and old[k] != v:
            raise ValueError(f"resume: the checkpoint {ck} is of another optimization ({k} = {old[k]!r} there, "
                             f"{v!r} asked); run without --resume to start afresh, or give another --out")


def _all_runs(prior: dict, analyses: int, wall_time_s: float, records=None) -> dict:
    """The totals of a resumed optimization: this run's analyses and wall time added to the earlier runs' (each
    counted to its last accepted design); with ``records``, the evaluation records of all of them."""
    out = dict(runs=prior["runs"] + 1, analyses=prior["analyses"] + analyses, wall_time_s=prior["wall_time_s"] + wall_time_s)
    return out if records is None else dict(out, records=list(records))


def _trim_lift(study, z, lower, upper, progress=None):
    """Secant steps in the angle of attack alone, the first from dC̄_l/dα of one adjoint solve, until
    |C̄_l − target| ≤ TRIM_CL_TOL: the optimizer's start. A failed analysis ends the trim at the last design
    that converged. Returns the scaled design the optimizer starts from."""
    from ..solvers.optimize import EvaluationFailed

    z = np.round(np.asarray(z, float), 11)
    c = float(study(z, False)["c_eq"][0])
    if abs(c) <= TRIM_CL_TOL:
        return z
    try:
        slope = float(study(z, True)["dc_eq"][0][-1])  # dC̄_l/dα per degree
        for _ in range(TRIM_MAX_STEPS):
            z_new = z.copy()
            z_new[-1] = np.clip(z[-1] - np.clip(c / slope, -TRIM_MAX_STEP_DEG, TRIM_MAX_STEP_DEG), lower[-1], upper[-1])
            z_new = np.round(z_new, 11)
            if z_new[-1] == z[-1]:
                break
            c_new = float(study(z_new, False)["c_eq"][0])
            slope = (c_new - c) / (z_new[-1] - z[-1])
            z, c = z_new, c_new
            if abs(c) <= TRIM_CL_TOL:
                break
    except EvaluationFailed as exc:
        if progress:
            progress(f"  lift trim stopped: {exc}")
    if progress:
        progress(f"  lift trim: α {study.design.alpha_mean_deg + z[-1]:.4f}°, C̄_l − target {c:+.2e}")
    return z


HARMONIC_CHECK_TOL = 0.01  # |V_f(n + 2) / V_f(n) − 1| above which the optimum's V_f is called truncated


def harmonic_check(case, mach, mesh, instances: int, amplitude_deg: float, box: FFDBox, x, q, solver,
                   progress=None, baseline_state=None) -> dict:
    """V_f of the optimized design x with two more time instances (n + 2, one more harmonic) at the same
    amplitude, from its converged state q trigonometrically resampled: the optimizer maximizes the n-instance
    V_f, and a section it has made strongly nonlinear can have its V_f inflated by the truncation — the coarse
    body-fitted max-vf optimum's 1° V_f is 1.0515 with n = 3, 0.9911 with 5 and 0.9667 with 7, while the
    baseline's moves by 0.1 % (benchmarks/README.md). Returns {instances, vf, relative_difference, truncated,
    converged, message, wall_time_s}; a failed solve is reported, not raised. With ``baseline_state`` (the
    baseline's converged n-instance state) the baseline is solved with n + 2 as well: ``vf_baseline`` and
    ``vf_ratio``, the ratio the optimizer's own would be with one more harmonic (on the coarse constrained optimum
    the one its time-accurate bracket confirms)."""
    from ..aeroelastic.sweeps import resampled_start

    t0 = time.perf_counter()
    n = instances + 2
    system = _system(case, mach, mesh, n, amplitude_deg)
    design = LCODesign(system, box, solver)
    start = resampled_start(q, n, np.radians(amplitude_deg))
    rec = dict(instances=n, vf_n=float(q.vf), vf=None, relative_difference=None, truncated=None, converged=False,
               message="", tolerance=HARMONIC_CHECK_TOL, vf_baseline=None, vf_ratio=None)
    try:
        q2, info = design.solve(np.asarray(x, float), start)
    except DesignFailure as exc:
        rec.update(message=f"not converged: {exc}", wall_time_s=time.perf_counter() - t0)
        if progress:
            progress(f"harmonic check (n = {n}): {rec['message']}")
        return rec
    rel = float(q2.vf) / float(q.vf) - 1.0
    # ω̄ beside V_f: from one start n + 2 instances can have more than one LCO at this amplitude (the coarse
    # supercritical optimum's n = 5: 1.0678 here, 1.0943 at ω/ω_α 1.0949 through `lco`'s start), told apart by it
    rec.update(omega_ratio_n=float(q.omega_ratio), omega_ratio=float(q2.omega_ratio))
    if baseline_state is not None:  # after the optimum's solve, which it must not steer (n + 2 may have two LCOs)
        try:
            qb, _ = design.solve(np.zeros(design.n_vars), resampled_start(baseline_state, n, np.radians(amplitude_deg)))
            rec.update(vf_baseline=float(qb.vf), vf_ratio=float(q2.vf) / float(qb.vf))
        except DesignFailure as exc:
            rec["baseline_message"] = f"not converged: {exc}"
    rec.update(vf=float(q2.vf), relative_difference=rel, truncated=bool(abs(rel) > HARMONIC_CHECK_TOL),
               converged=True, message=info["message"], newton_steps=info["newton_steps"],
               wall_time_s=time.perf_counter() - t0)
    if progress:
        progress(f"harmonic check: V_f {float(q.vf):.6f} with n = {instances}, {float(q2.vf):.6f} with n = {n} "
                 f"({rel:+.2%})" + ("" if rec["vf_ratio"] is None else
                                    f", × {rec['vf_ratio']:.4f} the baseline's {rec['vf_baseline']:.6f}")
                 + (f" — more than {HARMONIC_CHECK_TOL:.0%}: the optimum's V_f is not converged in "
                    f"the harmonics; optimize with --instances {n}" if rec["truncated"] else ""))
    return rec


def _harmonic_warning(check: dict | None, instances: int) -> str:
    """The clause the optimize message gets when the optimum's V_f moved with one more harmonic."""
    if not check or not check["truncated"]:
        return ""
    return (f"; but V_f is {check['vf']:.6f} with n = {check['instances']} ({check['relative_difference']:+.1%} "
            f"against n = {instances}): not converged in the harmonics, optimize with --instances {check['instances']}")


class _Study:
    """The evaluator the move-limit SLSQP calls: scaled variables z → the design x, one warm-started coupled solve
    per new design, adjoint gradients on request, constraints of the chosen problem."""

    def __init__(self, design: LCODesign, problem: str, cl_target: float, start, vf_floor=None, progress=None,
                 start_x=None, analysis_steps: int | None = None, branch: LCODesign | None = None,
                 branch_start=None, branch_deg: float | None = None):
        self.design, self.problem, self.cl_target, self.progress = design, problem, cl_target, progress
        self.analysis_steps = analysis_steps
        # the same section at a larger amplitude (`supercritical_deg`): V_f there ≥ V_f at the design amplitude
        self.branch, self.branch_state, self.branch_deg, self.branch_states = branch, branch_start, branch_deg, {}
        self.scale = np.r_[np.full(design.ffd.n_design, FFD_BOUND), 1.0]  # z = x / scale: FFD in 0.01 c, α in deg
        # the latest converged state and its design: the warm start (and the line of the design continuation)
        self.state, self.states = start, {}
        self.state_x = np.zeros(design.n_vars) if start_x is None else np.asarray(start_x, dtype=float)
        g0 = design.geometry(np.zeros(design.n_vars))
        self.area0, self.thick0 = g0["area"], g0["thickness"]
        self.vf_floor = vf_floor
        self.records = []
        self.inject_failure_at = None  # tests: the evaluation number whose analysis is made to fail

    def x(self, z):
        return np.asarray(z) * self.scale

    def __call__(self, z, gradients):
        from ..solvers.optimize import EvaluationFailed

        x, key = self.x(z), np.asarray(z).tobytes()
        try:
            if key not in self.states:
                if self.inject_failure_at is not None and len(self.records) + 1 == self.inject_failure_at:
                    self.inject_failure_at = None
                    raise DesignFailure("injected failure (test)")
                q, info = self.design.solve(x, self.state, start_x=self.state_x,
                                            max_newton_steps=self.analysis_steps)
                f = self.design.functions(x, q)
                q_branch = None
                if self.branch is not None:
                    q_branch, info_b = self.branch.solve(x, self.branch_state, start_x=self.state_x,
                                                         max_newton_steps=self.analysis_steps)
                    f["vf_branch"] = float(q_branch.vf)
                    info = dict(info, newton_steps=info["newton_steps"] + info_b["newton_steps"],
                                wall_time_s=info["wall_time_s"] + info_b["wall_time_s"])
                    self.branch_states[key] = q_branch
                    self.branch_state = q_branch
                self.states[key] = (q, f, len(self.records))
                self.state, self.state_x = q, x
                self.records.append(dict(evaluation=len(self.records) + 1, **{k: f[k] for k in ("vf", "cl_mean",
                                    "cd_mean", "area")}, area_ratio=f["area"] / self.area0, alpha_deg=
                                    self.design.alpha_mean_deg + x[-1], newton_steps=info["newton_steps"],
                                    solve_time_s=info["wall_time_s"], method=info["method"], x=x.tolist(),
                                    **({} if q_branch is None else dict(vf_branch=f["vf_branch"]))))
                if self.progress:
                    branch = "" if q_branch is None else f" (V_f {f['vf_branch']:.6f} at {self.branch_deg}°)"
                    self.progress(f"  analysis {len(self.records)}: V_f {f['vf']:.6f}{branch}, C̄_l {f['cl_mean']:.5f}, "
                                  f"C̄_d {f['cd_mean']:.6f}, S/S₀ {f['area'] / self.area0:.5f}, "
                                  f"{info['newton_steps']} Newton steps ({info['method']}), {info['wall_time_s']:.1f} s")
            q, f, _ = self.states[key]
            out = self._values(f)
            if gradients:
                names = ("vf", "cl_mean") + (("cd_mean",) if self.problem == "min-cd" else ())
                grads, recs = self.design.gradients(x, q, names)
                if self.branch is not None:
                    g_b, rec_b = self.branch.gradients(x, self.branch_states[key], ("vf",))
                    grads["vf_branch"], recs["vf_branch"] = g_b["vf"], rec_b["vf"]
                    names = names + ("vf_branch",)
                gj = self.design.geometry_jacobian(x)
                self.records[self.states[key][2]]["adjoint_iterations"] = {n: recs[n]["iterations"] for n in names}
                if self.progress:
                    self.progress("  adjoint: " + ", ".join(f"{n} {recs[n]['iterations']} GMRES {recs[n]['wall_time_s']:.1f} s"
                                                           for n in names))
                out.update(self._gradients(grads, gj))
            return out
        except DesignFailure as exc:
            raise EvaluationFailed(str(exc)) from None

    def _values(self, f):
        area = f["area"] / self.area0
        # a rising branch: V_f at the larger amplitude at least the design amplitude's (a supercritical LCO)
        rising = [] if self.branch is None else [f["vf_branch"] - f["vf"]]
        if self.problem == "max-vf":
            return dict(f=-f["vf"], c_eq=[f["cl_mean"] - self.cl_target], c_ineq=[area - 1.0, 10.0 - area, *rising])
        thick = f["thickness"] / self.thick0 - 0.75
        return dict(f=f["cd_mean"] * 100.0, c_eq=[f["cl_mean"] - self.cl_target],
                    c_ineq=np.r_[f["vf"] - self.vf_floor, area - 1.0, thick, rising])

    def _gradients(self, g, gj):
        s = self.scale  # d/dz = d/dx · scale
        darea = gj["area"] * s / self.area0
        rising = [] if self.branch is None else [(g["vf_branch"] - g["vf"]) * s]
        if self.problem == "max-vf":
            return dict(df=-g["vf"] * s, dc_eq=[g["cl_mean"] * s], dc_ineq=[darea, -darea, *rising])
        dthick = gj["thickness"] * s[None] / self.thick0[:, None]
        return dict(df=g["cd_mean"] * s * 100.0, dc_eq=[g["cl_mean"] * s],
                    dc_ineq=np.vstack([g["vf"] * s, darea, dthick, *rising]))


def optimize(problem: str = "max-vf", case="isogai", mach: float = 0.85, alpha_deg: float | None = 3.77,
             amplitude_deg: float = 1.0, instances: int = 3, mesh: str = "medium", ffd: int = 16,
             cl_target: float = 0.3, max_passes: int = 30, pass_iterations: int = 5, move: float = 0.1,
             warm_start_from: float | None = None, resume: bool = False, out=None, progress=None,
             inject_failure_at: int | None = None, trim: bool = False, ffd_lattice: str = "body-fitted",
             start_design=None, check_harmonics: bool = True, analysis_steps: int | None = ANALYSIS_STEPS,
             supercritical_deg: float | None = None, flow_block: str = "spectral") -> Result:
    """LCO-speed shape optimization of a typical section (§7.1.3): "max-vf" maximizes V_f (Table 7.3), "min-cd"
    minimizes the mean C_d with V_f ≥ the baseline's, both s.t. mean C_l = `cl_target`, S ≥ S₀ (max-vf also
    S ≤ 10 S₀; min-cd thickness ≥ 0.75 of the baseline's at 10 stations), |Δy| ≤ 0.01 c at 2·(ffd/2) FFD points
    with the leading- and trailing-edge pairs tied, 0° ≤ α ≤ 10°; ``ffd_lattice`` "body-fitted" (the thesis's
    Fig. 7.3: on the coarse max-vf × 1.615 where the Bernstein "box" reached × 1.155, benchmarks/README.md) or
    "box". SLSQP with move limits
    (`tsaero.solvers.optimize`); the accepted designs are checkpointed in ``<out>.checkpoint/`` and ``resume``
    continues from the last one. With ``trim`` a fresh run first moves α alone onto the lift target
    (`_trim_lift`; off by default: it helped on the tiny grid and cost passes on the coarse max-vf, see
    benchmarks/README.md); its trimmed airfoil is also the lift-matched baseline that the thesis's Table 7.4 starts
    from (C̄_l 0.30003 at 3.77°), so max-vf then reports ``vf_ratio_lift_matched`` beside ``vf_ratio``.
    ``start_design`` (an optimize results folder or its design.json, e.g. the same problem's optimum on a coarser
    grid): a fresh run's optimizer starts there instead of at the baseline, whose analysis still gives the
    baseline values; the first design is reached from the baseline state by the design continuation. With
    ``check_harmonics`` the optimum is solved again with n + 2 instances (`harmonic_check`), and the summary's
    ``harmonic_check`` says whether its V_f holds with one more harmonic. ``analysis_steps`` caps the Newton
    steps of each design analysis inside the optimizer (`LCODesign.solve`; None: the whole fallback chain): a
    design that needs more fails, and the optimizer backs its step off (the baseline and the optimum are solved
    without the cap). ``supercritical_deg`` (> ``amplitude_deg``): each design is also solved at that larger
    amplitude, and V_f there ≥ V_f at the design amplitude is one more constraint — the LCO branch rising through
    the design amplitude, a stable (supercritical) LCO. Without it the coarse max-vf optima lie on falling
    branches (n = 5 optimum: V_f 1.0273 at 1°, 0.9804 at 1.25°) and march to a larger LCO below their V_f; with
    1.25° the coarse n = 3 optimum's n = 5 V_f (`harmonic_check`) passes the time-accurate bracket
    (benchmarks/README.md). ``flow_block`` of the design analyses' coupled solver: "spectral" (the instances' mean
    first-order Jacobian) or "full" (each instance's own, one LU, with `LCO_FULL_BLOCK`'s settings, as `lco`
    uses for n ≤ 3: the coarse supercritical optimum's medium analysis in 12 line-search steps, 30 s, against 60
    steps with the spectral block; the same V_f)."""
    import dataclasses

    from ..aeroelastic.sweeps import load_state, save_state
    from ..io.results import write_vts
    from ..solvers.optimize import move_limit_slsqp
    from .flow import wall_x

    ck = None if out is None else Path(str(out).rstrip("/") + ".checkpoint")
    # the folder's progress.log gets every message as it comes, and each design analysis's Newton steps as well
    # (those only there: a medium analysis takes minutes, and the console keeps one line per analysis)
    progress = progress_printer(progress, None if ck is None else ck / "progress.log")
    newton_log = None if ck is None else log_appender(ck / "progress.log")
    checks.one_of(problem, OPTIMIZATION_PROBLEMS, "problem")
    checks.one_of(flow_block, LCO_FLOW_BLOCKS, "flow_block")
    checks.number(cl_target, "cl_target", -2.0, 2.0)
    if analysis_steps is not None:
        checks.integer(analysis_steps, "analysis_steps", 1)
    if supercritical_deg is not None:
        checks.number(supercritical_deg, "supercritical_deg", amplitude_deg, 10.0)
    case = resolve_case(case, "section")
    if alpha_deg is not None:
        checks.number(alpha_deg, "alpha", *ALPHA_RANGE_DEG, open_low=False)
        case = dataclasses.replace(case, alpha_mean_deg=float(alpha_deg))
    box = ffd_box(ffd, tie_edges=True, lattice=ffd_lattice)
    x_start = None if start_design is None else _start_design(start_design, box, ffd, case.alpha_mean_deg)
    if x_start is not None and trim:
        raise ValueError("start_design: a run from a given design does not trim the baseline's lift first (trim)")
    t0 = time.perf_counter()
    settings = dict(problem=problem, case=case.name, mach=mach, mesh=mesh, alpha_mean_deg=case.alpha_mean_deg,
                    amplitude_deg=amplitude_deg, instances=instances, ffd=ffd, ffd_lattice=ffd_lattice,
                    cl_target=cl_target, **({} if supercritical_deg is None else dict(supercritical_deg=supercritical_deg)))
    if resume and ck is not None:
        _check_checkpoint_settings(ck, settings)
    saved, baseline_on_disk = None, False
    if resume and ck is not None and (ck / "accepted.json").exists():
        saved = json.loads((ck / "accepted.json").read_text())
        start_state = load_state(ck / "accepted_state.npz")
        baseline = saved["baseline"]
        if progress:
            progress(f"resuming from pass {saved['pass']} ({ck})")
    elif resume and ck is not None and (ck / "baseline_state.npz").exists():
        start_state = load_state(ck / "baseline_state.npz")  # stopped before a design was accepted
        baseline, baseline_on_disk = None, True
        if progress:
            progress(f"resuming from the baseline state ({ck})")
    else:
        primal = flutter(case, mach=mach, mesh=mesh, amplitude_deg=amplitude_deg, instances=instances,
                         warm_start_from=warm_start_from, progress=progress)
        if not primal.converged:
            return Result(dict(analysis="optimize", problem=problem, case=case.name, converged=False,
                               message=f"baseline analysis not converged: {primal.message}"), primal.history)
        start_state = primal.solution
        baseline = None
    system = _system(case, mach, mesh, instances, amplitude_deg)

    def design_solver(**extra):
        settings = dict(LCO_FULL_BLOCK) if flow_block == "full" else {}
        # Double-precision flow blocks (either block), not the single of the PARDISO default and of the LCO
        # curves' full block: the coarse supercritical max-vf run with single factors failed the first analysis
        # of passes 4, 5 and 6 (the move limit cut to 7.8e-3; V_f 0.895 after 44 analyses) where the same run
        # with double factors, identical up to pass 4, converged it and went on at the full move limit (V_f
        # 1.157 after 44; benchmarks/README.md, session 41)
        settings["flow_precision"] = "double"
        return coupled_solver(progress=newton_log, flow_block=flow_block, **settings, **extra)

    design = LCODesign(system, box, design_solver())
    x0 = np.zeros(design.n_vars)
    q0, _ = design.solve(x0, start_state if saved is None else load_state(ck / "baseline_state.npz"))
    f0 = design.functions(x0, q0)
    baseline = baseline or dict(vf=f0["vf"], cl_mean=f0["cl_mean"], cd_mean=f0["cd_mean"], area=f0["area"])
    branch, qb0, branch_start = None, None, None
    if supercritical_deg is not None:
        from ..aeroelastic.sweeps import resampled_start

        branch = LCODesign(_system(case, mach, mesh, instances, supercritical_deg), box, design_solver())
        qb0, _ = branch.solve(x0, resampled_start(q0, instances, np.radians(supercritical_deg)))
        baseline.setdefault("vf_branch", float(qb0.vf))
        branch_start = qb0
        if saved is not None:  # the accepted design's branch state, saved with it (else from the accepted state)
            b = ck / "accepted_branch_state.npz"
            branch_start = load_state(b) if b.exists() else resampled_start(start_state, instances,
                                                                             np.radians(supercritical_deg))
        if progress:
            progress(f"baseline at {supercritical_deg}°: V_f {float(qb0.vf):.6f} (at {amplitude_deg}°: "
                     f"{baseline['vf']:.6f}; the branch {'rises' if qb0.vf >= baseline['vf'] else 'falls'})")
    study = _Study(design, problem, cl_target, q0 if saved is None else start_state, vf_floor=baseline["vf"],
                   progress=progress, start_x=None if saved is None else np.asarray(saved["x"]) * np.r_[
                       np.full(box.n_design, FFD_BOUND), 1.0], analysis_steps=analysis_steps, branch=branch,
                   branch_start=branch_start, branch_deg=supercritical_deg)
    study.inject_failure_at = inject_failure_at
    if saved is None and x_start is not None:
        # the start design's own states where its run saved them (a coarser grid's optimum, prolonged): its
        # analysis then starts next to its solution, not at the baseline's V_f (× 2 away on the coarse optimum)
        q_start, qb_start = _start_design_states(start_design, system, None if branch is None else branch.system)
        if q_start is not None:
            # their flow solved on this grid first (a prolonged flow and the coupled solve straight away stalled)
            study.state, study.state_x = design.flow_start(x_start, q_start), x_start.copy()
            if qb_start is not None:
                study.branch_state = branch.flow_start(x_start, qb_start)
            if progress:
                progress(f"the start design's saved states, prolonged to {mesh} and their flow solved there: the "
                         "first analysis starts from them")
    # earlier runs of a resumed optimization, counted to their last accepted design: their analyses and wall
    # time, and their records (evaluation numbers then continue, history.csv lists every run's)
    prior = dict(runs=0, analyses=0, wall_time_s=0.0, records=[])
    prior.update((saved or {}).get("totals", {}))
    study.records = list(prior["records"])
    lower = np.r_[np.full(box.n_design, -1.0), ALPHA_RANGE_DEG[0] - case.alpha_mean_deg]
    upper = np.r_[np.full(box.n_design, 1.0), ALPHA_RANGE_DEG[1] - case.alpha_mean_deg]
    if ck is not None:
        ck.mkdir(parents=True, exist_ok=True)
        if saved is None and not baseline_on_disk:
            # a fresh run: an older optimization's accepted design in this folder must not be resumed with it
            for stale in ("accepted.json", "accepted_state.npz"):
                (ck / stale).unlink(missing_ok=True)
            save_state(ck / "baseline_state.npz", q0)
            with atomic_file(ck / "settings.json") as f:
                f.write(json.dumps(jsonable(settings), indent=1))

    def on_accept(a):
        if ck is None:
            return
        q = study.states[np.asarray(a["x"]).tobytes()][0]
        save_state(ck / "accepted_state.npz", q)
        if branch is not None:
            save_state(ck / "accepted_branch_state.npz", study.branch_states[np.asarray(a["x"]).tobytes()])
        totals = _all_runs(prior, design.analyses, time.perf_counter() - t0, study.records)
        with atomic_file(ck / "accepted.json") as f:  # written last: a resume reads either this pass or the one before
            f.write(json.dumps(jsonable(dict(x=np.asarray(a["x"]).tolist(), move=a["move"], pass_=a["pass_"],
                                             baseline=baseline, totals=totals, **{"pass": a["pass_"]}))))

    start = None if saved is None else dict(x=saved["x"], move=saved["move"], **{"pass": saved["pass"]})
    z0, trimmed = x0 if x_start is None else x_start / study.scale, None
    if saved is None and trim:  # the last record is the trimmed design's (the baseline's if no move was needed)
        z0 = _trim_lift(study, x0, lower, upper, progress)
        trimmed = dict(analyses=len(study.records) - 1, alpha_deg=case.alpha_mean_deg + float(z0[-1]),
                       cl_mean=study.records[-1]["cl_mean"], vf=study.records[-1]["vf"])
    res = move_limit_slsqp(study, z0, lower, upper, move=move, max_move=0.5, max_passes=max_passes,
                           pass_iterations=pass_iterations, start=start, on_accept=on_accept, progress=progress)
    x_opt = study.x(res.x)
    q_opt = study.states[np.asarray(res.x).tobytes()][0] if np.asarray(res.x).tobytes() in study.states else None
    if q_opt is None:  # resumed with no new accepted design: re-solve the saved one
        q_opt, _ = design.solve(x_opt, start_state, start_x=study.x(saved["x"]) if saved else None)
    f_opt = design.functions(x_opt, q_opt)
    supercritical = None
    if branch is not None:
        key = np.asarray(res.x).tobytes()
        qb_opt = study.branch_states.get(key)
        if qb_opt is None:  # resumed with no new accepted design
            qb_opt, _ = branch.solve(x_opt, study.branch_state)
        f_opt["vf_branch"] = float(qb_opt.vf)
        supercritical = dict(amplitude_deg=supercritical_deg, vf_baseline=baseline["vf_branch"],
                             vf_optimized=f_opt["vf_branch"], margin=f_opt["vf_branch"] - f_opt["vf"],
                             rising=bool(f_opt["vf_branch"] >= f_opt["vf"] - 1e-4))
    final = study._values(f_opt)
    harmonics = None
    if check_harmonics:
        harmonics = harmonic_check(case, mach, mesh, instances, amplitude_deg, box, x_opt, q_opt,
                                   design_solver(forcing_max=DESIGN_HARMONIC_FORCING_MAX),
                                   progress, baseline_state=q0)
    wall = time.perf_counter() - t0
    summary = dict(analysis="optimize", problem=problem, case=case.name, mach=mach, mesh=mesh,
                   grid=[system.flow.grid.ni, system.flow.grid.nj], alpha_mean_deg=case.alpha_mean_deg,
                   amplitude_deg=amplitude_deg, instances=instances,
                   ffd_points=ffd, variables=design.names, analysis_steps=analysis_steps, flow_block=flow_block,
                   converged=res.converged,
                   message=(res.message if res.converged else f"{res.message}; the optimized values are the last "
                            "accepted design's (written with its plots); --resume continues from it")
                   + _harmonic_warning(harmonics, instances),
                   baseline=dict(baseline, area_ratio=1.0, alpha_deg=case.alpha_mean_deg),
                   optimized=dict(vf=f_opt["vf"], cl_mean=f_opt["cl_mean"], cd_mean=f_opt["cd_mean"],
                                  area_ratio=f_opt["area"] / baseline["area"], alpha_deg=case.alpha_mean_deg + x_opt[-1],
                                  x=x_opt.tolist()),
                   harmonic_check=harmonics, supercritical=supercritical,
                   lift_trim=trimmed, start_design=None if x_start is None else dict(source=str(start_design),
                                                                                    x=x_start.tolist()),
                   vf_ratio=f_opt["vf"] / baseline["vf"], cd_ratio=f_opt["cd_mean"] / baseline["cd_mean"],
                   max_eq_violation=float(np.max(np.abs(final["c_eq"]))),
                   max_ineq_violation=float(np.max(-np.asarray(final["c_ineq"]), initial=0.0)),
                   analyses=design.analyses, evaluations=res.evaluations, passes=res.passes,
                   failures=[dict(r, design_x=None if r.get("x") is None else (np.asarray(r["x"]) * study.scale).tolist())
                             for r in res.failures],
                   wall_time_s=wall, all_runs=_all_runs(prior, design.analyses, wall),
                   reference=OPTIMIZE_REFERENCE,
                   comparison=[dict(quantity="baseline V_f", ours=baseline["vf"], thesis=OPTIMIZE_REFERENCE["vf_baseline"],
                                    source="Table 7.4")] if problem == "max-vf" else [])
    if problem == "max-vf":
        thesis_ratio = OPTIMIZE_REFERENCE["vf_optimized"] / OPTIMIZE_REFERENCE["vf_baseline"]
        summary["comparison"] += [dict(quantity="V_f optimized / baseline", ours=summary["vf_ratio"], thesis=thesis_ratio,
                                       source="Table 7.4"),
                                  dict(quantity="baseline C̄_l", ours=baseline["cl_mean"],
                                       thesis=OPTIMIZE_REFERENCE["cl_mean"], source="Table 7.4")]
        if harmonics and harmonics["vf_ratio"] is not None:  # the same ratio with one more harmonic
            summary["comparison"].append(dict(quantity=f"V_f optimized / baseline, n = {harmonics['instances']}",
                                              ours=harmonics["vf_ratio"], thesis=thesis_ratio,
                                              source="Table 7.4 (n = 3)"))
        if trimmed is not None:
            # the thesis's baseline meets C̄_l = 0.3 at its angle; ours at that angle may not, so the ratio from
            # the trimmed (lift-matched) airfoil is the one that compares with Table 7.4's
            summary["vf_ratio_lift_matched"] = f_opt["vf"] / trimmed["vf"]
            summary["comparison"] += [
                dict(quantity="lift-matched baseline V_f", ours=trimmed["vf"], thesis=OPTIMIZE_REFERENCE["vf_baseline"],
                     source="Table 7.4"),
                dict(quantity="V_f optimized / lift-matched baseline", ours=summary["vf_ratio_lift_matched"],
                     thesis=thesis_ratio, source="Table 7.4")]
    if out is not None:
        title = f"{case.name} {problem}, M = {mach}, {mesh}, n = {instances}, |α₁| = {amplitude_deg}°"
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            keys = ["evaluation", "vf", "cl_mean", "cd_mean", "area", "area_ratio", "alpha_deg", "newton_steps",
                    "solve_time_s"] + ([] if branch is None else ["vf_branch"])
            rf.csv("history.csv", keys, [[r.get(k) for k in keys] for r in study.records])
            plots.optimization_history(rf.path("history.png"), study.records, cl_target, title, supercritical_deg)
            xw = np.asarray(design.grid.surface(np.zeros(box.n_design)))
            xo = np.asarray(design.grid.surface(x_opt[:-1]))
            lattice = design.grid.ffd  # fitted to the wall where body-fitted
            plots.geometry_comparison(rf.path("geometry.png"), xw, xo, title,
                                      lattice=(lattice.control_points(), lattice.control_points(x_opt[:-1])))
            rf.csv("geometry.csv", ["x_baseline", "y_baseline", "x_optimized", "y_optimized"],
                   np.hstack([xw, xo]).tolist())
            xm, _ = wall_x(system.flow)
            nodes_opt = design.nodes0(x_opt)
            wall_cp = jax.jit(system.flow.wall_cp)
            cps = [np.asarray(wall_cp(jnp.asarray(q.flow), system.motion(q), nodes))
                   for q, nodes in ((q0, design.nodes0(x0)), (q_opt, nodes_opt))]
            plots.cp_comparison(rf.path("cp_instances.png"), xm, cps[0], cps[1], title)
            write_vts(rf.path("optimized_grid.vts"), np.asarray(nodes_opt), dict(area=np.asarray(cell_areas(nodes_opt))))
            save_state(rf.path("optimized_state.npz"), q_opt)
            rf.json("design.json", dict(case=case.name, mach=mach, mesh=mesh, alpha_mean_deg=case.alpha_mean_deg,
                                        ffd_points=ffd, tie_edges=True, ffd_lattice=ffd_lattice,
                                        displacements=x_opt[:-1].tolist(),
                                        dalpha_deg=float(x_opt[-1]), vf=f_opt["vf"], amplitude_deg=amplitude_deg,
                                        instances=instances))
    return Result(summary, study.records, q_opt)
