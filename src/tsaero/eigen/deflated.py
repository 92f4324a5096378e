"""The bordered systems of eqs. (B.10) and (5.16) solved in deflated form (host side, NumPy / SciPy).

The bordered matrix J_i = [[M - lambda_i K, -K phi_i], [2 phi_i^T M, 0]] of eqs. (5.16), (B.10) inherits the
spread of M - lambda_i K, which maps mode j to (lambda_j - lambda_i) K phi_j: from the gap to the neighbouring
modes up to ~lambda_i omega_n^2 times the stiffness scale, so its condition number grows like n^4 (1-norm
estimates for mode 1 of the beam: 1.7e7, 1.0e10, 6.1e12, 3.8e15 at n = 80, 400, 2000, 10 000;
benchmarks/eigen/conditioning.py) and an LU of it costs adjoint/direct agreement digits.  The solution splits
exactly into

  * its components on the r computed modes, closed-form (the modal formulae, eqs. (5.21), (5.25), with the
    phi_i component fixed by the normalization row and lambda_dot by the phi_i^T row), and
  * the component w in the M-orthogonal complement of span(Phi), where (M - lambda_i K) w = Q^T g with
    Q = I - Phi Phi^T M.  Premultiplied by K^{-1} this is (lambda_i I - K^{-1} M) w = -Q K^{-1} g, a system that is
    symmetric positive definite in the M inner product with eigenvalues lambda_i - lambda_j (j > r), i.e.
    condition number lambda_i / (lambda_i - lambda_{r+1}) (3.03 for the beam's tenth of ten modes, whatever n;
    12-14 CG iterations to 1e-14).

Conjugate gradients on that system started from its first Neumann term -Q K^{-1} g / lambda_i -- which *is* the
correction of the improved modal method, eqs. (5.29), (5.31) -- converge in a few tens of K solves, all with the one
factorization of K that the shift-invert eigensolve already holds (§5.4.2).  The complement operator is symmetric, so
the same solve serves the direct method (B.10) and the adjoint (5.16).

The K solve of the right-hand side is refined (:meth:`FactorCache.K_solve`: its low-mode content makes the plain
LU's error reach every mode); those inside the iteration act on complement vectors and stay plain.
"""
from __future__ import annotations

import numpy as np

from .solve import FactorCache

#: relative residual (M norm) at which the complement conjugate gradients stop
CG_RTOL = 1e-14


def _colnorm_M(M, X):
    return np.sqrt(np.maximum(np.sum(X * (M @ X), axis=0), 0.0))


def complement_solve(cache: FactorCache, lam: np.ndarray, Phi: np.ndarray, G: np.ndarray,
                     rtol: float = CG_RTOL, maxiter: int | None = None):
    """W[:, i] in the M-orthogonal complement of span(Phi) with (M - lambda_i K) W[:, i] = Q^T G[:, i].

    Deflated form of eqs. (5.16)/(B.10) (module docstring): conjugate gradients in the M inner product on
    (lambda_i I - Q K^{-1} M) w = -Q K^{-1} g, all r columns at once, one block K solve per iteration.
    Returns (W, info) with info = {"iterations", "residual"} (largest relative M-norm residual over the columns).
    """
    M = cache.M
    lam = np.asarray(lam, dtype=float)
    n, r = Phi.shape
    G = np.asarray(G, dtype=float).reshape(n, r)
    if r >= n:  # full basis: the complement is empty
        return np.zeros((n, r)), {"iterations": 0, "residual": 0.0}
    maxiter = min(n, 1000) if maxiter is None else int(maxiter)

    def project(X):  # Q X = X - Phi Phi^T M X
        return X - Phi @ (Phi.T @ (M @ X))

    def apply(X):  # (lambda_i I - Q K^{-1} M) X, column i with lambda_i; X in the complement, so a plain solve
        return X * lam[None, :] - project(cache.K_solve(M @ X, refine=False))

    H = -project(cache.K_solve(G))
    hnorm = _colnorm_M(M, H)
    live = hnorm > 0
    safe = np.where(live, hnorm, 1.0)
    X = H / lam[None, :]  # first Neumann term = the improved modal correction, eq. (5.29)
    R = H - apply(X)
    MR = M @ R
    rr = np.sum(R * MR, axis=0)
    P = R.copy()
    it = 0
    res = np.where(live, np.sqrt(np.maximum(rr, 0.0)) / safe, 0.0)
    best = res.copy()
    stall = 0
    while it < maxiter and np.any(res > rtol):
        AP = apply(P)
        pAp = np.sum(P * (M @ AP), axis=0)
        active = (res > rtol) & (pAp > 0)
        alpha = np.where(active, rr / np.where(active, pAp, 1.0), 0.0)
        X = X + P * alpha[None, :]
        R = R - AP * alpha[None, :]
        MR = M @ R
        rr_new = np.sum(R * MR, axis=0)
        beta = np.where(active, rr_new / np.where(rr > 0, rr, 1.0), 0.0)
        P = R + P * beta[None, :]
        rr = rr_new
        it += 1
        res = np.where(live & active, np.sqrt(np.maximum(rr, 0.0)) / safe, np.minimum(res, rtol))
        # Round-off floors the residual near 1e-15 relative; stop once it no longer falls.
        if np.all(res >= 0.5 * best):
            stall += 1
            if stall >= 3:
                break
        else:
            stall = 0
        best = np.minimum(best, res)
    # Twice: Phi is M-orthonormal only to the eigensolver's accuracy, and one pass leaves (I - Phi^T M Phi) Phi^T M X.
    return project(project(X)), {"iterations": it, "residual": float(np.max(best)) if best.size else 0.0}


def _off_diagonal_weights(lam):
    """lambda_j / (lambda_j - lambda_i) at [j, i], zero on the diagonal (the F of eq. (5.21), transposed)."""
    D = lam[:, None] - lam[None, :]
    np.fill_diagonal(D, 1.0)
    W = lam[:, None] / D
    np.fill_diagonal(W, 0.0)
    return W


def direct_solve(cache: FactorCache, lam, Phi, F, g, **cg):
    """(Phi_dot, lam_dot) = J^{-1} [F; g] column by column, J the bordered matrix of eq. (B.10).

    F : (n, r) right-hand sides of the R_1 rows, g : (r,) of the R_2 rows (eq. (5.11) differentiated).
    """
    lam = np.asarray(lam, dtype=float)
    F = np.asarray(F, dtype=float)
    g = np.asarray(g, dtype=float)
    PF = Phi.T @ F
    lam_dot = -lam * np.diag(PF)  # the phi_i^T row: -phi_i^T K phi_i lambda_dot = phi_i^T f_i
    # phi_j^T (f_i + K phi_i lambda_dot_i) = phi_j^T f_i for j != i (K-orthogonality of the modes)
    C = _off_diagonal_weights(lam) * PF
    C[np.diag_indices_from(C)] = 0.5 * g
    W, info = complement_solve(cache, lam, Phi, F, **cg)
    return Phi @ C + W, lam_dot, info


def adjoint_solve(cache: FactorCache, lam, Phi, Phi_bar, lam_bar, **cg):
    """(Psi_R1, psi_R2) = J^{-T} [Phi_bar; lam_bar] column by column, the adjoint equation (5.16)."""
    lam = np.asarray(lam, dtype=float)
    Phi_bar = np.asarray(Phi_bar, dtype=float)
    lam_bar = np.asarray(lam_bar, dtype=float)
    PB = Phi.T @ Phi_bar
    psi2 = 0.5 * np.diag(PB).copy()  # phi_i^T of the first block row, phi_i^T M phi_i = 1
    C = _off_diagonal_weights(lam) * PB
    C[np.diag_indices_from(C)] = -lam * lam_bar  # the last row: -phi_i^T K psi = lam_bar_i
    W, info = complement_solve(cache, lam, Phi, Phi_bar, **cg)
    return Phi @ C + W, psi2, info
