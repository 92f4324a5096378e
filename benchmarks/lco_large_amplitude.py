"""Large-amplitude LCO points (issue: robust large-amplitude LCO): Thomas case, H = 3 (n = 7), coarse mesh.

    .venv/bin/python benchmarks/lco_large_amplitude.py --corrections 0,1,2 --precision double
    .venv/bin/python benchmarks/lco_large_amplitude.py --flow-block spectral,full --corrections 1 --precision single

1. The LCO curve is continued in amplitude up to --base-deg with the default flow block (checkpointed: a rerun
   reuses it).
2. From that state each flow-block variant (the mean block with c per-instance Jacobian corrections, or the full
   block with the `lco` settings LCO_FULL_BLOCK; LU precision; GMRES restart) continues over
   --large-deg; for every coupled Newton step we record the GMRES iterations and whether it hit the cap.
Prints a table (variant, amplitude, converged, Newton steps, GMRES per step, steps at the cap, wall time) and writes
summary.json and steps.csv.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.newton import CoupledNewtonKrylov
from tsaero.aeroelastic.sweeps import lco_curve
from tsaero.aeroelastic.system import build_system
from tsaero.analyses.aeroelastic import LCO_FULL_BLOCK
from tsaero.cases import THOMAS_LCO
from tsaero.io.results import jsonable
from tsaero.problem import ProblemDefinition


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def _floats(text):
    if ":" in text:
        a, b, c = (float(t) for t in text.split(":"))
        return list(np.round(np.arange(a, b + 0.5 * c, c), 6))
    return [float(t) for t in text.split(",") if t.strip()]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--harmonics", type=int, default=3)
    ap.add_argument("--base-deg", default="0.25:2.5:0.25", help="the continuation up to the large amplitudes")
    ap.add_argument("--large-deg", default="2.75,3.0")
    ap.add_argument("--corrections", default="0,2")
    ap.add_argument("--precision", default="double")
    ap.add_argument("--restart", default="30", help="comma list of GMRES restart lengths to compare")
    ap.add_argument("--flow-block", default="spectral", help="comma list of flow blocks: spectral (with the "
                                                              "corrections) | full (one LU of all instances)")
    ap.add_argument("--out", default="benchmarks/out/lco_large_amplitude")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    case = THOMAS_LCO
    n = 2 * args.harmonics + 1
    base, large = _floats(args.base_deg), _floats(args.large_deg)
    cap = CoupledNewtonKrylov().krylov[1]
    system = build_system(case.section, ProblemDefinition.from_case(case, None, args.mesh), n, np.radians(base[0]))
    cb = lambda h: log(f"    {h['step']:3d} ‖R‖ {h['residual']:.3e} GMRES {h['gmres']:3d} θ {h['step_length']:.2f} "  # noqa: E731
                       f"V_f {h['vf']:.5f} {h['time']:.1f} s")
    t0 = time.perf_counter()
    recs = lco_curve(system, base, solver=CoupledNewtonKrylov(rtol=1e-10, callback=cb),
                     checkpoint_dir=out / f"base_H{args.harmonics}_{args.mesh}", progress=log)
    t_base = time.perf_counter() - t0
    last = recs[-1]
    if not last["converged"]:
        log(f"the base continuation did not reach {base[-1]}°: {last['message']}")
        return 1
    start = last["state"]
    summary = dict(mesh=args.mesh, harmonics=args.harmonics, instances=n, gmres_cap=cap, base_deg=base,
                   base_time_s=t_base, base_vf=[r["vf"] for r in recs], runs={})
    rows = []
    variants = [(block, int(c), prec, int(m)) for block in args.flow_block.split(",")
                for c in (args.corrections.split(",") if block == "spectral" else ["0"])
                for prec in args.precision.split(",") for m in args.restart.split(",")]
    for block, c, prec, m in variants:
        name = (f"corrections={c}" if block == "spectral" else "full block") + f", {prec}, GMRES({m})"
        extra = {} if block == "spectral" else LCO_FULL_BLOCK
        solver = CoupledNewtonKrylov(rtol=1e-10, callback=cb, flow_corrections=c, krylov=(m, cap),
                                     flow_time_coupling=block, **dict(extra, flow_precision=prec))
        sysl = system.at(amplitude=np.radians(base[-1]))
        log(f"{name}: continuing from {base[-1]}° over {large}")
        t0 = time.perf_counter()
        rl = lco_curve(sysl, large, solver=solver, start_state=start, progress=log)
        runs = []
        for r in rl:
            g = [h["gmres"] for h in r["history"][1:]]
            runs.append(dict(amplitude_deg=r["amplitude_deg"], converged=r["converged"], vf=r["vf"],
                             newton_steps=r["newton_steps"], gmres=g, at_cap=int(sum(x >= cap for x in g)),
                             wall_time_s=r["wall_time_s"], newton_time_s=r["newton_time_s"], message=r["message"]))
            for k, x in enumerate(g, 1):
                rows.append([name, r["amplitude_deg"], k, x, x >= cap])
        summary["runs"][name] = dict(points=runs, wall_time_s=time.perf_counter() - t0)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    with open(out / "steps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "amplitude_deg", "newton_step", "gmres", "at_cap"])
        w.writerows(rows)
    print(f"\nThomas LCO, {args.mesh}, H = {args.harmonics} (n = {n}), from {base[-1]}° (base curve {t_base:.0f} s); "
          f"GMRES cap {cap}")
    ref = case.reference["simulate"]
    at_ref = [r["vf"] for a, r in zip(base, recs) if abs(a - ref["alpha1_deg"]) < 1e-9 and r["converged"]]
    if at_ref:
        print(f"V_f at |α₁| = {ref['alpha1_deg']}° on the base curve: ours {at_ref[0]:.4f} ({args.mesh}), thesis "
              f"{ref['vf']} ({ref['source']})")
    print(f"{'variant':<24} {'|α₁|°':>6} {'conv':>5} {'V_f':>8} {'steps':>5} {'at cap':>6} {'Newton s':>8}  GMRES per step")
    for name, run in summary["runs"].items():
        for p in run["points"]:
            print(f"{name:<24} {p['amplitude_deg']:6.2f} {str(p['converged']):>5} {p['vf']:8.5f} {p['newton_steps']:5d} "
                  f"{p['at_cap']:6d} {p['newton_time_s']:8.1f}  {p['gmres']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
