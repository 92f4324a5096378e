"""What the aeroelastic benchmark wrappers share: the starting-point options and the run of `tsaero`."""
import json

from tsaero.cli import main as tsaero_main


def add_start_options(ap):
    ap.add_argument("--vf", default=None, help="starting V_f (default: the linear estimate)")
    ap.add_argument("--omega-ratio", default=None, help="starting ω/ω_α (default: the estimate)")


def run(cmd, args, out):
    """Run `tsaero cmd` with the starting-point options of `args`; return (exit status, summary.json of `out`)."""
    if args.vf:
        cmd = cmd + ["--vf", args.vf]
    if args.omega_ratio:
        cmd = cmd + ["--omega-ratio", args.omega_ratio]
    rc = tsaero_main(cmd + ["--out", str(out)])
    return rc, json.loads((out / "summary.json").read_text())
