"""The coupled flow block's preconditioner variants side by side, in one process (so machine load hits them alike):
LU precision (double / single) and per-instance Jacobian corrections, at a saved coupled state.

    .venv/bin/python benchmarks/precond_precision.py --state benchmarks/out/flutter_point/state_inter_M0.83_medium_n3_0.5.npz \
        --mesh medium --mach 0.83

For each variant: build time, the time of one apply (median of --applies, variants interleaved), and the FGMRES
iterations of one Newton-step linear solve J Δq = −R at the state to 1e-3 (the coupled Newton's tightest early
forcing) — the trade-off table of the speed issue. Writes summary.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.newton import CoupledProblem
from tsaero.aeroelastic.sweeps import load_state
from tsaero.aeroelastic.system import build_system
from tsaero.cases import get_case
from tsaero.io.results import jsonable
from tsaero.problem import ProblemDefinition
from tsaero.solvers.krylov import fgmres


def state_arguments(ap):
    """The command-line fields naming a saved coupled state and the system it belongs to."""
    ap.add_argument("--state", required=True)
    ap.add_argument("--case", default="isogai")
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--mach", type=float, default=0.83)
    ap.add_argument("--amplitude-deg", type=float, default=0.5)
    return ap


def system_at_state(args):
    """(coupled system, flat state vector, instance count) of the saved state."""
    case = get_case(args.case, "section")
    q = load_state(args.state)
    n = int(q.alpha.shape[0])
    system = build_system(case.section, ProblemDefinition.from_case(case, args.mach, args.mesh), n,
                          np.radians(args.amplitude_deg))
    return system, np.asarray(CoupledProblem(system).fl.flatten(q)), n


def main(argv=None):
    ap = state_arguments(argparse.ArgumentParser())
    ap.add_argument("--variants", default="double:0,single:0,double:1,double:2")
    ap.add_argument("--applies", type=int, default=20)
    ap.add_argument("--rtol", type=float, default=1e-3)
    ap.add_argument("--out", default="benchmarks/out/precond_precision")
    args = ap.parse_args(argv)
    system, x, n = system_at_state(args)
    variants = [(p, int(c)) for p, c in (v.split(":") for v in args.variants.split(","))]
    # warm-up (discarded): compiles the coloured Jacobian, the residual and the jvp before anything is timed
    warm = CoupledProblem(system)
    fgmres(warm.linearize(x), -warm.residual(x), warm.preconditioner(x), rtol=0.5, maxiter=2)
    problems, precs, rows = {}, {}, {}
    for prec, corr in variants:
        pb = CoupledProblem(system, flow_precision=prec, flow_corrections=corr)
        t0 = time.perf_counter()
        P = pb.preconditioner(x)
        rows[(prec, corr)] = dict(precision=prec, corrections=corr, build_s=time.perf_counter() - t0)
        problems[(prec, corr)], precs[(prec, corr)] = pb, P
        print(f"built {prec}/{corr}: {rows[(prec, corr)]['build_s']:.1f} s", file=sys.stderr, flush=True)
    r = problems[variants[0]].residual(x)
    J = problems[variants[0]].linearize(x)
    v = np.random.default_rng(0).standard_normal(x.size)
    times = {k: [] for k in precs}
    for _ in range(args.applies):
        for k, P in precs.items():
            t0 = time.perf_counter()
            P(v)
            times[k].append(time.perf_counter() - t0)
    for k, P in precs.items():
        t0 = time.perf_counter()
        kr = fgmres(J, -r, P, rtol=args.rtol, restart=30, maxiter=300)
        rows[k].update(apply_s=float(np.median(times[k])), gmres=kr.iterations, converged=bool(kr.converged),
                       solve_s=time.perf_counter() - t0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = dict(state=args.state, case=args.case, mesh=args.mesh, mach=args.mach, instances=n, rtol=args.rtol,
                   variants=list(rows.values()))
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    print(f"\n{args.case} M = {args.mach}, {args.mesh}, n = {n}: one linear solve J Δq = −R to {args.rtol}")
    print(f"{'precision':>9} {'corr':>4} {'build s':>8} {'apply ms':>9} {'GMRES':>6} {'solve s':>8}")
    for row in rows.values():
        print(f"{row['precision']:>9} {row['corrections']:4d} {row['build_s']:8.2f} {1e3 * row['apply_s']:9.1f} "
              f"{row['gmres']:6d} {row['solve_s']:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
