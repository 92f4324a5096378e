"""The time-spectral LCO curves (Fig. 6.7: Thomas case, M = 0.8, H = 1, 2, 3) checked by time-accurate runs.

Each `tsaero simulate --start-from <lco checkpoint>/H<h>/point_*.npz` run marches the coupled system (Newmark-β +
BDF2 dual time) at that point's V_f, from its periodic motion. The check: the pitch amplitude |α₁| the march holds
over its last cycles against the amplitude each time-spectral curve gives at that V_f (linear interpolation
between its converged points), within 2 % (issue 15). The thesis's Fig. 6.7 values are not in our copy, so no
thesis number stands beside ours.

    .venv/bin/python benchmarks/aeroelastic/lco_time_accurate_check.py \\
        --curves <lco out H1>,<lco out H2>,<lco out H3> --time-accurate <simulate out>,<simulate out> --out <out>
"""
import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from tsaero.analyses import plots

TOLERANCE = 0.02


def load_curves(folders):
    """{H: records} merged from `tsaero lco` results folders (their summary.json)."""
    curves = {}
    for f in folders:
        s = json.loads((Path(f) / "summary.json").read_text())
        for H, recs in s["curves"].items():
            curves[str(H)] = recs
    return dict(sorted(curves.items()))


def curve(recs):
    """A curve's converged points as (|α₁| in degrees, V_f) in amplitude order."""
    return sorted((r["amplitude_deg"], r["vf"]) for r in recs if r.get("converged"))


def amplitude_at(recs, vf):
    """|α₁| of a curve at V_f by linear interpolation along the curve (in amplitude order), None outside it;
    the first bracketing segment if the curve turns (a subcritical branch)."""
    pts = curve(recs)
    for (a0, v0), (a1, v1) in zip(pts, pts[1:]):
        if min(v0, v1) <= vf <= max(v0, v1) and v1 != v0:
            return a0 + (a1 - a0) * (vf - v0) / (v1 - v0)
    return None


def vf_at(recs, amplitude_deg):
    """V_f of a curve at |α₁| by linear interpolation in amplitude, None outside it."""
    pts = curve(recs)
    a, v = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    if amplitude_deg is None or not len(a) or not a[0] <= amplitude_deg <= a[-1]:
        return None
    return float(np.interp(amplitude_deg, a, v))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--curves", required=True, help="comma-separated `tsaero lco` results folders")
    ap.add_argument("--time-accurate", required=True, help="comma-separated `tsaero simulate` results folders")
    ap.add_argument("--out", default="benchmarks/out/lco_time_accurate_check")
    args = ap.parse_args(argv)
    curves = load_curves([p for p in args.curves.split(",") if p])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, ta_points = [], []
    for f in [p for p in args.time_accurate.split(",") if p]:
        s = json.loads((Path(f) / "summary.json").read_text())
        start = s.get("start") or {}
        a_ta, vf = s["alpha1_deg"], float(s["vf"])
        ta_points.append(dict(vf=vf, amplitude_deg=a_ta, omega_ratio=s["frequency_ratio"]))
        print(f"{f}: V_f = {vf:.5f}, started from H = {(start.get('instances', 0) - 1) // 2} at "
              f"{start.get('alpha1_deg')}°; {s['state']}, {s['steps']} steps ({s['periods']} pitch periods), "
              f"|α₁| = {a_ta}, ω/ω_α = {s['frequency_ratio']}, growth rate {s['growth_rate']}, "
              f"peak spread {s.get('peak_spread')}, {s['wall_time_s']:.0f} s")
        print(f"  last peaks (deg): {[round(p, 4) for p in s['peaks']['alpha_deg'][-6:]]}")
        for H, recs in curves.items():
            a_ts = amplitude_at(recs, vf)
            rel = None if a_ts is None or a_ta is None else (a_ta - a_ts) / a_ts
            # the same comparison the other way: the curve's V_f at the amplitude the march held (a flat curve
            # turns a small V_f difference into a large amplitude one)
            v_ts = vf_at(recs, a_ta)
            rel_vf = None if v_ts is None else (vf - v_ts) / v_ts
            rows.append(dict(run=str(f), vf=vf, ta_state=s["state"], ta_alpha1_deg=a_ta,
                             ta_omega_ratio=s["frequency_ratio"], ta_growth_rate=s["growth_rate"], harmonics=int(H),
                             ts_alpha1_deg=a_ts, relative_difference=rel, ts_vf_at_ta_amplitude=v_ts,
                             vf_relative_difference=rel_vf,
                             within_tolerance=None if rel is None else bool(abs(rel) <= TOLERANCE)))
            ts = "outside the curve" if a_ts is None else f"{a_ts:.4f}°"
            print(f"  H = {H}: TS |α₁| at this V_f {ts}" + ("" if rel is None else f", TA − TS {100 * rel:+.2f} %")
                  + ("" if rel_vf is None else f"; TS V_f at the TA amplitude {v_ts:.5f}, TA − TS {100 * rel_vf:+.3f} %"))
    with open(out / "check.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(dict(tolerance=TOLERANCE, rows=rows, time_accurate=ta_points,
                                                      curves=list(curves)), indent=1))
    plots.lco_curves(out / "lco_alpha_vf.png", out / "lco_omega_vf.png", curves,
                     "Thomas LCO, M = 0.8: time-spectral curves and time-accurate runs (cf. Fig. 6.7)", ta_points)
    print("thesis: Fig. 6.7 compares the same curves with time-accurate runs; its values are not in our copy, so no "
          "thesis number stands beside ours")
    print(f"results in {out}/")
    return 0 if all(r["within_tolerance"] for r in rows if r["within_tolerance"] is not None) else 1


if __name__ == "__main__":
    sys.exit(main())
