"""3-D wing flow core: residual / jvp / vjp cost per cell and per instance with compile times, and a steady
Newton–Krylov solve (coloured first-order Jacobian; its global SuperLU in 3-D nested-dissection order, restricted
additive Schwarz over spanwise slabs, or an incomplete LU) with its residual history, wall time, every
preconditioner build (jvp, assembly, factor, fill) and application, GMRES iterations, loads and peak memory.

    PYTHONPATH=src python benchmarks/flow3d.py --kernels tiny:3 coarse:1 coarse:3 --solve onera-m6:coarse
    PYTHONPATH=src python benchmarks/flow3d.py --kernels --solve onera-m6:coarse --precond schwarz:width=2,overlap=1
    PYTHONPATH=src python benchmarks/flow3d.py --table      # the solves recorded so far, as a Markdown table

Run one solve per process: the peak memory is the process's.

The persistent XLA cache is switched off here so compile times are real. Writes benchmarks/out/flow3d.json
(merged with what an earlier run wrote).
"""
import os

os.environ["TSAERO_JAX_CACHE"] = "0"

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tsaero  # noqa: E402,F401
from tsaero.flow.euler3d import WingFlowConditions  # noqa: E402
from tsaero.flow.solve import FlowSystem, solve_flow  # noqa: E402
from tsaero.flow.wing import TimeSpectralWingFlow, modal_motion, steady_wing_motion  # noqa: E402
from tsaero.mesh.wing import bending_shape, make_wing_grid  # noqa: E402
from tsaero.solvers.newton import NewtonKrylov  # noqa: E402

OUT = Path(__file__).parent / "out" / "flow3d.json"
CASES = {"onera-m6": (0.8395, 3.06), "agard445.6": (0.954, 0.0)}  # Mach, α (deg)


def peak_rss_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def timeit(f, reps=10):
    f()
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps


def kernel_costs(level, n, wing="agard445.6"):
    g = make_wing_grid(wing, level)
    flow = TimeSpectralWingFlow(g, WingFlowConditions(0.8, 0.02), n=n, gcl=True)
    motion = modal_motion(n, 0.3, bending_shape(g), 0.05) if n > 1 else steady_wing_motion(g)
    q = flow.freestream() * (1 + 0.01 * np.random.default_rng(0).uniform(-1, 1, flow.shape))
    v = jnp.ones(flow.shape)
    res = jax.jit(flow.residual)
    jvp = jax.jit(lambda q, v, m: jax.jvp(lambda x: flow.residual(x, m), (q,), (v,))[1])
    vjp = jax.jit(lambda q, w, m: jax.vjp(lambda x: flow.residual(x, m), q)[1](w)[0])
    comp = {}
    for name, fn in (("residual", lambda: res(q, motion)), ("jvp", lambda: jvp(q, v, motion)),
                     ("vjp", lambda: vjp(q, v, motion))):
        t0 = time.perf_counter()
        fn().block_until_ready()
        comp[name] = time.perf_counter() - t0
    cells = g.cells
    out = dict(level=level, n=n, cells=cells, compile_s=comp)
    for name, fn in (("residual", lambda: res(q, motion)), ("jvp", lambda: jvp(q, v, motion)),
                     ("vjp", lambda: vjp(q, v, motion))):
        t = timeit(lambda: fn().block_until_ready())
        out[f"{name}_ms_per_instance"] = 1e3 * t / n
        out[f"{name}_us_per_cell_instance"] = 1e6 * t / (n * cells)
    out["peak_rss_gib"] = peak_rss_gib()
    return out


class TimedFlowSystem(FlowSystem):
    """`FlowSystem` that records every preconditioner build and the time spent applying it."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.builds, self.apply_s, self.applies = [], 0.0, 0

    def preconditioner(self, u, shift, reuse=None):
        if reuse is not None:
            return reuse
        t0 = time.perf_counter()
        P = super().preconditioner(u, shift)
        self.builds.append(dict(self.jacobian.timings, total_s=time.perf_counter() - t0))

        def timed(v, trans="N"):
            t = time.perf_counter()
            out = P(v, trans)
            self.apply_s += time.perf_counter() - t
            self.applies += 1
            return out

        return timed


def parse_precond(spec):
    """"lu", "schwarz:width=2,overlap=1,sweeps=1", "ilu:drop_tol=1e-4,fill_factor=10" → (name, options)."""
    name, _, rest = spec.partition(":")
    opts = {}
    for item in filter(None, rest.split(",")):
        k, _, v = item.partition("=")
        opts[k] = float(v) if k in ("drop_tol", "fill_factor") else int(v)
    return name, opts


def steady_solve(wing, level, rtol=1e-10, seed_batch=20, max_steps=80, refresh_every=3, precond="lu"):
    mach, alpha = CASES[wing]
    g = make_wing_grid(wing, level)
    flow = TimeSpectralWingFlow(g, WingFlowConditions(mach, np.radians(alpha)), n=1)
    motion = steady_wing_motion(g)
    local_solver, local_options = parse_precond(precond)
    system = TimedFlowSystem(flow, motion, seed_batch=seed_batch, local_solver=local_solver,
                             local_options=local_options)

    def show(h):
        print(f"  step {h['step']:3d}  residual {h['residual']:.3e}  gmres {h['gmres']:3d}  cfl {h['cfl']:.1e}  "
              f"t {h['time']:.1f} s", flush=True)

    t0 = time.perf_counter()
    solver = NewtonKrylov(rtol=rtol, max_steps=max_steps, refresh_every=refresh_every, callback=show)
    sol = solve_flow(flow, motion, solver=solver, system=system)
    wall = time.perf_counter() - t0
    builds = system.builds
    precond = dict(spec=precond, builds=len(builds), build_s_mean=float(np.mean([b["total_s"] for b in builds])),
                   factor_s_mean=float(np.mean([b["factor_s"] for b in builds])),
                   jvp_s_mean=float(np.mean([b["jvp_s"] for b in builds])), fill=builds[-1]["fill"],
                   build_s_total=float(sum(b["total_s"] for b in builds)), applies=system.applies,
                   apply_s_mean=system.apply_s / max(system.applies, 1), apply_s_total=system.apply_s,
                   first_build_s=builds[0]["total_s"], seeds=system.jacobian.pattern.n_seeds)
    cl, cd, cm = (float(x) for x in np.asarray(flow.loads(jnp.asarray(sol.value), motion))[0])
    h = sol.history
    return dict(wing=wing, level=level, mach=mach, alpha_deg=alpha, cells=g.cells, converged=sol.converged,
                message=sol.message, orders=float(np.log10(h[0]["residual"] / h[-1]["residual"])),
                steps=len(h) - 1, wall_s=wall, gmres_per_step=float(np.mean([e["gmres"] for e in h[1:]])),
                time_to_first_step_s=h[1]["time"] if len(h) > 1 else None,
                stats={k: v for k, v in sol.stats.items() if isinstance(v, (int, float))},
                preconditioner=precond, refresh_every=refresh_every,
                CL=cl, CD=cd, CM=cm, history=[dict(step=e["step"], residual=e["residual"], gmres=e["gmres"],
                                                   time=e["time"]) for e in h],
                peak_rss_gib=peak_rss_gib())


def table(solves):
    rows = ["| wing | level | preconditioner | seeds | refresh | builds | build s (mean) | factor s (mean) | fill | "
            "apply s (mean) | GMRES/step | steps | orders | wall s | peak GiB | C_L |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in solves.values():
        p = r["preconditioner"]
        if "spec" not in p:
            continue
        rows.append(f"| {r['wing']} | {r['level']} | {p['spec']} | {p.get('seeds', '135 (product)')} | "
                    f"{r['refresh_every']} | {p['builds']} | "
                    f"{p['build_s_mean']:.1f} | {p['factor_s_mean']:.1f} | {p['fill']:.1f} | {p['apply_s_mean']:.3f} | "
                    f"{r['gmres_per_step']:.1f} | {r['steps']} | {r['orders']:.2f} | {r['wall_s']:.0f} | "
                    f"{r['peak_rss_gib']:.2f} | {r['CL']:.4f} |")
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kernels", nargs="*", default=["tiny:3", "coarse:1", "coarse:3"], help="level:n pairs")
    ap.add_argument("--solve", nargs="*", default=[], help="wing:level pairs (e.g. onera-m6:coarse)")
    ap.add_argument("--refresh-every", type=int, default=3, help="Newton steps per preconditioner rebuild (at most)")
    ap.add_argument("--precond", default="lu", help="lu | schwarz:width=W,overlap=O,sweeps=S | ilu:drop_tol=T,fill_factor=F")
    ap.add_argument("--max-steps", type=int, default=80)
    ap.add_argument("--table", action="store_true", help="print the recorded solves as a Markdown table and stop")
    args = ap.parse_args()
    if args.table:
        print(table(json.loads(OUT.read_text())["solves"]))
        return
    OUT.parent.mkdir(exist_ok=True)
    results = json.loads(OUT.read_text()) if OUT.exists() else {}
    results.setdefault("kernels", {})
    results.setdefault("solves", {})
    results["device"] = str(jax.devices()[0])
    for spec in args.kernels:
        level, n = spec.split(":")
        r = kernel_costs(level, int(n))
        print(json.dumps(r))
        results["kernels"][spec] = r
        OUT.write_text(json.dumps(results, indent=1))
    for spec in args.solve:
        wing, level = spec.split(":")
        print(f"steady {wing} {level}", flush=True)
        r = steady_solve(wing, level, refresh_every=args.refresh_every, precond=args.precond,
                         max_steps=args.max_steps)
        print(json.dumps({k: v for k, v in r.items() if k != "history"}))
        results["solves"][f"{spec}/{args.precond}/refresh{args.refresh_every}"] = r
        OUT.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
