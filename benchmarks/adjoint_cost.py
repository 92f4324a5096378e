"""Cost of the coupled adjoint's products on one grid (issue 10, item 2): the jvp of the Newton solver, the vjp
the adjoint's GMRES uses (a jitted vjp that recomputes its forward pass per product), and a vjp whose linearization
is stored once per adjoint solve (jax.vjp outside, its jitted transpose applied per product).

    python benchmarks/adjoint_cost.py [--mesh medium] [--state point.npz] [--repeat 10]

Writes results/bench_adjoint_cost.json. Timings are medians of `repeat` calls after one warm-up call (compile)."""
import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401  (float64)
from tsaero.aeroelastic.newton import CoupledNewtonKrylov
from tsaero.aeroelastic.sweeps import cold_start, load_state
from tsaero.aeroelastic.system import build_system
from tsaero.cases import THOMAS_LCO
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
    ap.add_argument("--mach", type=float, default=0.81)
    ap.add_argument("--state", default=None)
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    system = build_system(THOMAS_LCO.section, ProblemDefinition.from_case(THOMAS_LCO, a.mach, a.mesh), 3, np.radians(0.1))
    q = load_state(a.state) if a.state else cold_start(system)[0]
    prob = CoupledNewtonKrylov().problem(system)
    x = jnp.asarray(prob.fl.flatten(q))
    x0 = prob.nodes0
    rng = np.random.default_rng(0)
    v, w = (jnp.asarray(rng.standard_normal(x.size)) for _ in range(2))
    F = lambda y, n: prob.fl.flatten(system.residual(prob.fl.unflatten(y), n))  # noqa: E731
    res = dict(mesh=a.mesh, unknowns=int(x.size), cells=int(np.prod(system.flow.shape[2:])), instances=system.n)
    res["residual_s"] = median_time(lambda: prob._F(x, x0), a.repeat)
    res["jvp_s"] = median_time(lambda: prob._jvp(x, v, x0), a.repeat)
    res["vjp_recompute_s"] = median_time(lambda: prob._vjp(x, w, x0), a.repeat)
    t = time.perf_counter()
    lin = jax.jit(lambda y, n: jax.vjp(lambda z: F(z, n), y)[1])(x, x0)
    apply = jax.jit(lambda p, c: p(c)[0])
    jax.block_until_ready(apply(lin, w))
    res["vjp_stored_setup_s"] = time.perf_counter() - t
    res["vjp_stored_s"] = median_time(lambda: apply(lin, w), a.repeat)
    res["vjp_over_jvp"] = res["vjp_recompute_s"] / res["jvp_s"]
    res["vjp_stored_over_jvp"] = res["vjp_stored_s"] / res["jvp_s"]
    err = float(jnp.max(jnp.abs(apply(lin, w) - prob._vjp(x, w, x0))))
    res["stored_vs_recompute_max_diff"] = err
    print(json.dumps(res, indent=2))
    Path("results").mkdir(exist_ok=True)
    Path("results/bench_adjoint_cost.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
