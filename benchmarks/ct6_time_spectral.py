"""CT6 forced pitching (NACA 64A010, M = 0.796, α₁ = 1.01°, k = 0.202): time-spectral max Cl / Cm with 1–3
harmonics on the coarse and medium meshes, beside the thesis's Table 6.3 (and wall time beside Table 6.5).

    .venv/bin/python benchmarks/ct6_time_spectral.py [--meshes coarse,medium] [--harmonics 1,2,3]

Each finished case is written to benchmarks/out/ct6_time_spectral/<mesh>_ts<h>/ and skipped on a rerun (resume).
"""
import argparse
import json
from pathlib import Path

import tsaero
from tsaero.cases import CT6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default="coarse,medium")
    ap.add_argument("--harmonics", default="1,2,3")
    ap.add_argument("--gcl", action="store_true")
    args = ap.parse_args()
    root = Path(__file__).parent / "out" / ("ct6_time_spectral" + ("_gcl" if args.gcl else ""))
    rows = []
    for mesh in args.meshes.split(","):
        for h in (int(x) for x in args.harmonics.split(",")):
            out = root / f"{mesh}_ts{h}"
            if (out / "summary.json").exists():
                s = json.loads((out / "summary.json").read_text())
            else:
                s = tsaero.forced(CT6, mesh, h, gcl=args.gcl, out=out).summary
            ref = CT6.reference
            row = dict(mesh=mesh, harmonics=h, converged=s["converged"], orders=s["orders_of_reduction"],
                       max_cl=s["max_cl"], max_cm=s["max_cm"],
                       thesis_ts_cl=ref["max_cl"][mesh][f"TS{h}"], thesis_ta_cl=ref["max_cl"][mesh]["TA"],
                       thesis_ts_cm=ref["max_cm"][mesh][f"TS{h}"], thesis_ta_cm=ref["max_cm"][mesh]["TA"],
                       wall_time_s=s["wall_time_s"], thesis_wall_time_s=ref["wall_time_s"][mesh][f"TS{h}"])
            row["cl_vs_thesis_ta_pct"] = 100 * (row["max_cl"] / row["thesis_ta_cl"] - 1)
            row["cm_vs_thesis_ta_pct"] = 100 * (row["max_cm"] / row["thesis_ta_cm"] - 1)
            rows.append(row)
            print(f"{mesh:>6} TS{h}: max Cl {row['max_cl']:.6f} (thesis TS {row['thesis_ts_cl']:.6f}, TA "
                  f"{row['thesis_ta_cl']:.6f}: {row['cl_vs_thesis_ta_pct']:+.2f} %)  max Cm {row['max_cm']:.7f} "
                  f"(thesis TS {row['thesis_ts_cm']:.7f}, TA {row['thesis_ta_cm']:.7f}: "
                  f"{row['cm_vs_thesis_ta_pct']:+.2f} %)  {row['orders']:.1f} orders  {row['wall_time_s']:.1f} s "
                  f"(thesis {row['thesis_wall_time_s']} s)", flush=True)
    root.mkdir(parents=True, exist_ok=True)
    (root / "table_6_3.json").write_text(json.dumps(rows, indent=2))
    print(f"written {root / 'table_6_3.json'}")


if __name__ == "__main__":
    main()
