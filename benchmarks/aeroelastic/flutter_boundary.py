"""Isogai flutter boundary over Mach (thesis §6.1.3, Fig. 6.13): the transonic dip, minimum V_f and its Mach.

    .venv/bin/python benchmarks/aeroelastic/flutter_boundary.py --mesh coarse --mach 0.70:0.90:0.01

Runs `tsaero flutter-boundary` (resumable: rerun after an interruption and it continues from its checkpoint) and
prints our minimum beside the thesis's description.
"""
import sys
from pathlib import Path

from _cli import add_start_options, run

from tsaero.cases import ISOGAI


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--mach", default="0.70:0.90:0.01")
    ap.add_argument("--amplitude-deg", default="0.1")
    add_start_options(ap)
    args = ap.parse_args(argv)
    out = Path(f"benchmarks/out/flutter_boundary_{args.mesh}")
    cmd = ["flutter-boundary", "--case", "isogai", "--mesh", args.mesh, "--mach", args.mach,
           "--amplitude-deg", args.amplitude_deg]
    rc, s = run(cmd, args, out)
    print(f"{'Mach':>6} {'V_f':>8} {'ω/ω_α':>8} {'conv':>5}")
    for p in s["points"]:
        print(f"{p['mach']:>6.3f} {p['vf']:>8.4f} {p['omega_ratio']:>8.4f} {str(p['converged']):>5}")
    print(f"minimum V_f = {s['min_vf']} at M = {s['min_vf_mach']} ({args.mesh})")
    print(f"thesis: V_f(0.70) = 1.32, V_f(0.83) = 0.56 (medium, 0.5°); {ISOGAI.reference['boundary']}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
