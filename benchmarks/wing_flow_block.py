"""The wing's coupled flow block (AGARD 445.6, n instances, 4 modes): peak memory per stage of a flutter point's
pieces, and GMRES iterations of the block's linear solves for the slab variants.

    PYTHONPATH=src python benchmarks/wing_flow_block.py --memory --mesh medium
    PYTHONPATH=src python benchmarks/wing_flow_block.py --slabs --mesh coarse

--memory builds, in turn, the residual, a jvp, the Jacobian, one flow block (the flow-only solve's) and then the
coupled solve's block while the first is alive, printing the peak resident memory of each stage (VmHWM of
/proc/self/status, reset through /proc/self/clear_refs between stages; Linux only). --slabs converges the flow a
few Newton steps from free stream, then solves J + V/Δt at CFL 1e3 and 1e6 by FGMRES(100) to 1e-6 with each
variant of the spanwise slabs (additive with 3 sweeps; symmetric multiplicative with 1 and 2). Writes
benchmarks/out/wing_flow_block.json (merged with an earlier run's).
"""
import argparse
import gc
import json
import time
from pathlib import Path

import numpy as np

import tsaero  # noqa: F401
from tsaero.aeroelastic.newton import CoupledProblem
from tsaero.aeroelastic.wing import first_mode_motion, initial_wing_state
from tsaero.analyses.wing_flutter import wing_system
from tsaero.flow.solve import FlowSystem, flow_system, solve_flow
from tsaero.solvers.krylov import fgmres
from tsaero.solvers.newton import NewtonKrylov

OUT = Path(__file__).parent / "out" / "wing_flow_block.json"
SLABS = (("additive, 3 sweeps", dict(width=1, overlap=0, sweeps=3)),
         ("symmetric multiplicative, 1 sweep", dict(width=1, overlap=0, sweeps=1, multiplicative=True)),
         ("symmetric multiplicative, 2 sweeps", dict(width=1, overlap=0, sweeps=2, multiplicative=True)))


def _gb(key):
    for line in open("/proc/self/status"):
        k, v = line.split(":", 1)
        if k == key:
            return int(v.split()[0]) / 1024**2
    raise KeyError(key)


class Stages:
    def __init__(self):
        self.rows, self.t = [], time.perf_counter()
        open("/proc/self/clear_refs", "w").write("5")

    def __call__(self, name):
        t = time.perf_counter()
        row = dict(stage=name, peak_gb=_gb("VmHWM"), resident_gb=_gb("VmRSS"), wall_s=t - self.t)
        print(f"{name:58s} peak {row['peak_gb']:6.2f} GB  resident {row['resident_gb']:6.2f} GB  {row['wall_s']:6.1f} s",
              flush=True)
        self.rows.append(row)
        open("/proc/self/clear_refs", "w").write("5")
        self.t = time.perf_counter()


def memory(system, s):
    stage = Stages()
    flow = system.flow
    fs = flow_system(flow)
    fs.motion, fs.nodes0 = system.motion(s), flow.nodes0
    u = np.asarray(s.flow).reshape(-1)
    r = fs.residual(u)
    stage("flow residual (compiled and run)")
    fs.linearize(u)(u)
    stage("flow jvp (compiled and run)")
    shift = fs.time_scale(u) / 50.0
    mats = fs.jacobian.matrices(fs._q(u), fs.flow, fs.motion, fs.nodes0, diag=shift.reshape(system.n, -1))
    stage(f"Jacobian ({fs.jacobian.pattern.n_seeds} seeds, batches of {fs.jacobian.seed_batch})")
    del mats
    gc.collect()
    P = fs.preconditioner(u, shift)
    P(r)
    stage("one flow block, built and applied")
    cp = CoupledProblem(system)
    x = cp.fl.flatten(s)
    rc = cp.residual(x)
    cp.linearize(x)(x)
    stage("coupled residual and jvp")
    cp.preconditioner(x)(rc)
    stage("the coupled block, the flow-only block alive")
    return stage.rows


def slabs(system, s, steps):
    flow, motion = system.flow, system.motion(s)
    sol = solve_flow(flow, motion, solver=NewtonKrylov(rtol=1e-4, max_steps=steps))
    u = np.asarray(sol.value).reshape(-1)
    rows = []
    for cfl in (1e3, 1e6):
        for label, opts in SLABS:
            fs = FlowSystem(flow, motion, seed_batch=8, local_solver="schwarz", local_options=opts, precision="single")
            r, J = fs.residual(u), fs.linearize(u)
            shift = fs.time_scale(u) / cfl
            t0 = time.perf_counter()
            P = fs.preconditioner(u, shift)
            tb = time.perf_counter() - t0
            t0 = time.perf_counter()
            P(-r)
            ta = time.perf_counter() - t0
            t0 = time.perf_counter()
            kr = fgmres(lambda v, s=shift, J=J: s * v + J(v), -r, P, 1e-6, restart=100, maxiter=300)
            row = dict(cfl=cfl, slabs=label, build_s=tb, apply_s=ta, gmres=kr.iterations, converged=kr.converged,
                       solve_s=time.perf_counter() - t0, state_residual=sol.history[-1]["residual"])
            print(f"CFL {cfl:.0e}  {label:36s} build {tb:5.1f} s  apply {ta:5.2f} s  GMRES {kr.iterations:3d}"
                  f"{'' if kr.converged else ' (not converged)'}  solve {row['solve_s']:6.1f} s", flush=True)
            rows.append(row)
            del P
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--mach", type=float, default=0.954)
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--memory", action="store_true")
    ap.add_argument("--slabs", action="store_true")
    ap.add_argument("--flow-steps", type=int, default=6, help="--slabs: Newton steps from free stream first")
    a = ap.parse_args()
    system = wing_system("agard445.6", a.mach, a.mesh, 4, a.instances, 0.01)
    s = initial_wing_state(system, 0.33, 0.42, eta_b=first_mode_motion(a.instances, system.r, 0.01))
    out = json.loads(OUT.read_text()) if OUT.exists() else {}
    key = f"{a.mesh}:M{a.mach}:n{a.instances}"
    if a.memory:
        out.setdefault(key, {})["memory"] = memory(system, s)
    if a.slabs:
        out.setdefault(key, {})["slabs"] = slabs(system, s, a.flow_steps)
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
