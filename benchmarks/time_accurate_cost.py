"""Cost of the time-accurate march against the time-spectral solve, CT6 medium (thesis Table 6.5).

    .venv/bin/python benchmarks/time_accurate_cost.py [--mesh medium] [--steps-per-period 256] [--steps 32]

Times TS1 twice in one process (the second is the compiled cost) and a short BDF2 march at N steps per period
from the steady start (4 steps to compile, then `--steps` timed); wall time per period = per-step time × N.
Run it alone on the machine: the ratio is what it is for. Writes benchmarks/out/time_accurate_cost_<mesh>.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import tsaero
from tsaero.analyses.flow import steady_start
from tsaero.cases import CT6
from tsaero.problem import ProblemDefinition
from tsaero.timeaccurate.dualtime import DualTimeStepper, step_solver

OUT = Path(__file__).resolve().parent / "out"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--steps-per-period", type=int, default=256)
    ap.add_argument("--steps", type=int, default=32, help="timed steps")
    ap.add_argument("--periods", type=int, default=4,
                    help="periods a steady-start march needs to be periodic (medium N = 128: the 4th period's max Cl "
                         "is within 0.02 %% of the periodic value)")
    a = ap.parse_args(argv)
    res = dict(mesh=a.mesh, steps_per_period=a.steps_per_period)
    for rep in (1, 2):
        t0 = time.perf_counter()
        s = tsaero.forced(CT6, a.mesh, 1)
        res[f"ts1_run{rep}_s"] = time.perf_counter() - t0
        print(f"TS1 {a.mesh} run {rep}: {res[f'ts1_run{rep}_s']:.1f} s (max Cl {s['max_cl']:.6f})", flush=True)
    # α about the mean angle, which is the free-stream angle of the problem (as in tsaero.forced_time_accurate)
    definition = ProblemDefinition.from_case(CT6, mesh=a.mesh)
    a1, om = np.radians(CT6.forcing.alpha_amplitude_deg), CT6.forcing.omega_flow(definition.mach)
    dt = 2 * np.pi / om / a.steps_per_period
    stepper = DualTimeStepper(definition.time_accurate(), dt, solver=step_solver(1e-6), reuse_preconditioner=8)
    stepper.start(steady_start(definition).value[0], 0.0, 0.0)
    for k in range(1, 5):
        stepper.step(a1 * np.sin(om * k * dt))
    t0, n0 = time.perf_counter(), stepper.stats["newton"]
    for k in range(5, 5 + a.steps):
        stepper.step(a1 * np.sin(om * k * dt))
    w = time.perf_counter() - t0
    res.update(ta_step_s=w / a.steps, ta_newton_per_step=(stepper.stats["newton"] - n0) / a.steps,
               ta_period_s=w / a.steps * a.steps_per_period, periods=a.periods)
    res["ratio"] = a.periods * res["ta_period_s"] / res["ts1_run2_s"]
    wt = CT6.reference["wall_time_s"].get(a.mesh, {})
    res["thesis_ratio"] = wt["TA"] / wt["TS1"] if wt else None
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"time_accurate_cost_{a.mesh}.json").write_text(json.dumps(res, indent=1))
    print(f"TA N={a.steps_per_period}: {res['ta_step_s']:.3f} s/step ({res['ta_newton_per_step']:.2f} Newton), "
          f"{res['ta_period_s']:.1f} s/period; {a.periods} periods / TS1 (compiled {res['ts1_run2_s']:.1f} s) = "
          f"{res['ratio']:.1f}×   thesis: {res['thesis_ratio'] and round(res['thesis_ratio'], 1)}×")


if __name__ == "__main__":
    sys.exit(main())
