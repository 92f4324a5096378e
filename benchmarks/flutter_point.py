"""The M = 0.83 Isogai flutter point warm-started from M = 0.70 (thesis §6.1.4, Fig. 6.15), with a time profile.

    .venv/bin/python benchmarks/flutter_point.py --mesh medium --precond direct,schur,sps,none

1. M = 0.70 (cold): the linear Theodorsen estimate → coupled solve on the tiny grid → prolonged to coarse, solved →
   prolonged to the target grid (grid sequencing of the coupled state), then flow-only + coupled solve there.
   The converged state is cached under benchmarks/out/flutter_point/ (reused with --reuse).
2. M = 0.83 (warm start, §3.2): one flow-only solve at M = 0.83 with the M = 0.70 motion, then the coupled
   Newton–Krylov solve, once per preconditioner. Each is run twice in the same process: the first run includes
   JIT compilation (the Mach number is a compile-time constant of the flow residual), the second is the cost of a
   point once compiled, which is what the thesis's 95 s on 4 cores compares with.
Prints our numbers beside the thesis's and writes summary.json, convergence.csv and convergence.png.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.newton import CoupledNewtonKrylov, CoupledProblem
from tsaero.aeroelastic.sweeps import (
    first_start,
    flow_only,
    load_state,
    point_record,
    prolong_state,
    save_state,
    solve_after_two_level,
    solve_point,
    two_level_warm_start,
)
from tsaero.aeroelastic.system import build_system
from tsaero.analyses.plots import convergence as plot_convergence
from tsaero.cases import ISOGAI
from tsaero.io.results import jsonable
from tsaero.problem import ProblemDefinition

REF = ISOGAI.reference  # thesis §6.1.4
THESIS = dict(vf_070=REF["vf"]["0.70"], vf_083=REF["vf"]["0.83"], steps=REF["newton_steps"],
              wall_s_4cores=REF["wall_time_s_4_cores"])


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def solve_profiled(solver, problem, q0, profile_path=None, solve=None):
    """The coupled solve (``solve``: a callable of no arguments doing it instead of ``solver.solve``); with
    `profile_path`, under cProfile, the 18 costliest functions written there."""
    solve = solve or (lambda: solver.solve(problem, q0))
    if profile_path is None:
        return solve()
    prof = cProfile.Profile()
    prof.enable()
    sol = solve()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(18)
    Path(profile_path).write_text(buf.getvalue())
    return sol


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--precond", default="direct,schur,sps,none")
    ap.add_argument("--amplitude-deg", type=float, default=0.5)
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--max-steps", type=int, default=40)
    ap.add_argument("--max-steps-none", type=int, default=40, help="cap for the unpreconditioned structure block")
    ap.add_argument("--flow-refresh", type=int, default=10, help="flow preconditioner rebuilt every k Newton steps")
    ap.add_argument("--repeat", type=int, default=2, help="runs per preconditioner (the first compiles)")
    ap.add_argument("--reuse", action="store_true", help="reuse the cached M = 0.70 state")
    ap.add_argument("--coarse-state", default=None,
                    help="a converged M = 0.70 state (.npz) one grid level coarser: prolong it instead of sequencing")
    ap.add_argument("--two-level", default="direct,schur",
                    help="preconditioners to run with the two-level warm start as well ('' for none)")
    ap.add_argument("--flow-precision", default=None,
                    help="of the flow block's LU factors: double | single (default: the package's, single with PARDISO)")
    ap.add_argument("--out", default="benchmarks/out/flutter_point")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    case = ISOGAI
    amp = np.radians(args.amplitude_deg)
    cb = lambda h: log(f"    {h['step']:3d} ‖R‖ {h['residual']:.3e} GMRES {h['gmres']:3d} θ {h['step_length']:.2f} "  # noqa: E731
                       f"V_f {h['vf']:.5f} ω/ω_α {h['omega_ratio']:.5f} {h['time']:.1f} s")
    base = CoupledNewtonKrylov(rtol=1e-10, max_steps=args.max_steps, callback=cb)
    cache = out / f"state_M0.70_{args.mesh}_n{args.instances}_{args.amplitude_deg}.npz"
    summary = dict(mesh=args.mesh, instances=args.instances, amplitude_deg=args.amplitude_deg, thesis=THESIS,
                   flow_precision=args.flow_precision)
    sys70 = build_system(case.section, ProblemDefinition.from_case(case, 0.70, args.mesh), args.instances, amp)
    grid = sys70.flow.grid
    summary["grid"] = [grid.ni, grid.nj]
    if args.reuse and cache.exists():
        q70 = load_state(cache)
        summary["m070"] = dict(cached=str(cache), vf=float(q70.vf), omega_ratio=float(q70.omega_ratio))
    else:
        t0 = time.perf_counter()
        if args.coarse_state:
            q0, info = prolong_state(load_state(args.coarse_state)), dict(method=f"prolonged from {args.coarse_state}")
        else:
            q0, info = first_start(sys70, solver=base, progress=log, start_level="tiny")
        sol70, _ = solve_point(sys70, q0, base, progress=log)
        summary["m070"] = point_record(sys70, sol70, dict(start=info, total_with_sequencing_s=time.perf_counter() - t0))
        if not sol70.converged:
            log(f"M = 0.70 did not converge: {sol70.message}")
            (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
            return 1
        q70 = sol70.value
        save_state(cache, q70)
    log(f"M = 0.70: V_f = {float(q70.vf):.4f} (thesis {THESIS['vf_070']}), ω/ω_α = {float(q70.omega_ratio):.4f}")

    sys83 = sys70.at(mach=0.83)
    problem = CoupledProblem(sys83)
    # §3.2 warm start: one flow-only solve at M = 0.83 with the M = 0.70 motion (shared by every preconditioner)
    inter = out / f"state_inter_M0.83_{args.mesh}_n{args.instances}_{args.amplitude_deg}.npz"
    if args.reuse and inter.exists():
        q_inter = load_state(inter)
        t_flow = float(json.loads((out / "flow_only_083.json").read_text())["wall_s"])
        summary["flow_only_083"] = dict(cached=str(inter), wall_s=t_flow)
    else:
        t0 = time.perf_counter()
        fs = flow_only(sys83, q70, progress=log)
        t_flow = time.perf_counter() - t0
        q_inter = q70._replace(flow=fs.value)
        save_state(inter, q_inter)
        summary["flow_only_083"] = dict(wall_s=t_flow, converged=fs.converged, steps=len(fs.history) - 1,
                                        message=fs.message)
        (out / "flow_only_083.json").write_text(json.dumps(jsonable(summary["flow_only_083"])))
    runs = {}
    for pc in [p.strip() for p in args.precond.split(",") if p.strip()]:
        solver = CoupledNewtonKrylov(rtol=1e-10, precond=pc, callback=cb, refresh_every=args.flow_refresh,
                                     flow_precision=args.flow_precision,
                                     max_steps=args.max_steps_none if pc == "none" else args.max_steps)
        runs[pc] = []
        for rep in range(args.repeat if pc == "direct" else 1):
            log(f"M = 0.83, precond {pc}, run {rep + 1}")
            t0 = time.perf_counter()
            sol = solve_profiled(solver, problem, q_inter, out / "profile_direct.txt"
                                 if (pc == "direct" and rep == args.repeat - 1) else None)
            st = sol.stats
            wall = time.perf_counter() - t0
            sol.stats["flow_only_time"] = t_flow
            sol.stats["total_time"] = t_flow + wall
            rec = point_record(sys83, sol, dict(precond=pc, run=rep + 1, includes_compile=(rep == 0 and pc == "direct"),
                                                 newton_wall_s=wall, wall_s=t_flow + wall,
                                                 t_precond=st["t_precond"], t_krylov=st["t_krylov"],
                                                 t_linesearch=st["t_residual"], matvecs=st["matvecs"]))
            runs[pc].append(rec)
            log(f"  {pc}: {sol.message}; V_f = {rec['vf']:.4f}, {rec['newton_steps']} steps, "
                f"{rec['gmres_total']} GMRES, Newton {wall:.1f} s + flow-only {t_flow:.1f} s")
    # The two-level warm start (tsaero.aeroelastic.sweeps.two_level_warm_start): the M = 0.83 point on the next
    # coarser grid from the restricted M = 0.70 state, its change carried up, then flow-only + coupled here.
    r_single = float(np.linalg.norm(problem.residual(problem.fl.flatten(q_inter))))
    two = {}
    for pc in [p.strip() for p in args.two_level.split(",") if p.strip()]:
        solver = CoupledNewtonKrylov(rtol=1e-10, precond=pc, callback=cb, refresh_every=args.flow_refresh,
                                     flow_precision=args.flow_precision,
                                     max_steps=args.max_steps)
        two[pc] = []
        for rep in range(2):  # the first compiles the coarse-grid problem at M = 0.83
            log(f"M = 0.83, two-level warm start, precond {pc}, run {rep + 1}")
            t0 = time.perf_counter()
            q0, tl = two_level_warm_start(q70, sys83, solver, progress=log)
            t1 = time.perf_counter()
            # as `tsaero flutter --warm-start-from`
            sol = solve_profiled(solver, problem, q0, out / "profile_two_level_direct.txt"
                                 if (pc == "direct" and rep == 1) else None,
                                 solve=lambda: solve_after_two_level(sys83, q0, solver, problem=problem, progress=log)[0])
            t3 = time.perf_counter()
            st = sol.stats
            t2 = t1 + st["flow_only_time"]
            fs_steps = st["flow_only_steps"]
            rec = point_record(sys83, sol, dict(precond=pc, run=rep + 1, warm_start="two-level", coarse=tl,
                                                 coarse_wall_s=t1 - t0, flow_only_wall_s=t2 - t1,
                                                 flow_only_steps=fs_steps, newton_wall_s=t3 - t2,
                                                 globalization=st["globalization"],
                                                 wall_s=t3 - t0, t_precond=st["t_precond"], t_krylov=st["t_krylov"],
                                                 matvecs=st["matvecs"],
                                                 orders_below_single_level_start=float(
                                                     np.log10(r_single / sol.history[-1]["residual"]))))
            two[pc].append(rec)
            log(f"  two-level {pc}: coarse {tl.get('coarse_newton_steps')} steps {t1 - t0:.1f} s; fine flow-only "
                f"{fs_steps} steps {t2 - t1:.1f} s; {sol.message} ({st['globalization']}); V_f = {rec['vf']:.4f}, "
                f"Newton {t3 - t2:.1f} s")
    summary["m083_two_level"] = two
    summary["m083"] = {pc: [{k: v for k, v in r.items()} for r in rs] for pc, rs in runs.items()}
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    with open(out / "convergence.csv", "w") as f:
        f.write("precond,step,residual,gmres,step_length,vf,omega_ratio,time_s\n")
        for pc, rs in runs.items():
            for h in rs[-1]["history"]:
                f.write(f"{pc},{h['step']},{h['residual']},{h['gmres']},{h['step_length']},{h['vf']},{h['omega_ratio']},{h['time']}\n")
    plot_convergence(out / "convergence.png", {**{pc: rs[-1]["history"] for pc, rs in runs.items()},
                                               **{f"{pc}, two-level start": rs[-1]["history"] for pc, rs in two.items()}},
                     f"Isogai M = 0.83 from M = 0.70, {args.mesh} {grid.ni}×{grid.nj}, n = {args.instances}, "
                     f"{args.amplitude_deg}° (cf. Fig. 6.15); all relative to the single-level start's ‖R₀‖",
                     reference={f"{pc}, two-level start": r_single for pc in two})
    print(f"\nIsogai case A, {args.mesh} {grid.ni}×{grid.nj}, n = {args.instances}, |α₁| = {args.amplitude_deg}°")
    print(f"V_f(M=0.70) = {float(q70.vf):.4f}   thesis {THESIS['vf_070']}")
    print(f"{'precond':>8} {'run':>3} {'conv':>5} {'V_f(0.83)':>10} {'steps':>5} {'GMRES':>6} {'orders':>6} "
          f"{'Newton s':>8} {'flow-only':>9} {'P build':>7} {'Krylov':>7} | thesis steps, s (4 cores)")
    for pc, rs in runs.items():
        for r in rs:
            print(f"{pc:>8} {r['run']:>3} {str(r['converged']):>5} {r['vf']:>10.4f} {r['newton_steps']:>5} "
                  f"{r['gmres_total']:>6} {r['orders']:>6.1f} {r['newton_wall_s']:>8.1f} {r['flow_only_time_s']:>9.1f} "
                  f"{r['t_precond']:>7.1f} {r['t_krylov']:>7.1f} | {THESIS['steps'][pc]}, {THESIS['wall_s_4cores'][pc]}")
    for pc, rs in two.items():
        for r in rs:
            below = r["coarse"].get("coarse_start") or {}
            print(f"two-level {pc:>6} run {r['run']}: {r['coarse']['method']}, coarse point "
                  f"{r['coarse'].get('coarse_newton_steps', 0)} steps "
                  f"(its start from the grid below: {below.get('coarse_newton_steps', 0)} steps) "
                  f"{r['coarse_wall_s']:.1f} s, fine flow-only {r['flow_only_steps']} steps {r['flow_only_wall_s']:.1f} s, "
                  f"fine Newton {r['newton_steps']} steps / {r['gmres_total']} GMRES / {r['newton_wall_s']:.1f} s, "
                  f"V_f {r['vf']:.4f}, {r['orders_below_single_level_start']:.1f} orders below the single-level start; "
                  f"point total {r['wall_s']:.1f} s")
    print(f"thesis V_f(0.83) = {THESIS['vf_083']} ({THESIS['wall_s_4cores']['direct']} s on 4 cores); issue 15's target: "
          f"the whole point ≤ 25 s, its coupled Newton part ≤ 12 s and ≤ 8 steps (compiled); the first run of each "
          f"includes JIT compilation")
    print(open(out / "profile_direct.txt").read()[:3000] if (out / "profile_direct.txt").exists() else "")
    print(f"results in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
