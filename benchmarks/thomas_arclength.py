"""V_f(M) of the Table 7.2 set-up (Thomas section of Table 6.7, 0.1°, n = 3) traced by pseudo-arclength
continuation in (state, Mach) from two converged sweep points towards the thesis's M = 0.825 (issue 10).

    .venv/bin/python benchmarks/thomas_arclength.py --mesh medium --start 0.815,0.82 --target 0.825 \
        [--from-sweep DIR.checkpoint] [--ds 1 --ds-max 10 --max-points 40]

The fixed-Mach warm start (§3.2) stalls at M = 0.825 on the medium grid (‖R‖ ≈ 3.5e-4, V_f ≈ 1.09). The trace
shows why: the branch turns vertical (a pair of folds) at M ≈ 0.8219 and climbs in V_f at almost constant Mach,
so no point near V_f ≈ 1.1 exists at 0.825 on our grid. Prints every continuation point (M, V_f, ω/ω_α, Newton
steps), the folds and, if the target is reached, V_f there beside the thesis's set-up; writes path.csv and
summary.json under --out.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.continuation import ContinuationError, branch_points, mach_arclength
from tsaero.aeroelastic.newton import CoupledNewtonKrylov
from tsaero.aeroelastic.sweeps import Checkpoint, flutter_boundary
from tsaero.aeroelastic.system import build_system
from tsaero.cases import THOMAS_LCO
from tsaero.io.results import jsonable
from tsaero.problem import ProblemDefinition

THESIS = dict(mach=0.825, amplitude_deg=0.1, instances=3, mesh="medium",
              note="Table 7.2 point; the thesis gives no V_f for it, only the gradients (|dV_f/dx| 0.03 … 2.0)")


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--start", default="0.815,0.82", help="the two Mach numbers of converged points to start from")
    ap.add_argument("--target", type=float, default=0.825)
    ap.add_argument("--from-sweep", default=None, help="a flutter-boundary checkpoint folder holding the two points")
    ap.add_argument("--ds", type=float, default=1.0)
    ap.add_argument("--ds-max", type=float, default=10.0)
    ap.add_argument("--max-points", type=int, default=40)
    ap.add_argument("--out", default="benchmarks/out/thomas_arclength")
    a = ap.parse_args(argv)
    machs = [float(m) for m in a.start.split(",")]
    system = build_system(THOMAS_LCO.section, ProblemDefinition.from_case(THOMAS_LCO, a.target, a.mesh), 3,
                          np.radians(0.1))
    solver = CoupledNewtonKrylov(rtol=1e-10)
    if a.from_sweep:
        ck = Checkpoint(a.from_sweep)
        pts = [(m, ck.state(f"{m:.4f}")) for m in machs]
        if any(q is None for _, q in pts):
            raise SystemExit(f"--from-sweep: no converged points {machs} in {a.from_sweep}")
    else:
        log(f"sweep {machs} on {a.mesh} (single-level warm starts)")
        pts = branch_points(flutter_boundary(system.at(mach=machs[0]), machs, solver, warm_start="single",
                                             progress=log))
    log(f"start: {[(m, round(float(q.vf), 5)) for m, q in pts]}")
    try:
        sol, rec = mach_arclength(system, pts, a.target, solver, ds=a.ds, ds_max=a.ds_max, max_points=a.max_points,
                                  progress=log)
        reached = dict(converged=sol.converged, vf=float(sol.value.vf), omega_ratio=float(sol.value.omega_ratio),
                       message=sol.message)
    except ContinuationError as exc:
        rec, reached = exc.record, dict(converged=False, message=str(exc))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "path.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["mach", "vf", "newton_steps", "ds"])
        for p in rec["points"]:
            w.writerow([p["mach"], p["vf"], p.get("newton_steps"), p.get("ds")])
    summary = dict(mesh=a.mesh, target=a.target, start=machs, points=rec["points"], folds=rec["folds"],
                   rejected=rec["rejected"], target_point=reached, thesis=THESIS)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    print(f"{'M':>10} {'V_f':>9} {'Newton':>6}")
    for p in rec["points"]:
        print(f"{p['mach']:>10.6f} {p['vf']:>9.5f} {p.get('newton_steps', ''):>6}")
    print("folds (M where the branch turned): " + (", ".join(f"{f['mach']:.6f} (V_f {f['vf']:.4f})"
                                                           for f in rec["folds"]) or "none"))
    print(f"target M = {a.target}: ours {reached.get('vf', 'not reached')} ({reached['message']}); thesis: "
          f"{THESIS['note']}")


if __name__ == "__main__":
    main()
