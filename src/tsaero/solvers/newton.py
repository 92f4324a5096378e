"""The one Newton–Krylov driver of tsaero: the flow solves and the coupled aeroelastic solve (thesis §3.2–3.3).

Each step solves (S + J) δ = −R(u) by restarted FGMRES, right-preconditioned, to the Eisenstat–Walker forcing
tolerance (choice 2 with its safeguard, never tighter than the target needs), with J·v the exact Jacobian-vector
product of the problem's residual. The step is then globalized one of two ways:

* ``globalization="pseudo-transient"`` (the flow; ANK [148]): S = diag(A/Δt) at a CFL number that grows as the
  residual falls (switched evolution relaxation), so the iteration turns into Newton's method and converges
  quadratically at the end; the step backtracks only to stay admissible and to keep the residual from blowing up,
  and a rejected step lowers the CFL number.
* ``globalization="line-search"`` (the coupled system, eq. 3.3): S = 0 and backtracking on ½‖R(u + θδ)‖² with
  the Armijo condition, quadratic then cubic interpolation. A failed search is retried once on the direction
  solved to ``forcing_retry`` with a fresh preconditioner (an inexact direction is the usual reason it fails);
  ``forcing_damped`` caps the forcing term after a damped step.

The preconditioner is rebuilt every ``refresh_every`` steps, after a GMRES solve that took more than
``refresh_krylov_iterations`` iterations (or ``refresh_krylov_rate`` iterations per order of reduction, and
KRYLOV_RATE_STALE_FACTOR times the rate of the preconditioner's first solve) or failed, after a rejected or
capped step, and (pseudo time) when the CFL number grew 10× since the build while still below ``cfl_matters``.
The loop lives on the host; the residual and jvp are the problem's (jitted). The problem object supplies, on flat
NumPy vectors:

  residual(u); linearize(u) -> (v -> J v); admissible(u) -> bool;
  preconditioner(u, shift, reuse) -> (v -> P⁻¹ v), where ``reuse`` is the previous preconditioner when no rebuild
  is due (a problem may return it as is or keep its expensive part) and None when it must be rebuilt;
  time_scale(u) -> A/Δt at CFL 1 per unknown (pseudo-transient only); optionally step_limit(u, du) -> the largest
  fraction (≤ 1) of the step it allows, monitor(u, r) -> a dict added to each history entry, and
  preconditioner_shifted = False where the preconditioner leaves the shift out (no rebuild as the CFL grows). A
  preconditioner returned for ``reuse`` None may carry ``seeded = True``: not built at u (another point's), so
  the rate rule does not take its first solve as a fresh preconditioner's.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import checks
from .krylov import eisenstat_walker, fgmres
from .solution import Solution

GLOBALIZATIONS = ("pseudo-transient", "line-search")
KRYLOV_RATE_MIN_ITERATIONS = 8
# A solve is slow by ``refresh_krylov_rate`` only if it is also this many times slower than the first solve with
# the same (freshly built) preconditioner: a block that is slow when new is not cured by building it again. Measured
# (Thomas, medium, H = 3, n = 7, full block, 2.5°): fresh blocks took 16–18 iterations per order, above the n ≤ 3
# threshold of 15, and the absolute rule rebuilt the block on four successive steps at 70–95 s each.
KRYLOV_RATE_STALE_FACTOR = 1.5


@dataclass(frozen=True)
class NewtonKrylov:
    """Settings of a Newton–Krylov solve (the solver holds no data; the problem goes into `solve`)."""

    rtol: float = 1e-10
    atol: float = 0.0
    max_steps: int = 200
    callback: object = None  # called with each history entry
    globalization: str = "pseudo-transient"
    # pseudo-transient continuation
    cfl_initial: float = 5.0
    cfl_max: float = 1e12
    cfl_growth: float = 1.5  # factor per step while the residual falls
    cfl_growth_rising: float = 1.2  # factor per step while it rises by less than 1/cfl_hold_ratio
    cfl_hold_ratio: float = 0.5
    cfl_growth_capped: float = 1.1  # factor per step when the problem capped the step length
    cfl_matters: float = 1e4
    # line search
    armijo: float = 1e-4
    max_backtracks: int = 10
    # linear solves: Eisenstat–Walker forcing (choice 2: γ, α), restarted FGMRES, preconditioner refresh
    forcing_initial: float = 0.1
    forcing_max: float = 0.1
    forcing_min: float = 1e-4
    # the loosest η the target safeguard may set near convergence (None: forcing_max); 1 leaves it uncapped
    forcing_ceiling: float | None = 1.0
    # line search: a failed search is retried once with the direction solved to this forcing term (None: never);
    # after a damped step (θ < 1) the forcing term is at most forcing_damped (None: plain Eisenstat–Walker)
    forcing_retry: float | None = 1e-4
    forcing_damped: float | None = None
    ew_gamma: float = 0.9
    ew_alpha: float = 2.0
    # (restart, maximum iterations) of FGMRES. One cycle of 90: CT6 TS1 medium's last Newton steps needed 29 and 53
    # iterations, restarted every 30 (218 in all); unrestarted 206, the medium stage 14.8–16.0 s against
    # 17.1–18.4 s (benchmarks/README.md "PARDISO for the flow block").
    krylov: tuple = (90, 90)
    # the restart is lowered (to no less than 30) so that FGMRES's two bases of double-precision vectors stay within
    # this many bytes (None: no cap): 90 vectors of a medium wing state (2.2 M unknowns at n = 3) would be 3.2 GB
    krylov_bytes: float | None = 1e9
    refresh_every: int = 3
    refresh_krylov_iterations: int = 30
    # rebuild also after a solve that took more than this many iterations per order of magnitude it reduced the
    # linear residual (None: not): a lagged preconditioner shows in its rate before its iteration count is large
    refresh_krylov_rate: float | None = None
    # stop as stalled when the residual is above stall_ratio × its value stall_steps steps before (None: never),
    # counted only where pseudo time no longer matters (CFL ≥ cfl_matters over those steps): a residual held at a
    # floor by a non-smooth term (limiter chatter) otherwise spends every remaining step there
    stall_steps: int | None = None
    stall_ratio: float = 0.9

    def __post_init__(self):
        checks.one_of(self.globalization, GLOBALIZATIONS, "globalization")
        if not (self.rtol > 0 or self.atol > 0):
            raise ValueError(f"rtol: rtol or atol must be positive, got {self.rtol}, {self.atol}")
        checks.integer(self.max_steps, "max_steps", 1)
        checks.integer(self.refresh_every, "refresh_every", 1)
        if self.stall_steps is not None:
            checks.integer(self.stall_steps, "stall_steps", 1)
        if self.cfl_initial <= 0 or self.cfl_max < self.cfl_initial:
            raise ValueError(f"cfl_initial: need 0 < cfl_initial ≤ cfl_max, got {self.cfl_initial}, {self.cfl_max}")

    @property
    def pseudo_transient(self) -> bool:
        return self.globalization == "pseudo-transient"

    def solve(self, problem, u0) -> Solution:
        t_start = time.perf_counter()
        u = np.array(u0, dtype=float)
        if not problem.admissible(u):
            raise ValueError("initial state: not admissible (non-finite, or a non-physical flow or motion)")
        monitor = getattr(problem, "monitor", lambda u, r: {})
        shifted = getattr(problem, "preconditioner_shifted", True)  # False: its P carries no A/Δt, CFL growth is moot
        r = problem.residual(u)
        rnorm = r0 = float(np.linalg.norm(r))
        target = max(self.rtol * r0, self.atol)
        cfl = self.cfl_initial if self.pseudo_transient else None
        eta = self.forcing_initial
        history = [dict(step=0, residual=rnorm, gmres=0, step_length=None, eta=None, cfl=cfl, time=0.0, **monitor(u, r))]
        stats = dict(matvecs=0, factorizations=0, t_residual=0.0, t_krylov=0.0, t_precond=0.0, rejected=0, backtracks=0)
        P, age, cfl_built, last_krylov, fresh_rate = None, 0, cfl, 0, None
        restart = self.krylov_restart(u.size)
        message = None
        for step in range(1, self.max_steps + 1):
            if rnorm <= target:
                break
            shift = problem.time_scale(u) / cfl if self.pseudo_transient else None
            tp = time.perf_counter()
            refresh = (P is None or age >= self.refresh_every or last_krylov > self.refresh_krylov_iterations
                       or (self.pseudo_transient and shifted and cfl > 10.0 * cfl_built and cfl_built < self.cfl_matters))
            if refresh:
                stats["factorizations"] += 1
                age, cfl_built = 0, cfl
                P = None  # dropped before its successor is built: two medium wing blocks would not fit at once
            P = problem.preconditioner(u, shift, P)
            age += 1
            # a block handed in by the problem (`seeded`: another point's) was not built at this state
            judge_fresh = refresh and not getattr(P, "seeded", False)
            stats["t_precond"] += time.perf_counter() - tp
            jv = problem.linearize(u)
            matvec = jv if shift is None else (lambda v, s=shift, j=jv: s * v + j(v))
            tk = time.perf_counter()
            kr = fgmres(matvec, -r, P, eta, restart=restart, maxiter=self.krylov[1])
            stats["t_krylov"] += time.perf_counter() - tk
            stats["matvecs"] += kr.iterations
            rate = self._rate(kr, rnorm)
            if refresh:
                fresh_rate = rate if judge_fresh else None
            last_krylov = kr.iterations if kr.converged and not self._slow(rate, fresh_rate) else 10**9
            tr = time.perf_counter()
            if self.pseudo_transient:
                lam_cap = float(problem.step_limit(u, kr.x)) if hasattr(problem, "step_limit") else 1.0
                lam, u_new, r_new, rn_new, nbt = self._backtrack(problem, u, rnorm, kr.x, lam_cap)
            else:
                lam_cap = 1.0
                lam, u_new, r_new, rn_new, nbt = self._line_search(problem, u, r, rnorm, kr.x, jv)
                if u_new is None and self.forcing_retry is not None and eta > self.forcing_retry:
                    # The line search failed on an inexact direction (η up to forcing_max while the residual
                    # stalls: EW keeps η large exactly when steps are short, and the short steps come from the
                    # loose direction). Before giving up: the Newton direction to a tight tolerance, with a fresh
                    # preconditioner, and the line search once more.
                    stats["retries"] = stats.get("retries", 0) + 1
                    stats["t_residual"] += time.perf_counter() - tr
                    tp = time.perf_counter()
                    P = None
                    P = problem.preconditioner(u, shift, None)
                    stats["factorizations"] += 1
                    age, fresh_rate = 1, None
                    stats["t_precond"] += time.perf_counter() - tp
                    tk = time.perf_counter()
                    eta = self.forcing_retry
                    kr = fgmres(matvec, -r, P, eta, restart=restart, maxiter=self.krylov[1])
                    stats["t_krylov"] += time.perf_counter() - tk
                    stats["matvecs"] += kr.iterations
                    last_krylov = kr.iterations if kr.converged else 10**9
                    tr = time.perf_counter()
                    lam, u_new, r_new, rn_new, nbt2 = self._line_search(problem, u, r, rnorm, kr.x, jv)
                    nbt += nbt2
            stats["t_residual"] += time.perf_counter() - tr
            stats["backtracks"] += nbt
            entry = dict(step=step, gmres=kr.iterations, eta=eta, linear_residual=kr.residual_norm / rnorm,
                         gmres_converged=kr.converged)
            if u_new is None:
                history.append(dict(entry, residual=rnorm, step_length=0.0, cfl=cfl, rejected=True,
                                    time=time.perf_counter() - t_start, **monitor(u, r)))
                if not self.pseudo_transient:
                    message = (f"not converged: line search failed at step {step} (residual {rnorm:.3e}, "
                               f"{rnorm / r0:.1e} of the initial; GMRES {kr.iterations} its, linear residual "
                               f"{kr.residual_norm / max(rnorm, 1e-300):.1e})")
                    break
                stats["rejected"] += 1
                cfl, P = max(cfl * 0.1, 1e-2), None
                continue
            ratio, prev = rnorm / rn_new, rnorm
            u, r, rnorm = u_new, r_new, rn_new
            if self.pseudo_transient:
                cfl, keep = self._next_cfl(cfl, ratio, lam, lam_cap)
                P = P if keep else None
            eta = eisenstat_walker(eta, rnorm, prev, self.forcing_min, self.forcing_max, self.ew_gamma, self.ew_alpha)
            if self.forcing_damped is not None and lam < 1.0:
                eta = min(eta, self.forcing_damped)  # a damped step: the next direction more exact, not less
            ceiling = self.forcing_max if self.forcing_ceiling is None else self.forcing_ceiling
            eta = min(ceiling, max(eta, 0.5 * target / max(rnorm, 1e-300)))
            history.append(dict(entry, residual=rnorm, step_length=lam, cfl=cfl, time=time.perf_counter() - t_start,
                                **monitor(u, r)))
            if self.callback is not None:
                self.callback(history[-1])
            if self._stalled(history, target):
                message = (f"not converged: stalled at residual {rnorm:.3e} ({rnorm / r0:.1e} of the initial; target "
                           f"{self.rtol:.0e}): above {self.stall_ratio:g} × its value {self.stall_steps} steps before")
                break
        converged = bool(np.isfinite(rnorm) and rnorm <= target)
        if message is None:
            steps = len(history) - 1
            message = (f"converged: residual {rnorm:.3e} ≤ {target:.3e} ({rnorm / r0:.1e} of the initial) in {steps} steps"
                       if converged else
                       f"not converged: residual {rnorm:.3e} after {self.max_steps} steps ({rnorm / r0:.1e} of the "
                       f"initial; target {self.rtol:.0e})"
                       + ("; raise max_steps or lower cfl_initial" if self.pseudo_transient else ""))
        stats.update(wall_time=time.perf_counter() - t_start, initial_residual=r0, steps=len(history) - 1,
                     gmres_total=int(sum(h["gmres"] for h in history)))
        return Solution(value=u, converged=converged, message=message, history=history, stats=stats)

    def krylov_restart(self, unknowns: int) -> int:
        """FGMRES's restart for a system of ``unknowns``: krylov[0], capped by ``krylov_bytes``."""
        restart = int(self.krylov[0])
        if self.krylov_bytes is not None:
            restart = min(restart, max(30, int(self.krylov_bytes // (16 * max(int(unknowns), 1)))))
        return restart

    def _stalled(self, history, target) -> bool:
        n = self.stall_steps
        if n is None or len(history) <= n or history[-1]["residual"] <= target:
            return False
        recent = history[-1 - n:]
        if self.pseudo_transient and min(h["cfl"] for h in recent) < self.cfl_matters:
            return False
        return history[-1]["residual"] > self.stall_ratio * recent[0]["residual"]

    def _rate(self, kr, rnorm) -> float | None:
        """A linear solve's GMRES iterations per order of residual reduction; None where ``refresh_krylov_rate``
        is off or the solve was too short to say."""
        if self.refresh_krylov_rate is None or kr.iterations <= KRYLOV_RATE_MIN_ITERATIONS:
            return None
        orders = np.log10(max(rnorm, 1e-300) / max(kr.residual_norm, 1e-300))
        return kr.iterations / max(orders, 0.3)

    def _slow(self, rate, fresh_rate) -> bool:
        """Whether a solve's ``rate`` calls for a rebuild: above ``refresh_krylov_rate`` and, where the first
        solve with this preconditioner was measured (``fresh_rate``), KRYLOV_RATE_STALE_FACTOR times above that."""
        if rate is None or rate <= self.refresh_krylov_rate:
            return False
        return fresh_rate is None or rate > KRYLOV_RATE_STALE_FACTOR * fresh_rate

    def _next_cfl(self, cfl, ratio, lam, lam_cap):
        """The CFL number after an accepted step, and whether the preconditioner may be kept."""
        if lam < lam_cap:
            return max(cfl * 0.5, self.cfl_initial * 0.1), False
        if lam_cap < 1.0:
            return cfl * self.cfl_growth_capped, True  # a capped step: the pseudo time step is near what the flow takes
        # Grow geometrically while the residual falls (faster once it falls fast: SER), hold it while the residual
        # rises a little, halve it when it rises a lot.
        if ratio >= 1.0:
            cfl *= min(max(self.cfl_growth, ratio), 10.0)
        elif ratio >= self.cfl_hold_ratio:
            cfl *= self.cfl_growth_rising
        else:
            cfl *= 0.5
        return float(np.clip(cfl, self.cfl_initial, self.cfl_max)), True

    @staticmethod
    def _backtrack(problem, u, rnorm, du, lam_cap):
        """Halve the (capped) step until the state is admissible and the residual has not grown 10×."""
        lam, k = lam_cap, 0
        while lam >= lam_cap / 16:
            u_new = u + lam * du
            if problem.admissible(u_new):
                r_new = problem.residual(u_new)
                rn_new = float(np.linalg.norm(r_new))
                if np.isfinite(rn_new) and rn_new < 10.0 * rnorm:
                    return lam, u_new, r_new, rn_new, k
            lam *= 0.5
            k += 1
        return lam, None, None, rnorm, k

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
