"""`tsaero steady` and `tsaero forced`."""
from __future__ import annotations


from rich.console import Console

from ..cases import FORCED_CASES, get_forced_case

console = Console(stderr=True)


def _progress(msg):
    console.print(msg, highlight=False)


def add_parser(sub):
    p = sub.add_parser("steady", help="steady Euler solution of an airfoil")
    p.add_argument("--airfoil", default="naca0012", help="naca0012 | naca64a010")
    p.add_argument("--mach", type=float, required=True, help="free-stream Mach number, 0 < M < 1")
    p.add_argument("--alpha", type=float, default=0.0, help="angle of attack (deg)")
    p.add_argument("--mesh", default="medium", help="tiny | coarse | medium | fine (Table 6.2)")
    p.add_argument("--farfield", default="vortex", choices=["vortex", "characteristic"],
                   help="far-field state: free stream with the point-vortex correction (default) or plain")
    p.add_argument("--rtol", type=float, default=1e-10, help="residual reduction to converge to")
    p.add_argument("--out", default="results/steady", help="results folder")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.set_defaults(func=run_steady_cmd)

    f = sub.add_parser("forced", help="time-spectral forced pitching (CT6)")
    f.add_argument("--case", default="ct6", help=f"one of: {', '.join(FORCED_CASES)}")
    f.add_argument("--mesh", default="coarse", help="tiny | coarse | medium | fine")
    f.add_argument("--harmonics", type=int, default=1, help="h ≥ 1: n = 2h+1 time instances")
    f.add_argument("--gcl", action="store_true", help="GCL-consistent area rates (eq. 2.42)")
    f.add_argument("--alpha1", type=float, default=None, help="override the pitch amplitude α₁ (deg, > 0)")
    f.add_argument("--rtol", type=float, default=1e-10, help="residual reduction to converge to")
    f.add_argument("--out", default="results/forced", help="results folder")
    f.add_argument("--json", action="store_true", help="print summary.json to stdout")
    f.set_defaults(func=run_forced_cmd)
    return f


def _mach(m):
    if not (0.0 < m < 1.0):
        raise ValueError(f"--mach must be in (0, 1) (subsonic free stream), got {m}")


def run_steady_cmd(args) -> int:
    from ..cli import print_summary
    from .analysis import run_steady

    _mach(args.mach)
    s = run_steady(args.airfoil, args.mach, args.alpha, args.mesh, out=args.out, farfield=args.farfield,
                   rtol=args.rtol, progress=_progress)
    print_summary(s, args.json, ("converged", "cl", "cd", "cm", "orders_of_reduction", "wall_time_s"))
    if not args.json:
        console.print(f"results in {args.out}/")
    return 0 if s["converged"] else 1


def run_forced_cmd(args) -> int:
    import dataclasses

    from ..cli import print_summary
    from .analysis import run_forced

    case = get_forced_case(args.case)
    if args.alpha1 is not None:
        case = dataclasses.replace(case, alpha_amplitude_deg=args.alpha1)
    s = run_forced(case, args.mesh, args.harmonics, out=args.out, gcl=args.gcl, rtol=args.rtol, progress=_progress)
    print_summary(s, args.json, ("converged", "max_cl", "max_cm", "reference", "orders_of_reduction", "wall_time_s"))
    if not args.json:
        console.print(f"results in {args.out}/")
    return 0 if s["converged"] else 1
