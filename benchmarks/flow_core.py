"""Flow-core performance on the medium (192×64) O-grid: residual / jvp / vjp cost, compile time, preconditioner
build and apply, and end-to-end wall times, beside the thesis's Table 6.5 and the issue's targets.

    .venv/bin/python benchmarks/flow_core.py [--skip-solves]

The persistent XLA cache is switched off here so compile times are real. Writes benchmarks/out/flow_core.json.
"""
import os

os.environ["TSAERO_JAX_CACHE"] = "0"

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tsaero  # noqa: E402,F401
from tsaero.cases import CT6  # noqa: E402
from tsaero.flow.problem import sinusoidal_pitch  # noqa: E402
from tsaero.flow.solve import FlowSystem  # noqa: E402
from tsaero.problem import ProblemDefinition  # noqa: E402

TARGETS = dict(residual_ms=3.0, jvp_ms=10.0, steady_medium_s=60.0, ct6_ts1_medium_s=60.0)
THESIS_TS1_MEDIUM_S = 22.313  # Table 6.5, on the thesis's cluster


def timeit(f, reps=20):
    f()
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps


def kernel_costs(n, mesh="medium"):
    definition = ProblemDefinition.from_case(CT6, mesh=mesh)
    flow = definition.time_spectral(n)
    motion = sinusoidal_pitch(n, CT6.forcing.omega_flow(definition.mach), np.radians(CT6.forcing.alpha_amplitude_deg))
    q = flow.freestream() * (1 + 0.01 * jax.random.uniform(jax.random.PRNGKey(0), flow.shape))
    v = jnp.ones(flow.shape)
    res = jax.jit(flow.residual)
    jvp = jax.jit(lambda q, v, m: jax.jvp(lambda x: flow.residual(x, m), (q,), (v,))[1])
    vjp = jax.jit(lambda q, w, m: jax.vjp(lambda x: flow.residual(x, m), q)[1](w)[0])
    t0 = time.perf_counter(); res(q, motion).block_until_ready(); c_res = time.perf_counter() - t0  # noqa: E702
    t0 = time.perf_counter(); jvp(q, v, motion).block_until_ready(); c_jvp = time.perf_counter() - t0  # noqa: E702
    t0 = time.perf_counter(); vjp(q, v, motion).block_until_ready(); c_vjp = time.perf_counter() - t0  # noqa: E702
    out = dict(
        n=n,
        residual_ms_per_instance=1e3 * timeit(lambda: res(q, motion).block_until_ready()) / n,
        jvp_ms_per_instance=1e3 * timeit(lambda: jvp(q, v, motion).block_until_ready()) / n,
        vjp_ms_per_instance=1e3 * timeit(lambda: vjp(q, v, motion).block_until_ready()) / n,
        compile_s=dict(residual=c_res, jvp=c_jvp, vjp=c_vjp),
    )
    system = FlowSystem(flow, motion)
    u = np.asarray(q).reshape(-1)
    diag = system.time_scale(u) / 100.0
    t0 = time.perf_counter(); system.preconditioner(u, diag); out["precond_first_build_s"] = time.perf_counter() - t0  # noqa: E702,E501
    for ordering in ("nested_dissection", "colamd"):
        system.ordering = ordering
        system.time_coupling = "block_jacobi"
        t0 = time.perf_counter()
        P = system.preconditioner(u, diag)
        build = time.perf_counter() - t0
        out[f"precond_block_jacobi_{ordering}"] = dict(build_s=build, **system.jacobian.timings,
                                                       apply_ms=1e3 * timeit(lambda: P(u), 5))
    if n > 1:
        system.ordering, system.time_coupling = "nested_dissection", "spectral"
        t0 = time.perf_counter()
        P = system.preconditioner(u, diag)
        out["precond_spectral_nested_dissection"] = dict(build_s=time.perf_counter() - t0, **system.jacobian.timings,
                                                         apply_ms=1e3 * timeit(lambda: P(u), 5))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-solves", action="store_true")
    args = ap.parse_args()
    result = dict(device=jax.devices()[0].device_kind, cores=os.cpu_count(), targets=TARGETS)
    for n in (1, 3):
        k = kernel_costs(n)
        result[f"kernels_n{n}"] = k
        print(f"n={n}: residual {k['residual_ms_per_instance']:.2f} ms/instance (target ≤ {TARGETS['residual_ms']}), "
              f"jvp {k['jvp_ms_per_instance']:.2f} ms (≤ {TARGETS['jvp_ms']}), vjp {k['vjp_ms_per_instance']:.2f} ms; "
              f"compile res/jvp/vjp {k['compile_s']['residual']:.1f}/{k['compile_s']['jvp']:.1f}/"
              f"{k['compile_s']['vjp']:.1f} s")
        for key in [x for x in k if x.startswith("precond_") and isinstance(k[x], dict)]:
            p = k[key]
            print(f"   {key}: build {p['build_s']:.2f} s (colouring jvp {p['jvp_s']:.2f}, assembly "
                  f"{p['assemble_s']:.2f}, factor {p['factor_s']:.2f}, fill {p['fill']:.1f}×), apply {p['apply_ms']:.1f} ms")
    if not args.skip_solves:
        # End-to-end through the CLI, from free stream, twice each: cold (an empty XLA disk cache, so every
        # compile is paid) and warm (the cache the first run filled, as for any later run on the machine).
        cache = Path(tempfile.mkdtemp(prefix="tsaero-bench-cache-"))
        cases = {"steady_naca0012_medium": ["steady", "--airfoil", "naca0012", "--mach", "0.8", "--alpha", "1.25",
                                            "--mesh", "medium"],
                 "ct6_ts1_medium": ["forced", "--case", "ct6", "--mesh", "medium", "--harmonics", "1"]}
        for name, argv in cases.items():
            result[name] = {}
            for run in ("cold", "warm"):
                env = dict(os.environ, TSAERO_JAX_CACHE=str(cache))
                t0 = time.perf_counter()
                proc = subprocess.run([sys.executable, "-m", "tsaero.cli", *argv, "--json", "--out",
                                       str(cache / f"{name}_{run}")], env=env, capture_output=True, text=True)
                wall = time.perf_counter() - t0
                s = json.loads(proc.stdout)
                result[name][run] = dict(process_wall_s=wall, solve_wall_s=s["wall_time_s"], converged=s["converged"],
                                         stages=s["stages"])
                target = TARGETS["steady_medium_s" if name.startswith("steady") else "ct6_ts1_medium_s"]
                extra = f"; thesis Table 6.5: {THESIS_TS1_MEDIUM_S} s on its cluster" if name.startswith("ct6") else ""
                print(f"{name} ({run}): solve {s['wall_time_s']:.1f} s, process {wall:.1f} s (target ≤ {target} s"
                      f"{extra}), converged {s['converged']}, stages "
                      + ", ".join(f"{st['level']} {st['steps']} steps {st['wall_time']:.1f} s" for st in s["stages"]),
                      flush=True)
        shutil.rmtree(cache, ignore_errors=True)
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "flow_core.json").write_text(json.dumps(result, indent=2, default=float))
    print(f"written {out / 'flow_core.json'}")


if __name__ == "__main__":
    main()
