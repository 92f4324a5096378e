"""Sparse Jacobians of stencil-local residuals on structured grids, assembled by graph colouring.

For a residual whose cell (i, j) depends only on the 5-point cross around it (i periodic, j bounded), two cells
can share a colour when no row touches both, i.e. when they are not within L1 distance 2. The colouring
c(i, j) = (i mod 3) + 3 (j mod 3) satisfies that with 9 colours; with 4 variables per cell this is 36 seed vectors,
pushed through one vmapped `jax.jvp`, after which every Jacobian entry is read off its unique compressed column.
All instances of a time-spectral state are assembled together: the seeds are the same for each instance, and the
instance-local residual never couples them.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

OFFSETS = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))


@lru_cache(maxsize=16)
def nested_dissection_order(ni: int, nj: int, leaf: int = 64) -> np.ndarray:
    """Cell ordering (flat i·nj + j) by nested dissection of the i-periodic ni×nj grid.

    One column of cells cuts the ring into a strip; the strip is then halved recursively across its longer side,
    each separator numbered after the two halves. On this machine it factorizes the first-order Jacobian of the
    192×64 grid 4× faster than SuperLU's COLAMD with about half the fill (measured in benchmarks/flow_core.py).
    """
    out = []

    def rec(i0, i1, j0, j1):
        wi, wj = i1 - i0, j1 - j0
        if wi <= 0 or wj <= 0:
            return
        if wi * wj <= leaf:
            out.append((np.arange(i0, i1)[:, None] * nj + np.arange(j0, j1)[None, :]).ravel())
            return
        if wi >= wj:
            m = (i0 + i1) // 2
            rec(i0, m, j0, j1)
            rec(m + 1, i1, j0, j1)
            out.append(m * nj + np.arange(j0, j1))
        else:
            m = (j0 + j1) // 2
            rec(i0, i1, j0, m)
            rec(i0, i1, m + 1, j1)
            out.append(np.arange(i0, i1) * nj + m)

    rec(1, ni, 0, nj)
    out.append(np.arange(nj))  # the column i = 0 that cut the ring
    order = np.concatenate(out)
    assert np.array_equal(np.sort(order), np.arange(ni * nj))
    return order


def _period(ni: int) -> int:
    for p in (3, 4, 5, 6, 7):
        if ni % p == 0:
            return p
    raise ValueError(f"grid: cells around the airfoil (ni={ni}) must be divisible by 3, 4, 5, 6 or 7 for colouring")


@dataclass(frozen=True)
class ColouringPattern:
    nvar: int
    ni: int
    nj: int
    seeds: np.ndarray  # (ncolour*nvar, nvar, ni, nj)
    rows: np.ndarray
    cols: np.ndarray
    gather: np.ndarray  # flat index into the compressed output (ncolour*nvar, nvar, ni, nj) per entry

    @property
    def n_seeds(self) -> int:
        return self.seeds.shape[0]


def structured_colouring(nvar: int, ni: int, nj: int) -> ColouringPattern:
    p = _period(ni)
    ii, jj = np.meshgrid(np.arange(ni), np.arange(nj), indexing="ij")
    colour = (ii % p) + p * (jj % 3)
    ncol = 3 * p
    seeds = np.zeros((ncol * nvar, nvar, ni, nj))
    for c in range(ncol):
        for v in range(nvar):
            seeds[c * nvar + v, v][colour == c] = 1.0
    rows, cols, gather = [], [], []
    n_cells = ni * nj
    for di, dj in OFFSETS:
        ic_all = (ii + di) % ni
        jc_all = jj + dj
        ok = (jc_all >= 0) & (jc_all < nj)
        ir, jr, ic, jc = ii[ok], jj[ok], ic_all[ok], jc_all[ok]
        cc = colour[ic, jc]
        for w in range(nvar):
            for v in range(nvar):
                rows.append(w * n_cells + ir * nj + jr)
                cols.append(v * n_cells + ic * nj + jc)
                gather.append(np.ravel_multi_index((cc * nvar + v, w, ir, jr), (ncol * nvar, nvar, ni, nj)))
    return ColouringPattern(nvar, ni, nj, seeds, np.concatenate(rows), np.concatenate(cols), np.concatenate(gather))


class StructuredJacobian:
    """Assemble the per-instance Jacobians of a stencil-local residual f(q), q of shape (n, nvar, ni, nj).

    ``matrices(q, …, diag)`` builds J_k + diag(diag_k) for every instance k; `block_diagonal_solver` and
    `circulant_kronecker_solver` factorize what a problem makes of them. Timings of the last build: `timings`.
    """

    def __init__(self, local_residual, shape):
        self.shape = tuple(shape)
        n, nvar, ni, nj = self.shape
        self.pattern = structured_colouring(nvar, ni, nj)
        seeds = jnp.asarray(np.broadcast_to(self.pattern.seeds[:, None], (self.pattern.n_seeds, n, nvar, ni, nj)))

        def compressed(q, *args):
            f = lambda x: local_residual(x, *args)  # noqa: E731
            return jax.vmap(lambda s: jax.jvp(f, (q,), (s,))[1])(seeds)

        self._compressed = jax.jit(compressed)
        self.timings = {}

    def matrices(self, q, *args, diag=None):
        n, nvar, ni, nj = self.shape
        t0 = time.perf_counter()
        out = np.asarray(self._compressed(q, *args))  # (nseed, n, nvar, ni, nj)
        t1 = time.perf_counter()
        m = nvar * ni * nj
        mats = []
        for k in range(n):
            vals = out[:, k].reshape(-1)[self.pattern.gather]
            A = sp.csc_matrix((vals, (self.pattern.rows, self.pattern.cols)), shape=(m, m))
            if diag is not None:
                A = A + sp.diags(np.asarray(diag[k]).reshape(-1))
            mats.append(A.tocsc())
        self.timings.update(jvp_s=t1 - t0, assemble_s=time.perf_counter() - t1)
        return mats

    def permutation(self, ordering: str = "nested_dissection"):
        """Symmetric permutation of the unknowns for the LU: nested dissection of the cells (cell-major, the
        variables of a cell together; factorized without further reordering), or None for SuperLU's COLAMD."""
        if ordering not in ORDERINGS:
            raise ValueError(f"ordering must be one of {', '.join(ORDERINGS)}, got {ordering!r}")
        if ordering == "colamd":
            return None
        _, nvar, ni, nj = self.shape
        cells = nested_dissection_order(ni, nj)
        return (np.arange(nvar)[None, :] * (ni * nj) + cells[:, None]).reshape(-1)


ORDERINGS = ("nested_dissection", "colamd")


def sparse_lu(A, perm=None):
    """SuperLU of A: with COLAMD when perm is None, else of A[perm][:, perm] pivoting on the diagonal."""
    if perm is None:
        return spla.splu(A.tocsc(), permc_spec="COLAMD")
    return spla.splu(A[perm][:, perm].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                     options=dict(SymmetricMode=True))


def _lu_solve(lu, perm, v, trans="N"):
    """A⁻¹v ("N"), A⁻ᵀv ("T") or A⁻ᴴv ("H") from the LU of A[perm][:, perm] (the permutation is symmetric)."""
    if perm is None:
        return lu.solve(v, trans=trans)
    out = np.empty_like(v)
    out[perm] = lu.solve(np.ascontiguousarray(v[perm]), trans=trans)
    return out


def block_diagonal_solver(mats, perm=None, timings=None):
    """v ↦ blockdiag(A_0 … A_{n−1})⁻¹ v on flat vectors, one sparse LU per block."""
    t0 = time.perf_counter()
    lus = [sparse_lu(A, perm) for A in mats]
    if timings is not None:
        timings.update(factor_s=time.perf_counter() - t0,
                       fill=sum(lu.L.nnz + lu.U.nnz for lu in lus) / sum(A.nnz for A in mats))
    n, m = len(mats), mats[0].shape[0]

    def solve(v, trans="N"):
        """P⁻¹v, or P⁻ᵀv with trans="T" (the adjoint's preconditioner)."""
        v = np.asarray(v).reshape(n, m)
        return np.concatenate([_lu_solve(lus[k], perm, v[k], trans) for k in range(n)])

    return solve


def circulant_kronecker_solver(J, mass, circulant_column, perm=None, timings=None):
    """v ↦ P⁻¹v for P = I_n ⊗ J + C ⊗ diag(mass), with C an n×n circulant matrix given by its first column.

    The discrete Fourier transform over the block index diagonalizes C (eigenvalues λ_k = FFT of its column), so
    P splits into one sparse system J + λ_k diag(mass) per frequency, solved for k = 0 … ⌊n/2⌋; the negative
    frequencies are the complex conjugates, as v is real. With trans="T" it solves Pᵀx = v: Cᵀ has the
    eigenvalues conj(λ_k) on the same Fourier vectors, and J + conj(λ_k) diag(mass) = (J + λ_k diag(mass))ᴴ for
    real J, so the same factors serve, solved conjugate-transposed.
    """
    n, m = len(circulant_column), J.shape[0]
    t0 = time.perf_counter()
    lam = np.fft.fft(np.asarray(circulant_column))
    n_half = n // 2 + 1
    lus, real = [], []
    for k in range(n_half):
        is_real = abs(lam[k].imag) <= 1e-12 * max(1.0, abs(lam).max())
        lus.append(sparse_lu(J + sp.diags((lam[k].real if is_real else lam[k]) * mass), perm))
        real.append(is_real)
    if timings is not None:
        timings.update(factor_s=time.perf_counter() - t0,
                       fill=sum(lu.L.nnz + lu.U.nnz for lu in lus) / (J.nnz * n_half))

    def solve(v, trans="N"):
        vh = np.fft.fft(np.asarray(v).reshape(n, m), axis=0)
        out = np.empty((n, m), dtype=complex)
        for k in range(n_half):
            # k = 0 (and the Nyquist term of even n): a real matrix and, for real v, real data
            t = trans if real[k] or trans == "N" else "H"
            out[k] = _lu_solve(lus[k], perm, np.ascontiguousarray(vh[k].real) if real[k] else vh[k], t)
            if 0 < k < n - k:
                out[n - k] = np.conj(out[k])
        return np.fft.ifft(out, axis=0).real.reshape(-1)

    return solve
