"""The `tsaero` command line: a thin layer over the library API (`tsaero.steady`, `tsaero.flutter`, …).

Every command maps its options onto one API call; the API validates (each error names its field, shown here as the
option: ``mach`` → ``--mach``) and returns a `Result`, whose summary is printed with our numbers beside the
thesis's. Bad input exits with status 2, a solve that does not converge with status 1 and its message.
"""
from __future__ import annotations

import argparse
import json
import re
import sys

from rich.console import Console

from .cases import CASES, WING_CASES
from .io.results import jsonable
from .mesh import MESH_LEVELS
from .mesh.wing import WING_MESH_LEVELS
from .solvers.solution import SolverError

console = Console(stderr=True)
MESHES = " | ".join(MESH_LEVELS)
WING_MESHES = " | ".join(WING_MESH_LEVELS)


def parse_range(text: str, field: str):
    """A number, a comma list (e.g. 0.499,0.678,0.901) or start:stop:step (inclusive), e.g. 0.70:0.90:0.02."""
    import numpy as np

    if "," in str(text):
        try:
            return [float(p) for p in str(text).split(",")]
        except ValueError:
            raise ValueError(f"{field}: expected a comma list of numbers, got {text!r}") from None
    try:
        vals = [float(p) for p in str(text).split(":")]
    except ValueError:
        raise ValueError(f"{field}: expected a number or start:stop:step, got {text!r}") from None
    if len(vals) == 3:
        a, b, s = vals
        if s <= 0:
            raise ValueError(f"{field}: the step must be > 0, got {text!r}")
        if b < a:
            raise ValueError(f"{field}: the range {text!r} is in the wrong order (start > stop)")
        vals = [round(a + i * s, 10) for i in range(int(np.floor((b - a) / s + 1e-9)) + 1)]
    elif len(vals) != 1:
        raise ValueError(f"{field}: expected a number or start:stop:step, got {text!r}")
    return vals


def _int_list(text: str, field: str):
    try:
        return [int(h) for h in str(text).split(",")]
    except ValueError:
        raise ValueError(f"{field}: expected a comma list of integers ≥ 1, got {text!r}") from None


def _add(p, *specs):
    for names, kw in specs:
        p.add_argument(*names.split(), **kw)
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    return p


_MESH = ("--mesh", dict(default="coarse", help=MESHES))
_LATTICE = lambda default: ("--ffd-lattice", dict(  # noqa: E731
    default=default, help=f"box (Bernstein basis over a ±0.1 c rectangle) | body-fitted (cubic B-splines, rows 0.01 c "
                          f"off the surface; the thesis's Fig. 7.3 lattice); default {default}"))
_OUT = lambda d: ("--out", dict(default=f"results/{d}", help="results folder"))  # noqa: E731
_MODEL = (
    ("--model", dict(default="euler", choices=["euler", "rans", "laminar"],
                     help="Euler (default), RANS with Spalart-Allmaras (SA-neg) or laminar Navier-Stokes, on the "
                          "blunt-trailing-edge RANS O-grids of Table 6.2 (typical sections; a wing is Euler only)")),
    ("--reynolds", dict(type=float, default=None, help="rans/laminar: Reynolds number per chord (default: the "
                                                       "case's; held fixed as V_f changes, see tsaero.cases)")),
)
_COUPLED = (
    *_MODEL,
    ("--precond", dict(default="direct", help="motion/CSD preconditioner: direct | schur | sps | none")),
    ("--diag-corr", dict(type=float, default=0.0, help="diagonal correction ε_corr of eq. (3.14), ≥ 0")),
    ("--vf", dict(type=float, default=None, help="starting V_f (default: linear Theodorsen estimate)")),
    ("--omega-ratio", dict(type=float, default=None, help="starting ω/ω_α (default: the estimate)")),
    ("--rtol", dict(type=float, default=None, help="coupled residual reduction to converge to (default 1e-10; "
                                                  "a wing: 1e-9)")),
    ("--max-steps", dict(type=int, default=40, help="Newton steps per point")),
    ("--flow-refresh", dict(type=int, default=None, help="rebuild the flow preconditioner block every k Newton steps "
                                                         "(and when GMRES needs > 30; default 10, lco with the full "
                                                         "block 20 and > 60)")),
    ("--flow-precision", dict(default=None, help="precision of the flow block's LU factors: double | single "
                                                 "(default single with PARDISO, double with SuperLU; lco with the full "
                                                 "block single)")),
    ("--flow-corrections", dict(type=int, default=None, help="per-instance Jacobian corrections of the flow block "
                                                            "(stationary steps, ≥ 0; for large amplitudes; default 1 "
                                                            "for lco, 0 otherwise)")),
)
_WARM = ("--warm-start", dict(default="two-level", help="how a point starts from its neighbour (§3.2): 'single' = "
                              "flow-only + coupled solve on this grid; 'two-level' = the same on the next coarser "
                              "nested grid first, its change carried up; 'arclength' (flutter-boundary) = 'single', and a "
                              "point that fails is reached by pseudo-arclength continuation in (state, Mach) from the "
                              "last two converged points (steep V_f(M), folds)"))
# the step controls of --warm-start arclength, in the (M/0.005, V_f/0.05) plane of `continuation.mach_arclength`
_ARCLENGTH = (
    ("--arclength-step", dict(type=float, default=None, help="arclength: first step Δs (scaled units; default 0.5)")),
    ("--arclength-min-step", dict(type=float, default=None, help="arclength: give up below this Δs (default 0.02)")),
    ("--arclength-max-step", dict(type=float, default=None, help="arclength: largest Δs (default 4)")),
    ("--arclength-points", dict(type=int, default=None, help="arclength: most continuation points per rescued "
                                                            "point (default 40)")),
)
_cluster = lambda units: (  # noqa: E731
    ("--workers", dict(type=int, default=None, help=f"run the {units} on a local Dask cluster of N single-threaded "
                       "workers (each unit starts cold)")),
    ("--scheduler", dict(default=None, metavar="ADDRESS", help=f"run the {units} on an existing Dask cluster (the "
                         "results folder must be on a file system its workers share)")))
_CASE = lambda d: ("--case", dict(default=d, help=f"{' | '.join(CASES)} | {' | '.join(WING_CASES)} (wing) | path to "  # noqa: E731
                                  "a .toml case file"))
_WING = (
    ("--modes", dict(type=int, default=4, help="wing: number of structural modes, 1–5 (AGARD 445.6 table)")),
    ("--modal-amplitude", dict(default=None, help="wing: prescribed first-mode magnitude |η̄₁| = |η₁|/b (default "
                                                  "0.01; lco: start:stop:step or a comma list)")),
    ("--start-level", dict(default="tiny", help=f"wing: the coarsest nested level of the start ({WING_MESHES})")),
    ("--farfield-blend", dict(type=float, default=None,
                              help="wing: blend the far field's inflow/outflow choice over |u_n| < this × c∞, in "
                                   "[0, 0.5) (default 1e-3: without it the medium point at M = 0.499 and the coarse "
                                   "3-mode one at 0.954 floor; 0: the hard switch)")),
)


def _coupled_kw(a) -> dict:
    if getattr(a, "farfield_blend", 0.0):
        raise ValueError("farfield_blend: a wing option (the section's far field keeps its hard switch)")
    kw = dict(vf=a.vf, omega_ratio=a.omega_ratio, rtol=1e-10 if a.rtol is None else a.rtol, max_steps=a.max_steps,
              diagonal_correction=a.diag_corr, model=a.model, reynolds=a.reynolds)
    for field, value in (("refresh_every", a.flow_refresh), ("flow_precision", a.flow_precision),
                         ("flow_corrections", a.flow_corrections)):
        if value is not None:  # else the analysis's own default
            kw[field] = value
    return kw


def _section_only(a):
    """The viscous models are the airfoil's (a wing is Euler only)."""
    if a.model != "euler":
        raise ValueError(f"model: a wing case is Euler only; --model {a.model} applies to the typical-section cases")


def _steady(a, api):
    if a.wing is not None:
        out = a.out if a.out != "results/steady" else f"results/steady_{a.wing}"
        a.out = out
        return api.steady_wing(a.wing, a.mach, a.alpha, a.mesh or "coarse", rtol=a.rtol, precond=a.precond,
                               start_level=a.start_level, max_steps=a.max_steps, seed_batch=a.seed_batch, out=out,
                               progress=True)
    if a.model != "euler" and a.wing is None and a.reynolds is None:
        raise ValueError(f"--reynolds: the {a.model} model needs a Reynolds number per chord")
    return api.steady(a.airfoil, a.mach, a.alpha, a.mesh or "medium", farfield=a.farfield, rtol=a.rtol, out=a.out,
                      progress=True, model=a.model, reynolds=a.reynolds)


def _forced(a, api):
    if a.resume and not a.time_accurate:
        raise ValueError("--resume: continues a time-accurate march (--time-accurate); a time-spectral solve has "
                         "nothing to resume")
    if a.wing is not None:
        _section_only(a)
        if a.time_accurate:
            raise ValueError("--time-accurate: the time-accurate reference is for airfoils; a wing is time spectral")
        a.out = a.out if a.out != "results/forced" else f"results/forced_{a.wing}"
        d = lambda v, default: default if v is None else v  # noqa: E731
        return api.forced_wing(a.wing, d(a.mach, 0.954), d(a.alpha, 0.0), d(a.mode, 1), d(a.amplitude, 0.01),
                               d(a.reduced_frequency, 0.1), a.harmonics, a.mesh, mode_file=a.mode_file, rtol=a.rtol,
                               start_level=a.start_level, out=a.out, progress=True)
    wing_only = ("mach", "alpha", "mode", "amplitude", "reduced_frequency", "mode_file", "start_level")
    for opt, value in ((f"--{k.replace('_', '-')}", getattr(a, k)) for k in wing_only):
        if value is not None:
            raise ValueError(f"{opt}: applies to a wing (--wing); the airfoil cases carry their own")
    if a.time_accurate:
        a.out = a.out if a.out != "results/forced" else "results/forced_ta"
        return api.forced_time_accurate(a.case, a.mesh, a.steps_per_period, a.periods, a.alpha1, a.gcl, a.step_rtol,
                                        start=a.ta_start, start_harmonics=a.harmonics, out=a.out, progress=True,
                                        model=a.model, reynolds=a.reynolds, resume=a.resume)
    return api.forced(a.case, a.mesh, a.harmonics, a.alpha1, a.gcl, a.rtol, out=a.out, progress=True,
                      model=a.model, reynolds=a.reynolds)


def _simulate(a, api):
    from .cases import get_case

    dtau = a.dt * get_case(a.case, "section").section.omega_alpha_rad_s if a.dt > 0 else a.dt
    return api.simulate(a.case, a.mach, a.vf, a.mesh, dtau, a.periods, a.alpha0, a.start_from, a.step_rtol,
                        a.coupling_tol, gcl=a.gcl, design=a.design, out=a.out, progress=True, model=a.model,
                        reynolds=a.reynolds, resume=a.resume)


def _wing_kw(a, sweep: bool = False) -> dict:
    """The wing's options; `sweep`: the LCO's list of amplitudes and n = 2H+1 from --harmonics (default H = 2)."""
    amplitudes = [0.01] if a.modal_amplitude is None else parse_range(a.modal_amplitude, "modal_amplitude")
    if sweep:
        hs = _int_list("2" if a.harmonics is None else a.harmonics, "harmonics")
        if len(hs) != 1:
            raise ValueError(f"harmonics: a wing LCO takes one harmonic count, got {a.harmonics!r}")
        n = 2 * hs[0] + 1
    else:
        n = a.instances
    return dict(modes=a.modes, n=n, amplitude=amplitudes if sweep else amplitudes[0], start_level=a.start_level,
                rtol=1e-9 if a.rtol is None else a.rtol, max_steps=a.max_steps, out=a.out, progress=True,
                **({} if a.farfield_blend is None else dict(farfield_blend=a.farfield_blend)))  # None: the library's


def _flutter(a, api):
    if a.case in WING_CASES:
        _section_only(a)
        a.out = a.out if a.out != "results/flutter" else f"results/flutter_{a.case}"
        if a.design is not None:
            raise ValueError(f"--design: applies to the typical-section cases, not the wing {a.case!r}")
        return api.wing_flutter(a.case, 0.499 if a.mach is None else a.mach, a.mesh, vf=a.vf,
                                omega_ratio=a.omega_ratio, **_wing_kw(a))
    preconds = [s.strip() for s in str(a.precond).split(",") if s.strip()]
    return api.flutter(a.case, a.mach, a.mesh, a.amplitude_deg, a.instances, preconds, warm_start_from=a.warm_start_from,
                       warm_start=a.warm_start, out=a.out, progress=True, design=a.design, **_coupled_kw(a))


def _boundary(a, api):
    flags = dict(ds="arclength_step", ds_min="arclength_min_step", ds_max="arclength_max_step",
                 max_points="arclength_points")
    given = [f for f in flags.values() if getattr(a, f) is not None]
    if given and (a.warm_start != "arclength" or a.case in WING_CASES):
        raise ValueError(f"{given[0]}: a step control of a section's --warm-start arclength, got --warm-start "
                         f"{a.warm_start!r} for case {a.case!r}")
    from .aeroelastic.sweeps import check_arclength_options

    arclength = check_arclength_options({k: getattr(a, f) for k, f in flags.items()}, names=flags)
    if a.case in WING_CASES:
        _section_only(a)
        a.out = a.out if a.out != "results/flutter-boundary" else f"results/flutter-boundary_{a.case}"
        return api.wing_flutter_boundary(a.case, parse_range(a.mach, "mach"), a.mesh, **_wing_kw(a))
    return api.flutter_boundary(a.case, parse_range(a.mach, "mach"), a.mesh, a.amplitude_deg, a.instances, a.precond,
                                warm_start=a.warm_start, out=a.out, progress=True, workers=a.workers,
                                scheduler=a.scheduler, arclength=arclength, **_coupled_kw(a))


def _lco(a, api):
    if a.case in WING_CASES:
        _section_only(a)
        for flag, value in (("--design", a.design), ("--start-from", a.start_from)):
            if value is not None:
                raise ValueError(f"{flag}: applies to the typical-section cases, not the wing {a.case!r}")
        a.out = a.out if a.out != "results/lco" else f"results/lco_{a.case}"
        kw = _wing_kw(a, sweep=True)
        kw["amplitudes"] = kw.pop("amplitude")
        return api.wing_lco(a.case, 0.954 if a.mach is None else a.mach, mesh=a.mesh, **kw)
    if a.amplitude_deg is None:
        raise ValueError("--amplitude-deg: an LCO curve of a section needs its pitch magnitudes, e.g. 0.1:2.0:0.1")
    return api.lco(a.case, a.mach, parse_range(a.amplitude_deg, "amplitude_deg"),
                   _int_list("1" if a.harmonics is None else a.harmonics, "harmonics"), a.mesh, a.precond, out=a.out,
                   progress=True, workers=a.workers, scheduler=a.scheduler, predictor=a.predictor,
                   flow_block=a.flow_block, design=a.design, start_from=a.start_from, **_coupled_kw(a))


def _adjoint(a, api):
    return api.adjoint(a.case, a.mach, a.mesh, a.amplitude_deg, a.instances, a.functions, a.ffd,
                       verify_fd=a.verify_fd, rtol=a.rtol, warm_start_from=a.warm_start_from, start_from=a.start_from,
                       out=a.out, progress=True, ffd_lattice=a.ffd_lattice)


def _optimize(a, api):
    return api.optimize(a.problem, a.case, a.mach, a.alpha, a.amplitude_deg, a.instances, a.mesh, a.ffd, a.cl,
                        max_passes=a.max_passes, move=a.move, warm_start_from=a.warm_start_from, resume=a.resume,
                        out=a.out, progress=True, trim=a.trim, ffd_lattice=a.ffd_lattice, start_design=a.start_design,
                        check_harmonics=not a.no_harmonic_check,
                        analysis_steps=None if a.analysis_steps == 0 else a.analysis_steps,
                        supercritical_deg=a.supercritical_deg, flow_block=a.flow_block)


SHOWN = {"steady": ("cl", "cd", "cm", "orders_of_reduction", "yplus_max"),
         "steady-wing": ("CL", "CD", "CM", "orders_of_reduction"),
         "forced": ("max_cl", "max_cm", "orders_of_reduction", "yplus_max"),
         "forced-wing": ("max_CL", "min_CL", "orders_of_reduction"),
         "forced-time-accurate": ("max_cl", "max_cm", "last_period_max_cl_change", "newton_per_step",
                                  "wall_time_per_period_s"),
         "simulate": ("state", "periodic", "alpha1_deg", "frequency_ratio", "growth_rate", "damping"),
         "flutter": ("vf", "omega_ratio", "newton_steps", "gmres_total"),
         "wing-flutter": ("vf", "omega_ratio", "reduced_frequency", "flutter_frequency_rad_s", "wall_time_s"),
         "wing-flutter-boundary": ("n_converged",), "wing-lco": ("n_converged", "branch"),
         "flutter-boundary": ("n_converged", "min_vf", "min_vf_mach"), "lco": (),
         "adjoint": ("functions_values", "adjoint_wall_time_s", "adjoint_to_primal"),
         "optimize": ("baseline", "optimized", "vf_ratio", "vf_ratio_lift_matched", "cd_ratio", "max_eq_violation",
                      "max_ineq_violation", "analyses", "evaluations")}


def _gradient_table(summary):
    from .analyses.design import gradient_table

    return gradient_table(summary)


REPORTS = {"adjoint": _gradient_table}


def build_parser() -> argparse.ArgumentParser:
    from .analyses.design import ANALYSIS_STEPS
    parser = argparse.ArgumentParser(prog="tsaero", description="Time-spectral flutter and LCO analysis (tsaero).")
    sub = parser.add_subparsers(dest="command", required=True)
    add = lambda name, run, help, *specs: _add(sub.add_parser(name, help=help), *specs).set_defaults(run=run)  # noqa: E731
    add("steady", _steady, "steady Euler or RANS solution of an airfoil, or Euler of a wing with --wing",
        ("--airfoil", dict(default="naca0012", help="naca0012 | naca64a010")),
        ("--wing", dict(default=None, help="onera-m6 | agard445.6: solve the wing instead of an airfoil")),
        ("--mach", dict(type=float, required=True, help="free-stream Mach number, 0 < M < 1")),
        ("--alpha", dict(type=float, default=0.0, help="angle of attack (deg)")),
        ("--mesh", dict(default=None, help=f"{MESHES} (default medium; a wing: {WING_MESHES}, default coarse)")),
        ("--farfield", dict(default="vortex", choices=["vortex", "characteristic"],
                            help="far-field state: free stream with the point-vortex correction (default) or plain")),
        ("--precond", dict(default="schwarz", help="wing: stand-in for the first-order Jacobian's inverse: schwarz "
                                                   "(spanwise planes, one symmetric multiplicative sweep; default) | "
                                                   "lu (global sparse LU) | ilu")),
        ("--start-level", dict(default=None, help=f"wing: converge on this coarser level first ({WING_MESHES})")),
        ("--max-steps", dict(type=int, default=80, help="wing: Newton steps at most per level")),
        ("--seed-batch", dict(type=int, default=8, help="wing: colour seeds per vmapped jvp of the preconditioner's "
                                                        "Jacobian build (fewer: less memory, slower)")),
        ("--model", dict(default="euler", choices=["euler", "rans", "laminar"],
                         help="airfoil: Euler (default), RANS with Spalart-Allmaras (SA-neg) or laminar "
                              "Navier-Stokes, on the blunt-trailing-edge RANS O-grids of Table 6.2")),
        ("--reynolds", dict(type=float, default=None, help="airfoil, rans/laminar: Reynolds number per chord")),
        ("--rtol", dict(type=float, default=1e-10, help="residual reduction to converge to")), _OUT("steady"))
    add("forced", _forced, "forced pitching (CT6): time spectral, or time accurate with --time-accurate",
        _CASE("ct6"), _MESH, ("--harmonics", dict(type=int, default=1, help="h ≥ 1: n = 2h+1 time instances")),
        ("--gcl", dict(action="store_true", help="GCL-consistent area rates (eq. 2.42)")),
        ("--alpha1", dict(type=float, default=None, help="override the pitch amplitude α₁ (deg, > 0)")),
        ("--rtol", dict(type=float, default=1e-10, help="residual reduction to converge to")),
        *_MODEL,
        ("--time-accurate", dict(action="store_true", help="BDF2 dual-time marching instead of the time-spectral solve")),
        ("--steps-per-period", dict(type=int, default=64, help="time-accurate: steps per period N")),
        ("--periods", dict(type=int, default=6, help="time-accurate: periods to march")),
        ("--step-rtol", dict(type=float, default=1e-6, help="time-accurate: residual reduction of each physical step")),
        ("--ta-start", dict(default="steady", choices=("steady", "time-spectral"),
                            help="time-accurate: start from the steady flow at α_m (BDF1 first step) or from the "
                                 "periodic time-spectral solution (--harmonics) on the same mesh (BDF2 history)")),
        ("--resume", dict(action="store_true", help="time-accurate: continue the march from <out>.checkpoint/ "
                                                    "(also to more --periods)")),
        ("--wing", dict(default=None, help="agard445.6: forced oscillation of the wing in one structural mode")),
        ("--mach", dict(type=float, default=None, help="wing: free-stream Mach number (default 0.954)")),
        ("--alpha", dict(type=float, default=None, help="wing: mean angle of attack (deg, default 0)")),
        ("--mode", dict(type=int, default=None, help="wing: the mode that moves, 1–5 (default 1: first bending)")),
        ("--amplitude", dict(type=float, default=None, help="wing: modal amplitude η̄ = η/b of that mode, > 0 "
                                                             "(default 0.01)")),
        ("--reduced-frequency", dict(type=float, default=None, help="wing: k = ωb/U∞, b the root semichord "
                                                                     "(default 0.1)")),
        ("--mode-file", dict(default=None, help="wing: mode table in the NASA 445.6-mode.dat format (default: the "
                                                "packaged AGARD 445.6 weakened model 3 table)")),
        ("--start-level", dict(default=None, help=f"wing: converge on this coarser level first ({WING_MESHES})")),
        _OUT("forced"))
    add("simulate", _simulate, "time-accurate aeroelastic response of a typical section (Newmark-β + BDF2)",
        _CASE("thomas-lco"), ("--mach", dict(type=float, default=None, help="free-stream Mach number (default: the case's)")),
        ("--vf", dict(type=float, default=None, help="speed index V_f = U∞/(b ω_α √μ) (required unless --start-from "
                                                     "gives it)")), _MESH,
        ("--dt", dict(type=float, default=0.0008, help="time step in seconds (with the case's ω_α, 100 rad/s in "
                                                       "Table 6.7: ω_α Δt = 100·dt)")),
        ("--periods", dict(type=float, default=60, help="duration in pitch natural periods 2π/ω_α")),
        ("--alpha0", dict(type=float, default=0.5, help="initial pitch perturbation (deg), section at rest")),
        ("--start-from", dict(default=None, metavar="STATE.npz", help="start from a time-spectral aeroelastic state "
                              "(an LCO point saved by `tsaero lco` in <out>.checkpoint/H<h>/point_*.npz) on the same "
                              "mesh instead of from rest; its V_f is the default --vf")),
        ("--step-rtol", dict(type=float, default=1e-6, help="residual reduction of each flow step")),
        ("--coupling-tol", dict(type=float, default=1e-8, help="fixed-point tolerance of the sub-iterations")),
        ("--gcl", dict(action="store_true", help="GCL-consistent area rates (eq. 2.42)")),
        ("--design", dict(default=None, metavar="DIR|design.json", help="march an optimized section: the design.json "
                          "of a `tsaero optimize` results folder (its shape, angle of attack)")), *_MODEL,
        ("--resume", dict(action="store_true", help="continue the march from <out>.checkpoint/ (also to more "
                                                    "--periods)")),
        _OUT("simulate"))
    add("flutter", _flutter, "one flutter/LCO point of a typical section (coupled Newton–Krylov)", _CASE("isogai"),
        ("--mach", dict(type=float, default=None, help="free-stream Mach number, 0 < M < 1 (default: the case's)")),
        _MESH, ("--amplitude-deg", dict(type=float, default=None, help="prescribed pitch magnitude |α₁| (deg, > 0)")),
        ("--instances", dict(type=int, default=3, help="odd number of time instances n = 2H+1 ≥ 3")),
        ("--warm-start-from", dict(type=float, default=None, metavar="M",
                                   help="solve at Mach M first, then warm-start the requested Mach from it (§3.2)")),
        ("--design", dict(default=None, metavar="DIR|design.json", help="section: the point of an optimized section, "
                          "the design.json of a `tsaero optimize` results folder (its shape, angle)")),
        _WARM, *_COUPLED, *_WING, _OUT("flutter"))
    add("flutter-boundary", _boundary, "flutter speed index over a Mach range (transonic dip)", _CASE("isogai"),
        ("--mach", dict(required=True, help="start:stop:step, ascending, e.g. 0.70:0.90:0.01")), _MESH,
        ("--amplitude-deg", dict(type=float, default=None, help="small prescribed pitch magnitude (deg)")),
        ("--instances", dict(type=int, default=3, help="odd number of time instances")), _WARM, *_ARCLENGTH,
        *_COUPLED, *_WING, *_cluster("contiguous Mach segments"), _OUT("flutter-boundary"))
    add("lco", _lco, "LCO curve |α₁|–V_f by continuation in amplitude", _CASE("thomas-lco"),
        ("--mach", dict(type=float, default=None, help="free-stream Mach number (default: the case's)")),
        ("--amplitude-deg", dict(default=None, help="start:stop:step (deg, > 0), e.g. 0.1:2.0:0.1 (a section)")),
        ("--harmonics", dict(default=None, help="comma list of harmonic counts H (n = 2H+1), e.g. 1,2,3 (default 1; "
                                                "a wing: one count, default 2)")), _MESH,
        ("--predictor", dict(default="secant", help="start of each continued point: secant (extrapolated through the "
                                                    "last two points) or rescale (the last point's motion rescaled)")),
        ("--flow-block", dict(default=None, help="the flow block of the preconditioner: full (each instance's own "
                                                 "first-order Jacobian, one LU; default up to 3 instances, and up "
                                                 "to 7 on the medium Euler grid) or spectral (their mean, with "
                                                 "--flow-corrections; default otherwise)")),
        ("--design", dict(default=None, metavar="DIR|design.json", help="section: the LCO curve of an optimized "
                          "section, the design.json of a `tsaero optimize` results folder (its shape, angle)")),
        ("--start-from", dict(default=None, metavar="STATE.npz", help="section: start the first curve from this "
                              "converged state on the same mesh (a sweep point, or an optimize run's "
                              "<out>.checkpoint/accepted_state.npz), rescaled to the first amplitude")),
        *_COUPLED, *_WING, *_cluster("harmonic counts' curves"), _OUT("lco"))
    add("adjoint", _adjoint, "coupled-adjoint gradients of V_f, mean C_l, mean C_d w.r.t. FFD shape variables and "
        "the angle of attack at an LCO point, with a finite-difference check (Tables 7.1–7.2)", _CASE("thomas-lco"),
        ("--mach", dict(type=float, default=0.825, help="free-stream Mach number, 0 < M < 1")),
        ("--mesh", dict(default="medium", help=MESHES)),
        ("--amplitude-deg", dict(type=float, default=0.1, help="prescribed pitch magnitude |α₁| (deg, > 0)")),
        ("--instances", dict(type=int, default=3, help="odd number of time instances n = 2H+1 ≥ 3")),
        ("--functions", dict(default="vf,cl_mean", help="comma list of vf, cl_mean, cd_mean")),
        ("--ffd", dict(type=int, default=8, help="FFD control points (even: a lower and an upper row)")), _LATTICE("box"),
        ("--verify-fd", dict(default=None, metavar="H1,H2,…", help="check against central differences of converged "
                             "coupled solves at these steps, e.g. 1e-5,1e-6,1e-7,1e-8")),
        ("--rtol", dict(type=float, default=1e-8, help="relative residual of the adjoint solves")),
        ("--warm-start-from", dict(type=float, default=None, metavar="M",
                                   help="solve the primal at Mach M first, then warm-start the requested Mach")),
        ("--start-from", dict(default=None, metavar="STATE.npz", help="a converged point of a sweep "
                              "(<out>.checkpoint/point_*.npz, same case, Mach, mesh, amplitude) instead of a new primal")),
        _OUT("adjoint"))
    add("optimize", _optimize, "LCO-speed shape optimization of a typical section (§7.1.3): max-vf (Table 7.3) or "
        "min-cd with V_f ≥ the baseline's", ("--problem", dict(default="max-vf", help="max-vf | min-cd")),
        _CASE("isogai"), ("--mach", dict(type=float, default=0.85, help="free-stream Mach number, 0 < M < 1")),
        ("--alpha", dict(type=float, default=3.77, help="baseline angle of attack (deg, 0–10)")),
        ("--amplitude-deg", dict(type=float, default=1.0, help="prescribed pitch magnitude |α₁| (deg, > 0)")),
        ("--instances", dict(type=int, default=3, help="odd number of time instances n = 2H+1 ≥ 3")),
        ("--mesh", dict(default="medium", help=MESHES)),
        ("--ffd", dict(type=int, default=16, help="FFD control points (even; LE and TE pairs tied)")), _LATTICE("body-fitted"),
        ("--cl", dict(type=float, default=0.3, help="mean C_l constraint (eq. 7.3)")),
        ("--max-passes", dict(type=int, default=30, help="move-limit passes of SLSQP (5 iterations each)")),
        ("--move", dict(type=float, default=0.1, help="initial move limit in scaled variables (0.01 c per FFD unit, "
                                                      "1° per angle unit)")),
        ("--warm-start-from", dict(type=float, default=None, metavar="M",
                                   help="solve the baseline at Mach M first, then warm-start the requested Mach")),
        ("--trim", dict(action="store_true",
                        help="start the optimizer at the angle that trims the mean C_l (α alone), not the baseline's")),
        ("--start-design", dict(default=None, metavar="RESULTS", help="start the optimizer at another optimize run's "
                                "design (its results folder or design.json; e.g. the coarse grid's optimum)")),
        ("--analysis-steps", dict(type=int, default=ANALYSIS_STEPS, metavar="N", help="Newton steps a design "
                                  "analysis may take inside the optimizer before it counts as failed "
                                  "(default %(default)s; 0: no cap)")),
        ("--supercritical-deg", dict(type=float, default=None, metavar="A", help="also solve each design at this "
                                     "larger amplitude and require V_f there ≥ V_f at --amplitude-deg (a rising, "
                                     "stable LCO branch)")),
        ("--flow-block", dict(default="spectral", help="the design analyses' flow block: spectral (default) or "
                              "full (each instance's own first-order Jacobian, one LU; fewer Newton steps on the "
                              "medium grid)")),
        ("--no-harmonic-check", dict(action="store_true", help="skip solving the optimum again with n + 2 "
                                     "instances (the check that its V_f holds with one more harmonic)")),
        ("--resume", dict(action="store_true", help="continue from <out>.checkpoint/")), _OUT("optimize"))
    from .eigen import cli as eig_cli

    eig_cli.add_parser(sub)
    return parser


def _option_error(parser, command: str, exc: Exception) -> str:
    """The error message with its leading field shown as the command's option where it has one."""
    msg = str(exc)
    m = re.match(r"([a-z_][a-z0-9_]*):", msg)
    if m:
        flag = "--" + m.group(1).replace("_", "-")
        sub = parser._subparsers._group_actions[0].choices[command]
        if any(flag in a.option_strings for a in sub._actions):
            msg = flag + msg[len(m.group(1)):]
    return msg


def print_result(result, as_json: bool, out: str | None):
    s = result.summary
    if as_json:
        json.dump(jsonable(s), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return
    for k in ("converged",) + SHOWN.get(s["analysis"], ()) + ("wall_time_s",):
        if k in s:
            print(f"{k:>26}: {s[k]}")
    if s.get("message"):
        print(f"{'message':>26}: {s['message']}")
    if result.comparison:
        print("\n" + result.table())
    if s["analysis"] in REPORTS:
        print("\n" + REPORTS[s["analysis"]](s))
    if out:
        console.print(f"results in {out}/")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if hasattr(args, "func"):  # eig-derivs: its own runner
            return int(args.func(args) or 0)
        from . import analyses

        result = args.run(args, analyses)
    except ValueError as exc:  # bad input: name the field, exit non-zero, write nothing
        print(f"tsaero {args.command}: error: {_option_error(parser, args.command, exc)}", file=sys.stderr)
        return 2
    except SolverError as exc:  # a solve the analysis could not go on without
        print(f"tsaero {args.command}: not converged: {exc}", file=sys.stderr)
        return 1
    print_result(result, args.json, getattr(args, "out", None) if not args.json else None)
    return 0 if result.converged else 1


if __name__ == "__main__":
    sys.exit(main())
