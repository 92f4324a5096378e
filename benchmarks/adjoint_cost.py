"""Cost of the coupled adjoint's products on one grid (issue 10, item 2): the jvp of the Newton solver, a vjp
that recomputes its forward pass per product, and the adjoint's vjp (`CoupledProblem.transpose_linearize`: the
forward pass and the Roe flux's per-face Jacobians stored once per adjoint solve, the transpose applied per
product).

    python benchmarks/adjoint_cost.py [--case isogai] [--mach 0.83] [--mesh medium] [--state point.npz] [--repeat 10]

Without --state the state is the case's free stream at the prescribed motion, perturbed by 1 % (the products'
cost does not depend on the values; a converged state costs a cold start first).

Writes results/bench_adjoint_cost.json. Timings are medians of `repeat` calls after one warm-up call (compile)."""
import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401  (float64)
from tsaero.aeroelastic.newton import CoupledNewtonKrylov, _coupled_vjp_linearization, coupled_residual
from tsaero.aeroelastic.sweeps import load_state
from tsaero.aeroelastic.system import build_system, initial_state
from tsaero.cases import CASES
from tsaero.problem import ProblemDefinition


def median_time(f, repeat):
    f()  # compile / warm
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--case", default="isogai", choices=sorted(CASES))
    ap.add_argument("--mach", type=float, default=0.83)
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--state", default=None)
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    case = CASES[a.case]
    system = build_system(case.section, ProblemDefinition.from_case(case, a.mach, a.mesh), a.instances,
                          np.radians(1.0))
    rng = np.random.default_rng(0)
    if a.state:
        q = load_state(a.state)
    else:
        q = initial_state(system, 0.6, 1.0)
        q = q._replace(flow=q.flow * (1 + 1e-2 * rng.standard_normal(q.flow.shape)))
    prob = CoupledNewtonKrylov().problem(system)
    x = jnp.asarray(prob.fl.flatten(q))
    x0 = prob.nodes0
    v, w = (jnp.asarray(rng.standard_normal(x.size)) for _ in range(2))
    res = dict(case=a.case, mach=a.mach, mesh=a.mesh, unknowns=int(x.size), cells=int(np.prod(system.flow.shape[2:])),
               instances=system.n, state=a.state or "perturbed free stream")
    res["residual_s"] = median_time(lambda: coupled_residual(system, x, x0), a.repeat)
    res["jvp_s"] = median_time(lambda: prob._residual_jvp(x, v, x0)[1], a.repeat)
    res["vjp_recompute_s"] = median_time(lambda: prob._vjp(x, w, x0), a.repeat)
    t = time.perf_counter()
    matvec = prob.transpose_linearize(x)
    matvec(w)
    res["vjp_stored_first_call_s"] = time.perf_counter() - t  # the linearization and both compilations
    res["vjp_linearization_s"] = median_time(lambda: _coupled_vjp_linearization(system, x, x0), 3)
    res["vjp_stored_s"] = median_time(lambda: matvec(w), a.repeat)
    res["vjp_recompute_over_jvp"] = res["vjp_recompute_s"] / res["jvp_s"]
    res["vjp_stored_over_jvp"] = res["vjp_stored_s"] / res["jvp_s"]
    res["stored_vs_recompute_max_diff"] = float(np.max(np.abs(matvec(w) - np.asarray(prob._vjp(x, w, x0)))))
    print(json.dumps(res, indent=2))
    Path("results").mkdir(exist_ok=True)
    Path("results/bench_adjoint_cost.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
