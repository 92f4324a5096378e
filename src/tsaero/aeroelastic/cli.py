"""`tsaero flutter`, `tsaero flutter-boundary` and `tsaero lco` (thesis §6.1.2–6.1.4)."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from rich.console import Console

console = Console(stderr=True)
MESHES = ("tiny", "coarse", "medium", "fine")


def _progress(msg):
    console.print(msg, highlight=False, markup=False)


def _step_cb(h):
    _progress(f"    Newton {h['step']:3d}  ‖R‖ {h['residual']:.3e}  GMRES {h['gmres']:3d}  θ {h['step_length']:.3f}  "
              f"V_f {h['vf']:.5f}  ω/ω_α {h['omega']:.5f}  {h['time']:.1f} s")


def _common(p, amplitude_default):
    p.add_argument("--case", default="isogai", help="isogai | thomas-lco | path to a .toml typical-section file")
    p.add_argument("--mesh", default="coarse", help="tiny | coarse | medium | fine")
    p.add_argument("--precond", default="direct", help="motion/CSD preconditioner: direct | schur | sps | none")
    p.add_argument("--diag-corr", type=float, default=0.0, help="diagonal correction ε_corr of eq. (3.14), ≥ 0")
    p.add_argument("--vf", type=float, default=None, help="starting V_f (default: linear Theodorsen estimate)")
    p.add_argument("--omega-ratio", type=float, default=None, help="starting ω/ω_α (default: the estimate)")
    p.add_argument("--rtol", type=float, default=1e-10, help="coupled residual reduction to converge to")
    p.add_argument("--max-steps", type=int, default=40, help="Newton steps per point")
    p.add_argument("--flow-refresh", type=int, default=10,
                   help="rebuild the flow preconditioner block every k Newton steps (and when GMRES needs > 30)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    return p


def _warm_start_arg(p):
    p.add_argument("--warm-start", default="two-level",
                   help="how a point starts from its neighbour (§3.2): 'single' = flow-only solve + coupled solve on "
                        "this grid; 'two-level' = the same on the next coarser nested grid first, its change carried "
                        "up (fewer fine-grid steps; the same as 'single' on the tiny grid)")


def add_parser(sub):
    f = _common(sub.add_parser("flutter", help="one flutter/LCO point of a typical section (coupled Newton–Krylov)"), 0.5)
    f.add_argument("--mach", type=float, required=True, help="free-stream Mach number, 0 < M < 1")
    f.add_argument("--amplitude-deg", type=float, default=None, help="prescribed pitch magnitude |α₁| (deg, > 0)")
    f.add_argument("--instances", type=int, default=3, help="odd number of time instances n = 2H+1 ≥ 3")
    f.add_argument("--warm-start-from", type=float, default=None, metavar="M",
                   help="solve at Mach M first, then warm-start the requested Mach from it (§3.2)")
    f.add_argument("--out", default="results/flutter", help="results folder")
    _warm_start_arg(f)
    f.set_defaults(func=run_flutter_cmd)
    f.set_defaults(precond_list=True)

    b = _common(sub.add_parser("flutter-boundary", help="flutter speed index over a Mach range (transonic dip)"), 0.1)
    b.add_argument("--mach", required=True, help="start:stop:step, ascending, e.g. 0.70:0.90:0.01")
    b.add_argument("--amplitude-deg", type=float, default=None, help="small prescribed pitch magnitude (deg)")
    b.add_argument("--instances", type=int, default=3, help="odd number of time instances")
    b.add_argument("--out", default="results/flutter-boundary", help="results folder")
    _warm_start_arg(b)
    b.set_defaults(func=run_boundary_cmd)

    lc = _common(sub.add_parser("lco", help="LCO curve |α₁|–V_f by continuation in amplitude"), 0.5)
    lc.add_argument("--mach", type=float, default=None, help="free-stream Mach number (default: the case's)")
    lc.add_argument("--amplitude-deg", required=True, help="start:stop:step (deg, > 0), e.g. 0.1:2.0:0.1")
    lc.add_argument("--harmonics", default="1", help="comma list of harmonic counts H (n = 2H+1), e.g. 1,2,3")
    lc.add_argument("--out", default="results/lco", help="results folder")
    lc.set_defaults(func=run_lco_cmd)
    return lc


def run(args):  # every parser sets its own func
    raise NotImplementedError


# ---------------------------------------------------------------- parsing helpers
def parse_range(text: str, field: str, positive: bool = False):
    parts = str(text).split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{field}: expected a number or start:stop:step, got {text!r}") from None
    if len(vals) == 1:
        out = vals
    elif len(vals) == 3:
        a, b, s = vals
        if s <= 0:
            raise ValueError(f"{field}: the step must be > 0, got {text!r}")
        if b < a:
            raise ValueError(f"{field}: the range {text!r} is in the wrong order (start > stop)")
        m = int(np.floor((b - a) / s + 1e-9))
        out = [round(a + i * s, 10) for i in range(m + 1)]
    else:
        raise ValueError(f"{field}: expected a number or start:stop:step, got {text!r}")
    if positive and any(v <= 0 for v in out):
        raise ValueError(f"{field}: values must be > 0, got {text!r}")
    return out


def _mach(m, field="--mach"):
    if not (0.0 < m < 1.0):
        raise ValueError(f"{field} must be in (0, 1), got {m}")


def _instances(n):
    if n < 3 or n % 2 == 0:
        raise ValueError(f"--instances must be odd and ≥ 3 (n = 2H+1; even counts are not supported), got {n}")


def _amplitude(a, field="--amplitude-deg"):
    if a is None or not (a > 0):
        raise ValueError(f"{field} must be > 0 (deg), got {a}")


def _preconds(text):
    from .newton import PRECONDITIONERS

    names = [s.strip() for s in str(text).split(",") if s.strip()]
    for n in names:
        if n not in PRECONDITIONERS:
            raise ValueError(f"--precond: must be one of {', '.join(PRECONDITIONERS)} (comma list allowed), got {n!r}")
    return names


def _solver(args, precond):
    from .newton import CoupledNewtonKrylov

    if args.diag_corr < 0:
        raise ValueError(f"--diag-corr must be ≥ 0, got {args.diag_corr}")
    if args.max_steps < 1:
        raise ValueError(f"--max-steps must be ≥ 1, got {args.max_steps}")
    if not (args.rtol > 0):
        raise ValueError(f"--rtol must be > 0, got {args.rtol}")
    if args.flow_refresh < 1:
        raise ValueError(f"--flow-refresh must be ≥ 1, got {args.flow_refresh}")
    return CoupledNewtonKrylov(rtol=args.rtol, precond=precond, diagonal_correction=args.diag_corr,
                               max_steps=args.max_steps, flow_refresh_every=args.flow_refresh, callback=_step_cb)


def _mesh(level):
    if level not in MESHES:
        raise ValueError(f"--mesh: unknown level {level!r}; allowed: {', '.join(MESHES)}")


def _start(args):
    if args.vf is not None and not args.vf > 0:
        raise ValueError(f"--vf must be > 0, got {args.vf}")
    if args.omega_ratio is not None and not args.omega_ratio > 0:
        raise ValueError(f"--omega-ratio must be > 0, got {args.omega_ratio}")


# ---------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_convergence(path, runs: dict, title, reference: dict | None = None):
    """‖R‖ per Newton step and per cumulative GMRES iteration; each history is divided by its first residual, or by
    ``reference[name]`` where given (to draw runs that start from different states on one scale)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name, hist in runs.items():
        r = np.array([h["residual"] for h in hist])
        r0 = (reference or {}).get(name, r[0])
        ax[0].semilogy(np.arange(len(r)), r / r0, "o-", ms=3, label=name)
        ax[1].semilogy(np.cumsum([h["gmres"] for h in hist]), r / r0, "o-", ms=3, label=name)
    ax[0].set_xlabel("Newton step")
    ax[1].set_xlabel("cumulative GMRES iterations")
    for a in ax:
        a.set_ylabel("‖R‖/‖R₀‖")
        a.grid(True, which="both", alpha=0.3)
        a.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def curve_points(recs, key):
    """The (V_f, key) pairs of the converged points only: a non-converged point never joins a curve."""
    ok = [r for r in recs if r.get("converged")]
    return np.array([r["vf"] for r in ok]), np.array([r[key] for r in ok])


def plot_boundary(path, recs, reference, title):
    plt = _plt()
    vf, mach = curve_points(recs, "mach")
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if vf.size:
        ax.plot(mach, vf, "o-", label="tsaero (converged points)")
    bad = [r for r in recs if not r["converged"]]
    for r in bad:
        ax.axvline(r["mach"], color="r", alpha=0.2)
    ref = (reference or {}).get("vf", {})
    if ref:
        ax.plot([float(k) for k in ref], list(ref.values()), "ks", label="thesis §6.1.4 (medium)")
    ax.set_xlabel("Mach number")
    ax.set_ylabel("flutter speed index V_f")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title + (f" ({len(bad)} not converged: red lines)" if bad else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_lco(path_alpha, path_omega, curves: dict, title):
    plt = _plt()
    for path, key, ylabel in ((path_alpha, "amplitude_deg", "|α₁| (deg)"), (path_omega, "omega_ratio", "ω/ω_α")):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for H, recs in curves.items():
            x, y = curve_points(recs, key)
            if x.size:
                ax.plot(x, y, "o-", ms=3, label=f"TS, {H} harmonic(s)")
        ax.set_xlabel("V_f")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend()
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


# ---------------------------------------------------------------- commands
def run_flutter_cmd(args) -> int:
    from ..cli import print_summary
    from ..io import ResultsFolder
    from ..mesh import make_ogrid
    from .cases import get_case
    from .newton import CoupledProblem
    from .sweeps import check_warm_start, first_start, point_record, solve_point, two_level_warm_start
    from .system import build_system

    case = get_case(args.case)
    _mach(args.mach)
    _mesh(args.mesh)
    _instances(args.instances)
    amp = args.amplitude_deg if args.amplitude_deg is not None else case.defaults.get("amplitude_deg", 0.5)
    _amplitude(amp)
    _start(args)
    preconds = _preconds(args.precond)
    check_warm_start(args.warm_start, "--warm-start")
    if args.warm_start_from is not None:
        _mach(args.warm_start_from, "--warm-start-from")
    t0 = time.perf_counter()
    grid = make_ogrid(case.section.airfoil, args.mesh)
    target = build_system(case.section, args.mach, grid, args.instances, np.radians(amp))
    summary = dict(analysis="flutter", case=case.section.name, mesh=args.mesh, grid=[grid.ni, grid.nj],
                   mach=args.mach, amplitude_deg=amp, instances=args.instances, reference=case.reference,
                   warm_start=args.warm_start if args.warm_start_from is not None else None)
    if args.warm_start_from is not None:
        prev = build_system(case.section, args.warm_start_from, grid, args.instances, np.radians(amp))
        q0, info = first_start(prev, args.vf, args.omega_ratio, _solver(args, preconds[0]), _progress)
        _progress(f"warm-start point M = {args.warm_start_from}")
        sol_prev, _ = solve_point(prev, q0, _solver(args, preconds[0]), progress=_progress)
        summary["warm_start_point"] = point_record(prev, sol_prev, dict(start=info))
        if not sol_prev.converged:
            raise_msg = f"the warm-start point M = {args.warm_start_from} did not converge: {sol_prev.message}"
            _progress(raise_msg)
        start, info = sol_prev.value, dict(method=f"warm start from M = {args.warm_start_from} (§3.2)")
        if args.warm_start == "two-level":
            start, tl = two_level_warm_start(start, target, _solver(args, preconds[0]), progress=_progress)
            info = dict(tl, method=f"{info['method']}, {tl['method']}")
    else:
        start, info = first_start(target, args.vf, args.omega_ratio, _solver(args, preconds[0]), _progress)
    runs = {}
    problem = CoupledProblem(target)
    for pc in preconds:
        _progress(f"M = {args.mach}: precond {pc}")
        sol, _ = solve_point(target, start, _solver(args, pc), problem=problem, progress=_progress)
        rec = point_record(target, sol, dict(start=info, precond=pc))
        runs[pc] = rec
        _progress(f"  {pc}: {sol.message}; V_f = {rec['vf']:.5f}, ω/ω_α = {rec['omega_ratio']:.5f}, "
                  f"{rec['newton_steps']} steps, {rec['gmres_total']} GMRES, {rec['wall_time_s']:.1f} s")
    main = runs[preconds[0]]
    summary.update(vf=main["vf"], omega_ratio=main["omega_ratio"], reduced_frequency=main["reduced_frequency"],
                   converged=main["converged"], message=main["message"], newton_steps=main["newton_steps"],
                   gmres_total=main["gmres_total"], wall_time_s=time.perf_counter() - t0, point=main,
                   preconditioners={k: {kk: v[kk] for kk in ("converged", "vf", "omega_ratio", "newton_steps",
                                                             "gmres_total", "orders", "wall_time_s", "newton_time_s",
                                                             "history")} for k, v in runs.items()})
    with ResultsFolder(args.out) as rf:
        rf.json("summary.json", summary)
        rf.csv("convergence.csv", ["precond", "step", "residual", "gmres", "step_length", "vf", "omega_ratio", "time_s"],
               [(k, h["step"], h["residual"], h["gmres"], h["step_length"], h["vf"], h["omega"], h["time"])
                for k, v in runs.items() for h in v["history"]])
        plot_convergence(rf.path("convergence.png"), {k: v["history"] for k, v in runs.items()},
                         f"{case.section.name}, M = {args.mach}, {args.mesh}, n = {args.instances}, |α₁| = {amp}°")
    print_summary(summary, args.json, ("converged", "vf", "omega_ratio", "newton_steps", "gmres_total", "wall_time_s"))
    if not args.json:
        console.print(f"results in {args.out}/")
    return 0 if main["converged"] else 1


def run_boundary_cmd(args) -> int:
    from ..cli import print_summary
    from ..io import ResultsFolder
    from ..mesh import make_ogrid
    from .cases import get_case
    from .sweeps import check_warm_start, flutter_boundary

    case = get_case(args.case)
    machs = parse_range(args.mach, "--mach")
    for m in machs:
        _mach(m)
    _mesh(args.mesh)
    _instances(args.instances)
    amp = args.amplitude_deg if args.amplitude_deg is not None else case.defaults.get("boundary_amplitude_deg", 0.1)
    _amplitude(amp)
    _start(args)
    check_warm_start(args.warm_start, "--warm-start")
    pc = _preconds(args.precond)[0]
    t0 = time.perf_counter()
    grid = make_ogrid(case.section.airfoil, args.mesh)
    ck = Path(str(args.out).rstrip("/") + ".checkpoint")
    recs = flutter_boundary(case.section, machs, grid, args.instances, amp, solver=_solver(args, pc),
                            checkpoint_dir=ck, vf=args.vf, omega=args.omega_ratio, progress=_progress,
                            warm_start=args.warm_start)
    ok = [r for r in recs if r["converged"]]
    best = min(ok, key=lambda r: r["vf"]) if ok else None
    summary = dict(analysis="flutter-boundary", case=case.section.name, mesh=args.mesh, grid=[grid.ni, grid.nj],
                   amplitude_deg=amp, instances=args.instances, precond=pc, machs=machs, warm_start=args.warm_start,
                   converged=len(ok) == len(recs), n_converged=len(ok),
                   min_vf=best["vf"] if best else None, min_vf_mach=best["mach"] if best else None,
                   points=[{k: v for k, v in r.items() if k != "history"} for r in recs],
                   reference=case.reference, checkpoint=str(ck), wall_time_s=time.perf_counter() - t0)
    with ResultsFolder(args.out) as rf:
        rf.json("summary.json", summary)
        rf.csv("flutter_boundary.csv", ["mach", "vf", "omega_ratio", "reduced_frequency", "converged", "newton_steps",
                                        "gmres_total", "wall_time_s"],
               [(r["mach"], r["vf"], r["omega_ratio"], r["reduced_frequency"], r["converged"], r["newton_steps"],
                 r["gmres_total"], r["wall_time_s"]) for r in recs])
        plot_boundary(rf.path("flutter_boundary.png"), recs, case.reference,
                      f"{case.section.name}, {args.mesh}, n = {args.instances}, |α₁| = {amp}°")
    if best:
        console.print(f"minimum V_f = {best['vf']:.4f} at M = {best['mach']:.3f}")
    print_summary(summary, args.json, ("n_converged", "min_vf", "min_vf_mach", "wall_time_s"))
    return 0 if ok and len(ok) == len(recs) else 1


def run_lco_cmd(args) -> int:
    from ..cli import print_summary
    from ..io import ResultsFolder
    from ..mesh import make_ogrid
    from .cases import get_case
    from .sweeps import lco_curve

    case = get_case(args.case)
    mach = args.mach if args.mach is not None else case.defaults.get("mach")
    if mach is None:
        raise ValueError("--mach: the case gives no default Mach number; pass --mach")
    _mach(mach)
    amps = parse_range(args.amplitude_deg, "--amplitude-deg", positive=True)
    _mesh(args.mesh)
    _start(args)
    try:
        Hs = [int(h) for h in str(args.harmonics).split(",")]
    except ValueError:
        raise ValueError(f"--harmonics: expected a comma list of integers ≥ 1, got {args.harmonics!r}") from None
    if any(h < 1 for h in Hs):
        raise ValueError(f"--harmonics: harmonic counts must be ≥ 1, got {args.harmonics!r}")
    pc = _preconds(args.precond)[0]
    t0 = time.perf_counter()
    grid = make_ogrid(case.section.airfoil, args.mesh)
    curves, start = {}, None
    for H in sorted(Hs):
        n = 2 * H + 1
        ck = Path(str(args.out).rstrip("/") + f".checkpoint/H{H}")
        recs = lco_curve(case.section, mach, amps, grid, n, solver=_solver(args, pc), checkpoint_dir=ck,
                         vf=args.vf, omega=args.omega_ratio, start_state=start, progress=_progress)
        curves[H] = recs
        from .sweeps import Checkpoint

        first_ok = next((r for r in recs if r["converged"]), None)
        if first_ok is not None:
            start = Checkpoint(ck).state(first_ok["key"])
    summary = dict(analysis="lco", case=case.section.name, mesh=args.mesh, grid=[grid.ni, grid.nj], mach=mach,
                   amplitudes_deg=amps, harmonics=sorted(Hs), precond=pc,
                   converged=all(r["converged"] for rs in curves.values() for r in rs),
                   curves={str(H): [{k: v for k, v in r.items() if k != "history"} for r in rs] for H, rs in curves.items()},
                   reference=case.reference, wall_time_s=time.perf_counter() - t0)
    with ResultsFolder(args.out) as rf:
        rf.json("summary.json", summary)
        rf.csv("lco.csv", ["harmonics", "instances", "amplitude_deg", "vf", "omega_ratio", "plunge_amplitude",
                           "converged", "newton_steps", "gmres_total", "wall_time_s"],
               [(H, r["instances"], r["amplitude_deg"], r["vf"], r["omega_ratio"], r["plunge_amplitude"],
                 r["converged"], r["newton_steps"], r["gmres_total"], r["wall_time_s"]) for H, rs in curves.items()
                for r in rs])
        plot_lco(rf.path("lco_alpha_vf.png"), rf.path("lco_omega_vf.png"), curves,
                 f"{case.section.name}, M = {mach}, {args.mesh}")
    print_summary(summary, args.json, ("converged", "wall_time_s"))
    return 0 if summary["converged"] else 1
