"""Single points, warm starts and sweeps of the coupled system (thesis §3.2, §6.1.2–6.1.3).

* `solve_point`: one flow-only solve with the starting motion (V_f, ω̄, uⁿ fixed) at the system's Mach number, then
  the coupled Newton–Krylov solve from (V_f, ω̄, uⁿ, ζⁿ_inter): the warm start of §3.2 when the starting state is a
  neighbour's solution, the cold start when it comes from `start.theodorsen_estimate` or the user's (V_f, ω̄).
* `flutter_boundary`: small amplitude, Mach rising, each point warm-started from the last converged one.
* `lco_curve`: continuation in the pitch amplitude |α₁| (not in V_f), so a subcritical response's unstable branch,
  where V_f turns back, is followed like any other part of the curve.

Sweeps write every point as it finishes into a checkpoint folder (`<out>.checkpoint/`: points.csv, one JSON and one
.npz state per point); a rerun skips the converged points found there and continues from the last converged state.
A non-converged point is recorded with converged = false and the sweep goes on from the last converged state.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import time
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import checks
from ..flow.solve import prolong_cells, restrict_cells, solve_flow
from ..io.results import atomic_file, jsonable
from ..mesh import MESH_LEVELS, coarser_level
from ..solvers.newton import NewtonKrylov
from ..solvers.solution import Solution, SolverError
from ..timespectral import instance_times, trigonometric_interpolation
from .motion import first_harmonic, magnitude_phase
from .newton import CoupledNewtonKrylov, CoupledProblem, admissible_state
from .start import theodorsen_estimate
from .system import AeroelasticState, AeroelasticSystem, initial_state, system_loads


def flow_only(system: AeroelasticSystem, q: AeroelasticState, rtol: float = 1e-6, progress=None):
    """Converge A_TS(ζ; V_f, ω̄, uⁿ) = 0 with the structure frozen (the flow-only step of the warm start)."""
    solver = NewtonKrylov(rtol=rtol)
    sol = solve_flow(system.flow, system.motion(q), q0=q.flow, solver=solver)
    if progress:
        progress(f"  flow-only solve at M = {system.mach:.3f}: {sol.message} ({sol.stats['wall_time']:.1f} s)")
    return sol


# A coupled solve whose line search fails is run again from the same start pseudo-transiently (a CFL-scaled
# diagonal on the flow rows, `CoupledProblem.time_scale`) from this CFL number, for at most PTC_STEPS steps: the
# fallback that converged a design move whose line search crept at θ = 0.1 (`aeroelastic.design.LCODesign.solve`,
# 17 steps). It is not a cure for every failure: Isogai RANS, coarse, M = 0.86 from the tiny point (line search
# at θ ≈ 0.01 for 40 steps, ‖R‖ 8.4e-3 → 8.0e-3) stayed unconverged pseudo-transiently too (‖R‖ 4.6e-2 after 60).
PTC_CFL, PTC_STEPS = 10.0, 60
# A coupled solve straight from the neighbour (`solve_point(flow_first=False)`) that needs more steps than this is
# abandoned for the flow-only solve first. 20 was too few: on the Thomas medium curve at 1.0° the line search
# crept (θ ≈ 0.2–0.4 for 12 steps) and stood at 4.7e-7 after 20, and the fallback took 135 s more.
DIRECT_MAX_STEPS = 30
# The LCO curve's direct attempt is pseudo-transient from this CFL number: past |α₁| ≈ 1° (Thomas, medium) the
# secant start's error sits at the shocks, which must move a cell or two, and a line search there crept at θ = 0.1
# for 8 steps. 1.15° → 1.30° from the secant start: line search 20 steps (493 GMRES), CFL 30 10 (245), CFL 100 11
# (250), CFL 300 14 (269), CFL 1000 15 (301), the same V_f to 10 digits; 0.40° → 0.55°: 10 steps line search, 9 at
# CFL 100 (benchmarks/README.md "The 21-point medium curve, second pass").
LCO_DIRECT_CFL = 100.0
# The two-level warm start's two solves — the point on the coarser grid from the restricted neighbour, then the
# point itself from the two-grid start — are coupled solves straight from their starts, pseudo-transient from this
# CFL number, with the flow-only-first sequence only if one fails (`solve_point(flow_first=False)`). Isogai M = 0.83
# from M = 0.70, medium, n = 3, 0.5° (one core each, another job on the other core): the whole point 56.7 s with
# the flow-only solve first on both grids (coarse 13.7 s; fine flow-only 21.8 s, 13 steps, + coupled 21.2 s),
# 32.6–34.6 s straight (coarse 9.9–10.4 s; fine 22.7–24.2 s, 11 steps, 159 GMRES, the same V_f to 6 digits); on the
# fine grid from CFL 30 / 300 27.7 / 26.5 s, with the line search (no CFL) 73.3 s and 510 GMRES.
WARM_START_DIRECT_CFL = 100.0
# A straight coupled solve that converges with ω/ω_α moved by more than this fraction of its start's is taken to
# have left the branch the continuation follows, and is discarded for the flow-only-first sequence. Measured: the
# Isogai coarse boundary at M = 0.88 → 0.90, from the tiny point's ω/ω_α = 0.962: flow-only first, then the line
# search, reach the dip's branch (V_f 0.511, ω/ω_α 0.791: −18 %); the straight pseudo-transient solve went to
# another (1.741, 1.535: +60 %). Legitimate moves: the medium flutter point's coarse stage, M = 0.70 → 0.83 from
# the restricted neighbour, −35 % (both ways reach the same point); its fine stage 1.5 %; an LCO amplitude step
# < 1 %. A heuristic, not a branch tracker (that is `--warm-start arclength`).
DIRECT_MAX_FREQUENCY_CHANGE = 0.5


def _failed_attempt(sol) -> dict:
    """What `solve_point` keeps of a solve it gave up on before trying another way."""
    return dict(message=sol.message, steps=sol.stats["steps"], residual=sol.history[-1]["residual"],
                wall_time_s=sol.stats["wall_time"])


def solve_point(system: AeroelasticSystem, q0: AeroelasticState, solver: CoupledNewtonKrylov | None = None,
                flow_rtol: float = 1e-6, problem: CoupledProblem | None = None, progress=None,
                ptc_cfl: float | None = PTC_CFL, flow_first: bool = True, direct_cfl: float | None = None):
    """Flow-only solve from q0's motion, then the coupled solve; if that fails with the line search, the coupled
    solve again from the same state pseudo-transient from CFL ``ptc_cfl`` (None: not). Returns (Solution, stats
    dict); the stats say which globalization gave the answer and keep the failed attempt's message.

    ``flow_first=False``: the coupled solve straight from q0, and only if it fails the sequence above — for a
    neighbour whose flow already fits the new motion (a small amplitude step: Thomas LCO, medium, 0.40° → 0.55°,
    11 coupled steps in 27 s against 17 flow-only + 4 coupled steps in 55 s, the same V_f to 8 digits); that
    direct attempt is pseudo-transient from CFL ``direct_cfl`` where given, else the solver's globalization; a
    direct solve that converged with ω/ω_α moved by more than DIRECT_MAX_FREQUENCY_CHANGE counts as failed."""
    solver = solver or CoupledNewtonKrylov()
    problem = problem or solver.problem(system)
    t0 = time.perf_counter()
    direct_failed = None
    if not flow_first:
        direct = dataclasses.replace(solver, max_steps=min(solver.max_steps, DIRECT_MAX_STEPS))
        if direct_cfl is not None:
            direct = dataclasses.replace(direct, globalization="pseudo-transient", cfl_initial=direct_cfl)
        sol = direct.solve(problem, q0)
        jump = abs(float(sol.value.omega_ratio) / float(q0.omega_ratio) - 1.0)
        if sol.converged and jump > DIRECT_MAX_FREQUENCY_CHANGE:
            sol.converged = False
            sol.message = (f"{sol.message}, but ω/ω_α moved {float(q0.omega_ratio):.4f} → "
                           f"{float(sol.value.omega_ratio):.4f} (more than {DIRECT_MAX_FREQUENCY_CHANGE:.0%}: "
                           f"another branch)")
        if sol.converged:
            how = direct.globalization + ("" if direct_cfl is None else f" from CFL {direct_cfl:g}")
            sol.stats.update(flow_only_time=0.0, flow_only_converged=None, flow_only_steps=0,
                             total_time=time.perf_counter() - t0, line_search_attempt=None,
                             globalization=f"{how} (no flow-only solve)")
            return sol, sol.stats
        direct_failed = _failed_attempt(sol)
        if progress:
            progress(f"  coupled solve straight from the neighbour {sol.message}; again with the flow-only solve first")
    t1 = time.perf_counter()
    fs = flow_only(system, q0, flow_rtol, progress)
    t_flow = time.perf_counter() - t1
    q = q0._replace(flow=jnp.asarray(fs.value)) if fs.converged or np.isfinite(fs.history[-1]["residual"]) else q0
    sol = solver.solve(problem, q)
    globalization, failed = solver.globalization, None
    if not sol.converged and ptc_cfl is not None and solver.globalization == "line-search":
        failed = _failed_attempt(sol)
        if progress:
            progress(f"  coupled solve with line search {sol.message}; again pseudo-transient from CFL {ptc_cfl:g}")
        sol = dataclasses.replace(solver, globalization="pseudo-transient", cfl_initial=ptc_cfl,
                                  max_steps=PTC_STEPS).solve(problem, q)
        globalization = "pseudo-transient (after the line search failed)"
    sol.stats.update(flow_only_time=t_flow, flow_only_converged=fs.converged, flow_only_steps=len(fs.history) - 1,
                     total_time=time.perf_counter() - t0, globalization=globalization, line_search_attempt=failed,
                     direct_attempt=direct_failed)
    return sol, sol.stats


def rescale_amplitude(q: AeroelasticState, factor: float) -> AeroelasticState:
    """Scale the motion about its mean (for continuation in amplitude): α ↦ ᾱ + f(α − ᾱ), the same for h."""
    a, h = np.asarray(q.alpha), np.asarray(q.plunge_b)
    return q._replace(alpha=jnp.asarray(a.mean() + factor * (a - a.mean())),
                      plunge_b=jnp.asarray(h.mean() + factor * (h - h.mean())))


def resampled_start(q: AeroelasticState, n_new: int, amplitude: float) -> AeroelasticState:
    """A converged state as the start of a point with n_new instances at pitch magnitude `amplitude` (rad):
    trigonometrically resampled, its motion rescaled to that magnitude."""
    q = resample_instances(q, n_new)
    return rescale_amplitude(q, amplitude / float(magnitude_phase(q.alpha)[0]))


def resample_instances(q: AeroelasticState, n_new: int) -> AeroelasticState:
    """Trigonometric interpolation of a converged state onto n_new instances (a start for more harmonics)."""
    n = q.alpha.shape[0]
    if n_new == n:
        return q
    t = instance_times(n_new, 1.0)  # in units where ω = 1
    f = lambda v: jnp.asarray(trigonometric_interpolation(np.asarray(v), 1.0, t))  # noqa: E731
    return q._replace(plunge_b=f(q.plunge_b), alpha=f(q.alpha), flow=f(q.flow))


def cold_start(system: AeroelasticSystem, vf=None, omega_ratio=None, plunge_ratio=None, progress=None):
    """q0 from the user's (V_f, ω̄) or, where they are missing, the linear Theodorsen estimate (see `start`).

    With both given, the estimate only supplies the plunge/pitch ratio of the starting mode, and a start in pure
    pitch is used where it finds no flutter crossing."""
    info = dict(method="user")
    if vf is None or omega_ratio is None or plunge_ratio is None:
        try:
            est = theodorsen_estimate(system.section, system.mach)
        except ValueError:
            if vf is None or omega_ratio is None:
                raise
            est = dict(vf=vf, omega_ratio=omega_ratio, plunge_ratio=0j, method="user (no linear estimate: pure pitch)")
        info = dict(est, plunge_ratio=[est["plunge_ratio"].real, est["plunge_ratio"].imag])
        vf = est["vf"] if vf is None else vf
        omega_ratio = est["omega_ratio"] if omega_ratio is None else omega_ratio
        plunge_ratio = est["plunge_ratio"] if plunge_ratio is None else plunge_ratio
        user = info.get("vf") != vf or info.get("omega_ratio") != omega_ratio
        info["method"] = est["method"] + (" (V_f/ω̄ from the user)" if user else "")
        if progress:
            progress(f"  starting point: {info['method']}: V_f = {vf:.4f}, ω/ω_α = {omega_ratio:.4f}")
    return initial_state(system, vf, omega_ratio, plunge_ratio), info


def point_record(system: AeroelasticSystem, sol: Solution, extra=None) -> dict:
    s = sol.value
    loads = np.asarray(system_loads(system, s))
    rec = dict(
        mach=system.mach, amplitude_deg=float(np.degrees(system.amplitude)), instances=system.n,
        vf=float(s.vf), omega_ratio=float(s.omega_ratio),
        reduced_frequency=float(s.omega_ratio / (s.vf * np.sqrt(system.section.mu))),
        plunge_b_amplitude=float(np.hypot(*[float(c) for c in first_harmonic(jnp.asarray(s.plunge_b))])),
        converged=bool(sol.converged), message=sol.message,
        newton_steps=len(sol.history) - 1, gmres_total=int(sum(h["gmres"] for h in sol.history)),
        orders=float(np.log10(sol.history[0]["residual"] / sol.history[-1]["residual"])),
        wall_time_s=float(sol.stats.get("total_time", sol.stats["wall_time"])),
        newton_time_s=float(sol.stats["wall_time"]), flow_only_time_s=float(sol.stats.get("flow_only_time", 0.0)),
        globalization=sol.stats.get("globalization", "line-search"),
        line_search_attempt=sol.stats.get("line_search_attempt"),
        cl=loads[:, 0].tolist(), cm=loads[:, 2].tolist(), alpha_deg=np.degrees(np.asarray(s.alpha)).tolist(),
        plunge_b=np.asarray(s.plunge_b).tolist(),
        history=[dict(h) for h in sol.history],
    )
    rec.update(extra or {})
    return rec


def save_state(path, q: AeroelasticState):
    """Write q as an .npz file, atomically (a reader — a resuming run, another worker — never sees half of it)."""
    with atomic_file(path, "wb") as f:
        np.savez(f, **{k: np.asarray(v) for k, v in q._asdict().items()})


def read_start_state(start_from, field: str = "start_from"):
    """(state, label) of a ``start_from`` argument: a state as it is (label None), or the path of a saved one
    (label the path; a missing file named as such)."""
    if not isinstance(start_from, (str, Path)):
        return start_from, None
    label = str(start_from)
    if not Path(start_from).is_file():
        raise ValueError(f"{field}: no such state file {label!r}")
    return load_state(start_from, field=field), label


def load_state(path, state_type=AeroelasticState, field: str = "start_from"):
    """A state saved by `save_state` (an .npz file with the fields of ``state_type``: `AeroelasticState`, or a
    wing's `WingAeroelasticState`); ``field`` names the input in the error."""
    try:
        with np.load(path) as d:
            return state_type(*(jnp.asarray(d[k]) for k in state_type._fields))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{field}: {str(path)!r} is not a saved {state_type.__name__} ({exc})") from None


CSV_FIELDS = ["key", "mach", "amplitude_deg", "instances", "vf", "omega_ratio", "reduced_frequency", "plunge_b_amplitude",
              "converged", "newton_steps", "gmres_total", "orders", "wall_time_s"]


class Checkpoint:
    """Points of a sweep, written as each finishes; `record(key)` and `state(key)` let a rerun skip them."""

    def __init__(self, folder, state_type=AeroelasticState, fields=CSV_FIELDS):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.csv = self.folder / "points.csv"
        self.state_type, self.fields = state_type, list(fields)

    def _name(self, key):
        return "point_" + key.replace(".", "p").replace("/", "_")

    def record(self, key):
        p = self.folder / (self._name(key) + ".json")
        return json.loads(p.read_text()) if p.exists() else None

    def state(self, key):
        p = self.folder / (self._name(key) + ".npz")
        return load_state(p, self.state_type, "checkpoint") if p.exists() else None

    def write(self, key, rec: dict, q):
        rec = dict(rec, key=key)
        if q is not None and rec.get("converged"):
            # the old record first: a crash before the new one is written must not pair it with the new state
            (self.folder / (self._name(key) + ".json")).unlink(missing_ok=True)
            save_state(self.folder / (self._name(key) + ".npz"), q)
        with atomic_file(self.folder / (self._name(key) + ".json")) as f:
            f.write(json.dumps(jsonable(rec), indent=1))
        self.rewrite_table()

    def rewrite_table(self):
        """points.csv from every point's JSON, in key order: one row per point, written atomically, so workers of
        a parallel sweep sharing the folder never interleave rows (the last writer sees every finished point)."""
        rows = []
        for p in sorted(self.folder.glob("point_*.json")):
            try:
                rec = json.loads(p.read_text())
            except (OSError, ValueError):  # being replaced by another worker: its own rewrite will list it
                continue
            rows.append([jsonable(rec.get(k)) for k in self.fields])
        rows.sort(key=lambda r: str(r[0]))
        with atomic_file(self.csv, newline="") as f:
            w = csv.writer(f)
            w.writerow(self.fields)
            w.writerows(rows)


def _run_sweep(keys, make_system, first_start, next_start, solver, checkpoint: Checkpoint, flow_rtol, progress,
               rescue=None, flow_first_next: bool = True, direct_cfl: float | None = None,
               carry_flow_block: bool = False):
    """Generic continuation: for each key build the system, start from the last converged state, solve, record.
    ``next_start(path, system)`` gets the last two converged points, [(system, state), …] in sweep order (a
    predictor may use more than the last; older ones are dropped with their flow problems).
    ``rescue(records, system)`` (optional) is tried on a point whose solve failed: a (Solution, info) or None.
    ``flow_first_next=False``: a continued point tries the coupled solve before the flow-only one, pseudo-transient
    from ``direct_cfl`` where given (`solve_point`). ``carry_flow_block``: a point's coupled problem starts with the
    last flow block of the previous converged point (`CoupledProblem.seed_flow_block`) instead of building one."""
    records, path, last_problem = [], [], None
    solved_times = []
    for idx, key in enumerate(keys):
        system = make_system(key)
        rec = checkpoint.record(key) if checkpoint else None
        if rec is not None and rec.get("converged"):
            q = checkpoint.state(key)
            if q is not None:
                if progress:
                    progress(f"[{key}] already done: V_f = {rec['vf']:.4f}, ω/ω_α = {rec['omega_ratio']:.4f} (resumed)")
                records.append(dict(rec, state=q))
                path = [*path[-1:], (system, q)]
                continue
        if not path:
            q0, info = first_start(system)
        else:
            q0, info = next_start(path, system)
            last_sys = path[-1][0]
            info = dict(info, method=f"continued from {last_sys.mach:.3f}/{np.degrees(last_sys.amplitude):.3f}°"
                        + (f", {info['method']}" if "method" in info else ""))
        if progress:
            progress(f"[{key}] M = {system.mach:.3f}, |α₁| = {np.degrees(system.amplitude):.3f}°, n = {system.n}: "
                     f"start V_f = {float(q0.vf):.4f}, ω/ω_α = {float(q0.omega_ratio):.4f} ({info['method']})")
        problem = solver.problem(system)
        if carry_flow_block and last_problem is not None:
            problem.seed_flow_block = last_problem.last_flow_block
        sol, _ = solve_point(system, q0, solver, flow_rtol=flow_rtol, problem=problem, progress=progress,
                             flow_first=flow_first_next or not path, direct_cfl=direct_cfl)
        last_problem = problem if sol.converged else None
        if not sol.converged and rescue is not None:
            rescued, more = rescue(records, system)
            if more is not None:
                info = dict(info, rescue=more)
            if rescued is not None:
                sol = rescued
        rec = point_record(system, sol, dict(start=info))
        solved_times.append(rec["wall_time_s"])
        if progress:
            left = len(keys) - idx - 1
            eta = f", ETA {np.mean(solved_times) * left:.0f} s for {left} more" if left else ""
            progress(f"[{key}] {sol.message}; V_f = {rec['vf']:.4f}, ω/ω_α = {rec['omega_ratio']:.4f}, "
                     f"{rec['wall_time_s']:.1f} s (point {idx + 1}/{len(keys)}{eta})")
        if checkpoint:
            checkpoint.write(key, rec, sol.value)
        records.append(dict(rec, key=key, state=sol.value if sol.converged else None))
        if sol.converged:
            path = [*path[-1:], (system, sol.value)]
    return records


def flutter_boundary(system: AeroelasticSystem, machs, solver=None, checkpoint_dir=None, vf=None, omega_ratio=None,
                     flow_rtol=1e-6, progress=None, warm_start: str = "two-level", arclength: dict | None = None):
    """V_f(M) of `system` (small prescribed amplitude) over Mach ascending, warm-started point to point (§6.1.3).

    ``warm_start``: "single" is §3.2 as written (the neighbour's state, flow-only, coupled); "two-level" passes
    through the next coarser nested grid first (`two_level_warm_start`); "arclength" is "single", and a point whose
    solve fails is reached by pseudo-arclength continuation in (q, M) from the last two converged points
    (`continuation.mach_arclength`: the steep rise of V_f(M) past the dip, and folds); ``arclength``: its step
    controls (`mach_arclength`'s keywords: ds, ds_min, ds_max, max_points).
    """
    check_warm_start(warm_start)
    arclength = check_arclength_options(arclength)
    machs = [float(m) for m in machs]
    if any(b <= a for a, b in zip(machs, machs[1:])):
        raise ValueError(f"mach: the Mach numbers of a flutter boundary must increase, got {machs}")
    solver = solver or CoupledNewtonKrylov()
    two_level = warm_start == "two-level"
    if two_level:
        nxt = lambda path, new: two_level_warm_start(path[-1][1], new, solver, flow_rtol, progress)  # noqa: E731
    else:
        nxt = lambda path, new: (path[-1][1], {})  # noqa: E731
    return _run_sweep([f"{m:.4f}" for m in machs], lambda key: system.at(mach=float(key)),
                      lambda s: first_start(s, vf, omega_ratio, solver, progress), nxt, solver,
                      Checkpoint(checkpoint_dir) if checkpoint_dir else None, flow_rtol, progress,
                      rescue=(lambda recs, s: arclength_rescue(recs, s, solver, progress, arclength))
                      if warm_start == "arclength" else None, flow_first_next=not two_level,
                      direct_cfl=WARM_START_DIRECT_CFL if two_level else None)


def check_arclength_options(options: dict | None, field: str = "arclength", names: dict | None = None) -> dict:
    """The step controls of `continuation.mach_arclength` a sweep passes on (None values dropped): Δs > 0 (the
    first step, scaled units), 0 < Δs_min ≤ Δs ≤ Δs_max, max_points ≥ 1; unknown keys are refused by name.
    ``names``: the field each key's error names (the command line's options), default ``field.key``."""
    from .continuation import ARCLENGTH_DEFAULTS

    options = {k: v for k, v in dict(options or {}).items() if v is not None}
    unknown = sorted(set(options) - set(ARCLENGTH_DEFAULTS))
    if unknown:
        raise ValueError(f"{field}: unknown option(s) {', '.join(unknown)}; allowed: {', '.join(ARCLENGTH_DEFAULTS)}")
    name = lambda key: (names or {}).get(key, f"{field}.{key}")  # noqa: E731
    for key in ("ds", "ds_min", "ds_max"):
        if key in options:
            options[key] = checks.positive(options[key], name(key))
    if "max_points" in options:
        options["max_points"] = checks.integer(options["max_points"], name("max_points"), 1)
    ds = options.get("ds", ARCLENGTH_DEFAULTS["ds"])
    if options.get("ds_min", min(ARCLENGTH_DEFAULTS["ds_min"], ds)) > ds:
        raise ValueError(f"{name('ds_min')}: must be ≤ the first step {ds}, got {options['ds_min']}")
    if options.get("ds_max", max(ARCLENGTH_DEFAULTS["ds_max"], ds)) < ds:
        raise ValueError(f"{name('ds_max')}: must be ≥ the first step {ds}, got {options['ds_max']}")
    return options


def arclength_rescue(records, system: AeroelasticSystem, solver, progress=None, options: dict | None = None):
    """The point of `system` by pseudo-arclength continuation from the last two converged points of `records`
    (the same grid and n): (Solution or None, info or None) — None, None with fewer than two such points; a
    continuation that fails leaves the point not converged, its info the path it followed and the folds.
    ``options``: `mach_arclength`'s step controls (`check_arclength_options`)."""
    from .continuation import ContinuationError, branch_points, mach_arclength

    pts = [p for p in branch_points(records) if p[0] < system.mach][-2:]
    if len(pts) < 2:
        return None, None
    if progress:
        progress(f"  pseudo-arclength continuation in Mach from M = {pts[0][0]:.4f}, {pts[1][0]:.4f}")
    t0 = time.perf_counter()
    try:
        sol, rec = mach_arclength(system, pts, system.mach, solver, progress=progress, **(options or {}))
    except ContinuationError as exc:
        if progress:
            progress(f"  arclength continuation failed: {exc}")
        return None, dict(method="pseudo-arclength continuation in Mach (failed)", message=str(exc),
                          points=exc.record["points"], folds=exc.record["folds"], rejected=exc.record["rejected"],
                          wall_time_s=time.perf_counter() - t0)
    sol.stats.update(total_time=time.perf_counter() - t0)
    return sol, dict(method="pseudo-arclength continuation in Mach", points=rec["points"], folds=rec["folds"],
                     rejected=rec["rejected"], wall_time_s=rec["wall_time_s"])


WARM_STARTS = ("single", "two-level", "arclength")


def check_warm_start(name, field: str = "warm_start"):
    return checks.one_of(name, WARM_STARTS, field)


PREDICTORS = ("secant", "rescale")


def amplitude_predictor(path, amplitude: float, kind: str = "secant"):
    """The start of the next point of an amplitude continuation from the converged points ``path`` =
    [(system, state), …] of one grid and instance count: "rescale" scales the last state's motion to the new |α₁|
    (`rescale_amplitude`); "secant" extrapolates every unknown (V_f, ω̄, uⁿ, ζⁿ) linearly in |α₁| through the last
    two points and then rescales the motion to the exact |α₁| — an error of O(Δ|α₁|²) instead of O(Δ|α₁|) where
    the state is smooth in |α₁|, but not at the shocks, whose cell values jump as they move (Thomas, medium, 0.55°
    from 0.25°/0.40°: start residual 2.0e-3 against 4.1e-3, nearly all of it in the two shock bands). With one
    point (or two at the same |α₁|) "secant" is "rescale", and so it is where the secant start is not admissible
    (`admissible_state`). Returns (state, info)."""
    checks.one_of(kind, PREDICTORS, "predictor")
    s1, q1 = path[-1]
    if kind == "secant" and len(path) >= 2:
        s0, q0 = path[-2]
        if s0.amplitude != s1.amplitude:
            t = (amplitude - s1.amplitude) / (s1.amplitude - s0.amplitude)
            q = AeroelasticState(*(jnp.asarray(b) + t * (jnp.asarray(b) - jnp.asarray(a)) for a, b in zip(q0, q1)))
            mag = float(magnitude_phase(q.alpha)[0])
            through = f"{np.degrees(s0.amplitude):.3f}° and {np.degrees(s1.amplitude):.3f}°"
            q = rescale_amplitude(q, amplitude / mag)
            if admissible_state(s1, q):
                return q, dict(method=f"secant through {through}")
            # Extrapolated cell values can leave the physical states where the flow changes fast in |α₁| (Thomas,
            # medium, H = 2, 2.75° from 2.25° and 2.50°: p < 0 somewhere, and the sweep stopped there)
            return rescale_amplitude(q1, amplitude / s1.amplitude), dict(
                method=f"rescaled (the secant start through {through} was not admissible)")
    return rescale_amplitude(q1, amplitude / s1.amplitude), {}


def lco_curve(system: AeroelasticSystem, amplitudes_deg, solver=None, checkpoint_dir=None, vf=None, omega_ratio=None,
              start_state=None, flow_rtol=1e-6, progress=None, predictor: str = "secant",
              direct_cfl: float | None = LCO_DIRECT_CFL):
    """V_f and ω̄ of `system` along |α₁| at its Mach number, by continuation in amplitude (§6.1.2). A continued
    point goes straight to the coupled solve from the `amplitude_predictor` start, pseudo-transient from CFL
    ``direct_cfl`` (None: the solver's line search; the flow-only solve first only if that fails): the
    neighbours' flow already fits a small amplitude step. With the "full" flow block (``solver.flow_time_coupling``)
    each point starts from the previous point's block: its factorization costs several Newton steps' GMRES, and a
    neighbour's first-order Jacobian preconditions the next amplitude almost as well (Thomas, medium, 3.10° →
    3.25°: 12 steps / 154 GMRES / 31 s with the 3.10° block against 12 / 184 / 40 s with its own; benchmarks/README.md)."""
    amps = [float(a) for a in amplitudes_deg]
    if any(a <= 0 for a in amps):
        raise ValueError(f"amplitude_deg: amplitudes must be > 0, got {amps}")
    checks.one_of(predictor, PREDICTORS, "predictor")
    solver = solver or CoupledNewtonKrylov()

    def first(s):
        if start_state is not None:
            return resampled_start(start_state, s.n, s.amplitude), dict(method="from a lower-harmonic solution")
        return first_start(s, vf, omega_ratio, solver, progress)

    def nxt(path, new):
        return amplitude_predictor(path, new.amplitude, predictor)

    return _run_sweep([f"{a:.4f}" for a in amps], lambda key: system.at(amplitude=np.radians(float(key))), first,
                      nxt, solver, Checkpoint(checkpoint_dir) if checkpoint_dir else None, flow_rtol, progress,
                      flow_first_next=False, direct_cfl=direct_cfl,
                      carry_flow_block=solver.flow_time_coupling == "full")


def prolong_state(q: AeroelasticState) -> AeroelasticState:
    """A converged coarse-grid state on the next finer nested grid (each cell fills its 2×2 children)."""
    return q._replace(flow=prolong_cells(q.flow))


def solve_after_two_level(system: AeroelasticSystem, q0: AeroelasticState, solver: CoupledNewtonKrylov | None = None,
                          **kwargs):
    """`solve_point` for a point whose start came from `two_level_warm_start`: the coupled solve straight from q0,
    pseudo-transient from WARM_START_DIRECT_CFL, the flow-only solve first only if that fails."""
    return solve_point(system, q0, solver, flow_first=False, direct_cfl=WARM_START_DIRECT_CFL, **kwargs)


def two_level_warm_start(q_prev: AeroelasticState, system: AeroelasticSystem, solver=None, flow_rtol: float = 1e-6,
                         progress=None, direct_cfl: float | None = WARM_START_DIRECT_CFL):
    """The §3.2 warm start carried out on the next coarser nested grid first (a two-grid correction), and on that
    grid the same way, down to the coarsest.

    The neighbour's solution q_prev is restricted to the coarser grid, the new point is solved there (cheap),
    and the fine start takes (V_f, ω̄, uⁿ) from the coarse solution and the flow
    ζ_prev + P(ζ_c − R ζ_prev): the coarse grid supplies the change from the old point to the new one, the old fine
    solution keeps the detail the coarse grid cannot represent. The coarse point's own start is made so from the
    grid below it (with ``direct_cfl``): on the Isogai M = 0.70 → 0.83 medium point the coarse solve from the
    restricted state took 27 pseudo-transient steps, from the tiny grid's correction 10 (plus 15 tiny ones), 10.4 →
    5.4 s (benchmarks/README.md). The fine point then goes through `solve_after_two_level` (`solve_point`, straight, from
    WARM_START_DIRECT_CFL). The coarse point is solved straight from its start, pseudo-transient from
    ``direct_cfl`` (None: flow-only solve first, from the restricted state). Returns (state, info); on the coarsest
    grid, or if the coarse point fails, q_prev unchanged.
    """
    coarse = coarser_level(system.definition.mesh)
    if coarse is None:
        return q_prev, dict(method="warm start (single level)")
    rz = restrict_cells(q_prev.flow)
    t0 = time.perf_counter()
    start, below = q_prev._replace(flow=rz), None
    if direct_cfl is not None and coarser_level(coarse) is not None:
        start, below = two_level_warm_start(start, system.at(mesh=coarse), solver, flow_rtol, progress, direct_cfl)
    if progress:
        progress(f"  two-level warm start: the point on {coarse} first")
    sol, _ = solve_point(system.at(mesh=coarse), start, solver, flow_rtol=flow_rtol,
                         progress=progress, flow_first=direct_cfl is None, direct_cfl=direct_cfl)
    info = dict(method=f"two-level warm start through {coarse}", coarse_converged=bool(sol.converged),
                coarse_newton_steps=len(sol.history) - 1, coarse_gmres=int(sum(h["gmres"] for h in sol.history)),
                coarse_vf=float(sol.value.vf), coarse_time_s=time.perf_counter() - t0, coarse_start=below)
    if not sol.converged:
        return q_prev, dict(info, method="warm start (single level: the coarse point did not converge)")
    qc = sol.value
    return qc._replace(flow=q_prev.flow + prolong_cells(qc.flow - rz)), info


def first_start(system: AeroelasticSystem, vf=None, omega_ratio=None, solver=None, progress=None,
                start_level: str = "tiny"):
    """The start of a sweep's first point: the cold start (user's (V_f, ω̄) or the linear estimate, carried up in
    Mach where needed: `mach_continuation_start`) on `start_level`, then a coupled solve on each coarser nested
    level up to the system's, each prolonged to the next (grid sequencing). The linear estimate alone can be far
    off (Isogai at M = 0.7: 2.08 against ≈1.34); on the tiny grid Newton recovers from it in ~15 cheap steps, and
    every finer level then starts next to its solution. Raises `SolverError` if a coarser level fails."""
    level = system.definition.mesh
    chain = MESH_LEVELS[MESH_LEVELS.index(start_level) : MESH_LEVELS.index(level) + 1] or (level,)
    q = info = None
    for lvl in chain:
        s = system.at(mesh=lvl)
        if q is None:
            q, info = mach_continuation_start(s, vf, omega_ratio, solver, progress=progress)
        else:
            q = prolong_state(q)
        if lvl == level:
            return q, dict(info, sequenced_from=list(chain[:-1]))
        if progress:
            progress(f"  grid sequencing: coupled solve on {lvl}")
        sol, _ = solve_point(s, q, solver, progress=progress)
        if not sol.converged:
            raise SolverError(f"grid sequencing: the {lvl} level did not converge: {sol.message}", sol.history)
        q = sol.value


def mach_continuation_start(system: AeroelasticSystem, vf=None, omega_ratio=None, solver=None,
                            subsonic_mach: float = 0.6, dmach: float = 0.05, progress=None):
    """A cold start for a transonic Mach number: the user's (V_f, ω̄) are used as given; otherwise the linear
    estimate at `subsonic_mach` (where it is close: no shocks) is converged on this grid and carried up in Mach
    steps of `dmach` by warm starts (§3.2) to the system's Mach number. Returns (state, info)."""
    if (vf is not None and omega_ratio is not None) or system.mach <= subsonic_mach + 1e-9:
        return cold_start(system, vf, omega_ratio, progress=progress)
    solver = solver or CoupledNewtonKrylov()
    q, path = None, []
    for m in np.round(np.arange(subsonic_mach, system.mach - 1e-9, dmach), 10):
        sm = system.at(mach=float(m))
        q0 = cold_start(sm, vf, omega_ratio, progress=progress)[0] if q is None else q
        sol, _ = solve_point(sm, q0, solver, progress=progress)
        if progress:
            progress(f"  Mach continuation on {system.definition.mesh}: M = {m:.3f}: {sol.message}; "
                     f"V_f = {float(sol.value.vf):.4f}")
        if not sol.converged:
            break
        q = sol.value
        path.append(float(m))
    if q is None:
        return cold_start(system, vf, omega_ratio, progress=progress)
    return q, dict(method=f"linear estimate at M = {subsonic_mach}, continued in Mach through {path}")
