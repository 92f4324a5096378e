"""Restarted flexible GMRES with right preconditioning (Saad's FGMRES), on NumPy vectors.

The operator and the preconditioner are callables, so the same routine serves the flow solver (jvp matvecs, sparse-LU
preconditioner) and the coupled aeroelastic system (block preconditioners that may change from one application to
the next — the reason for the flexible variant).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def eisenstat_walker(eta, rnorm, prev_rnorm, forcing_min, forcing_max, gamma=0.9, alpha=2.0) -> float:
    """Next inexact-Newton forcing term, Eisenstat–Walker choice 2 with its safeguard, clipped to the bounds."""
    eta_new = gamma * (rnorm / prev_rnorm) ** alpha
    if gamma * eta**alpha > 0.1:
        eta_new = max(eta_new, gamma * eta**alpha)
    return float(np.clip(eta_new, forcing_min, forcing_max))


@dataclass
class KrylovResult:
    x: np.ndarray
    iterations: int
    residual_norm: float
    converged: bool


def fgmres(matvec, b, precond=None, rtol=1e-3, atol=0.0, restart=30, maxiter=200, x0=None,
           callback=None) -> KrylovResult:
    """Solve A x = b to ‖b − A x‖ ≤ max(rtol‖b‖, atol) with at most `maxiter` matvecs; `callback(iteration,
    residual estimate)` after each one (the residual histories of the adjoint)."""
    if restart < 1 or maxiter < 1:
        raise ValueError(f"fgmres: restart and maxiter must be ≥ 1, got {restart}, {maxiter}")
    precond = precond or (lambda v: v)
    b = np.asarray(b, dtype=float)
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=float)
    bnorm = np.linalg.norm(b)
    target = max(rtol * bnorm, atol)
    r = b - matvec(x) if x0 is not None else b.copy()
    beta = np.linalg.norm(r)
    total = 0
    if beta <= target or bnorm == 0.0:
        return KrylovResult(x, 0, float(beta), True)
    while total < maxiter:
        m = min(restart, maxiter - total)
        V = np.zeros((m + 1, b.size))
        Z = np.zeros((m, b.size))
        H = np.zeros((m + 1, m))
        cs, sn = np.zeros(m), np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        V[0] = r / beta
        k_used = 0
        for k in range(m):
            Z[k] = precond(V[k])
            w = matvec(Z[k])
            total += 1
            # Classical Gram–Schmidt applied twice (CGS2: as orthogonal as modified Gram–Schmidt twice, "twice is
            # enough"), as two matrix-vector products over the basis instead of 2(k+1) vector operations
            basis = V[: k + 1]
            h = basis @ w
            w -= h @ basis
            c = basis @ w
            w -= c @ basis
            H[: k + 1, k] = h + c
            H[k + 1, k] = np.linalg.norm(w)
            breakdown = H[k + 1, k] == 0.0
            if not breakdown:
                V[k + 1] = w / H[k + 1, k]
            for i in range(k):
                t = cs[i] * H[i, k] + sn[i] * H[i + 1, k]
                H[i + 1, k] = -sn[i] * H[i, k] + cs[i] * H[i + 1, k]
                H[i, k] = t
            denom = np.hypot(H[k, k], H[k + 1, k])
            cs[k], sn[k] = (1.0, 0.0) if denom == 0 else (H[k, k] / denom, H[k + 1, k] / denom)
            H[k, k] = cs[k] * H[k, k] + sn[k] * H[k + 1, k]
            H[k + 1, k] = 0.0
            g[k + 1] = -sn[k] * g[k]
            g[k] = cs[k] * g[k]
            k_used = k + 1
            if callback is not None:
                callback(total, abs(g[k + 1]))
            if abs(g[k + 1]) <= target or breakdown:
                break
        y = np.linalg.solve(np.triu(H[:k_used, :k_used]), g[:k_used])
        x = x + Z[:k_used].T @ y
        r = b - matvec(x)
        total += 1
        beta = np.linalg.norm(r)
        if beta <= target:
            return KrylovResult(x, total, float(beta), True)
    return KrylovResult(x, total, float(beta), False)
