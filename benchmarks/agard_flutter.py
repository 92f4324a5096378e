"""AGARD 445.6 weakened model 3: coupled time-spectral flutter points beside Yates's experiment (thesis §6.2.2,
Fig. 6.20), with the wall time per point.

    .venv/bin/python benchmarks/agard_flutter.py --mesh coarse --mach 0.499,0.678,0.901,0.954 --modes 4

Each point starts on the tiny wing level from the k-method on the CFD's generalized aerodynamic matrices, then
goes level by level to --mesh (flow-only, then coupled Newton–Krylov on each). Writes one results folder per
point and benchmarks/out/agard_flutter/<mesh>_<modes>modes.json, and <mesh>_<modes>modes.png: V_f and ω/ω_α over M
of every level a point went through (Fig. 6.20 analogue, with the grid convergence) beside Yates; prints ours beside
the experiment. A point keeps its finished levels (<folder>.checkpoint/levels/): a rerun takes them.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import tsaero  # noqa: F401
from tsaero.analyses import plots
from tsaero.analyses.wing_flutter import wing_flutter, yates_flutter
from tsaero.io.results import jsonable


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", default="coarse")
    p.add_argument("--mach", default="0.499,0.678,0.901,0.954")
    p.add_argument("--modes", type=int, default=4)
    p.add_argument("--instances", type=int, default=3)
    p.add_argument("--out", default="benchmarks/out/agard_flutter")
    a = p.parse_args()
    yates = yates_flutter()
    rows = []
    for m in (float(v) for v in a.mach.split(",")):
        t0 = time.perf_counter()
        r = wing_flutter("agard445.6", m, a.mesh, a.modes, a.instances,
                         out=Path(a.out) / f"{a.mesh}_{a.modes}modes_M{m:.3f}", progress=True)
        s = r.summary
        ref = yates.get(m, {})
        rows.append(dict(mach=m, converged=s["converged"], vf=s.get("vf"), omega_ratio=s.get("omega_ratio"),
                         yates_vf=ref.get("vf"), yates_omega_ratio=ref.get("omega_ratio"),
                         wall_time_s=time.perf_counter() - t0, stages=s.get("stages")))
        print(f"M = {m:.3f}: V_f = {s.get('vf', float('nan')):.4f} (Yates {ref.get('vf', float('nan')):.4f}), "
              f"ω/ω_α = {s.get('omega_ratio', float('nan')):.4f} (Yates {ref.get('omega_ratio', float('nan')):.4f}), "
              f"{rows[-1]['wall_time_s']:.0f} s, {'converged' if s['converged'] else 'NOT converged'}", flush=True)
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / f"{a.mesh}_{a.modes}modes.json").write_text(json.dumps(jsonable(rows), indent=1))
    levels = {}
    for row in rows:
        for st in row["stages"] or []:
            levels.setdefault(st["level"], []).append(dict(mach=row["mach"], converged=st.get("converged"),
                                                           vf=st.get("vf"), omega_ratio=st.get("omega_ratio")))
    plots.wing_boundary(Path(a.out) / f"{a.mesh}_{a.modes}modes.png", {f"tsaero {lvl}": pts for lvl, pts in levels.items()},
                        yates, f"AGARD 445.6, {a.modes} modes, n = {a.instances}: levels up to {a.mesh}")


if __name__ == "__main__":
    main()
