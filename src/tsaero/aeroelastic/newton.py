"""Coupled Newton–Krylov for R(q) = 0 (thesis §3.2–3.3, eqs. 3.3–3.14).

Each Newton step solves J Δq = −R(q) (eq. 3.3) by restarted FGMRES (restart 30) with the exact Jacobian-vector
product J v = jax.jvp of the same coupled residual, to the Eisenstat–Walker forcing tolerance; the step length θ
comes from a backtracking line search with quadratic/cubic interpolation on ½‖R‖² (Armijo condition).

The right preconditioner is block Jacobi (eqs. 3.7–3.8): the motion/CSD block acts on (V_f, ω̄, uⁿ) and the flow
block on ζⁿ; the blocks that couple the two are left to the Krylov solver. The motion/CSD block is the Jacobian of
(R_m, R_p, S_TS) with respect to (V_f, ω̄, uⁿ) at frozen loads,

    P_s = [0  B₂ᵀ; B₁  A],  A = MⁿD_Q + Kⁿ,  B₁ = [−(2V_f/π) f̄ⁿ, Mⁿ (dD_Q/dω̄) uⁿ],  B₂ᵀ = ∂(|α₁|, θ₁)/∂uⁿ
    (eqs. 3.9–3.11),

taken by forward-mode AD of the structural residual, and is applied as
  "direct": a dense LU of P_s (eq. 3.9);
  "schur":  block elimination through the Schur complement S_A = −B₂ᵀA⁻¹B₁ (eqs. 3.10–3.12);
  "sps":    diag(S_A, A)⁻¹, the off-diagonal terms dropped (eq. 3.13);
  "none":   the identity.
`diagonal_correction` = ε_corr adds ε_corr to the two motion rows' diagonal (eq. 3.14). The flow block is the core's
first-order time-spectral preconditioner (`FlowSystem.preconditioner`), optionally with a pseudo-time diagonal
A/Δt at `flow_cfl` (None: the plain Jacobian).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sla

from ..flow.solve import FlowSystem
from ..solvers.krylov import eisenstat_walker, fgmres
from ..solvers.solution import Solution
from .system import AeroelasticState, AeroelasticSystem, Flattener

PRECONDITIONERS = ("direct", "schur", "sps", "none")


def _check_precond(name):
    if name not in PRECONDITIONERS:
        raise ValueError(f"precond: must be one of {', '.join(PRECONDITIONERS)}, got {name!r}")


class StructurePreconditioner:
    """v ↦ P_s⁻¹ v for the motion/CSD block (2 + 2n unknowns), built from the dense block Jacobian."""

    def __init__(self, Ps: np.ndarray, kind: str, correction: float = 0.0):
        _check_precond(kind)
        Ps = np.array(Ps, dtype=float)
        Ps[0, 0] += correction  # eq. (3.14)
        Ps[1, 1] += correction
        self.kind, self.matrix = kind, Ps
        if kind == "direct":
            self._lu = sla.lu_factor(Ps)
        elif kind in ("schur", "sps"):
            C, B2t, B1, A = Ps[:2, :2], Ps[:2, 2:], Ps[2:, :2], Ps[2:, 2:]
            self._A = sla.lu_factor(A)
            AinvB1 = sla.lu_solve(self._A, B1)
            # With the correction the (1,1) block is ε I, so S_A = ε I − B₂ᵀ A⁻¹ B₁ (eq. 3.12 with C = 0 otherwise).
            self._S = sla.lu_factor(C - B2t @ AinvB1)
            self._B2t, self._AinvB1 = B2t, AinvB1

    def __call__(self, y):
        if self.kind == "none":
            return np.array(y)
        if self.kind == "direct":
            return sla.lu_solve(self._lu, y)
        y1, y2 = y[:2], y[2:]
        Ainv_y2 = sla.lu_solve(self._A, y2)
        if self.kind == "sps":  # eq. (3.13)
            return np.concatenate([sla.lu_solve(self._S, y1), Ainv_y2])
        x1 = sla.lu_solve(self._S, y1 - self._B2t @ Ainv_y2)  # eq. (3.12), first row
        x2 = Ainv_y2 - self._AinvB1 @ x1  # second row
        return np.concatenate([x1, x2])


class CoupledProblem:
    """Flat-vector adapter of an `AeroelasticSystem`: jitted residual, jvp, loads and the block preconditioner."""

    def __init__(self, system: AeroelasticSystem):
        self.system = system
        self.fl = Flattener(system.n, system.flow.shape)
        fl = self.fl

        def F(x):
            return fl.flatten(system.residual(fl.unflatten(x)))

        self._F = jax.jit(F)
        self._jvp = jax.jit(lambda x, v: jax.jvp(F, (x,), (v,))[1])
        self._motion = jax.jit(lambda x: system.motion(fl.unflatten(x)))
        self._loads = jax.jit(lambda x: system.loads(fl.unflatten(x)))

        def struct(xs, cl, cm):
            n = system.n
            rm, rp, sh, sa = system.structure_residual(xs[0], xs[1], xs[2 : 2 + n], xs[2 + n :], cl, cm)
            return jnp.concatenate([rm[None], rp[None], sh, sa])

        self._struct_jac = jax.jit(jax.jacfwd(struct))
        self.flow_system = None  # built lazily: its Jacobian colouring compiles on first use

    def residual(self, x):
        return np.array(self._F(jnp.asarray(x)))

    def jvp(self, x):
        # One jvp through everything per matvec. Measured on the medium grid (quiet machine): 26 ms; splitting off
        # the 2n + 2 motion columns (dense, once per Newton step: 200 ms) leaves a 23 ms flow jvp — a net loss at
        # ~12 matvecs per step; jax.linearize (18 ms per matvec) retraces every Newton step (240 ms).
        xj = jnp.asarray(x)
        return lambda v: np.array(self._jvp(xj, jnp.asarray(v)))

    def admissible(self, x):
        s = self.fl.unflatten(np.asarray(x))
        if not (np.isfinite(x).all() and s.vf > 0 and s.omega > 0):
            return False
        q = np.asarray(s.flow)
        g = self.system.flow.cond.gamma
        rho = q[:, 0]
        p = (g - 1.0) * (q[:, 3] - 0.5 * (q[:, 1] ** 2 + q[:, 2] ** 2) / rho)
        return bool((rho > 0).all() and (p > 0).all())

    def structure_block(self, x):
        """The dense Jacobian of (R_m, R_p, S_TS) with respect to (V_f, ω̄, uⁿ) at frozen loads (eq. 3.9)."""
        x = jnp.asarray(x)
        loads = self._loads(x)
        return np.asarray(self._struct_jac(x[: self.fl.n_struct], loads[:, 0], loads[:, 2]))

    def preconditioner(self, x, kind="direct", correction=0.0, flow_cfl=None, flow_block=None):
        """The block-Jacobi P⁻¹ of eq. (3.8); `flow_block` reuses an earlier flow factorization (a lagged block)."""
        ns = self.fl.n_struct
        Ps = StructurePreconditioner(self.structure_block(x), kind, correction)
        Pf = flow_block if flow_block is not None else self.flow_preconditioner(x, flow_cfl)

        def apply(v):
            return np.concatenate([Ps(v[:ns]), Pf(v[ns:])])

        apply.flow_block = Pf
        return apply

    def flow_preconditioner(self, x, flow_cfl=None):
        ns = self.fl.n_struct
        motion = self._motion(jnp.asarray(x))
        if self.flow_system is None:
            self.flow_system = FlowSystem(self.system.flow, motion)
        fs = self.flow_system
        fs.motion = motion
        u = np.asarray(x[ns:])
        diag = np.zeros_like(u) if flow_cfl is None else fs.time_scale(u) / flow_cfl
        return fs.preconditioner(u, diag)


@dataclass(frozen=True)
class CoupledNewtonKrylov:
    """Settings of the coupled Newton–Krylov solve (the solver holds no data)."""

    rtol: float = 1e-10
    atol: float = 1e-13  # the round-off floor of ‖R‖ (≈5e-14 measured on the tiny grid): a small-amplitude point's
    # ‖R₀‖ can be so small that rtol·‖R₀‖ lies below it
    max_steps: int = 40
    precond: str = "direct"
    diagonal_correction: float = 0.0
    flow_cfl: float | None = None
    restart: int = 30
    # The flow block's LU dominates a step's cost (benchmarks/flutter_point.py profile); it may be kept for
    # `flow_refresh_every` steps and is rebuilt early when a linear solve needed more than `flow_refresh_gmres`
    # iterations. The Jacobian-vector products stay exact, so a lagged block costs GMRES iterations, not accuracy.
    flow_refresh_every: int = 10
    flow_refresh_gmres: int = 30
    krylov_maxiter: int = 300
    forcing_initial: float = 0.1
    forcing_max: float = 0.5
    forcing_min: float = 1e-8
    ew_gamma: float = 0.9
    ew_alpha: float = 2.0
    armijo: float = 1e-4
    max_backtracks: int = 10
    callback: object = None

    def __post_init__(self):
        _check_precond(self.precond)
        if not (self.rtol > 0 or self.atol > 0):
            raise ValueError("rtol or atol must be positive")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be ≥ 1, got {self.max_steps}")
        if self.diagonal_correction < 0:
            raise ValueError(f"diagonal_correction must be ≥ 0, got {self.diagonal_correction}")
        if self.flow_refresh_every < 1:
            raise ValueError(f"flow_refresh_every must be ≥ 1, got {self.flow_refresh_every}")
        if self.flow_cfl is not None and self.flow_cfl <= 0:
            raise ValueError(f"flow_cfl must be > 0 or None, got {self.flow_cfl}")

    def solve(self, problem: CoupledProblem | AeroelasticSystem, q0: AeroelasticState) -> Solution:
        if isinstance(problem, AeroelasticSystem):
            problem = CoupledProblem(problem)
        fl = problem.fl
        t0 = time.perf_counter()
        x = np.asarray(fl.flatten(q0), dtype=float)
        if not problem.admissible(x):
            raise ValueError("initial state: V_f and ω must be > 0 and the flow state physical")
        r = problem.residual(x)
        rnorm = r0 = float(np.linalg.norm(r))
        target = max(self.rtol * r0, self.atol)
        eta = self.forcing_initial
        stats = dict(t_precond=0.0, t_krylov=0.0, t_linesearch=0.0, matvecs=0, residuals=1, backtracks=0,
                     flow_factorizations=0)
        Pf, age, last_its = None, 0, 0
        history = [dict(step=0, residual=rnorm, gmres=0, step_length=None, eta=None, vf=float(x[0]), omega=float(x[1]),
                        time=0.0, structure_residual=float(np.linalg.norm(r[: fl.n_struct])),
                        flow_residual=float(np.linalg.norm(r[fl.n_struct :])))]
        message = None
        for step in range(1, self.max_steps + 1):
            if rnorm <= target:
                break
            tp = time.perf_counter()
            if Pf is None or age >= self.flow_refresh_every or last_its > self.flow_refresh_gmres:
                Pf, age = None, 0
                stats["flow_factorizations"] += 1
            P = problem.preconditioner(x, self.precond, self.diagonal_correction, self.flow_cfl, flow_block=Pf)
            Pf, age = P.flow_block, age + 1
            stats["t_precond"] += time.perf_counter() - tp
            J = problem.jvp(x)
            tk = time.perf_counter()
            kr = fgmres(J, -r, P, rtol=eta, restart=self.restart, maxiter=self.krylov_maxiter)
            stats["t_krylov"] += time.perf_counter() - tk
            stats["matvecs"] += kr.iterations
            last_its = kr.iterations if kr.converged else 10**9
            dx = kr.x
            tl = time.perf_counter()
            lam, x_new, r_new, rn_new, nbt = self._line_search(problem, x, r, rnorm, dx, J)
            stats["t_linesearch"] += time.perf_counter() - tl
            stats["backtracks"] += nbt
            stats["residuals"] += nbt + 1
            if x_new is None:
                message = (f"not converged: line search failed at step {step} (residual {rnorm:.3e}, "
                           f"{rnorm / r0:.1e} of the initial; GMRES {kr.iterations} its, linear residual "
                           f"{kr.residual_norm / max(rnorm, 1e-300):.1e})")
                history.append(dict(step=step, residual=rnorm, gmres=kr.iterations, step_length=0.0, eta=eta,
                                    vf=float(x[0]), omega=float(x[1]), time=time.perf_counter() - t0, failed=True))
                break
            prev = rnorm
            x, r, rnorm = x_new, r_new, rn_new
            # Eisenstat–Walker choice 2 with the usual safeguard, never asking for more than the target needs.
            eta = eisenstat_walker(eta, rnorm, prev, self.forcing_min, self.forcing_max, self.ew_gamma, self.ew_alpha)
            eta = min(self.forcing_max, max(eta, 0.5 * target / max(rnorm, 1e-300)))
            history.append(dict(step=step, residual=rnorm, gmres=kr.iterations, step_length=lam, eta=eta,
                                linear_residual=kr.residual_norm / prev, gmres_converged=kr.converged,
                                vf=float(x[0]), omega=float(x[1]), time=time.perf_counter() - t0,
                                structure_residual=float(np.linalg.norm(r[: fl.n_struct])),
                                flow_residual=float(np.linalg.norm(r[fl.n_struct :]))))
            if self.callback is not None:
                self.callback(history[-1])
        converged = bool(np.isfinite(rnorm) and rnorm <= target)
        if message is None:
            steps = len(history) - 1
            message = (f"converged: residual {rnorm:.3e} ≤ {target:.3e} ({rnorm / r0:.1e} of the initial) in {steps} steps"
                       if converged else
                       f"not converged: residual {rnorm:.3e} after {self.max_steps} steps ({rnorm / r0:.1e} of the "
                       f"initial; target {self.rtol:.0e})")
        stats["wall_time"] = time.perf_counter() - t0
        stats["initial_residual"] = r0
        stats["newton_steps"] = len(history) - 1
        stats["gmres_total"] = int(sum(h["gmres"] for h in history))
        return Solution(value=fl.unflatten(jnp.asarray(x)), converged=converged, message=message, history=history,
                        stats=stats)

    def _line_search(self, problem, x, r, rnorm, dx, J):
        """Backtracking on φ(θ) = ½‖R(x + θΔx)‖² with the Armijo condition, quadratic then cubic interpolation."""
        phi0 = 0.5 * rnorm**2
        dphi0 = float(r @ J(dx))
        if not dphi0 < 0:  # not a descent direction for ‖R‖ (an inaccurate linear solve): try it anyway
            dphi0 = -rnorm**2 * 1e-3
        lam, lam_prev, phi_prev = 1.0, None, None
        for k in range(self.max_backtracks + 1):
            xn = x + lam * dx
            phi = np.inf
            if problem.admissible(xn):
                rn = problem.residual(xn)
                nrm = float(np.linalg.norm(rn))
                if np.isfinite(nrm):
                    phi = 0.5 * nrm**2
                    if phi <= phi0 + self.armijo * lam * dphi0:
                        return lam, xn, rn, nrm, k
            if not np.isfinite(phi):
                lam_new = 0.25 * lam
            elif lam_prev is None:
                lam_new = -dphi0 * lam**2 / (2.0 * (phi - phi0 - dphi0 * lam))
            else:
                m = np.array([[1 / lam**2, -1 / lam_prev**2], [-lam_prev / lam**2, lam / lam_prev**2]]) / (lam - lam_prev)
                a, b = m @ np.array([phi - phi0 - dphi0 * lam, phi_prev - phi0 - dphi0 * lam_prev])
                if abs(a) < 1e-300:
                    lam_new = -dphi0 / (2 * b)
                else:
                    disc = max(b * b - 3 * a * dphi0, 0.0)
                    lam_new = (-b + np.sqrt(disc)) / (3 * a)
            lam_prev, phi_prev = (lam, phi) if np.isfinite(phi) else (None, None)
            lam = float(np.clip(lam_new if np.isfinite(lam_new) else 0.5 * lam, 0.1 * lam, 0.5 * lam))
        return lam, None, None, rnorm, self.max_backtracks + 1
