"""Pseudo-arclength continuation of the coupled system in the Mach number, through steep parts and folds of
V_f(M) (thesis §3.2 extended).

The warm start of §3.2 takes the neighbour's solution as the next point's start: a zero-order predictor in M at
fixed step. Where V_f(M) climbs steeply (Thomas section, medium grid: dV_f/dM ≈ 30 at M = 0.82, doubling every
0.005), the start is far from the solution and Newton stalls; where the branch folds (dM/dV_f = 0), ∂R/∂q is
singular at the fold and no fixed-Mach solve can pass it. Here the Mach number joins the unknowns, z = (q, M), and
the coupled residual is bordered by one scalar equation (Keller's pseudo-arclength condition, taken in the
(M, V_f) plane of the boundary, where the curve is what we want to follow):

    R(q; M) = 0,
    N(q, M) = w [t_M (M − M₁)/s_M + t_V (V_f − V_f,1)/s_V − Δs] = 0,

with (t_M, t_V) the unit secant of the last two converged points in the scaled coordinates (M/s_M, V_f/s_V), Δs
the arclength step and w = s_M ‖∂R/∂M‖ so that N is as sensitive to a unit scaled step as R is. The bordered
Jacobian [∂R/∂q ∂R/∂M; ∂N/∂q ∂N/∂M] stays regular at a simple fold. The predictor is the secant of the whole
state, z₁ + Δs (z₁ − z₀)/|z₁ − z₀|_scaled. Each corrector is the core's Newton–Krylov driver (line search, FGMRES
with exact jvp matvecs in (q, M) jointly), right-preconditioned by the coupled block preconditioner of eq. (3.8)
at the iterate's Mach number and 1/∂N/∂M on the border. When a step brackets the target Mach number, the point at
the target is solved at fixed M from the linear interpolation of the two bracketing states.
"""
from __future__ import annotations

import copy
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..solvers.newton import NewtonKrylov
from ..solvers.solution import Solution, SolverError
from .newton import CoupledNewtonKrylov, CoupledProblem, _flat_residual
from .system import AeroelasticState, AeroelasticSystem


def with_mach(system: AeroelasticSystem, mach) -> AeroelasticSystem:
    """`system` with its one Mach leaf (flow.cond.mach) replaced, a tracer included; nothing else is rebuilt (the
    static definition keeps the original's Mach, which nothing traced reads)."""
    cond = copy.copy(system.flow.cond)
    object.__setattr__(cond, "mach", mach)
    flow = copy.copy(system.flow)
    object.__setattr__(flow, "cond", cond)
    s = copy.copy(system)
    object.__setattr__(s, "flow", flow)
    return s


_residual_m = jax.jit(lambda system, x, m, x0: _flat_residual(with_mach(system, m), x, x0))
_jvp_m = jax.jit(lambda system, x, m, v, dm, x0: jax.jvp(
    lambda y, mm: _flat_residual(with_mach(system, mm), y, x0), (x, m), (v, dm))[1])


class ContinuationError(SolverError):
    """A continuation that did not reach its target; ``record`` holds the path it did follow."""

    def __init__(self, message: str, history: list, record: dict):
        super().__init__(message, history)
        self.record = record


class ArclengthProblem:
    """The bordered system in z = (q flat, M) for the Newton–Krylov driver (residual, linearize, admissible,
    preconditioner, monitor on flat NumPy vectors)."""

    def __init__(self, coupled: CoupledProblem, anchor, tangent, ds: float, scales, weight: float):
        self.coupled, self.system = coupled, coupled.system
        self.m1, self.v1 = map(float, anchor)
        self.tm, self.tv = map(float, tangent)
        self.ds, (self.sm, self.sv), self.w = float(ds), map(float, scales), float(weight)

    def _n(self, m, vf):
        return self.w * (self.tm * (m - self.m1) / self.sm + self.tv * (vf - self.v1) / self.sv - self.ds)

    def residual(self, z):
        x, m = jnp.asarray(z[:-1]), jnp.float64(z[-1])
        r = np.asarray(_residual_m(self.system, x, m, self.coupled.nodes0))
        return np.concatenate([r, [self._n(z[-1], z[0])]])

    def linearize(self, z):
        x, m = jnp.asarray(z[:-1]), jnp.float64(z[-1])
        nodes0 = self.coupled.nodes0

        def jv(v):
            jr = np.asarray(_jvp_m(self.system, x, m, jnp.asarray(v[:-1]), jnp.float64(v[-1]), nodes0))
            return np.concatenate([jr, [self.w * (self.tm * v[-1] / self.sm + self.tv * v[0] / self.sv)]])

        return jv

    def admissible(self, z):
        return bool(0.0 < z[-1] < 1.0) and self.coupled.admissible(z[:-1])

    def monitor(self, z, r):
        return dict(self.coupled.monitor(z[:-1], r[:-1]), mach=float(z[-1]))

    def _inner(self, m):
        inner = CoupledProblem(with_mach(self.system, float(m)), self.coupled.precond, self.coupled.correction,
                               self.coupled.flow_cfl, self.coupled.flow_precision, self.coupled.flow_corrections,
                               self.coupled.flow_time_coupling)
        inner.nodes0 = self.coupled.nodes0
        return inner

    def time_scale(self, z):
        """The pseudo-transient diagonal (a corrector run pseudo-transient): the coupled problem's at the
        iterate's Mach number, 0 on the border row."""
        return np.concatenate([self._inner(z[-1]).time_scale(z[:-1]), [0.0]])

    def step_limit(self, z, dz):
        return self._inner(z[-1]).step_limit(z[:-1], dz[:-1])

    def preconditioner(self, z, shift=None, reuse=None):
        """diag(P(q; M), s_M/w): eq. (3.8)'s block preconditioner of the problem at the iterate's Mach number (its
        flow block lagged like the fixed-Mach solve's; with a pseudo-time shift in a pseudo-transient corrector),
        the border's diagonal inverted."""
        P = self._inner(z[-1]).preconditioner(z[:-1], None if shift is None else shift[:-1],
                                              None if reuse is None else reuse.inner)
        scale = self.sm / self.w / max(abs(self.tm), 0.1)

        def apply(v):
            return np.concatenate([P(v[:-1]), [scale * v[-1]]])

        apply.inner = P
        return apply


def _scaled(m, vf, scales):
    return np.array([m / scales[0], vf / scales[1]])


# the step controls a sweep may set (`tsaero.aeroelastic.sweeps.check_arclength_options`), at their defaults
ARCLENGTH_DEFAULTS = dict(ds=0.5, ds_min=0.02, ds_max=4.0, max_points=40)


def mach_arclength(system: AeroelasticSystem, points, target_mach: float, solver: CoupledNewtonKrylov | None = None,
                   ds: float = ARCLENGTH_DEFAULTS["ds"], ds_min: float = ARCLENGTH_DEFAULTS["ds_min"],
                   ds_max: float = ARCLENGTH_DEFAULTS["ds_max"], scales=(0.005, 0.05),
                   max_points: int = ARCLENGTH_DEFAULTS["max_points"], corrector_rtol: float = 1e-6,
                   corrector_steps: int = 12, grow_steps: int = 6,
                   ptc_cfl: float | None = 10.0, on_point=None, progress=None):
    """Follow the branch through two converged points ``points = [(M₀, q₀), (M₁, q₁)]`` (M₁ > M₀, the same grid and
    n as `system`) to `target_mach` by pseudo-arclength steps (see the module docstring), then solve the point at
    the target with `solver` from the interpolation of the two bracketing points.

    Returns (Solution at the target, record): the record lists every continuation point (M, V_f, Newton steps),
    the arclength steps taken and rejected, and the folds passed (where M turned). The branch is followed through
    folds until a step brackets the target; a step below ``ds_min`` or ``max_points`` points without reaching the
    target raise `ContinuationError` (a `SolverError` carrying the path followed). The step grows ×1.5 after a
    corrector of at most ``grow_steps`` Newton steps.
    A corrector whose line search fails is rerun pseudo-transient from CFL ``ptc_cfl`` (None: not) before the
    step is halved. ``on_point(mach, state)`` is called with each continuation point (to save it).
    The correctors converge to ``corrector_rtol`` (relative): their points serve only as predictors; the point at
    the target is converged by `solver` to its own tolerance.
    """
    checks.mach(target_mach)
    checks.positive(ds, "ds")
    checks.positive(ds_min, "ds_min")
    if len(points) != 2:
        raise ValueError(f"points: need two converged points (M, state) on the branch, got {len(points)}")
    (m0, q0), (m1, q1) = [(float(m), q) for m, q in points]
    if not (m0 < m1 < target_mach):
        raise ValueError(f"points: need M₀ < M₁ < target, got {m0}, {m1}, {target_mach}")
    solver = solver or CoupledNewtonKrylov()
    coupled = solver.problem(system)
    fl = coupled.fl
    z0 = np.concatenate([np.asarray(fl.flatten(q0)), [m0]])
    z1 = np.concatenate([np.asarray(fl.flatten(q1)), [m1]])
    # w: the residual's sensitivity to one scaled Mach unit (one jvp)
    dRdm = _jvp_m(system, jnp.asarray(z1[:-1]), jnp.float64(m1), jnp.zeros(z1.size - 1), jnp.float64(1.0),
                  coupled.nodes0)
    weight = scales[0] * float(jnp.linalg.norm(dRdm))
    corrector = NewtonKrylov(rtol=corrector_rtol, atol=solver.atol, max_steps=corrector_steps,
                             globalization="line-search", krylov=solver.krylov, krylov_bytes=solver.krylov_bytes,
                             forcing_max=solver.forcing_max,
                             forcing_min=solver.forcing_min, forcing_ceiling=solver.forcing_ceiling,
                             refresh_every=solver.refresh_every, forcing_damped=solver.forcing_damped,
                             forcing_retry=solver.forcing_retry, callback=solver.callback)
    path = [dict(mach=m0, vf=float(z0[0])), dict(mach=m1, vf=float(z1[0]))]
    record = dict(points=path, rejected=[], weight=weight, scales=list(scales), folds=[])
    t0 = time.perf_counter()
    for _ in range(max_points):
        sec = _scaled(z1[-1], z1[0], scales) - _scaled(z0[-1], z0[0], scales)
        length = float(np.linalg.norm(sec))
        t = sec / length
        while True:
            zp = z1 + (ds / length) * (z1 - z0)
            prob = ArclengthProblem(coupled, (z1[-1], z1[0]), t, ds, scales, weight)
            sol = corrector.solve(prob, zp) if prob.admissible(zp) else None
            if sol is not None and sol.converged:
                break
            if sol is not None and ptc_cfl is not None:  # the line search stalled: the corrector pseudo-transient
                sol = dataclasses.replace(corrector, globalization="pseudo-transient", cfl_initial=ptc_cfl,
                                          max_steps=3 * corrector_steps).solve(prob, zp)
                if sol.converged:
                    break
            record["rejected"].append(dict(from_mach=float(z1[-1]), ds=ds,
                                           message="predictor not admissible" if sol is None else sol.message))
            if progress:
                progress(f"  arclength step Δs = {ds:.3g} from M = {z1[-1]:.5f} rejected: "
                         f"{record['rejected'][-1]['message']}")
            ds *= 0.5
            if ds < ds_min:
                raise ContinuationError(f"arclength continuation: step below {ds_min} at M = {z1[-1]:.5f}, "
                                        f"V_f = {z1[0]:.5f}", [] if sol is None else sol.history, record)
        z0, z1 = z1, np.asarray(sol.value)
        steps = len(sol.history) - 1
        path.append(dict(mach=float(z1[-1]), vf=float(z1[0]), ds=ds, newton_steps=steps,
                         gmres=int(sum(h["gmres"] for h in sol.history)), tangent=t.tolist()))
        if on_point is not None:
            on_point(float(z1[-1]), fl.unflatten(jnp.asarray(z1[:-1])))
        if progress:
            progress(f"  arclength point: M = {z1[-1]:.5f}, V_f = {z1[0]:.5f} (Δs = {ds:.3g}, {steps} Newton steps, "
                     f"tangent (t_M, t_V) = ({t[0]:.3f}, {t[1]:.3f}), {time.perf_counter() - t0:.0f} s)")
        if (z0[-1] - target_mach) * (z1[-1] - target_mach) <= 0:  # the step brackets the target
            break
        if (z1[-1] - z0[-1]) * (z0[-1] - path[-3]["mach"]) < 0:  # M turned: a fold; follow the branch on
            record["folds"].append(dict(mach=float(z0[-1]), vf=float(z0[0])))
            if progress:
                progress(f"  fold of the branch at M ≈ {z0[-1]:.5f}, V_f ≈ {z0[0]:.5f}")
        ds = min(ds * (1.5 if steps <= grow_steps else 1.0), ds_max)
    else:
        raise ContinuationError(f"arclength continuation: target M = {target_mach} not reached in {max_points} "
                                f"points (at M = {z1[-1]:.5f}, V_f = {z1[0]:.5f}; folds at "
                                f"{[round(f['mach'], 6) for f in record['folds']]})", [], record)
    # the target between z0 and z1: interpolate, then the fixed-Mach solve
    f = (target_mach - z0[-1]) / (z1[-1] - z0[-1])
    zt = z0 + f * (z1 - z0)
    target = system if float(system.mach) == float(target_mach) else system.at(mach=float(target_mach))
    sol: Solution = solver.solve(target, fl.unflatten(jnp.asarray(zt[:-1])))
    record.update(wall_time_s=time.perf_counter() - t0, final_message=sol.message,
                  final_newton_steps=len(sol.history) - 1)
    return sol, record


def branch_points(states) -> list[tuple[float, AeroelasticState]]:
    """(M, state) pairs from a sweep's records (converged points with their states), in Mach order."""
    return sorted((float(r["mach"]), r["state"]) for r in states if r.get("converged") and r.get("state") is not None)
