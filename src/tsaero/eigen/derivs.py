"""Forward and reverse derivatives of the generalized eigenproblem (thesis ch. 5).

Reverse (``eigh_vjp``) computes the seeds of eq. (5.10),

    M_bar = dPhi/dM^T Phi_bar + dLam/dM^T Lam_bar,   K_bar likewise,

by
  * ``"adjoint"``: one bordered adjoint solve per seeded eigenpair, eq. (5.16), then
    eq. (5.20)  -- exact;
  * ``"modal"``: projection on the r computed modes, eq. (5.25) -- only matrix products,
    exact for eigenvalue seeds, truncation error eq. (5.27) for eigenvector seeds;
  * ``"improved_modal"``: eq. (5.30) with the r solves K Y = Phi_bar of eq. (5.31) sharing
    one factorization of K.

Forward (``eigh_jvp``) gives the matching tangent formulae: eq. (B.10) (direct method,
pairs with the adjoint), eq. (5.21) (modal) and eq. (5.29) (improved modal); they exist
for the dot-product test of eq. (5.22)/(B.8) and as the FAD baseline.

Conventions: M_bar, K_bar are the gradients with respect to M and K taken as general
(unsymmetric) matrices, exactly as eqs. (5.20), (5.25), (5.30) write them; for a symmetric
perturbation only their symmetric part matters.  F_ij = lambda_i/(lambda_j - lambda_i)
(F_ii = 0), G_ij = lambda_i/lambda_j.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import _checks as chk
from .deflated import adjoint_solve, direct_solve
from .lowrank import LowRank
from .solve import FactorCache, get_cache

REVERSE_METHODS = ("adjoint", "modal", "improved_modal")
FORWARD_METHODS = ("direct", "modal", "improved_modal")
#: how the bordered systems (5.16)/(B.10) are solved: "deflated" (modal part closed-form, complement by conjugate
#: gradients on the K^{-1}-premultiplied system, see tsaero.eigen.deflated) or "bordered" (LU of J as written)
BORDERED_FORMS = ("deflated", "bordered")


def f_matrix(lam: np.ndarray) -> np.ndarray:
    """F_ij = lambda_i / (lambda_j - lambda_i), F_ii = 0 (eq. (5.21))."""
    lam = np.asarray(lam, dtype=float)
    D = lam[None, :] - lam[:, None]
    np.fill_diagonal(D, 1.0)
    F = lam[:, None] / D
    np.fill_diagonal(F, 0.0)
    return F


def g_matrix(lam: np.ndarray) -> np.ndarray:
    """G_ij = lambda_i / lambda_j (eq. (5.29))."""
    lam = np.asarray(lam, dtype=float)
    return lam[:, None] / lam[None, :]


def _prepare(M, K, lam, Phi, cache):
    cache = get_cache(M, K, cache)
    lam, Phi = chk.check_eigpairs(cache.n, lam, Phi)
    return cache, lam, Phi


# ----------------------------------------------------------------------------- reverse
def _modal_cores(lam, P, lam_bar, improved):
    """r x r cores C_M, C_K with M_bar = Phi C_M Phi^T (+ ...), eqs. (5.25), (5.30)."""
    H = f_matrix(lam)
    if improved:
        H = H - g_matrix(lam)
    A = np.diag(lam * lam_bar) + H * P
    C_M = A - 0.5 * np.diag(np.diag(P))
    C_K = -A * lam[None, :]
    return C_M, C_K


def eigh_vjp(M, K, lam, Phi, lam_bar=None, Phi_bar=None, method: str = "adjoint",
             dense: bool = False, *, cache: FactorCache | None = None, form: str = "deflated"):
    """Reverse seeds (M_bar, K_bar) of eq. (5.10) for the r eigenpairs (lam, Phi).

    Parameters
    ----------
    M, K : the (n, n) matrices the eigenpairs solve (dense or scipy.sparse).
    lam, Phi : (r,), (n, r) eigenpairs from :func:`generalized_eigh` (distinct lam > 0,
        Phi^T M Phi = I).
    lam_bar, Phi_bar : (r,), (n, r) reverse seeds (None = zero).
    method : "adjoint" (eqs. (5.16), (5.20)), "modal" (eq. (5.25)) or "improved_modal"
        (eqs. (5.30), (5.31)).
    dense : False -> two :class:`LowRank` objects holding n x r factors (§5.4.1);
        True -> two dense (n, n) arrays.
    cache : optional :class:`FactorCache` of (M, K) whose factorization of K and bordered
        LUs are reused (§5.4.2).
    form : how the adjoint system (5.16) is solved, "deflated" (default, well conditioned) or "bordered" (an LU of
        the bordered matrix as eq. (5.16) writes it); ignored by the modal methods.
    """
    chk.check_method(method, REVERSE_METHODS)
    if form not in BORDERED_FORMS:
        raise ValueError(f"form must be one of {BORDERED_FORMS}, got {form!r}")
    cache, lam, Phi = _prepare(M, K, lam, Phi, cache)
    n, r = Phi.shape
    lam_bar, Phi_bar = chk.check_seeds(n, r, lam_bar, Phi_bar)

    if method == "adjoint" and form == "deflated":
        Psi1, psi2, _ = adjoint_solve(cache, lam, Phi, Phi_bar, lam_bar)
        L_M = -(Psi1 + Phi * psi2[None, :])  # eq. (5.20)
        L_K = Psi1 * lam[None, :]
    elif method == "adjoint":
        L_M = np.zeros((n, r))
        L_K = np.zeros((n, r))
        for i in range(r):
            if lam_bar[i] == 0.0 and not np.any(Phi_bar[:, i]):
                continue  # zero seed -> zero adjoint
            psi1, psi2 = cache.bordered(lam[i], Phi[:, i]).solve_T(Phi_bar[:, i], lam_bar[i])
            L_M[:, i] = -(psi1 + Phi[:, i] * psi2)  # eq. (5.20)
            L_K[:, i] = psi1 * lam[i]
    else:
        improved = method == "improved_modal"
        P = Phi.T @ Phi_bar
        C_M, C_K = _modal_cores(lam, P, lam_bar, improved)
        L_M = Phi @ C_M
        L_K = Phi @ C_K
        if improved and np.any(Phi_bar):
            Y = cache.K_solve(Phi_bar)  # eq. (5.31), one factorization for all r columns
            L_M = L_M + Y / lam[None, :]
            L_K = L_K - Y
    M_bar = LowRank(L_M, Phi)
    K_bar = LowRank(L_K, Phi)
    if dense:
        return M_bar.to_dense(), K_bar.to_dense()
    return M_bar, K_bar


# ----------------------------------------------------------------------------- forward
def _as_op(A, n, name):
    if A is None:
        return None
    if isinstance(A, LowRank):
        return A
    if sp.issparse(A):
        if A.shape != (n, n):
            raise ValueError(f"{name} must have shape ({n}, {n}), got {A.shape}")
        return sp.csr_matrix(A, dtype=float)
    A = np.asarray(A, dtype=float)
    if A.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {A.shape}")
    return A


def eigh_jvp(M, K, lam, Phi, M_dot=None, K_dot=None, method: str = "direct", *,
             cache: FactorCache | None = None, form: str = "deflated"):
    """Tangents (lam_dot, Phi_dot) of the r eigenpairs for input tangents (M_dot, K_dot).

    method : "direct" (eq. (B.10), exact, one bordered solve per eigenpair), "modal"
        (eq. (5.21) restricted to the r modes) or "improved_modal" (eq. (5.29)).
    M_dot, K_dot : (n, n) dense, sparse or :class:`LowRank` (None = zero).
    form : how the direct system (B.10) is solved, "deflated" (default) or "bordered" (LU), as in :func:`eigh_vjp`.
    """
    chk.check_method(method, FORWARD_METHODS)
    if form not in BORDERED_FORMS:
        raise ValueError(f"form must be one of {BORDERED_FORMS}, got {form!r}")
    cache, lam, Phi = _prepare(M, K, lam, Phi, cache)
    n, r = Phi.shape
    Md = _as_op(M_dot, n, "M_dot")
    Kd = _as_op(K_dot, n, "K_dot")
    MdPhi = np.zeros((n, r)) if Md is None else np.asarray(Md @ Phi)
    KdPhi = np.zeros((n, r)) if Kd is None else np.asarray(Kd @ Phi)

    if method == "direct" and form == "deflated":
        F = -MdPhi + KdPhi * lam[None, :]
        g = -np.sum(Phi * MdPhi, axis=0)
        Phi_dot, lam_dot, _ = direct_solve(cache, lam, Phi, F, g)
        return lam_dot, Phi_dot
    if method == "direct":
        lam_dot = np.zeros(r)
        Phi_dot = np.zeros((n, r))
        for i in range(r):
            b_phi = -MdPhi[:, i] + KdPhi[:, i] * lam[i]
            b_lam = -Phi[:, i] @ MdPhi[:, i]
            if not np.any(b_phi) and b_lam == 0.0:
                continue
            Phi_dot[:, i], lam_dot[i] = cache.bordered(lam[i], Phi[:, i]).solve(b_phi, b_lam)
        return lam_dot, Phi_dot

    Sm = Phi.T @ MdPhi  # Phi^T M_dot Phi
    Sk = Phi.T @ KdPhi
    B = -Sk * lam[None, :] + Sm
    lam_dot = lam * np.diag(B)  # eq. (5.21), first line
    H = f_matrix(lam)
    if method == "improved_modal":
        H = H - g_matrix(lam)
    Phi_dot = Phi @ (H * B - 0.5 * np.diag(np.diag(Sm)))
    if method == "improved_modal" and (Md is not None or Kd is not None):
        Phi_dot = Phi_dot + cache.K_solve(-KdPhi + MdPhi / lam[None, :])  # eq. (5.29)
    return lam_dot, Phi_dot
