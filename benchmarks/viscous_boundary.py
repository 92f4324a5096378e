"""Isogai case A: the viscous flutter boundary beside the inviscid one on the same level (thesis Fig. 6.13), each
warm-started point to point from M = 0.70 through the transonic dip and the steep rise past it.

    PYTHONPATH=src python benchmarks/viscous_boundary.py --mesh coarse

Each model's boundary is computed by `tsaero.flutter_boundary` into <out>/<model>_<mesh>/ (its checkpoints make a
rerun resume; a folder with a summary.json is read, not recomputed): RANS-SA with the arclength warm start (a point
the neighbour's warm start cannot reach is found by pseudo-arclength continuation in (state, Mach), Δs ≤ 1),
Euler with the single-level warm start. Prints V_f and ω/ω_α per Mach number for both models beside the thesis's
values, and writes <out>/figure_<mesh>/: summary.json, viscous_boundary.csv and viscous_boundary.png.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import tsaero
from tsaero.analyses import plots
from tsaero.cases import ISOGAI
from tsaero.io.results import ResultsFolder

MACHS = "0.70,0.72,0.74,0.76,0.78,0.80,0.82,0.83,0.84,0.845,0.85,0.852,0.854,0.856,0.858,0.86"
# the continuation's step controls of the measured run (the viscous rise past the dip is steep: V_f × 3 within 0.006
# in Mach on the coarse RANS grid); the defaults passed this Mach list too (benchmarks/README.md "Isogai viscous
# flutter boundary")
ARCLENGTH = dict(ds=0.5, ds_max=1.0, ds_min=0.01, max_points=80)


def boundary_of(model, mesh, machs, out):
    folder = out / f"{model}_{mesh}"
    if (folder / "summary.json").exists():
        return json.loads((folder / "summary.json").read_text())
    kw = dict(warm_start="arclength", arclength=ARCLENGTH) if model == "rans" else dict(warm_start="single")
    return tsaero.flutter_boundary(ISOGAI, machs, mesh, 0.5, 3, model=model, out=folder, progress=True, **kw).summary


def _line(row) -> str:
    """One Mach number: each model's V_f (the thesis's where it has one) and ω/ω_α; "—" where none converged."""
    cell = lambda x, spec: "—" if x is None else format(x, spec)  # noqa: E731
    return "  ".join([f"M = {row['mach']:.3f}"] + [
        f"{name} V_f {cell(row[f'vf_{m}'], '.5f')} (thesis {cell(row[f'vf_thesis_{m}'], '.2f')}), "
        f"ω/ω_α {cell(row[f'omega_ratio_{m}'], '.4f')}" for m, name in (("euler", "Euler"), ("rans", "RANS"))])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--mach", default=MACHS, help="comma list, ascending")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out" / "viscous_boundary"))
    args = ap.parse_args()
    out = Path(args.out)
    machs = [float(m) for m in args.mach.split(",")]
    summaries = {m: boundary_of(m, args.mesh, machs, out) for m in ("euler", "rans")}
    thesis = {"euler": ISOGAI.reference["vf"], "rans": ISOGAI.reference["viscous"]["vf"]}
    by_mach = {m: {round(p["mach"], 6): p for p in s["points"] if p["converged"]} for m, s in summaries.items()}
    rows = []
    for mach in machs:
        row = dict(mach=mach)
        for m in ("euler", "rans"):
            p = by_mach[m].get(round(mach, 6))
            row[f"vf_{m}"] = None if p is None else p["vf"]
            row[f"omega_ratio_{m}"] = None if p is None else p["omega_ratio"]
            row[f"vf_thesis_{m}"] = thesis[m].get(f"{mach:.2f}") if abs(mach - round(mach, 2)) < 1e-9 else None
        rows.append(row)
        print(_line(row), flush=True)
    for m, s in summaries.items():
        print(f"{m}: {s['n_converged']} of {len(s['points'])} points converged, minimum V_f {s['min_vf']:.5f} at "
              f"M = {s['min_vf_mach']}, {s['wall_time_s']:.0f} s")
    curves = {f"tsaero, {name}": tuple(zip(*sorted((k, p["vf"]) for k, p in by_mach[m].items())))
              for m, name in (("euler", "Euler"), ("rans", "RANS-SA"))}
    refs = {"thesis, Euler (§6.1.4, medium)": thesis["euler"], "thesis, RANS-SA (§6.1.4, coarse)": thesis["rans"]}
    with ResultsFolder(out / f"figure_{args.mesh}") as rf:
        rf.json("summary.json", dict(mesh=args.mesh, machs=machs, rows=rows, thesis=thesis,
                                     models={m: {k: s[k] for k in ("n_converged", "min_vf", "min_vf_mach",
                                                                   "wall_time_s", "warm_start", "arclength")
                                                 if k in s} for m, s in summaries.items()}))
        rf.csv("viscous_boundary.csv", list(rows[0]), [list(r.values()) for r in rows])
        plots.flutter_boundaries(rf.path("viscous_boundary.png"), curves, refs,
                                 f"Isogai case A, {args.mesh} level, n = 3, |α₁| = 0.5°: viscous beside inviscid "
                                 "(Fig. 6.13)")
    print(f"written {out / f'figure_{args.mesh}'}/ (summary.json, viscous_boundary.csv, viscous_boundary.png)")


if __name__ == "__main__":
    main()
