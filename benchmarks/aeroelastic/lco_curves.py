"""Thomas et al.'s LCO case at M = 0.8 (thesis §6.1.2, Table 6.7, Fig. 6.7): |α₁|–V_f and ω–V_f with H = 1, 2, 3.

    .venv/bin/python benchmarks/aeroelastic/lco_curves.py --mesh coarse --amplitude-deg 0.1:2.0:0.1 --harmonics 1,2,3
"""
import sys
from pathlib import Path

from _cli import add_start_options, run

from tsaero.cases import THOMAS_LCO


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--amplitude-deg", default="0.1:2.0:0.1")
    ap.add_argument("--harmonics", default="1,2,3")
    add_start_options(ap)
    args = ap.parse_args(argv)
    out = Path(f"benchmarks/out/lco_thomas_{args.mesh}")
    cmd = ["lco", "--case", "thomas-lco", "--mach", "0.8", "--mesh", args.mesh, "--amplitude-deg", args.amplitude_deg,
           "--harmonics", args.harmonics]
    rc, s = run(cmd, args, out)
    for H, pts in s["curves"].items():
        print(f"H = {H}:")
        for p in pts:
            print(f"  |α₁| = {p['amplitude_deg']:.2f}°  V_f = {p['vf']:.4f}  ω/ω_α = {p['omega_ratio']:.4f}  "
                  f"converged = {p['converged']}")
    print(f"thesis: {THOMAS_LCO.reference['source']}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
