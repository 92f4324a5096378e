"""Steady NACA 0012, M = 0.8, α = 1.25°: grid study on the coarse/medium/fine O-grids with Richardson extrapolation.

Published Euler values for this classic case (AGARD AR-211 and later fine-grid studies) lie near Cl ≈ 0.35–0.36,
Cd ≈ 0.022–0.023. Prints our numbers beside them and writes benchmarks/out/steady_naca0012/.

    .venv/bin/python benchmarks/steady_naca0012.py [--farfield vortex|characteristic] [--levels coarse,medium,fine]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import tsaero

REFERENCE = {"cl": (0.35, 0.36), "cd": (0.022, 0.023)}


def richardson(f1, f2, f3, r=2.0):
    """Extrapolated value and observed order from fine (f1), medium (f2), coarse (f3) on nested grids."""
    p = np.log(abs((f3 - f2) / (f2 - f1))) / np.log(r) if f2 != f1 else float("nan")
    return f1 + (f1 - f2) / (r**p - 1.0), p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--farfield", default="vortex", choices=["vortex", "characteristic"])
    ap.add_argument("--levels", default="coarse,medium,fine")
    args = ap.parse_args()
    out = Path(__file__).parent / "out" / f"steady_naca0012_{args.farfield}"
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for level in args.levels.split(","):
        t0 = time.perf_counter()
        s = tsaero.steady("naca0012", 0.8, 1.25, level, farfield=args.farfield, out=out / level,
                          progress=lambda m: print(m, file=sys.stderr) if m.startswith("level") else None).summary
        rows.append(dict(level=level, grid=s["grid"], cl=s["cl"], cd=s["cd"], cm=s["cm"], converged=s["converged"],
                         orders=s["orders_of_reduction"], wall_time_s=time.perf_counter() - t0,
                         stages=[(st["level"], st["steps"], round(st["wall_time"], 1)) for st in s["stages"]]))
        print(f"{level:>7} {s['grid']}: Cl {s['cl']:.5f}  Cd {s['cd']:.5f}  Cm {s['cm']:.5f}  "
              f"converged {s['converged']} ({s['orders_of_reduction']:.1f} orders)  {rows[-1]['wall_time_s']:.1f} s")
    result = dict(case="NACA 0012 M=0.8 alpha=1.25 deg, Euler", farfield=args.farfield, meshes=rows,
                  reference=REFERENCE)
    if len(rows) == 3:
        ext = {k: richardson(rows[2][k], rows[1][k], rows[0][k]) for k in ("cl", "cd", "cm")}
        result["richardson"] = {k: dict(value=v[0], observed_order=v[1]) for k, v in ext.items()}
        print(f"{'Richardson':>7}: Cl {ext['cl'][0]:.5f} (p={ext['cl'][1]:.2f})  Cd {ext['cd'][0]:.5f} "
              f"(p={ext['cd'][1]:.2f})  Cm {ext['cm'][0]:.5f} (p={ext['cm'][1]:.2f})")
        fine_cl = rows[2]["cl"]
        result["fine_cl_error_vs_0.355"] = fine_cl / 0.355 - 1.0
    print(f"published: Cl {REFERENCE['cl'][0]}–{REFERENCE['cl'][1]}, Cd {REFERENCE['cd'][0]}–{REFERENCE['cd'][1]}")
    (out / "grid_study.json").write_text(json.dumps(result, indent=2))
    print(f"written {out / 'grid_study.json'}")


if __name__ == "__main__":
    main()
