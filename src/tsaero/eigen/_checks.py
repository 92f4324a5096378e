"""Input validation for the generalized eigenproblem M phi = K phi lambda (thesis eq. (5.1)).

Every check raises ``ValueError`` naming the offending field and the allowed range,
following the package convention.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: relative tolerance on ||A - A^T||_F / ||A||_F for "symmetric"
SYM_RTOL = 1e-10
#: two eigenvalues closer than this (relative to max |lambda|) count as repeated
GAP_RTOL = 1e-10


def frob(A) -> float:
    if sp.issparse(A):
        return float(sp.linalg.norm(A, "fro"))
    return float(np.linalg.norm(A))


def check_square(name: str, A) -> int:
    shape = getattr(A, "shape", None)
    if shape is None or len(shape) != 2 or shape[0] != shape[1] or shape[0] < 1:
        raise ValueError(f"{name} must be a square n x n matrix with n >= 1, got shape {shape}")
    if sp.issparse(A):
        data = A.data
    else:
        data = np.asarray(A)
    if not np.issubdtype(np.asarray(data).dtype, np.floating) and not np.issubdtype(
        np.asarray(data).dtype, np.integer
    ):
        raise ValueError(f"{name} must be a real matrix, got dtype {np.asarray(data).dtype}")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{name} must contain only finite entries")
    return int(shape[0])


def check_symmetric(name: str, A, rtol: float = SYM_RTOL) -> None:
    nrm = frob(A)
    if nrm == 0.0:
        raise ValueError(f"{name} must be symmetric positive definite, got the zero matrix")
    asym = frob(A - A.T) / nrm
    if not asym <= rtol:
        raise ValueError(
            f"{name} must be symmetric: ||{name} - {name}^T||_F / ||{name}||_F = {asym:.3e}, "
            f"allowed range [0, {rtol:g}]"
        )


def check_pair(M, K) -> int:
    """Shape, finiteness and symmetry checks for (M, K); returns n."""
    n = check_square("M", M)
    nk = check_square("K", K)
    if nk != n:
        raise ValueError(f"K must have the same shape as M ({n} x {n}), got {K.shape}")
    check_symmetric("M", M)
    check_symmetric("K", K)
    return n


def check_r(r, n: int) -> int:
    if isinstance(r, bool) or not isinstance(r, (int, np.integer)):
        raise ValueError(f"r must be an integer in [1, n={n}], got {r!r}")
    if not 1 <= int(r) <= n:
        raise ValueError(f"r must be an integer in [1, n={n}], got {r}")
    return int(r)


def check_distinct(lam: np.ndarray, rtol: float = GAP_RTOL, name: str = "lam") -> None:
    """The formulae (5.16)-(5.31) assume distinct eigenvalues; refuse near-repeated ones."""
    lam = np.asarray(lam, dtype=float)
    if lam.size < 2:
        return
    s = np.sort(lam)
    gaps = np.diff(s)
    scale = np.maximum(np.abs(s[:-1]), np.abs(s[1:]))
    rel = gaps / scale
    k = int(np.argmin(rel))
    if not rel[k] > rtol:
        raise ValueError(
            f"{name} has repeated eigenvalues {s[k]:.15e} and {s[k + 1]:.15e} "
            f"(relative gap {rel[k]:.3e}, allowed range > {rtol:g}); the derivative "
            "formulae of thesis ch. 5 assume distinct eigenvalues"
        )


def check_eigpairs(n: int, lam, Phi) -> tuple[np.ndarray, np.ndarray]:
    lam = np.asarray(lam, dtype=float)
    Phi = np.asarray(Phi, dtype=float)
    if lam.ndim != 1 or lam.size < 1:
        raise ValueError(f"lam must be a 1-D array of r >= 1 eigenvalues, got shape {lam.shape}")
    r = lam.size
    if Phi.shape != (n, r):
        raise ValueError(f"Phi must have shape (n, r) = ({n}, {r}), got {Phi.shape}")
    if not np.all(lam > 0):
        raise ValueError("lam must be positive (lambda = 1/omega^2 for SPD M, K), allowed range (0, inf)")
    check_distinct(lam)
    return lam, Phi


def check_seeds(n: int, r: int, lam_bar, Phi_bar) -> tuple[np.ndarray, np.ndarray]:
    lam_bar = np.zeros(r) if lam_bar is None else np.asarray(lam_bar, dtype=float)
    Phi_bar = np.zeros((n, r)) if Phi_bar is None else np.asarray(Phi_bar, dtype=float)
    if lam_bar.shape != (r,):
        raise ValueError(f"lam_bar must have shape (r,) = ({r},), got {lam_bar.shape}")
    if Phi_bar.shape != (n, r):
        raise ValueError(f"Phi_bar must have shape (n, r) = ({n}, {r}), got {Phi_bar.shape}")
    if not (np.all(np.isfinite(lam_bar)) and np.all(np.isfinite(Phi_bar))):
        raise ValueError("lam_bar and Phi_bar must be finite")
    return lam_bar, Phi_bar


def check_method(method: str, allowed: tuple[str, ...]) -> str:
    if method not in allowed:
        raise ValueError(f"method must be one of {allowed}, got {method!r}")
    return method
