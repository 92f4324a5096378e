"""`tsaero simulate` (aeroelastic time marching) and `tsaero forced --time-accurate` (added to the flow CLI's
`forced` subcommand, whose own behaviour is unchanged without the flag)."""
from __future__ import annotations

from rich.console import Console

console = Console(stderr=True)


def add_parser(sub):
    forced = sub.choices.get("forced")
    if forced is not None:
        forced.add_argument("--time-accurate", action="store_true",
                            help="BDF2 dual-time marching instead of the time-spectral solve")
        forced.add_argument("--steps-per-period", type=int, default=64, help="time-accurate: steps per period N")
        forced.add_argument("--periods", type=int, default=6, help="time-accurate: periods to march")
        forced.add_argument("--step-rtol", type=float, default=1e-6,
                            help="time-accurate: residual reduction of each physical step")
        forced.add_argument("--ta-start", default="steady", choices=("steady", "time-spectral"),
                            help="time-accurate: start from the steady flow at α_m (BDF1 first step) or from the "
                                 "periodic time-spectral solution (--harmonics) on the same mesh (BDF2 history)")
        ts_func = forced.get_default("func")

        def forced_func(args):
            if getattr(args, "time_accurate", False):
                return run_forced_ta_cmd(args)
            return ts_func(args)

        forced.set_defaults(func=forced_func)

    p = sub.add_parser("simulate", help="time-accurate aeroelastic response of a typical section (Newmark-β + BDF2)")
    p.add_argument("--case", default="thomas-lco", help="thomas-lco | isogai (typical-section parameters)")
    p.add_argument("--mach", type=float, required=True, help="free-stream Mach number, 0 < M < 1")
    p.add_argument("--vf", type=float, default=None,
                   help="speed index V_f = U∞/(b ω_α √μ) (required unless --start-from gives it)")
    p.add_argument("--mesh", default="coarse", help="tiny | coarse | medium | fine")
    p.add_argument("--dt", type=float, default=0.0008,
                   help="time step in seconds with ω_α = 100 rad/s (Table 6.7): ω_α Δt = 100·dt")
    p.add_argument("--periods", type=float, default=60, help="duration in pitch natural periods 2π/ω_α")
    p.add_argument("--alpha0", type=float, default=0.5, help="initial pitch perturbation (deg), section at rest")
    p.add_argument("--start-from", default=None, metavar="STATE.npz",
                   help="start from a time-spectral aeroelastic state (e.g. an LCO point saved by `tsaero lco` in "
                        "<out>.checkpoint/H<h>/point_*.npz) on the same mesh instead of from rest; its V_f is the "
                        "default --vf")
    p.add_argument("--step-rtol", type=float, default=1e-6, help="residual reduction of each flow step")
    p.add_argument("--coupling-tol", type=float, default=1e-8, help="fixed-point tolerance of the sub-iterations")
    p.add_argument("--gcl", action="store_true", help="GCL-consistent area rates (eq. 2.42)")
    p.add_argument("--out", default="results/simulate", help="results folder")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.set_defaults(func=run_simulate_cmd)
    return p


def run(args):  # every parser here sets its own func
    raise NotImplementedError


def run_forced_ta_cmd(args) -> int:
    import dataclasses

    from ..cases import get_forced_case
    from ..cli import print_summary
    from .analysis import run_forced_time_accurate

    case = get_forced_case(args.case)
    if args.alpha1 is not None:
        case = dataclasses.replace(case, alpha_amplitude_deg=args.alpha1)
    out = args.out if args.out != "results/forced" else "results/forced_ta"
    s = run_forced_time_accurate(case, args.mesh, args.steps_per_period, args.periods, out=out, gcl=args.gcl,
                                 rtol=args.step_rtol, progress=True, start=args.ta_start,
                                 start_harmonics=args.harmonics)
    print_summary(s, args.json, ("converged", "max_cl", "max_cm", "last_period_max_cl_change", "reference",
                                 "newton_per_step", "wall_time_s", "wall_time_per_period_s"))
    if not args.json:
        console.print(f"results in {out}/")
    return 0 if s["converged"] else 1


def run_simulate_cmd(args) -> int:
    from ..cli import print_summary
    from .analysis import run_simulate
    from .newmark import get_section

    section = get_section(args.case)
    if not (args.dt > 0):
        raise ValueError(f"dt: time step must be > 0 s, got {args.dt}")
    state, vf = None, args.vf
    if args.start_from is not None:
        from pathlib import Path

        from ..aeroelastic.sweeps import load_state

        if not Path(args.start_from).is_file():
            raise ValueError(f"--start-from: no such state file {args.start_from!r}")
        state = load_state(args.start_from)
        if vf is None:
            vf = float(state.vf)
    if vf is None:
        raise ValueError("--vf: give the speed index V_f (> 0), or --start-from a state that carries one")
    s = run_simulate(section, args.mach, vf, args.mesh, args.dt * section.omega_alpha, args.periods,
                     alpha0_deg=args.alpha0, out=args.out, rtol=args.step_rtol, coupling_tol=args.coupling_tol,
                     gcl=args.gcl, progress=True, start_state=state, start_label=args.start_from)
    print_summary(s, args.json, ("state", "periodic", "alpha1_deg", "frequency_ratio", "growth_rate", "damping",
                                 "converged", "interrupted", "wall_time_s"))
    if not args.json:
        console.print(f"results in {args.out}/")
    return 0 if s["converged"] else 1
