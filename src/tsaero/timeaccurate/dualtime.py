"""Dual (pseudo) time stepping of the time-accurate Euler reference (`tsaero.flow.bdf`): the march in physical time.

Each physical step is a nonlinear system in q^{m+1}, solved by the core's Newton–Krylov driver in pseudo-transient
mode (`tsaero.solvers.newton`) with the colouring-assembled first-order Jacobian (plus c₀A/Δt) as preconditioner;
its factorization can be reused over several physical steps (``reuse_preconditioner``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..flow.bdf import TimeAccurateFlow, bdf_coefficients
from ..flow.solve import is_physical, mean_flow, step_fraction_limit
from ..solvers.jacobian import StructuredJacobian, block_diagonal_solver
from ..solvers.newton import NewtonKrylov
from ..solvers.solution import Solution

# A step whose residual has not fallen below 0.9 × its value this many Newton steps before is stopped as stalled.
# Measured (the coarse supercritical max-vf optimum marched from its LCO at V_f 1.09): step 46 chattered between
# ‖R‖ 5e-5 and 1e-3 at full Newton steps for its 30 steps and the 30 of the retry, in each of 7 sub-iterations
# (40 s of the first 60 steps' 90 s); stopped after 8, the sub-iterations moved the section on and the step
# converged in its sixth (9 s; 60 steps in 47 s, the same motion to the printed digits).
STEP_STALL_STEPS = 8


def step_solver(rtol: float = 1e-6, max_steps: int = 30, stall_steps: int | None = STEP_STALL_STEPS) -> NewtonKrylov:
    """The pseudo-time solver of one physical step (see `DualTimeStepper`); ``stall_steps``: see STEP_STALL_STEPS
    (None: never stopped before ``max_steps``)."""
    if not (0 < rtol < 1):
        raise ValueError(f"step_rtol: per-step residual reduction must be in (0, 1), got {rtol}")
    # cfl_matters = 0: the stall rule counts from the first step (pseudo time is Newton's method here at once)
    return NewtonKrylov(rtol=rtol, cfl_initial=1e3, max_steps=max_steps, refresh_every=10**6, cfl_matters=0.0,
                        stall_steps=stall_steps)


class _StepSystem:
    """One physical step as the flat-vector problem of the Newton–Krylov driver (see tsaero.solvers.newton)."""

    def __init__(self, stepper: "DualTimeStepper"):
        self.s = stepper
        self.args = None
        self.first_call = True
        self.reused = False

    def _q(self, u):
        return jnp.asarray(u).reshape(self.s.flow.shape)

    def residual(self, u):
        return np.asarray(self.s._res(self._q(u), *self.args)).reshape(-1)

    def linearize(self, u):
        q = self._q(u)
        return lambda v: np.asarray(self.s._jvp(q, self._q(v), *self.args)).reshape(-1)

    def time_scale(self, u):
        return np.broadcast_to(np.asarray(self.s._scale(self._q(u), *self.args[1:]))[None], self.s.flow.shape).reshape(-1)

    def preconditioner(self, u, shift, reuse=None):
        s = self.s
        if reuse is not None:
            return reuse
        if self.first_call and s._pc is not None and s._pc_age < s.reuse_preconditioner:
            self.first_call = False
            self.reused = True
            return s._pc
        self.first_call = False
        t0 = time.perf_counter()
        mats = s.jacobian.matrices(self._q(u)[None], *self.args, diag=shift.reshape(1, -1))
        # double precision: a coupled march with hard steps (the Isogai medium march of an optimized section from
        # its LCO state, steps 13 on) reached step 19 in 553 s with single-precision factors, in 217 s with double
        s._pc = block_diagonal_solver(mats, s.jacobian.permutation(), s.jacobian.timings, "double")
        s._pc_age = 0
        s.stats["factorizations"] += 1
        s.stats["t_factor"] += time.perf_counter() - t0
        return s._pc

    def step_limit(self, u, du):
        return float(self.s._limit(self._q(u)[None], self._q(du)[None]))

    def admissible(self, u):
        return bool(self.s._adm(self._q(u)[None]))


@dataclass
class StepRecord:
    t: float
    alpha: float
    plunge_c: float
    loads: np.ndarray
    converged: bool
    newton: int
    residual0: float
    residual: float
    order: int


class DualTimeStepper:
    """March the time-accurate flow: BDF1 first step, BDF2 after; each step converged by pseudo time / Newton.

    A step is converged when its residual ‖R*‖₂ has fallen by ``solver.rtol`` from its value at the initial guess
    (the second-order extrapolation 2q^m − q^{m−1}, or q^m on the first step), or below ``solver.atol``. A step
    that does not converge is recorded as such (`StepRecord.converged`) and the march goes on; `all_converged`
    says whether every step did.
    """

    def __init__(self, flow: TimeAccurateFlow, dt: float, solver: NewtonKrylov | None = None,
                 reuse_preconditioner: int = 1, extrapolate: bool = True, max_relative_change: float = 0.2):
        self.flow, self.dt = flow, checks.positive(dt, "dt")
        checks.integer(reuse_preconditioner, "reuse_preconditioner", 1)
        # Large pseudo time steps from the start: the physical term c₀A/Δt already makes the step system well
        # conditioned; the factorization is kept for the whole step and over `reuse_preconditioner` steps
        # (refresh only on a rejected/capped step or a slow GMRES). cfl_matters = 0 turns off the refresh on CFL
        # growth meant for steady solves: it refactorized every step (CT6 N = 256, coarse: 0.288 → 0.133 s per
        # step, loads equal to 4e-9).
        self.solver = solver or step_solver()
        self.reuse_preconditioner = int(reuse_preconditioner)
        self.extrapolate = extrapolate
        self._res = jax.jit(flow.step_residual)
        self._jvp = jax.jit(lambda q, v, *a: jax.jvp(lambda x: flow.step_residual(x, *a), (q,), (v,))[1])
        self._scale = jax.jit(flow.pseudo_time_scale)
        # the checks read the mean flow (ρ, ρu, ρv, ρE) only: a RANS state's ρν̃ is no energy
        self._adm = jax.jit(lambda q: is_physical(mean_flow(flow, q), flow.cond.gamma))
        self._limit = jax.jit(lambda q, dq: step_fraction_limit(mean_flow(flow, q), mean_flow(flow, dq),
                                                                flow.cond.gamma, max_relative_change))
        self._loads = jax.jit(flow.loads)
        # a viscous step's loads need the wall's velocity, i.e. the step's levels (`TimeAccurateRansFlow.step_loads`)
        self._step_loads = jax.jit(flow.step_loads) if hasattr(flow, "step_loads") else None
        self.jacobian = StructuredJacobian(flow.local_residual, (1,) + flow.shape)
        self._pc, self._pc_age = None, 0
        self.stats = dict(factorizations=0, t_factor=0.0, newton=0, steps=0, wall_time=0.0)
        self.q_hist, self.a_hist, self.h_hist = [], [], []
        self.t = 0.0
        # the step that produced q^m from q^{m−1}: with `dt` of the next step it sets the BDF2 coefficients of a
        # variable step (an aeroelastic march halves a step its sub-iterations cannot converge)
        self.dt_prev = self.dt
        self.records: list[StepRecord] = []

    def set_dt(self, dt: float):
        """The physical step of the next steps (the history stays: `dt_prev` makes the next BDF2 step a
        variable one); a factorization of the old step's c₀A/Δt is dropped."""
        dt = checks.positive(dt, "dt")
        if dt != self.dt:
            self.dt, self._pc = dt, None
        return self

    # ---- history ----
    def start(self, q0, alpha0: float = 0.0, plunge_c0: float = 0.0, t0: float = 0.0, previous=None):
        """Initial condition: the flow q0 (4, ni, nj) around the section at (α₀, h₀) at t0.

        Without ``previous`` the section was at rest before t0 and the first step is BDF1. With ``previous =
        (q, α, h)`` at t0 − Δt (e.g. from a periodic time-spectral solution) the history is complete and the
        march is BDF2 from the first step.
        """
        q0 = jnp.asarray(q0)
        if q0.shape != self.flow.shape:
            raise ValueError(f"q0: expected shape {self.flow.shape}, got {q0.shape}")
        self.q_hist, self.a_hist, self.h_hist = [q0], [float(alpha0)], [float(plunge_c0)]
        if previous is not None:
            qp, ap, hp = previous
            qp = jnp.asarray(qp)
            if qp.shape != self.flow.shape:
                raise ValueError(f"previous: expected a flow of shape {self.flow.shape}, got {qp.shape}")
            self.q_hist, self.a_hist, self.h_hist = [qp, q0], [float(ap), float(alpha0)], [float(hp), float(plunge_c0)]
        self.t = float(t0)
        self.dt_prev = self.dt
        self.records = []
        return self

    @property
    def q(self):
        return self.q_hist[-1]

    @property
    def order(self) -> int:
        return 1 if len(self.q_hist) < 2 else 2

    def _args(self, alpha_new, plunge_c_new):
        order = self.order
        coef = jnp.asarray(bdf_coefficients(order, self.dt / self.dt_prev))
        qm = self.q_hist[-1]
        qm1 = self.q_hist[-2] if order == 2 else qm
        am1 = self.a_hist[-2] if order == 2 else self.a_hist[-1]
        hm1 = self.h_hist[-2] if order == 2 else self.h_hist[-1]
        a3 = jnp.asarray([alpha_new, self.a_hist[-1], am1], dtype=float)
        h3 = jnp.asarray([plunge_c_new, self.h_hist[-1], hm1], dtype=float)
        return (jnp.stack([qm, qm1]), a3, h3, coef, jnp.asarray(self.dt))

    def guess(self):
        if self.extrapolate and len(self.q_hist) >= 2:
            w = self.dt / self.dt_prev
            return (1.0 + w) * self.q_hist[-1] - w * self.q_hist[-2]
        return self.q_hist[-1]

    # ---- one step ----
    def solve_step(self, alpha_new: float, plunge_c_new: float = 0.0, q_guess=None, atol: float | None = None,
                   retry: bool = True) -> Solution:
        """Converge R*(q^{m+1}) = 0 for the section at (α, h) at t + Δt, without advancing the history.

        ``atol`` overrides the solver's absolute tolerance: the coupling sub-iterations pass the first
        sub-iteration's target, since a restart from an already converged state cannot fall by ``rtol`` again.
        ``retry`` False: a step that fails with a reused factorization is not solved again with a fresh one (a
        caller that will halve the step instead: `AeroelasticMarcher`).
        """
        t0 = time.perf_counter()
        system = _StepSystem(self)
        system.args = self._args(alpha_new, plunge_c_new)
        u0 = np.asarray(self.guess() if q_guess is None else q_guess).reshape(-1)
        if not system.admissible(u0):
            u0 = np.asarray(self.q_hist[-1]).reshape(-1)
        solver = self.solver if atol is None else replace(self.solver, atol=float(atol))
        sol = solver.solve(system, u0)
        if not sol.converged and system.reused and retry:
            # The factorization carried over from earlier steps can be too stale for this one: retry once from
            # the same guess with a fresh one. (It does not help a step that stalls on a non-smooth point of the
            # residual — seen once in 1179 steps of a coarse LCO march — which stays flagged not converged.)
            self._pc = None  # past its first call the step system factorizes afresh
            retry = solver.solve(system, u0)
            self.stats["retries"] = self.stats.get("retries", 0) + 1
            retry.history = sol.history + retry.history
            sol = retry
        sol.value = jnp.asarray(sol.value.reshape(self.flow.shape))
        sol.stats["order"] = self.order
        self.stats["newton"] += len(sol.history) - 1
        self.stats["wall_time"] += time.perf_counter() - t0
        return sol

    def loads(self, q, alpha, plunge_c):
        return np.asarray(self._loads(q, jnp.asarray(float(alpha)), jnp.asarray(float(plunge_c))))

    def step_loads(self, q, alpha_new, plunge_c_new):
        """[Cl, Cd, Cm] of a solved (not yet committed) step to (α, h) at t + Δt: for a viscous flow from the
        step's own levels (the wall's friction at its BDF velocity, `TimeAccurateRansFlow.step_loads`), else at
        the position (`loads`)."""
        if self._step_loads is None:
            return self.loads(q, alpha_new, plunge_c_new)
        return np.asarray(self._step_loads(q, *self._args(alpha_new, plunge_c_new)))

    def commit(self, sol: Solution, alpha_new: float, plunge_c_new: float) -> StepRecord:
        """Accept a solved step: advance time and history; return its record (loads at t^{m+1})."""
        order = self.order
        loads = self.step_loads(sol.value, alpha_new, plunge_c_new)  # before the history moves on
        self.q_hist = (self.q_hist + [sol.value])[-2:]
        self.a_hist = (self.a_hist + [float(alpha_new)])[-2:]
        self.h_hist = (self.h_hist + [float(plunge_c_new)])[-2:]
        self.t += self.dt
        self.dt_prev = self.dt
        self._pc_age += 1
        self.stats["steps"] += 1
        rec = StepRecord(self.t, float(alpha_new), float(plunge_c_new), loads,
                         bool(sol.converged), len(sol.history) - 1, float(sol.history[0]["residual"]),
                         float(sol.history[-1]["residual"]), order)
        self.records.append(rec)
        return rec

    def step(self, alpha_new: float, plunge_c_new: float = 0.0) -> StepRecord:
        sol = self.solve_step(alpha_new, plunge_c_new)
        return self.commit(sol, alpha_new, plunge_c_new)

    @property
    def all_converged(self) -> bool:
        return all(r.converged for r in self.records)
