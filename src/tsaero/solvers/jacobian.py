"""Sparse Jacobians of stencil-local residuals on structured grids, assembled by graph colouring.

For a residual whose cell (i, j) depends only on the 5-point cross around it (i periodic, j bounded), two cells
can share a colour when no row touches both, i.e. when they are not within L1 distance 2. The colouring
c(i, j) = (i mod 3) + 3 (j mod 3) satisfies that with 9 colours; with 4 variables per cell this is 36 seed vectors,
pushed through one vmapped `jax.jvp`, after which every Jacobian entry is read off its unique compressed column.
A 3-D grid (i periodic, j and k bounded, 7-point star) is coloured the same way with (i mod 3) + 3 (j mod 3)
+ 9 (k mod 3): 27 colours, or by the lattice colouring (i + 2j + 3k) mod 8: 8 colours (the star's seven cells
get 0, ±1, ±2, ±3 mod 8). All instances of a time-spectral state are assembled together: the seeds are the same
for each instance, and the instance-local residual never couples them.
"""
from __future__ import annotations

import inspect
import os
import threading
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .pardiso import TRANSPOSE_MODES, PardisoHandle
from .pardiso import library as pardiso_library


@lru_cache(maxsize=16)
def nested_dissection_order(ni: int, nj: int, leaf: int = 4) -> np.ndarray:
    """Cell ordering (flat i·nj + j) by nested dissection of the i-periodic ni×nj grid.

    One column of cells cuts the ring into a strip; the strip is then halved recursively across its longer side,
    each separator numbered after the two halves. On this machine it factorizes the first-order Jacobian of the
    192×64 grid 4× faster than SuperLU's COLAMD with about half the fill (measured in benchmarks/flow_core.py).
    Blocks of up to ``leaf`` cells end the recursion. Leaves of 4 cells instead of 64 (Thomas medium, 192×64, at
    3.10°): the mean block's real / complex system fill 12.7 → 10.6 M, solve 29 / 54 → 15 / 34 ms, factorization
    0.53 / 1.26 → 0.43 / 0.75 s; the whole n = 3 system in single precision 7.3 → 5.3 s, 109 → 87 ms.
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


@lru_cache(maxsize=16)
def nested_dissection_order3d(ni: int, nj: int, nk: int, leaf: int = 64) -> np.ndarray:
    """Cell ordering (flat (i·nj + j)·nk + k) by nested dissection of the i-periodic ni×nj×nk block.

    As in 2-D: one i-plane of cells cuts the ring into a box, which is halved recursively across its longest side,
    each separating plane numbered after the two halves.
    """
    out = []

    def cells(i0, i1, j0, j1, k0, k1):
        i, j, k = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), np.arange(k0, k1), indexing="ij")
        return ((i * nj + j) * nk + k).ravel()

    def rec(b):
        (i0, i1), (j0, j1), (k0, k1) = b
        w = (i1 - i0, j1 - j0, k1 - k0)
        if min(w) <= 0:
            return
        if w[0] * w[1] * w[2] <= leaf:
            out.append(cells(i0, i1, j0, j1, k0, k1))
            return
        a = int(np.argmax(w))
        lo, hi = b[a]
        m = (lo + hi) // 2
        left, right, sep = list(b), list(b), list(b)
        left[a], right[a], sep[a] = (lo, m), (m + 1, hi), (m, m + 1)
        rec(left)
        rec(right)
        out.append(cells(*sep[0], *sep[1], *sep[2]))

    rec([(1, ni), (0, nj), (0, nk)])
    out.append(cells(0, 1, 0, nj, 0, nk))  # the plane i = 0 that cut the ring
    order = np.concatenate(out)
    assert np.array_equal(np.sort(order), np.arange(ni * nj * nk))
    return order


def _period(ni: int) -> int:
    for p in (3, 4, 5, 6, 7):
        if ni % p == 0:
            return p
    raise ValueError(f"grid: cells around the airfoil (ni={ni}) must be divisible by 3, 4, 5, 6 or 7 for colouring")


@dataclass(frozen=True)
class ColouringPattern:
    nvar: int
    cells: tuple  # (ni, nj) or (ni, nj, nk); i periodic
    seeds: np.ndarray  # (ncolour*nvar, nvar, *cells)
    rows: np.ndarray
    cols: np.ndarray
    gather: np.ndarray  # flat index into the compressed output (ncolour*nvar, nvar, *cells) per entry

    @property
    def n_seeds(self) -> int:
        return self.seeds.shape[0]


COLOURINGS = ("product", "lattice")
# 2-D lattice colourings (i + 2j) mod m: the star's five cells get 0, ±1, ±2 mod m, distinct for m ≥ 5; i periodic
# needs m to divide ni
LATTICE_MODULI_2D = (5, 6, 7, 8)


def lattice_colouring_available(cells: tuple) -> bool:
    """Whether the "lattice" colouring applies to a grid of ``cells`` (i periodic)."""
    if len(cells) == 2:
        return any(cells[0] % m == 0 for m in LATTICE_MODULI_2D)
    return len(cells) == 3 and cells[0] % 8 == 0


@lru_cache(maxsize=32)
def structured_colouring(nvar: int, ni: int, *rest: int, colouring: str = "product") -> ColouringPattern:
    """Distance-2 colouring of the star stencil (the cell and its ±1 neighbours along each axis) on an
    ni × nj (× nk) grid, i periodic.

    "product": colour (i mod p) + p (j mod 3) (+ 3p (k mod 3)), 3p (9p) colours. "lattice": in 3-D (ni divisible
    by 8) colour (i + 2j + 3k) mod 8 — the seven cells of a star get the seven distinct colours 0, ±1, ±2, ±3 mod
    8, so 8 colours serve where the product needs 27 (3.4× fewer seeds); in 2-D (i + 2j) mod m with the smallest m
    of 5 … 8 dividing ni — 6 colours on the Euler O-grids (192 cells around) where the product needs 9. Either is
    checked: no row sees a colour twice. Cached per grid shape (the check costs 0.3 s on a medium grid); the
    pattern's arrays are shared, read-only.
    """
    cells = (ni, *rest)
    if colouring not in COLOURINGS:
        raise ValueError(f"colouring must be one of {', '.join(COLOURINGS)}, got {colouring!r}")
    idx = np.meshgrid(*(np.arange(c) for c in cells), indexing="ij")
    if colouring == "lattice":
        if not lattice_colouring_available(cells):
            raise ValueError(f"colouring: 'lattice' needs cells around divisible by one of {LATTICE_MODULI_2D} "
                             f"(2-D) or by 8 (3-D), got {cells}")
        if len(cells) == 2:
            ncol = next(m for m in LATTICE_MODULI_2D if ni % m == 0)
            colour = (idx[0] + 2 * idx[1]) % ncol
        else:
            colour, ncol = (idx[0] + 2 * idx[1] + 3 * idx[2]) % 8, 8
    else:
        p = _period(ni)
        colour, ncol = idx[0] % p, p
        for x in idx[1:]:
            colour, ncol = colour + ncol * (x % 3), ncol * 3
    seeds = np.zeros((ncol * nvar, nvar, *cells))
    for c in range(ncol):
        for v in range(nvar):
            seeds[c * nvar + v, v][colour == c] = 1.0
    offsets = [(0,) * len(cells)]
    for a in range(len(cells)):
        for sgn in (1, -1):
            offsets.append(tuple(sgn if b == a else 0 for b in range(len(cells))))
    rows, cols, gather = [], [], []
    n_cells = int(np.prod(cells))
    for off in offsets:
        nb = [x + o for x, o in zip(idx, off)]
        nb[0] = nb[0] % ni
        ok = np.ones(cells, dtype=bool)
        for x, c in zip(nb[1:], cells[1:]):
            ok &= (x >= 0) & (x < c)
        here = [x[ok] for x in idx]
        there = [x[ok] for x in nb]
        r_flat = np.ravel_multi_index(here, cells)
        c_flat = np.ravel_multi_index(there, cells)
        cc = colour[tuple(there)]
        for w in range(nvar):
            for v in range(nvar):
                rows.append(w * n_cells + r_flat)
                cols.append(v * n_cells + c_flat)
                gather.append(np.ravel_multi_index((cc * nvar + v, np.full_like(cc, w), *here),
                                                   (ncol * nvar, nvar, *cells)))
    rows, cols, gather = np.concatenate(rows), np.concatenate(cols), np.concatenate(gather)
    n_keys = np.unique(rows.astype(np.int64) * (ncol * nvar) + colour.reshape(-1)[cols % n_cells] * nvar
                       + cols // n_cells).size
    if n_keys != rows.size:
        raise AssertionError(f"colouring {colouring!r}: two columns of one colour meet in a row")
    return ColouringPattern(nvar, cells, seeds, rows, cols, gather)


class StructuredJacobian:
    """Assemble the per-instance Jacobians of a stencil-local residual f(q), q of shape (n, nvar, ni, nj) or
    (n, nvar, ni, nj, nk).

    ``seed_batch`` caps how many colour seeds go through one vmapped jvp (None: all at once); a 3-D grid needs
    it, as every seed holds a whole state. ``colouring``: see `structured_colouring`.

    ``matrices(q, …, diag)`` builds J_k + diag(diag_k) for every instance k; `block_diagonal_solver` and
    `circulant_kronecker_solver` factorize what a problem makes of them. Timings of the last build: `timings`.
    """

    def __init__(self, local_residual, shape, seed_batch: int | None = None, colouring: str = "product"):
        self.shape = tuple(shape)
        n, nvar, *cells = self.shape
        self.pattern = structured_colouring(nvar, *cells, colouring=colouring)
        n_seeds = self.pattern.n_seeds
        self.seed_batch = n_seeds if seed_batch is None else min(int(seed_batch), n_seeds)
        seeds = np.broadcast_to(self.pattern.seeds[:, None], (n_seeds, n, nvar, *cells))
        self._seeds = [jnp.asarray(seeds[a:a + self.seed_batch]) for a in range(0, n_seeds, self.seed_batch)]
        if len(self._seeds) > 1 and self._seeds[-1].shape[0] != self.seed_batch:  # one shape: one compilation
            pad = np.zeros((self.seed_batch - self._seeds[-1].shape[0], n, nvar, *cells))
            self._seeds[-1] = jnp.concatenate([self._seeds[-1], jnp.asarray(pad)])

        self._compressed = _compressed_jvp(local_residual)
        self.timings = {}

    def matrices(self, q, *args, diag=None):
        n, nvar, *cells = self.shape
        t0 = time.perf_counter()
        out = np.concatenate([np.asarray(self._compressed(q, s, *args)) for s in self._seeds])
        out = out[: self.pattern.n_seeds]  # (nseed, n, nvar, *cells)
        t1 = time.perf_counter()
        m = nvar * int(np.prod(cells))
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
        _, nvar, *dims = self.shape
        cells = nested_dissection_order(*dims) if len(dims) == 2 else nested_dissection_order3d(*dims)
        n_cells = int(np.prod(dims))
        return (np.arange(nvar)[None, :] * n_cells + cells[:, None]).reshape(-1)


ORDERINGS = ("nested_dissection", "colamd")

_COMPRESSED = {}


def _compressed_jvp(local_residual):
    """The jitted seeded jvps of a residual function, one per function: every Jacobian of a module-level
    ``local_residual(q, *args)`` (its problem passed among the args as a pytree) shares one compilation."""
    def compressed(q, seed_block, *args):
        f = lambda x: local_residual(x, *args)  # noqa: E731
        return jax.vmap(lambda s: jax.jvp(f, (q,), (s,))[1])(seed_block)

    if not (inspect.isfunction(local_residual) and local_residual.__closure__ is None):
        # a bound method or a closure carries its own data: its own compilation
        return jax.jit(compressed)
    if local_residual not in _COMPRESSED:
        _COMPRESSED[local_residual] = jax.jit(compressed)
    return _COMPRESSED[local_residual]


PRECISIONS = ("double", "single")


def check_precision(precision: str, field: str = "precision") -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"{field}: must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision


class SparseLU:
    """A SuperLU factorization and the precision it was computed in; `solve` takes and returns float64/complex128.

    ``precision="single"`` factors in float32/complex64: a preconditioner needs a few digits, not sixteen; the
    Newton residual and the Krylov vectors stay in double precision (the right-hand side is cast on the way in, the
    solution on the way out). Measured on the medium Isogai flutter point (benchmarks/flutter_point.py
    --flow-precision): the same GMRES counts, but SuperLU's single-precision solves were no faster (14.9 s against
    14.7 s for 282 solves) and its factorization slower, so "double" stays SuperLU's default
    (`default_precision`; PARDISO's single precision is faster, `PardisoLU`)."""

    def __init__(self, A, permc_spec, precision: str = "double", **options):
        self.single = check_precision(precision) == "single"
        self.complex = np.iscomplexobj(A.data)
        if self.single:
            A = A.astype(np.complex64 if self.complex else np.float32)
        self.lu = thread_owned(spla.splu(A.tocsc(), permc_spec=permc_spec, **options))

    @property
    def fill_nnz(self) -> int:
        """Stored entries of the factors, as SuperLU keeps them (its supernodal count: L's supernodes with their
        dense diagonal blocks, above nnz(L) + nnz(U): by 10 % on a 3 600-unknown test matrix). Read in O(1):
        forming ``lu.L`` and ``lu.U`` to count them copied both factors and cost as much as the factorization
        itself (10.2 s of a 78 s CT6 TS1 medium run, cProfile)."""
        return int(self.lu.nnz)

    def solve(self, v, trans="N"):
        if np.iscomplexobj(v) and not self.complex:
            return _by_real_parts(self.solve, v, trans)
        dtype = np.result_type(v.dtype, np.complex128 if self.complex else np.float64)
        if self.single:
            v = v.astype(np.complex64 if np.iscomplexobj(v) or self.complex else np.float32)
        return self.lu.solve(v, trans=trans).astype(dtype, copy=False)


def _by_real_parts(solve, v, trans):
    """A real factor's solve of a complex right-hand side: its real and imaginary parts, each solved real."""
    return solve(np.ascontiguousarray(v.real), trans) + 1j * solve(np.ascontiguousarray(v.imag), trans)


class PardisoLU:
    """Intel oneMKL PARDISO's LU of A (`tsaero.solvers.pardiso`: float64 / complex128, or float32 / complex64 with
    ``precision="single"``), with the interface of `SparseLU`: ``solve(v, trans)`` for A, Aᵀ ("T") or Aᴴ ("H"),
    all three from the one factorization, and ``fill_nnz``.

    PARDISO orders A by its own METIS nested dissection (less fill than our cell ordering gives it: 163 against
    183 MB for the complex CT6 medium system) and pivots within its supernodes, perturbing tiny pivots (none were
    perturbed on the flow blocks measured). Scaling and weighted matching are off: the first-order flow Jacobians
    factor without pivoting (SuperLU runs them with diag_pivot_thresh = 0), and matching cost half the analysis.
    Measured on the CT6 TS1 medium frequency systems (49 152 unknowns, one thread each; benchmarks/README.md
    "PARDISO for the flow block"): factorization 0.46 / 0.91 s (real / complex) against SuperLU's 0.58 / 1.24 s,
    0.22 / 0.56 s when the analysis of the same pattern is reused (below); solve 11.4 / 23.6 ms against 18.7 /
    47.3 ms; single precision about 1.5× faster again in both (`tsaero.solvers.pardiso`). Its MKL is sequential
    and the calls release the GIL, so the frequencies still run in threads (`map_independent`).

    A preconditioner is rebuilt on the same sparsity pattern many times: a collected factorization releases its
    numbers (PARDISO phase 0) and leaves its analysis in a small pool (`_ANALYSES`, two kept), from which the next
    factorization of that pattern and precision takes it (phase 22 only)."""

    def __init__(self, A, precision: str = "double"):
        A = sp.csr_matrix(A)
        if not A.has_sorted_indices:
            A = A.sorted_indices()
        self.complex = np.iscomplexobj(A.data)
        pattern = (A.indptr.astype(np.int64), A.indices.astype(np.int64))
        key = (pattern[0].size - 1, A.data.size, self.complex, check_precision(precision))
        handle = _take_analysis(key, pattern)
        if handle is None:
            handle = PardisoHandle(pattern[0], pattern[1], self.complex, precision)
        handle.factor(A.data)
        self._handle = handle
        # the analysis goes back to the pool when this factorization is collected (not `self` in the callback)
        weakref.finalize(self, _return_analysis, (key, pattern, handle)).atexit = False

    @property
    def fill_nnz(self) -> int:
        """Entries of the L and U factors, as PARDISO reports them (iparm[17])."""
        return self._handle.factor_nnz

    def solve(self, v, trans="N"):
        if trans not in TRANSPOSE_MODES:
            raise ValueError(f"trans: must be one of N, T, H, got {trans!r}")
        if not self.complex:
            trans = "T" if trans == "H" else trans
            if np.iscomplexobj(v):
                # both parts in one solve: the factors are read once for two right-hand sides
                x = self._handle.solve(np.stack([v.real, v.imag], axis=1), trans)
                return x[:, 0].astype(np.float64) + 1j * x[:, 1].astype(np.float64)
        return self._handle.solve(v, trans).astype(np.complex128 if self.complex else np.float64, copy=False)


# Idle PARDISO analyses (their numeric factors released), most recent last. An idle analysis still holds much
# of its memory (CT6 TS1 medium peak RSS: 1.20 GB keeping none, 1.42 GB keeping 2, 1.78 GB keeping 6, at about
# the same wall time), so only the two of the level being solved (the real and the complex frequency system) are
# kept; a finer level's evict a coarser one's.
_ANALYSES: list = []
_ANALYSES_LOCK = threading.Lock()
MAX_IDLE_ANALYSES = 2


def _take_analysis(key, pattern):
    with _ANALYSES_LOCK:
        for k in range(len(_ANALYSES) - 1, -1, -1):
            entry = _ANALYSES[k]
            if entry[0] == key and all(np.array_equal(a, b) for a, b in zip(entry[1], pattern)):
                return _ANALYSES.pop(k)[2]
    return None


def _return_analysis(entry: tuple):
    entry[2].release_factors()  # release L and U, keep the analysis
    with _ANALYSES_LOCK:
        _ANALYSES.append(entry)
        del _ANALYSES[: max(len(_ANALYSES) - MAX_IDLE_ANALYSES, 0)]


SPARSE_LU_BACKENDS = ("pardiso", "superlu")


def sparse_lu_backend() -> str:
    """The direct solver of the flow blocks' double-precision LU: TSAERO_SPARSE_LU ("pardiso" or "superlu"),
    default PARDISO where py-mkl-pardiso is installed (Linux x86-64 wheels), else SuperLU."""
    value = os.environ.get("TSAERO_SPARSE_LU")
    if value is not None:
        if value not in SPARSE_LU_BACKENDS:
            raise ValueError(f"TSAERO_SPARSE_LU: must be one of {', '.join(SPARSE_LU_BACKENDS)}, got {value!r}")
        if value == "pardiso":
            pardiso_library()  # an ImportError here names the missing package
        return value
    try:
        pardiso_library()
    except ImportError:
        return "superlu"
    return "pardiso"


def default_precision() -> str:
    """The precision of a preconditioner's LU factors where none is asked for: TSAERO_LU_PRECISION ("single" or
    "double") where set, else "single" with PARDISO (its float32 factorization and solves about 1.5× faster, the
    same GMRES counts: benchmarks/README.md "PARDISO in single precision"), "double" with SuperLU (whose
    single-precision solves were no faster, its factorization slower)."""
    value = os.environ.get("TSAERO_LU_PRECISION")
    if value is not None:
        return check_precision(value, "TSAERO_LU_PRECISION")
    return "single" if sparse_lu_backend() == "pardiso" else "double"


class _PermutedLU:
    """The SuperLU of A[perm][:, perm] (diagonal pivoting), solving with A itself."""

    def __init__(self, A, perm, precision: str):
        self.perm = perm
        self.lu = SparseLU(A[perm][:, perm], "NATURAL", precision, diag_pivot_thresh=0.0,
                           options=dict(SymmetricMode=True))

    @property
    def fill_nnz(self) -> int:
        return self.lu.fill_nnz

    def solve(self, v, trans="N"):
        return _lu_solve(self.lu, self.perm, v, trans)


def sparse_lu(A, perm=None, precision: str = "double"):
    """A sparse LU of A whose ``solve(v, trans)`` solves with A (Aᵀ, Aᴴ): SuperLU with COLAMD and partial
    pivoting when perm is None; else a fill-reducing factorization pivoting (near) the diagonal — PARDISO (in
    either precision) where `sparse_lu_backend` says so, else SuperLU of A[perm][:, perm]."""
    if perm is None:
        return SparseLU(A, "COLAMD", precision)
    if sparse_lu_backend() == "pardiso":
        return PardisoLU(A, precision)
    return _PermutedLU(A, perm, precision)


def _lu_solve(lu: SparseLU, perm, v, trans="N"):
    """A⁻¹v ("N"), A⁻ᵀv ("T") or A⁻ᴴv ("H") from the LU of A[perm][:, perm] (the permutation is symmetric)."""
    if perm is None:
        return lu.solve(v, trans=trans)
    x = lu.solve(np.ascontiguousarray(v[perm]), trans=trans)
    out = np.empty_like(x)  # complex for a complex factor, whatever v is
    out[perm] = x
    return out


# The independent sparse systems of one preconditioner (the frequencies of the circulant solver, the blocks of the
# block-diagonal one) are factorized and solved in threads: SuperLU releases the GIL in both. Measured on this
# 2-core machine: one real and one complex 40 000-unknown system, 20 solves each, 0.75 s in turn vs 0.57 s in two
# threads; two factorizations 0.58 s vs 0.38 s. TSAERO_SOLVER_THREADS caps the threads (a Dask worker sets 1).
#
# SciPy's SuperLU books its allocations in a per-thread table and frees a pointer only if the freeing thread's
# table holds it: a factorization made in a worker thread and dropped in the main thread was never freed (75 MB
# per preconditioner build on the coarse Thomas grid; a 21-point medium LCO curve reached 23 GB and was killed).
# So each worker is a one-thread pool of its own ("slot"), and a factor made there (`thread_owned`) is released
# there when its owner is collected.
_SLOTS: list = []
_HOME = threading.local()


def _enter_slot(k: int):
    _HOME.slot = k


def _slots(threads: int) -> list:
    while len(_SLOTS) < threads:
        k = len(_SLOTS)
        _SLOTS.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"tsaero-lu{k}", initializer=_enter_slot,
                                         initargs=(k,)))
    return _SLOTS[:threads]


class _ThreadOwned:
    """A SuperLU object made in a solver thread, released in that thread (see above); attributes pass through."""

    __slots__ = ("_box", "__weakref__")

    def __init__(self, obj, slot: int):
        self._box = [obj]  # the only reference: emptied by the slot's thread when this wrapper is collected
        weakref.finalize(self, _release, slot, self._box).atexit = False

    def __getattr__(self, name):
        return getattr(self._box[0], name)


def _release(slot: int, box: list):
    try:
        _SLOTS[slot].submit(box.clear)
    except RuntimeError:  # the pool is shut down (interpreter exit): nothing left to leak into
        box.clear()


def thread_owned(obj):
    """``obj`` (a SuperLU factorization) as it is on the main thread; made in a solver slot, a wrapper that has
    the slot's thread release it."""
    slot = getattr(_HOME, "slot", None)
    return obj if slot is None else _ThreadOwned(obj, slot)


def solver_threads() -> int:
    """Threads for a preconditioner's independent factorizations and solves: TSAERO_SOLVER_THREADS, else the
    cores this process may run on."""
    value = os.environ.get("TSAERO_SOLVER_THREADS")
    if value is None:
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"TSAERO_SOLVER_THREADS: must be a positive integer, got {value!r}")
    return int(value)


# Below this many unknowns per system a thread hand-off costs more than the solve it overlaps. Above the second
# bound the factorizations run one at a time: concurrent ones hold their SuperLU workspaces at once, which a 3-D
# grid's factors cannot afford (not measured since: the CT6 TS1 medium rise 1.6 → 2.7 GB once put down to this was
# the leak `thread_owned` fixes; with threads it now peaks at 1.64 GB).
THREADED_MIN_UNKNOWNS = 4096
THREADED_MAX_FACTOR_UNKNOWNS = 250_000


def map_independent(fn, items, unknowns: int, factorizations: bool = False) -> list:
    """[fn(x) for x in items], in threads when there are several items of ``unknowns`` ≥ THREADED_MIN_UNKNOWNS
    each (for ``factorizations``, at most THREADED_MAX_FACTOR_UNKNOWNS) and more than one thread is allowed."""
    items = list(items)
    large = factorizations and unknowns > THREADED_MAX_FACTOR_UNKNOWNS
    threads = min(len(items), solver_threads()) if unknowns >= THREADED_MIN_UNKNOWNS and not large else 1
    if threads <= 1 or getattr(_HOME, "slot", None) is not None:  # (inside a slot: a slot waiting on itself)
        return [fn(x) for x in items]
    slots = _slots(threads)
    futures = [slots[k % threads].submit(fn, x) for k, x in enumerate(items)]
    return [f.result() for f in futures]


def block_diagonal_solver(mats, perm=None, timings=None, precision: str = "double", factor=None):
    """v ↦ blockdiag(A_0 … A_{n−1})⁻¹ v on flat vectors, one sparse LU per block (in `precision`: `SparseLU`), or
    one ``factor`` of each block (`lu_factorization`, `schwarz_factorization`, `ilu_factorization`)."""
    factor = factor or lu_factorization(perm, precision)
    t0 = time.perf_counter()
    facs = map_independent(factor, mats, mats[0].shape[0], factorizations=True)
    if timings is not None:
        timings.update(factor_s=time.perf_counter() - t0,
                       fill=sum(f[1] for f in facs) / sum(A.nnz for A in mats))
    n, m = len(mats), mats[0].shape[0]

    def solve(v, trans="N"):
        """P⁻¹v, or P⁻ᵀv with trans="T" (the adjoint's preconditioner)."""
        v = np.asarray(v).reshape(n, m)
        return np.concatenate(map_independent(lambda k: facs[k][0](v[k], trans), range(n), m))

    return solve


def circulant_kronecker_solver(J, mass, circulant_column, perm=None, timings=None, precision: str = "double",
                               factor=None):
    """v ↦ P⁻¹v for P = I_n ⊗ J + C ⊗ diag(mass), with C an n×n circulant matrix given by its first column.

    The discrete Fourier transform over the block index diagonalizes C (eigenvalues λ_k = FFT of its column), so
    P splits into one sparse system J + λ_k diag(mass) per frequency, solved for k = 0 … ⌊n/2⌋; the negative
    frequencies are the complex conjugates, as v is real. With trans="T" it solves Pᵀx = v: Cᵀ has the
    eigenvalues conj(λ_k) on the same Fourier vectors, and J + conj(λ_k) diag(mass) = (J + λ_k diag(mass))ᴴ for
    real J, so the same factors serve, solved conjugate-transposed. ``precision``: as `SparseLU`. ``factor``
    replaces the sparse LU of each frequency's system (see `block_diagonal_solver`).
    """
    n, m = len(circulant_column), J.shape[0]
    t0 = time.perf_counter()
    lam = np.fft.fft(np.asarray(circulant_column))
    n_half = n // 2 + 1
    factor = factor or lu_factorization(perm, precision)
    real = [abs(lam[k].imag) <= 1e-12 * max(1.0, abs(lam).max()) for k in range(n_half)]
    facs = map_independent(lambda k: factor(J + sp.diags((lam[k].real if real[k] else lam[k]) * mass)),
                           range(n_half), m, factorizations=True)
    if timings is not None:
        timings.update(factor_s=time.perf_counter() - t0,
                       fill=sum(f[1] for f in facs) / (J.nnz * n_half))

    def solve(v, trans="N"):
        vh = np.fft.fft(np.asarray(v).reshape(n, m), axis=0)
        out = np.empty((n, m), dtype=complex)

        def one(k):
            # k = 0 (and the Nyquist term of even n): a real matrix and, for real v, real data
            t = trans if real[k] or trans == "N" else "H"
            return facs[k][0](np.ascontiguousarray(vh[k].real) if real[k] else vh[k], t)

        for k, xk in enumerate(map_independent(one, range(n_half), m)):
            out[k] = xk
            if 0 < k < n - k:
                out[n - k] = np.conj(xk)
        return np.fft.ifft(out, axis=0).real.reshape(-1)

    return solve


def corrected_circulant_solver(mats, mass, C, perm=None, timings=None, precision: str = "double", corrections: int = 1,
                               factor=None):
    """v ↦ an approximate P⁻¹v for P = blockdiag(A_0 … A_{n−1}) + C ⊗ diag(mass), C circulant (n×n), by
    `corrections` stationary (Richardson) steps on the mean-Jacobian preconditioner P̄ = I ⊗ Ā + C ⊗ diag(mass):

        x ← P̄⁻¹v,   then `corrections` times   x ← x + P̄⁻¹(v − P x).

    Each instance keeps its own Jacobian A_k in P, which P̄'s mean Ā loses once the instances differ (large
    amplitudes: the shock moves); each correction costs one P̄ solve (the circulant LU solves) and n sparse
    matvecs. With trans="T" it applies the same steps to Pᵀ (P̄ᵀ through the same factors).

    Measured (benchmarks/precond_precision.py, lco_large_amplitude.py): at a small amplitude (Isogai M = 0.83,
    medium, 0.5°) one correction cuts a linear solve's GMRES from 21 to 17 at twice the apply cost — a net loss; at
    a large one (Thomas, coarse, H = 3, 2.75°) two corrections made GMRES hit its cap on the first Newton step
    (36 iterations without): the stationary iteration does not contract there. Off by default."""
    n, m = len(mats), mats[0].shape[0]
    C = np.asarray(C, dtype=float)
    base = circulant_kronecker_solver(sum(mats) / n, mass, C[:, 0], perm, timings, precision, factor)
    mats_t = [A.T.tocsr() for A in mats]
    mats = [A.tocsr() for A in mats]

    def apply_P(x, trans):
        X = x.reshape(n, m)
        Cx = (C.T if trans == "T" else C) @ X
        return np.concatenate([(mats_t[k] if trans == "T" else mats[k]) @ X[k] + Cx[k] * mass for k in range(n)])

    def solve(v, trans="N"):
        v = np.asarray(v).reshape(-1)
        x = base(v, trans)
        for _ in range(corrections):
            x = x + base(v - apply_P(x, trans), trans)
        return x

    return solve


def time_spectral_lu_solver(mats, measure, D, nvar: int, perm=None, timings=None, precision: str = "double"):
    """v ↦ P⁻¹v for the whole first-order time-spectral Jacobian P = blockdiag(A_0 … A_{n−1}) + diag(measure)(D ⊗ I)
    (eq. 2.29 linearized: row block k holds A_k + V_k D_kk and V_k D_kl, V_k the cell measures of instance k), by one
    sparse LU of all instances together.

    Where `circulant_kronecker_solver` replaces every A_k by their mean (exact for a small motion) this keeps each
    instance's own Jacobian, so it does not weaken as the amplitude grows (the shock moving between instances); the
    price is one factorization with n² the coupling of one cell. ``perm`` (cell-major, the variables of a cell
    together, as `StructuredJacobian.permutation`) is extended to keep a cell's unknowns of every instance together:
    nested dissection of the cells with dense n·nvar blocks. ``measure``: (n, m), per unknown; ``nvar``: unknowns
    per cell."""
    n, m = len(mats), mats[0].shape[0]
    t0 = time.perf_counter()
    A = sp.block_diag(mats, format="csr") + sp.diags(np.asarray(measure).reshape(-1)) @ sp.kron(
        sp.csr_matrix(np.asarray(D, dtype=float)), sp.identity(m, format="csr"), format="csr")
    full_perm = None
    if perm is not None:
        cell_rows = np.asarray(perm).reshape(-1, nvar)  # (cells in order, the variables of each)
        full_perm = (cell_rows[:, None, :] + m * np.arange(n)[None, :, None]).reshape(-1)
    lu = sparse_lu(A, full_perm, precision)
    if timings is not None:
        timings.update(factor_s=time.perf_counter() - t0, fill=lu.fill_nnz / A.nnz)

    def solve(v, trans="N"):
        return lu.solve(np.asarray(v, dtype=float).reshape(-1), trans)

    return solve


# ---------------------------------------------------------------------------------------------------------------
# Local factorizations that scale: one of them stands in for the global sparse LU of an instance's Jacobian.
# A factorization maps a sparse matrix A to (solve, nnz): solve(v, trans) ≈ A⁻¹v (trans "N"), A⁻ᵀv ("T") or
# A⁻ᴴv ("H"), and nnz the number of stored factor entries (for the fill). `block_diagonal_solver` and
# `circulant_kronecker_solver` take one as ``factor``; without it they factorize A by `sparse_lu`.


def lu_factorization(perm=None, precision: str = "double"):
    """The global sparse LU (`sparse_lu`, in `precision`) as a factorization: exact, and its fill grows fastest
    with the grid."""

    def factor(A):
        lu = sparse_lu(A, perm, precision)
        return lu.solve, lu.fill_nnz

    return factor


def _cell_major(cells_flat, nvar, n_cells):
    """Unknown indices (variable-major layout v·n_cells + cell) of the given cells, the variables of a cell together."""
    return (np.arange(nvar)[None, :] * n_cells + np.asarray(cells_flat)[:, None]).reshape(-1)


def slab_partition(cells: tuple, axis: int, width: int, overlap: int):
    """Slabs of ``width`` cell layers along ``axis`` of a structured block of shape ``cells`` (flat index in C
    order), each extended by ``overlap`` layers on both sides where the block has them.

    Returns a list of (extended cells in nested-dissection order, owned mask over them). Layers along ``axis``
    are never periodic here (axis 0, the periodic one, cannot be cut into slabs).
    """
    if not 1 <= axis < len(cells):
        raise ValueError(f"slab axis: must be 1 … {len(cells) - 1} (axis 0 is periodic), got {axis}")
    n_ax = cells[axis]
    if not 1 <= width <= n_ax:
        raise ValueError(f"slab width: must be 1 … {n_ax} cell layers, got {width}")
    if not 0 <= overlap < n_ax:
        raise ValueError(f"slab overlap: must be 0 … {n_ax - 1} cell layers, got {overlap}")
    out = []
    for a0 in range(0, n_ax, width):
        a1 = min(a0 + width, n_ax)
        e0, e1 = max(a0 - overlap, 0), min(a1 + overlap, n_ax)
        sub = list(cells)
        sub[axis] = e1 - e0
        local = nested_dissection_order(*sub) if len(sub) == 2 else nested_dissection_order3d(*sub)
        idx = list(np.unravel_index(local, sub))
        owned = (idx[axis] >= a0 - e0) & (idx[axis] < a1 - e0)
        idx[axis] = idx[axis] + e0
        out.append((np.ravel_multi_index(idx, cells), owned))
    return out


def schwarz_factorization(cells: tuple, nvar: int, axis: int = -1, width: int = 4, overlap: int = 1,
                          sweeps: int = 1, precision: str = "double", multiplicative: bool = False):
    """Restricted additive Schwarz over slabs of cell layers: one sparse LU (nested dissection inside the slab)
    per overlapping slab, each owning the update of its own layers (Cai & Sarkis' RAS).

    ``sweeps`` > 1 repeats x ← x + M⁻¹(v − A x) with the assembled matrix A (a stationary iteration on the slab
    couplings the slabs drop). The transpose solves use Mᵀ = Σ R_extᵀ A_sᵀ⁻¹ R̃_owned and the same sweeps with Aᵀ,
    so a transposed solve is the exact transpose of the forward one. The fill stays that of a slab (a 2-D-like
    factorization of width + 2·overlap layers) whatever the extent along ``axis``. ``precision`` of the slab
    factors (`SparseLU`); the sweeps' products with A stay in double precision. Aᵀ / Aᴴ for the transposed sweeps
    are formed on the first transposed solve: only an adjoint needs them, and on the medium wing grid each copy of
    a complex frequency system is 0.5 GB.

    ``multiplicative``: symmetric multiplicative Schwarz instead (block symmetric Gauss–Seidel over the slabs):
    each sweep visits the slabs forward and then backward, each visit x ← x + R_sᵀ A_s⁻¹ R_s (v − A x) with the
    latest x, so a slab sees its neighbours' updates of the same sweep. A sweep costs two slab solves per slab (the
    additive one, one) and one product with A's rows; its error factor is about that of four additive sweeps where
    the slabs couple only to their neighbours. The transpose visits the same sequence (a palindrome) with Aᵀ and
    the transposed slab solves — the exact transpose again.
    """
    cells = tuple(int(c) for c in cells)
    axis = axis % len(cells)
    if not isinstance(sweeps, (int, np.integer)) or sweeps < 1:
        raise ValueError(f"schwarz sweeps: must be a positive integer, got {sweeps!r}")
    check_precision(precision)
    n_cells = int(np.prod(cells))
    parts = [(_cell_major(c, nvar, n_cells), np.repeat(owned, nvar)) for c, owned in
             slab_partition(cells, axis, width, overlap)]

    def factor(A):
        A = A.tocsr()
        lus = [SparseLU(A[idx][:, idx], "NATURAL", precision, diag_pivot_thresh=0.0,
                        options=dict(SymmetricMode=True)) for idx, _ in parts]
        nnz = sum(lu.fill_nnz for lu in lus)
        transposed = {}

        def matrix(trans):
            if trans == "N":
                return A
            key = trans if np.iscomplexobj(A.data) else "T"  # a real A's conjugate transpose is its transpose
            if key not in transposed:
                transposed[key] = (A.T if key == "T" else A.conj().T).tocsr()
            return transposed[key]

        def once(v, trans):
            x = np.zeros(v.shape, dtype=np.result_type(v, A.dtype))
            for (idx, owned), lu in zip(parts, lus):
                if trans == "N":
                    x[idx[owned]] = lu.solve(np.ascontiguousarray(v[idx]))[owned]
                else:
                    x[idx] += lu.solve(np.ascontiguousarray(np.where(owned, v[idx], 0)), trans=trans)
            return x

        def additive(v, trans="N"):
            x = once(v, trans)
            if sweeps > 1:
                M = matrix(trans)
                for _ in range(sweeps - 1):
                    x = x + once(v - M @ x, trans)
            return x

        rows = {}  # each slab's rows of A (or of Aᵀ, Aᴴ): together one more copy of the matrix, made on first use
        order = list(range(len(parts))) + list(range(len(parts) - 1, -1, -1))

        def slab_rows(trans):
            if trans not in rows:
                M = matrix(trans)
                rows[trans] = [M[idx] for idx, _ in parts]
            return rows[trans]

        def symmetric(v, trans="N"):
            B = slab_rows(trans)
            x = np.zeros(v.shape, dtype=np.result_type(v, A.dtype))
            for _ in range(sweeps):
                for s in order:
                    idx = parts[s][0]
                    x[idx] += lus[s].solve(np.ascontiguousarray(v[idx] - B[s] @ x), trans=trans)
            return x

        return (symmetric if multiplicative else additive), nnz

    return factor


def ilu_factorization(perm=None, drop_tol: float = 1e-4, fill_factor: float = 10.0):
    """SuperLU's threshold incomplete LU (ILUTP) of A[perm][:, perm], diagonal pivoting: the fill is capped at
    ``fill_factor`` × nnz(A) and entries below ``drop_tol`` (relative to their column) are dropped."""
    if not drop_tol >= 0:
        raise ValueError(f"ilu drop_tol: must be ≥ 0, got {drop_tol}")
    if not fill_factor >= 1:
        raise ValueError(f"ilu fill_factor: must be ≥ 1, got {fill_factor}")

    def factor(A):
        B = A.tocsc() if perm is None else A[perm][:, perm].tocsc()
        ilu = thread_owned(spla.spilu(B, drop_tol=drop_tol, fill_factor=fill_factor, permc_spec="NATURAL",
                                      diag_pivot_thresh=0.0, options=dict(SymmetricMode=True)))
        return (lambda v, trans="N": _lu_solve(ilu, perm, v, trans)), ilu.nnz

    return factor
