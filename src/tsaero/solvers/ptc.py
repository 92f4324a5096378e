"""Pseudo-transient continuation into Newton–Krylov (the flow solver's outer loop; thesis §2.3, ANK [148]).

Each step solves (diag(A/Δt) + J) δ = −R with J·v the exact Jacobian-vector product of the residual the problem
defines, by FGMRES right-preconditioned with a factorized approximate Jacobian. The pseudo time step grows as the
residual falls (switched evolution relaxation), so the iteration turns into Newton's method and converges
quadratically at the end. The loop lives on the host: the residual and jvp are jitted, the preconditioner is SciPy.

The problem object supplies, on flat NumPy vectors:
  residual(u), linearize(u) -> (v -> J v), time_scale(u) -> A/Δt at CFL 1 per unknown,
  preconditioner(u, diag) -> (v -> P⁻¹ v), admissible(u) -> bool, and optionally
  step_limit(u, du) -> the largest fraction of the step (≤ 1) it allows.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .krylov import eisenstat_walker, fgmres
from .solution import Solution


@dataclass(frozen=True)
class PseudoTransientNewtonKrylov:
    rtol: float = 1e-10
    atol: float = 0.0
    max_steps: int = 200
    cfl_initial: float = 5.0
    cfl_max: float = 1e12
    cfl_growth: float = 1.5  # factor per step while the residual falls
    cfl_growth_rising: float = 1.2  # factor per step while it rises by less than 1/cfl_hold_ratio
    cfl_hold_ratio: float = 0.5
    cfl_growth_capped: float = 1.1  # factor per step when the problem capped the step length
    forcing_max: float = 0.1
    forcing_min: float = 1e-4
    restart: int = 30
    krylov_maxiter: int = 90
    refresh_every: int = 3  # preconditioner factorizations: at least every k steps (and after a rejected step)
    refresh_krylov_iterations: int = 30  # ... and after a step whose GMRES took more iterations than this
    cfl_matters: float = 1e4  # ... and after CFL grew 10× since the factorization, while below this
    callback: object = None

    def __post_init__(self):
        if not (self.rtol > 0 or self.atol > 0):
            raise ValueError("rtol or atol must be positive")
        if self.cfl_initial <= 0 or self.cfl_max < self.cfl_initial:
            raise ValueError(f"need 0 < cfl_initial ≤ cfl_max, got {self.cfl_initial}, {self.cfl_max}")
        if self.refresh_every < 1:
            raise ValueError(f"refresh_every must be ≥ 1, got {self.refresh_every}")

    def solve(self, problem, u0) -> Solution:
        t_start = time.perf_counter()
        u = np.array(u0, dtype=float)
        r = problem.residual(u)
        rnorm = float(np.linalg.norm(r))
        r0 = rnorm
        target = max(self.rtol * r0, self.atol)
        cfl = self.cfl_initial
        eta = self.forcing_max
        history = [dict(step=0, residual=rnorm, cfl=cfl, krylov=0, time=0.0)]
        stats = dict(matvecs=0, factorizations=0, t_residual=0.0, t_krylov=0.0, t_precond=0.0, rejected=0)
        precond, since_refresh, cfl_built, last_krylov = None, None, cfl, 0
        prev_rnorm = rnorm
        message = None
        for step in range(1, self.max_steps + 1):
            if not np.isfinite(rnorm):
                message = f"residual became non-finite at step {step}"
                break
            if rnorm <= target:
                break
            scale = problem.time_scale(u)
            diag = scale / cfl
            tp = time.perf_counter()
            # Refactorize on schedule, or early when the pseudo time step moved a lot since the factorization
            # while it still shapes the matrix, or when GMRES needed many iterations last time.
            stale = precond is not None and (
                since_refresh >= self.refresh_every
                or (cfl > 10.0 * cfl_built and cfl_built < self.cfl_matters)
                or last_krylov > self.refresh_krylov_iterations
            )
            if precond is None or stale:
                precond = problem.preconditioner(u, diag)
                stats["factorizations"] += 1
                since_refresh, cfl_built = 0, cfl
            stats["t_precond"] += time.perf_counter() - tp
            since_refresh += 1
            jv = problem.linearize(u)
            tk = time.perf_counter()
            kr = fgmres(lambda v: diag * v + jv(v), -r, precond, rtol=eta, restart=self.restart, maxiter=self.krylov_maxiter)
            stats["t_krylov"] += time.perf_counter() - tk
            stats["matvecs"] += kr.iterations
            last_krylov = kr.iterations
            # The problem may cap the step (a physicality limit on relative changes); then backtrack only to keep
            # the state admissible and the residual from blowing up.
            lam_cap = float(problem.step_limit(u, kr.x)) if hasattr(problem, "step_limit") else 1.0
            lam, accepted = lam_cap, False
            tr = time.perf_counter()
            while lam >= lam_cap / 16:
                u_new = u + lam * kr.x
                if problem.admissible(u_new):
                    r_new = problem.residual(u_new)
                    rn_new = float(np.linalg.norm(r_new))
                    if np.isfinite(rn_new) and rn_new < 10.0 * rnorm:
                        accepted = True
                        break
                lam *= 0.5
            stats["t_residual"] += time.perf_counter() - tr
            if not accepted:
                stats["rejected"] += 1
                cfl = max(cfl * 0.1, 1e-2)
                precond = None
                history.append(dict(step=step, residual=rnorm, cfl=cfl, krylov=kr.iterations, rejected=True,
                                    time=time.perf_counter() - t_start))
                continue
            ratio = rnorm / rn_new
            u, r, prev_rnorm, rnorm = u_new, r_new, rnorm, rn_new
            if lam < lam_cap:
                cfl = max(cfl * 0.5, self.cfl_initial * 0.1)
                precond = None
            elif lam_cap < 1.0:
                cfl *= self.cfl_growth_capped  # a capped step: the pseudo time step is near what the flow takes now
            else:
                # Grow geometrically while the residual falls (faster once it falls fast: SER), hold it while the
                # residual rises a little, halve it when it rises a lot.
                if ratio >= 1.0:
                    cfl *= min(max(self.cfl_growth, ratio), 10.0)
                elif ratio >= self.cfl_hold_ratio:
                    cfl *= self.cfl_growth_rising
                else:
                    cfl *= 0.5
                cfl = float(np.clip(cfl, self.cfl_initial, self.cfl_max))
            eta = eisenstat_walker(eta, rnorm, prev_rnorm, self.forcing_min, self.forcing_max)
            eta = max(eta, 0.5 * target / max(rnorm, 1e-300))
            history.append(dict(step=step, residual=rnorm, cfl=cfl, krylov=kr.iterations, step_length=lam,
                                time=time.perf_counter() - t_start))
            if self.callback is not None:
                self.callback(history[-1])
        converged = rnorm <= target and np.isfinite(rnorm)
        if message is None:
            message = (
                f"converged: residual {rnorm:.3e} ≤ {target:.3e} ({rnorm / r0:.1e} of the initial) in {len(history) - 1} steps"
                if converged
                else f"not converged: residual {rnorm:.3e} after {self.max_steps} steps "
                f"({rnorm / r0:.1e} of the initial; target {self.rtol:.0e}); raise max_steps or lower cfl_initial"
            )
        stats["wall_time"] = time.perf_counter() - t_start
        stats["initial_residual"] = r0
        return Solution(value=u, converged=bool(converged), message=message, history=history, stats=stats)
