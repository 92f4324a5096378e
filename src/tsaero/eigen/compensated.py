"""Compensated (twice-working-precision) residuals and dot products, and iterative refinement of K solves.

Why: for the smooth low modes of a long beam, K phi is a sum of entries ~|K||phi| that cancel down to ~(k L)^4 of
their size (k the mode's wavenumber, L the element length; ~1e-11 for mode 1 of the 2000-DOF beam).  A float64 LU
of K solves K x = b with a backward error ~eps |L||U| ~ eps |K| that the low modes therefore feel ~(k L)^-4 times
more: on the 2000-DOF beam the shift-invert eigensolve left lambda_1 wrong by ~1e-7 relative and phi_1 by ~6e-9,
and the derivative formulae of eqs. (5.16)-(5.31) evaluated there inherit it (benchmarks/eigen/README.md).
Classical iterative refinement fixes this when the residual b - K x is formed more accurately than the cancellation
it contains: here with error-free transformations (Knuth's TwoSum, Dekker's TwoProduct with Veltkamp's split),
i.e. the Dot2 scheme of Ogita, Rump and Oishi (SIAM J. Sci. Comput. 26, 2005), in plain float64 NumPy.

Verification helpers (``exact_dot``) use the same transformations with ``math.fsum``.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp


def two_sum(a, b):
    """(s, e) with s = fl(a + b) and a + b = s + e exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def two_prod(a, b):
    """(p, e) with p = fl(a b) and a b = p + e exactly (Dekker; barring overflow/underflow)."""
    p = a * b
    ah, al = _split_bits(a)
    bh, bl = _split_bits(b)
    return p, (((ah * bh - p) + ah * bl) + al * bh) + al * bl


def _split_bits(a):
    """(hi, lo) with a = hi + lo exactly and hi holding the upper 26 significand bits (bit mask, immune to the
    contraction into fused multiply-adds that could spoil Veltkamp's split)."""
    a = np.ascontiguousarray(a, dtype=float)
    hi = (a.view(np.int64) & np.int64(~((1 << 27) - 1))).view(float)
    return hi, a - hi


class PaddedCSR:
    """A sparse float64 matrix stored row by row in a padded (rows, m) layout (m = most entries in a row), its
    entries split once into 26-bit halves for the exact products of :meth:`residual`."""

    def __init__(self, A):
        A = sp.csr_matrix(A, dtype=float)
        A.sum_duplicates()
        n = A.shape[0]
        counts = np.diff(A.indptr)
        m = int(counts.max()) if n and A.nnz else 0
        data = np.zeros((n, m))
        cols = np.zeros((n, m), dtype=np.int64)
        pos = np.arange(A.nnz) - np.repeat(A.indptr[:-1], counts)
        rows = np.repeat(np.arange(n), counts)
        data[rows, pos] = A.data
        cols[rows, pos] = A.indices
        self.data, self.cols, self.shape, self.m = data, cols, A.shape, m
        self.hi, self.lo = _split_bits(data)
        self._csr = A

    def dot2(self, X, B):
        """(s, c) with B - A X = s + c to twice-float64 accuracy (Dot2 per row: exact products, TwoSum on
        their leading parts, the error terms summed in float64).  X (cols, k), B (rows, k)."""
        X = np.ascontiguousarray(X, dtype=float)
        k = X.shape[1]
        rows, m = self.data.shape
        S = np.array(B, dtype=float, copy=True).reshape(rows, k)
        C = np.zeros_like(S)
        step = max(1, _BLOCK // max(1, k))
        mask = np.int64(~((1 << 27) - 1))
        for a in range(0, rows, step):
            b = min(rows, a + step)
            s, c = S[a:b], C[a:b]
            xh = np.empty((b - a, k))
            xl, p, e, t, u = (np.empty_like(xh) for _ in range(5))
            for j in range(m):
                xg = X[self.cols[a:b, j]]
                np.bitwise_and(xg.view(np.int64), mask, out=xh.view(np.int64))
                np.subtract(xg, xh, out=xl)
                aj, ah, al = self.data[a:b, j, None], self.hi[a:b, j, None], self.lo[a:b, j, None]
                np.multiply(aj, xg, out=p)
                # e = a x - p exactly (Dekker's order; the four partial products are exact)
                np.multiply(ah, xh, out=e)
                e -= p
                np.multiply(ah, xl, out=u)
                e += u
                np.multiply(al, xh, out=u)
                e += u
                np.multiply(al, xl, out=u)
                e += u
                c -= e
                # TwoSum(s, -p): t = s - p, c += (s - (t - bb)) - (p + bb), bb = t - s
                np.subtract(s, p, out=t)
                np.subtract(t, s, out=u)  # bb
                p += u  # p + bb
                np.subtract(t, u, out=u)  # t - bb
                np.subtract(s, u, out=u)  # s - (t - bb)
                u -= p
                c += u
                s[...] = t
        return S, C

    def residual(self, X, B):
        s, c = self.dot2(X, B)
        return s + c

    def __matmul__(self, X):
        return self._csr @ X


class FactoredResidual:
    """Residuals of K = G^T diag(d) G without forming K: B - G^T (d * (G X)) with the strains G X, their
    products with d and the nodal sums all carried to twice-float64 accuracy.  The eigenpairs of the beam are
    well conditioned in d (an element rigidity enters lambda with weight ~ its share of the strain energy), but
    ~(k L)^-4 times worse in the entries of the assembled K, so refinement against this residual solves the
    problem that a FactoredMatrix defines, not its float64 assembly."""

    def __init__(self, G, d):
        G = sp.csr_matrix(G, dtype=float)
        d = np.asarray(d, dtype=float)
        if d.shape != (G.shape[0],):
            raise ValueError(f"d must have shape ({G.shape[0]},) (one weight per row of G), got {d.shape}")
        self.G, self.Gt, self.d = PaddedCSR(G), PaddedCSR(G.T), d
        self.shape = (G.shape[1], G.shape[1])

    def residual(self, X, B):
        s, c = self.G.dot2(X, np.zeros((self.G.shape[0], X.shape[1])))  # -G X = s + c
        t, e = two_prod(self.d[:, None], -s)
        e = e - self.d[:, None] * c
        s2, c2 = self.Gt.dot2(t, B)
        return s2 + (c2 - self.Gt @ e)


#: entries (rows x columns) processed at once by :meth:`PaddedCSR.dot2`
_BLOCK = 1 << 16


def residual(A, X, B):
    """B - A X with the accuracy of twice-float64 arithmetic, rounded once to float64; A a :class:`PaddedCSR`
    or :class:`FactoredResidual`.  X : (n,) or (n, k); B of A's rows.  Cost ~25 flops per stored entry and
    column."""
    X = np.asarray(X, dtype=float)
    B = np.asarray(B, dtype=float)
    if X.ndim == 1:
        return A.residual(X[:, None], B[:, None])[:, 0]
    return A.residual(X, B)


def exact_dot(x, y, axis: int = 0):
    """sum(x * y, axis) correctly rounded (products split exactly by :func:`two_prod`, summed by ``math.fsum``);
    for verification, O(n) Python-level work per output."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    p, e = two_prod(x, y)
    p, e = np.moveaxis(p, axis, 0), np.moveaxis(e, axis, 0)
    flat_p = p.reshape(p.shape[0], -1)
    flat_e = e.reshape(e.shape[0], -1)
    out = np.array([math.fsum(np.concatenate([flat_p[:, j], flat_e[:, j]])) for j in range(flat_p.shape[1])])
    return out.reshape(p.shape[1:]) if p.ndim > 1 else float(out[0])


#: most refinement steps of :func:`refined_solve`
REFINE_STEPS = 4


def refined_solve(solve, A, B, steps: int = REFINE_STEPS, X0=None):
    """X = A^{-1} B by ``solve`` plus iterative refinement with compensated residuals (:func:`residual`).

    X0 : optional starting guess (e.g. Phi Lambda for K^{-1} M Phi in an eigensolve): the first correction then
    starts from its residual instead of from ``solve(B)``.  Stops when the correction is below 4 eps of X in
    every column, when the last two corrections predict that the next one would be (linear convergence), or when
    the corrections stop shrinking (refinement diverges only if ``solve`` is wrong by more than ~100 % on the
    residual).  Returns (X, number of compensated residuals formed)."""
    B = np.asarray(B, dtype=float)
    X = solve(B) if X0 is None else np.array(X0, dtype=float, copy=True)
    eps4 = 4 * np.finfo(float).eps
    prev = np.inf
    done = 0
    for _ in range(int(steps)):
        D = solve(residual(A, X, B))
        done += 1
        xs = np.max(np.abs(X), axis=0)
        size = float(np.max(np.max(np.abs(D), axis=0) / np.where(xs > 0, xs, 1.0)))
        if not np.isfinite(size) or size >= prev:
            break
        X = X + D
        if size <= eps4 or (np.isfinite(prev) and size * (size / prev) <= eps4):
            break
        prev = size
    return X, done
