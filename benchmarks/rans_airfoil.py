"""Steady RANS-SA (SA-neg) on the blunt-trailing-edge O-grids of Table 6.2 (`tsaero.mesh.ogrid.make_rans_ogrid`),
Newton–Krylov in pseudo time with grid sequencing (each level started from the previous one's solution).

Default: the CT6 section (NACA 64A010) at its mean condition, M = 0.796, α = 0, Re = 12.56e6 (Davis). Prints
Cl, Cd, Cm, y⁺ of the first cell row, the Newton convergence (orders, steps) and wall times; writes
benchmarks/out/rans_airfoil/<airfoil>_M<mach>.json.

    PYTHONPATH=src taskset -c 1 python benchmarks/rans_airfoil.py [--airfoil naca64a010] [--mach 0.796]
        [--alpha-deg 0] [--reynolds 12.56e6] [--levels tiny,coarse]
"""
import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401  (float64)
from tsaero.flow.problem import flow_loads, steady_motion
from tsaero.flow.rans import RansConditions, TimeSpectralRansFlow, flow_wall_yplus
from tsaero.flow.solve import prolong_cells, solve_flow
from tsaero.mesh.ogrid import make_rans_ogrid
from tsaero.solvers.newton import NewtonKrylov


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--airfoil", default="naca64a010")
    ap.add_argument("--mach", type=float, default=0.796)
    ap.add_argument("--alpha-deg", type=float, default=0.0)
    ap.add_argument("--reynolds", type=float, default=12.56e6)
    ap.add_argument("--levels", default="tiny,coarse")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--cfl", type=float, default=1.0)
    args = ap.parse_args()
    out = Path(__file__).parent / "out" / "rans_airfoil"
    out.mkdir(parents=True, exist_ok=True)
    cond = RansConditions(args.mach, float(np.radians(args.alpha_deg)), reynolds=args.reynolds)
    rows, q = [], None
    for level in args.levels.split(","):
        grid = make_rans_ogrid(args.airfoil, level)
        flow = TimeSpectralRansFlow(grid, cond, n=1)
        solver = NewtonKrylov(rtol=args.rtol, max_steps=args.max_steps, cfl_initial=args.cfl,
                              callback=lambda h: print(f"  step {h['step']:3d} res {h['residual']:.3e} "
                                                       f"cfl {h['cfl']:.2e} gmres {h['gmres']} "
                                                       f"λ {h['step_length']}", flush=True))
        print(f"level {level} ({grid.ni}×{grid.nj})", flush=True)
        t0 = time.perf_counter()
        sol = solve_flow(flow, steady_motion(), q0=None if q is None else prolong_cells(q), solver=solver)
        wall = time.perf_counter() - t0
        qs = jnp.asarray(sol.value)
        cl, cd, cm = (float(x) for x in np.asarray(flow_loads(flow, qs, steady_motion()))[0])
        yp = np.asarray(flow_wall_yplus(flow, qs, steady_motion()))[0]
        hist = [h["residual"] for h in sol.history]
        rows.append(dict(level=level, cells=[grid.ni, grid.nj], converged=sol.converged, message=sol.message,
                         steps=len(hist) - 1, orders=float(np.log10(hist[0] / hist[-1])), wall_time_s=wall,
                         cl=cl, cd=cd, cm=cm, yplus_max=float(yp.max()), yplus_mean=float(yp.mean()),
                         residual_history=hist, stats={k: sol.stats[k] for k in
                                                       ("factorizations", "matvecs", "t_precond", "t_krylov")}))
        print(f"{level:>7} {grid.ni}×{grid.nj}: Cl {cl:.5f} Cd {cd:.5f} Cm {cm:.5f}  y+ max {yp.max():.2f} "
              f"mean {yp.mean():.2f}  {sol.message}  {wall:.1f} s", flush=True)
        name = f"{args.airfoil}_M{args.mach}_a{args.alpha_deg}.json"
        (out / name).write_text(json.dumps(dict(case=f"{args.airfoil} steady RANS SA-neg", mach=args.mach,
                                                alpha_deg=args.alpha_deg, reynolds=args.reynolds, levels=rows),
                                           indent=1))
        if not sol.converged:
            break
        q = sol.value


if __name__ == "__main__":
    main()
