"""Low-rank reverse seeds (thesis §5.4.1, Recommendation 1) and sparse element sensitivities.

All three reverse formulae, eqs. (5.20), (5.25) and (5.30), have the form of eq. (5.32),
sum_j P_j S_j Phi^T, i.e. a rank-<=r matrix ``left @ Phi.T`` with ``left`` of size n x r.
:class:`LowRank` stores only the two n x r factors.  :class:`ElementSensitivity` holds
dA/dx as element contributions (design variable index, element DOFs, d x d element
derivative matrix), so the contraction <A_bar, dA/dx_k> of eq. (5.18) costs
O(n_elements d^2 r) and never forms an n x n matrix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


class LowRank:
    """A = left @ right.T with left, right of shape (n, q)."""

    def __init__(self, left: np.ndarray, right: np.ndarray):
        left = np.asarray(left, dtype=float)
        right = np.asarray(right, dtype=float)
        if left.ndim != 2 or right.ndim != 2 or left.shape != right.shape:
            raise ValueError(
                f"left and right must be 2-D arrays of equal shape (n, q), got {left.shape}, {right.shape}"
            )
        self.left = left
        self.right = right

    @property
    def shape(self) -> tuple[int, int]:
        n = self.left.shape[0]
        return (n, n)

    @property
    def rank_bound(self) -> int:
        return self.left.shape[1]

    @property
    def nbytes(self) -> int:
        return int(self.left.nbytes + self.right.nbytes)

    @property
    def T(self) -> "LowRank":
        return LowRank(self.right, self.left)

    def to_dense(self) -> np.ndarray:
        return self.left @ self.right.T

    def matvec(self, v):
        """A @ v for v of shape (n,) or (n, k)."""
        return self.left @ (self.right.T @ np.asarray(v, dtype=float))

    def rmatvec(self, v):
        """A.T @ v."""
        return self.right @ (self.left.T @ np.asarray(v, dtype=float))

    def __matmul__(self, v):
        return self.matvec(v)

    def __add__(self, other: "LowRank") -> "LowRank":
        if not isinstance(other, LowRank):
            return NotImplemented
        return LowRank(np.hstack([self.left, other.left]), np.hstack([self.right, other.right]))

    def __neg__(self) -> "LowRank":
        return LowRank(-self.left, self.right)

    def inner(self, B) -> float:
        """Frobenius product <A, B> = Tr(A^T B) for a dense or sparse n x n B."""
        if isinstance(B, LowRank):
            return float(np.sum((self.left.T @ B.left) * (self.right.T @ B.right)))
        BR = B @ self.right
        return float(np.sum(self.left * np.asarray(BR)))

    def fro_norm(self) -> float:
        return float(np.sqrt(max(self.inner(self), 0.0)))

    def contract(self, dA: "ElementSensitivity") -> np.ndarray:
        """g_k = <A, dA/dx_k>, k = 1..n_x, from element contributions (eq. (5.18))."""
        return dA.contract(self)

    def __repr__(self) -> str:
        n, q = self.left.shape
        return f"LowRank(n={n}, rank<={q}, {self.nbytes} bytes)"


def frobenius_inner(A, B) -> float:
    """<A, B> for any mix of dense arrays, scipy.sparse matrices and :class:`LowRank`."""
    if isinstance(A, LowRank):
        return A.inner(B)
    if isinstance(B, LowRank):
        return B.inner(A)
    if sp.issparse(A):
        return float(A.multiply(B).sum())
    if sp.issparse(B):
        return float(B.multiply(A).sum())
    return float(np.sum(np.asarray(A) * np.asarray(B)))


def to_dense(A) -> np.ndarray:
    if isinstance(A, LowRank):
        return A.to_dense()
    if sp.issparse(A):
        return A.toarray()
    return np.asarray(A, dtype=float)


@dataclass(frozen=True)
class ElementSensitivity:
    """dA/dx as a list of element contributions.

    Entry k says: dA/dx[var[k]] contains ``dmat[k]`` (d x d) scattered at rows/cols
    ``dofs[k]``; a negative DOF index marks a removed (clamped) DOF and is skipped.

    Attributes
    ----------
    var : (m,) int, design-variable index of each contribution, in [0, n_x).
    dofs : (m, d) int, global DOF indices in [0, n) or negative.
    dmat : (m, d, d) float.
    n_x, n : number of design variables and of DOFs.
    """

    var: np.ndarray
    dofs: np.ndarray
    dmat: np.ndarray
    n_x: int
    n: int

    def __post_init__(self):
        var = np.asarray(self.var)
        dofs = np.asarray(self.dofs)
        dmat = np.asarray(self.dmat, dtype=float)
        m = var.shape[0]
        if var.ndim != 1 or dofs.ndim != 2 or dofs.shape[0] != m or dmat.shape != (m,) + (dofs.shape[1],) * 2:
            raise ValueError(
                "ElementSensitivity needs var (m,), dofs (m, d), dmat (m, d, d); got "
                f"{var.shape}, {dofs.shape}, {dmat.shape}"
            )
        if m and (var.min() < 0 or var.max() >= self.n_x):
            raise ValueError(f"var must lie in [0, n_x={self.n_x})")
        if m and dofs.max() >= self.n:
            raise ValueError(f"dofs must lie in [0, n={self.n}) (negative = removed)")

    def _gather(self, X: np.ndarray) -> np.ndarray:
        """X[dofs] with zero rows for removed DOFs: (m, d, q)."""
        Xp = np.vstack([X, np.zeros((1, X.shape[1]))])
        idx = np.where(self.dofs < 0, X.shape[0], self.dofs)
        return Xp[idx]

    def contract(self, A) -> np.ndarray:
        """g_k = <A, dA/dx_k>_F for A a :class:`LowRank`, dense array or sparse matrix."""
        if isinstance(A, LowRank):
            Le = self._gather(A.left)
            Re = self._gather(A.right)
            vals = np.einsum("mar,mab,mbr->m", Le, self.dmat, Re, optimize=True)
        else:
            Ad = to_dense(A)
            Adp = np.zeros((self.n + 1, self.n + 1))
            Adp[: self.n, : self.n] = Ad
            idx = np.where(self.dofs < 0, self.n, self.dofs)
            blocks = Adp[idx[:, :, None], idx[:, None, :]]
            vals = np.einsum("mab,mab->m", blocks, self.dmat)
        return np.bincount(self.var, weights=vals, minlength=self.n_x)

    def apply(self, xdot: np.ndarray):
        """The directional derivative sum_k (dA/dx_k) xdot_k as a sparse n x n matrix."""
        xdot = np.asarray(xdot, dtype=float)
        if xdot.shape != (self.n_x,):
            raise ValueError(f"xdot must have shape (n_x,) = ({self.n_x},), got {xdot.shape}")
        w = xdot[self.var][:, None, None] * self.dmat
        d = self.dofs.shape[1]
        rows = np.repeat(self.dofs, d, axis=1).reshape(-1, d, d)
        cols = np.tile(self.dofs, (1, d)).reshape(-1, d, d)
        keep = (rows >= 0) & (cols >= 0)
        return sp.csr_matrix((w[keep], (rows[keep], cols[keep])), shape=(self.n, self.n))

    def column(self, k: int):
        """dA/dx_k as a sparse matrix (only the contributions of variable k are touched)."""
        if not 0 <= int(k) < self.n_x:
            raise ValueError(f"k must lie in [0, n_x={self.n_x}), got {k}")
        sel = np.flatnonzero(self.var == k)
        sub = ElementSensitivity(np.zeros(sel.size, dtype=int), self.dofs[sel], self.dmat[sel], 1, self.n)
        return sub.apply(np.ones(1))
