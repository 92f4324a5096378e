"""RANS-SA (SA-neg) zero-pressure-gradient flat plate, NASA TMR verification case: M = 0.2, Re = 5e6 per unit length,
plate 0 ≤ x ≤ 2. Grid study on our nested plate grids (`tsaero.mesh.plate`), each level started from the previous
one's converged solution (grid sequencing), steady Newton–Krylov in pseudo time.

Reference (TMR, CFL3D and FUN3D on the finest 545 × 385 grid, SA): C_f(x = 0.97) = 0.002706, C_D = 0.00286
(reference length 2, i.e. C_D = drag / (½ρ∞U∞² · 2)). Prints ours beside them and writes
benchmarks/out/flat_plate/grid_study.json (with each level's residual history).

    PYTHONPATH=src taskset -c 1 python benchmarks/flat_plate.py [--levels coarse,medium,fine] [--rtol 1e-10]
        [--cfl 1] [--inviscid-time-step]

``--inviscid-time-step``: the local pseudo time step from the convective spectral radius only (the experiment of
what the near-wall cells need; the results go to flat_plate_inviscid_dt/).
"""
import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401  (float64)
from tsaero.flow.problem import register_flow_problem, steady_motion
from tsaero.flow.rans import RansConditions, TimeSpectralRansFlow, flow_skin_friction, rans_spectral_radius
from tsaero.flow.solve import prolong_cells, solve_flow
from tsaero.mesh.plate import first_cell_height, make_plate_grid
from tsaero.solvers.newton import NewtonKrylov

REFERENCE = {"cf_x0.97": 0.002706, "cd": 0.00286}
MACH, REYNOLDS = 0.2, 5e6


class InviscidTimeStepFlow(TimeSpectralRansFlow):
    """The plate problem with the viscous term dropped from the local pseudo time step (the experiment)."""

    def pseudo_time_scale(self, q, motion, nodes0=None):
        import dataclasses

        import jax

        _, geom, _ = self.geometry(motion, nodes0)
        cond = dataclasses.replace(self.cond, reynolds=1e300)  # μ∞ → 0: the convective radius alone
        return jax.vmap(lambda qq, gg: rans_spectral_radius(qq, gg, cond, self.boundaries))(q, geom)


register_flow_problem(InviscidTimeStepFlow)


def richardson(f1, f2, f3, r=2.0):
    p = np.log(abs((f3 - f2) / (f2 - f1))) / np.log(r) if f2 != f1 else float("nan")
    return f1 + (f1 - f2) / (r**p - 1.0), p


def plate_numbers(flow, q):
    """C_f(0.97) (linear interpolation between face midpoints), C_D (reference length 2), y⁺ of the first cell
    at x = 0.97."""
    motion = steady_motion()
    cf = np.asarray(flow_skin_friction(flow, q, motion))[0]
    g = flow.grid
    i0, i1 = g.wall_faces
    xm = 0.5 * (g.nodes[i0:i1, 0, 0] + g.nodes[i0 + 1:i1 + 1, 0, 0])
    dx = np.diff(g.nodes[i0:i1 + 1, 0, 0])
    cfw = cf[i0:i1]
    cd = float((cfw * dx).sum() / 2.0)
    cf97 = float(np.interp(0.97, xm, cfw))
    k = int(np.searchsorted(xm, 0.97))
    y1 = float(g.nodes[i0 + k, 1, 1])  # first node off the wall
    yplus = y1 * REYNOLDS * np.sqrt(0.5 * cf97)  # ρ_w ≈ ρ∞ at M = 0.2: y⁺ = y u_τ/ν = y Re √(C_f/2)
    return dict(cf_x097=cf97, cd=cd, yplus_x097=float(yplus), x=xm.tolist(), cf=cfw.tolist())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", default="coarse,medium,fine")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--cfl", type=float, default=1.0)
    ap.add_argument("--inviscid-time-step", action="store_true")
    args = ap.parse_args()
    out = Path(__file__).parent / "out" / ("flat_plate_inviscid_dt" if args.inviscid_time_step else "flat_plate")
    problem = InviscidTimeStepFlow if args.inviscid_time_step else TimeSpectralRansFlow
    out.mkdir(parents=True, exist_ok=True)
    cond = RansConditions(MACH, 0.0, reynolds=REYNOLDS)
    rows, q = [], None
    for level in args.levels.split(","):
        grid = make_plate_grid(level)
        flow = problem(grid, cond, n=1)
        solver = NewtonKrylov(rtol=args.rtol, max_steps=args.max_steps, cfl_initial=args.cfl,
                              callback=lambda h: print(f"  step {h['step']:3d} res {h['residual']:.3e} "
                                                       f"cfl {h['cfl']:.2e} gmres {h['gmres']} "
                                                       f"λ {h['step_length']}", flush=True))
        t0 = time.perf_counter()
        q0 = None if q is None else prolong_cells(q)
        print(f"level {level} ({grid.ni}×{grid.nj}), first cell {first_cell_height(grid):.2e}", flush=True)
        sol = solve_flow(flow, steady_motion(), q0=q0, solver=solver)
        wall = time.perf_counter() - t0
        nums = plate_numbers(flow, jnp.asarray(sol.value))
        hist = [h["residual"] for h in sol.history]
        orders = float(np.log10(hist[0] / hist[-1]))
        rows.append(dict(level=level, cells=[grid.ni, grid.nj], first_cell=first_cell_height(grid),
                         converged=sol.converged, message=sol.message, steps=len(hist) - 1, orders=orders,
                         wall_time_s=wall, residual_history=hist, **{k: nums[k] for k in
                                                                     ("cf_x097", "cd", "yplus_x097")},
                         cf_distribution=dict(x=nums["x"], cf=nums["cf"])))
        print(f"{level:>7} {grid.ni}×{grid.nj}: Cf(0.97) {nums['cf_x097']:.6f} (ref {REFERENCE['cf_x0.97']})  "
              f"CD {nums['cd']:.6f} (ref {REFERENCE['cd']})  y+ {nums['yplus_x097']:.2f}  "
              f"{sol.message}  {wall:.1f} s", flush=True)
        (out / "grid_study.json").write_text(json.dumps(dict(case="TMR 2DZP flat plate, SA-neg", mach=MACH,
                                                             cfl_initial=args.cfl,
                                                             inviscid_time_step=args.inviscid_time_step,
                                                             reynolds_per_length=REYNOLDS, reference=REFERENCE,
                                                             levels=rows), indent=1))
        if not sol.converged:
            print("not converged: the study stops here")
            break
        q = sol.value
    if len(rows) >= 3 and all(r["converged"] for r in rows[-3:]):
        for key in ("cf_x097", "cd"):
            v, p = richardson(rows[-1][key], rows[-2][key], rows[-3][key])
            print(f"Richardson {key}: {v:.6f} (observed order {p:.2f})")
    print(f"written {out / 'grid_study.json'}")


if __name__ == "__main__":
    main()
