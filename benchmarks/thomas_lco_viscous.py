"""Thomas LCO section (Table 6.7, M = 0.8): the LCO curves |α₁|–V_f with RANS-SA beside the Euler ones on the same
level (thesis Figs. 6.7 and 6.8), by continuation in amplitude with 1–3 harmonics.

    PYTHONPATH=src python benchmarks/thomas_lco_viscous.py --mesh coarse --amplitudes 0.25:2.0:0.25 --harmonics 1,2,3

Each model's curves are computed by `tsaero.lco` into <out>/<model>_<mesh>/ (its checkpoints make a rerun resume;
a folder with a summary.json is read, not recomputed). Prints V_f and ω/ω_α per amplitude for both models and the
viscous change, and writes <out>/thomas_lco_<mesh>.csv and .png (both models, every H, on one pair of axes).
"""
from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

import tsaero
from tsaero.cases import THOMAS_LCO

MODELS = ("euler", "rans")


def _floats(text):
    if ":" in text:
        a, b, c = (float(t) for t in text.split(":"))
        return list(np.round(np.arange(a, b + 0.5 * c, c), 6))
    return [float(t) for t in text.split(",") if t.strip()]


def curves_of(model, mesh, amplitudes, harmonics, out):
    folder = out / f"{model}_{mesh}"
    if (folder / "summary.json").exists():
        return json.loads((folder / "summary.json").read_text())
    return tsaero.lco(THOMAS_LCO, 0.8, amplitudes, harmonics, mesh, model=model, out=folder, progress=True).summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--amplitudes", default="0.25:2.0:0.25")
    ap.add_argument("--harmonics", default="1,2,3")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out" / "thomas_lco_viscous"))
    args = ap.parse_args()
    out = Path(args.out)
    amplitudes, harmonics = _floats(args.amplitudes), [int(h) for h in args.harmonics.split(",")]
    summaries = {m: curves_of(m, args.mesh, amplitudes, harmonics, out) for m in MODELS}
    rows = []
    for H in harmonics:
        # amplitudes as keys to 1e-6°: a range's points carry float round-off (0.7500000000000001)
        by_amp = {m: {round(r["amplitude_deg"], 6): r for r in summaries[m]["curves"].get(str(H), [])}
                  for m in MODELS}
        for a in amplitudes:
            e, v = by_amp["euler"].get(round(a, 6)), by_amp["rans"].get(round(a, 6))
            row = dict(harmonics=H, amplitude_deg=a)
            for m, r in (("euler", e), ("rans", v)):
                ok = r is not None and r["converged"]
                row[f"vf_{m}"] = r["vf"] if ok else None
                row[f"omega_ratio_{m}"] = r["omega_ratio"] if ok else None
            row["vf_change_pct"] = (100 * (row["vf_rans"] / row["vf_euler"] - 1)
                                    if row["vf_rans"] is not None and row["vf_euler"] is not None else None)
            rows.append(row)

            def fmt(x, w=".5f"):
                return "—" if x is None else format(x, w)
            print(f"H={H} |α₁|={a:5.2f}°  V_f Euler {fmt(row['vf_euler'])}  RANS {fmt(row['vf_rans'])}  "
                  f"({fmt(row['vf_change_pct'], '+.2f')} %)  ω/ω_α Euler {fmt(row['omega_ratio_euler'], '.4f')}  "
                  f"RANS {fmt(row['omega_ratio_rans'], '.4f')}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    table = out / f"thomas_lco_{args.mesh}.csv"
    with open(table, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for m, style in (("euler", "--"), ("rans", "-")):
        for H in harmonics:
            pts = [(r["vf"], r["amplitude_deg"], r["omega_ratio"]) for r in summaries[m]["curves"].get(str(H), [])
                   if r["converged"]]
            if not pts:
                continue
            vf, amp, om = np.array(pts).T
            label = f"{'RANS-SA' if m == 'rans' else 'Euler'}, H = {H}"
            axes[0].plot(vf, amp, style, marker="o", ms=3, label=label)
            axes[1].plot(vf, om, style, marker="o", ms=3, label=label)
    for ax, ylabel in zip(axes, ("|α₁| (deg)", "ω/ω_α")):
        ax.set_xlabel("V_f")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Thomas section, M = 0.8, {args.mesh} level: LCO curves, RANS-SA (Fig. 6.8) beside Euler "
                 "(Fig. 6.7)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / f"thomas_lco_{args.mesh}.png", dpi=120)
    print(f"written {table} and {table.with_suffix('.png')}")


if __name__ == "__main__":
    main()
