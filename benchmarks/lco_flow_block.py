"""The coupled flow block of a large-amplitude LCO point, three ways: the instance-mean Jacobian ("spectral", no
correction), the mean with one per-instance correction (the `lco` default before), and the whole first-order
time-spectral Jacobian ("full", one LU of all instances). At converged points of a Thomas medium curve, one Newton
linear system J Δq = −R (R: the residual of the secant start from the two points before) is solved by FGMRES(100)
to 1e-6; printed: the build (Jacobian + factorization), one apply, the iterations to each order and the solve.

    tsaero lco --case thomas-lco --mesh medium --harmonics 1 --amplitude-deg 0.25:3.25:0.15 --out results/lco21
    .venv/bin/python benchmarks/lco_flow_block.py --checkpoint results/lco21.checkpoint/H1 --amplitudes 0.7,1.45,3.25

Writes summary.json to --out. The thesis has no such study (its preconditioner is the mean block of §3.3).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.newton import CoupledNewtonKrylov, StructurePreconditioner
from tsaero.aeroelastic.sweeps import amplitude_predictor, load_state
from tsaero.analyses.aeroelastic import _system
from tsaero.analyses.result import resolve_case
from tsaero.io.results import jsonable
from tsaero.solvers.krylov import fgmres

VARIANTS = {"mean": dict(flow_corrections=0), "mean+1": dict(flow_corrections=1),
            "full": dict(flow_time_coupling="full"), "full single": dict(flow_time_coupling="full",
                                                                          flow_precision="single")}


def point_file(folder: Path, amplitude: float) -> Path:
    return folder / ("point_" + f"{amplitude:.4f}".replace(".", "p") + ".npz")


def study(folder: Path, amplitude: float, step: float, variants, mesh: str, tol: float) -> list:
    case = resolve_case("thomas-lco", "section")
    amps = (round(amplitude - 2 * step, 6), round(amplitude - step, 6), amplitude)
    systems = {a: _system(case, None, mesh, 3, a) for a in amps}
    states = {a: load_state(point_file(folder, a)) for a in amps}
    start = amplitude_predictor([(systems[a], states[a]) for a in amps[:2]], systems[amplitude].amplitude)[0]
    rows = []
    for name in variants:
        problem = CoupledNewtonKrylov(**VARIANTS[name]).problem(systems[amplitude])
        x = np.asarray(problem.fl.flatten(states[amplitude]))
        rhs, jv = -problem.residual(np.asarray(problem.fl.flatten(start))), problem.linearize(x)
        problem.flow_preconditioner(x)  # compiles the Jacobian's jvps before the clock runs
        t0 = time.perf_counter()
        Ps = StructurePreconditioner(problem.structure_block(x), "direct")
        Pf = problem.flow_preconditioner(x)
        build = time.perf_counter() - t0

        def P(v, Ps=Ps, Pf=Pf, fl=problem.fl):
            vs, vf = fl.split(v)
            return np.concatenate([Ps(vs), Pf(vf)])

        v = np.random.default_rng(0).standard_normal(rhs.size)
        t0 = time.perf_counter()
        for _ in range(3):
            P(v)
        apply = (time.perf_counter() - t0) / 3
        hist = []
        t0 = time.perf_counter()
        kr = fgmres(jv, rhs, P, tol, restart=100, maxiter=400, callback=lambda k, r: hist.append(r))
        solve = time.perf_counter() - t0
        h = np.array(hist) / np.linalg.norm(rhs)
        to_order = {e: (int(np.argmax(h <= 10.0**-e)) + 1 if (h <= 10.0**-e).any() else None) for e in range(1, 7)}
        rows.append(dict(amplitude_deg=amplitude, variant=name, build_s=build, apply_ms=1e3 * apply,
                         gmres=kr.iterations, converged=kr.converged, solve_s=solve, iterations_to_order=to_order))
        print(f"{amplitude:5.2f}° {name:>11}: build {build:5.2f} s  apply {1e3 * apply:4.0f} ms  GMRES {kr.iterations:3d}"
              f" ({solve:5.1f} s, converged {kr.converged})  iterations to 1e-1 … 1e-6: {list(to_order.values())}",
              flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="the H1 checkpoint folder of a Thomas LCO curve")
    ap.add_argument("--amplitudes", default="0.7,1.45,3.25", help="points studied (the two before each must exist)")
    ap.add_argument("--step", type=float, default=0.15, help="the curve's amplitude step (deg)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--out", default="benchmarks/out/lco_flow_block")
    args = ap.parse_args(argv)
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"--variants: unknown {unknown}; allowed {list(VARIANTS)}")
    rows = [r for a in args.amplitudes.split(",")
            for r in study(Path(args.checkpoint), float(a), args.step, variants, args.mesh, args.tol)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(dict(rows=rows, tol=args.tol, mesh=args.mesh)), indent=1))
    print(f"results in {out}/")


if __name__ == "__main__":
    main()
