"""The generalized symmetric eigenproblem M phi = K phi lambda (eq. (5.1)) as a differentiable JAX function.

``jax_generalized_eigh(M, K, r, method)`` returns the r eigenpairs with the largest lambda = 1/omega^2, usable
inside ``jax.jit`` and ``jax.vmap``, for dense arrays, ``jax.experimental.sparse.BCOO`` matrices, a
:class:`SparseMatrix` (a fixed pattern plus traced values) or a :class:`FactoredMatrix` (G^T diag(d) G).
The eigensolve is a host callback (``jax.pure_callback``) to :func:`tsaero.eigen.generalized_eigh`
(shift-invert Lanczos for sparse input).

Derivatives are one ``custom_jvp`` per method whose tangent map is linear in (M_dot, K_dot) and transposable, so
forward and reverse mode come from the same rule:

* ``"adjoint"`` (alias ``"direct"``): the bordered system of eq. (B.10) through ``jax.lax.custom_linear_solve``
  with the matrix J as its matvec, J^{-1} by the deflated host solve for jvp and J^{-T} (the adjoint equation
  (5.16)) for vjp; transposing the right-hand side of (B.10) gives eq. (5.20).  Exact.
* ``"modal"``: eq. (5.21) in jnp; its transpose is eq. (5.25).
* ``"improved_modal"``: eq. (5.29), the K^{-1} of eq. (5.31) by a symmetric ``custom_linear_solve`` on the host
  factorization; its transpose is eq. (5.30).

The forward and reverse rules of one method are exact transposes (the dot-product identity (5.22)).  Cotangents of
sparse input are gathered on its pattern, O(nnz r), never the dense rank-r matrices of §5.4.1.  Host
factorizations of K are kept for the last few (M, K) seen, so the derivative solves reuse the eigensolve's (§5.4.2).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from . import _checks as chk
from .deflated import adjoint_solve, direct_solve
from .solve import FactorCache, generalized_eigh

#: method names accepted by jax_generalized_eigh; "direct" and "adjoint" name the same exact pair
JAX_METHODS = ("adjoint", "direct", "modal", "improved_modal")
JAX_FORMS = ("deflated", "bordered")


@jax.tree_util.register_pytree_node_class
@dataclass(frozen=True)
class SparseMatrix:
    """An n x n sparse matrix as COO values on a pattern: A[rows[k], cols[k]] += data[k] (duplicates add).

    ``data`` is the traced, differentiable leaf; ``rows``, ``cols`` are integer arrays (traced or not, never
    differentiated); ``n`` is static.  Build from SciPy with :meth:`from_scipy`, from a BCOO with :meth:`from_bcoo`.
    """

    data: jax.Array
    rows: jax.Array
    cols: jax.Array
    n: int

    def tree_flatten(self):
        return (self.data, self.rows, self.cols), self.n

    @classmethod
    def tree_unflatten(cls, n, children):
        return cls(*children, n)

    @classmethod
    def from_scipy(cls, A) -> "SparseMatrix":
        A = sp.coo_matrix(A)
        if A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be square, got shape {A.shape}")
        return cls(jnp.asarray(A.data, dtype=float), jnp.asarray(A.row, dtype=jnp.int32),
                   jnp.asarray(A.col, dtype=jnp.int32), int(A.shape[0]))

    @classmethod
    def from_bcoo(cls, A) -> "SparseMatrix":
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.n_batch or A.n_dense:
            raise ValueError(f"A must be a square 2-D BCOO without batch or dense dimensions, got shape {A.shape}, "
                             f"n_batch={A.n_batch}, n_dense={A.n_dense}")
        return cls(A.data, A.indices[:, 0], A.indices[:, 1], int(A.shape[0]))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    def __matmul__(self, X):
        return jax.ops.segment_sum(self.data[:, None] * X[self.cols], self.rows, num_segments=self.n)

    def todense(self):
        return jnp.zeros((self.n, self.n), self.data.dtype).at[self.rows, self.cols].add(self.data)


@jax.tree_util.register_pytree_node_class
@dataclass(frozen=True)
class FactoredMatrix:
    """An n x n matrix A = G^T diag(d) G with G a fixed m x n sparse operator in COO form (``g_rows`` in [0, m),
    ``g_cols`` in [0, n), ``g_data``) and ``d`` (m,) the traced, differentiable weights.

    For a stiffness matrix, G maps nodal DOFs to element strains and d holds the element rigidities; then
    K_dot phi = G^T (d_dot * (G phi)) and the cotangent of d, (G psi) * (G phi), are formed from strains instead of
    from nodal forces, which for smooth modes cancel to ~(k L)^4 of their terms (the 2000-DOF beam loses ~8 digits
    that way, see benchmarks/eigen/conditioning.py).  G is a constant: no derivative flows to ``g_data``.
    """

    d: jax.Array
    g_data: jax.Array
    g_rows: jax.Array
    g_cols: jax.Array
    m: int
    n: int

    def tree_flatten(self):
        return (self.d, self.g_data, self.g_rows, self.g_cols), (self.m, self.n)

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls(*children, *aux)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    def __matmul__(self, X):
        GX = jax.ops.segment_sum(self.g_data[:, None] * X[self.g_cols], self.g_rows, num_segments=self.m)
        return jax.ops.segment_sum(self.g_data[:, None] * (self.d[:, None] * GX)[self.g_rows], self.g_cols,
                                   num_segments=self.n)

    def todense(self):
        G = jnp.zeros((self.m, self.n), self.g_data.dtype).at[self.g_rows, self.g_cols].add(self.g_data)
        return G.T @ (self.d[:, None] * G)


class _Config(NamedTuple):
    n: int
    r: int
    method: str
    form: str
    m_kind: str  # "dense", "sparse" or "factored" (FactoredMatrix), for M and K
    k_kind: str
    m_rows: int  # rows of G of a FactoredMatrix (0 otherwise)
    k_rows: int

    @property
    def sparse(self) -> bool:
        return self.m_kind != "dense"


# ----------------------------------------------------------------------------- host side
_CACHES: OrderedDict = OrderedDict()
_CACHE_SIZE = 4


def _host_matrix(kind, rows, n, values, aux):
    """(A, factors): the host matrix, and (G, d) for a FactoredMatrix (None otherwise)."""
    values = np.asarray(values, dtype=float)
    if kind == "dense":
        return values, None
    if kind == "sparse":
        idx = np.asarray(aux[0])
        return sp.csr_matrix((values, (idx[0], idx[1])), shape=(n, n)), None
    idx, g = np.asarray(aux[0]), np.asarray(aux[1], dtype=float)
    G = sp.csr_matrix((g, (idx[0], idx[1])), shape=(rows, n))
    A = sp.csr_matrix(G.T @ sp.diags(values) @ G)
    # Symmetrized: SciPy's product rounds (i, j) and (j, i) differently, and the deflated direct and adjoint
    # solves are exact transposes only for symmetric K (measured at n = 2000: 1.6e-7 adjoint/direct disagreement without it).
    return sp.csr_matrix(0.5 * (A + A.T)), (G, values)


def _host_cache(cfg: _Config, Mv, Kv, Mi, Ki) -> FactorCache:
    """The FactorCache of one (M, K), kept for the derivative callbacks that follow its eigensolve."""
    leaves = [np.ascontiguousarray(a) for a in jax.tree_util.tree_leaves((Mv, Kv, Mi, Ki))]
    key = cfg[4:] + (cfg.n,) + tuple(hash(a.tobytes()) for a in leaves)
    cache = _CACHES.get(key)
    if cache is not None:
        _CACHES.move_to_end(key)
        return cache
    M, _ = _host_matrix(cfg.m_kind, cfg.m_rows, cfg.n, Mv, Mi)
    K, K_factors = _host_matrix(cfg.k_kind, cfg.k_rows, cfg.n, Kv, Ki)
    cache = FactorCache(M, K, K_factors=K_factors)
    _CACHES[key] = cache
    while len(_CACHES) > _CACHE_SIZE:
        _CACHES.popitem(last=False)
    return cache


def _host_eigh(cfg, Mv, Kv, Mi, Ki):
    cache = _host_cache(cfg, Mv, Kv, Mi, Ki)
    lam, Phi = generalized_eigh(*cache._src, cfg.r, cache=cache)
    return lam, Phi


def _host_direct(cfg, Mv, Kv, Mi, Ki, lam, Phi, F, g):
    cache = _host_cache(cfg, Mv, Kv, Mi, Ki)
    lam, Phi, F, g = (np.asarray(a, dtype=float) for a in (lam, Phi, F, g))
    if cfg.form == "bordered":
        out = [cache.bordered(lam[i], Phi[:, i]).solve(F[:, i], g[i]) for i in range(cfg.r)]
        return np.stack([o[0] for o in out], axis=1), np.array([o[1] for o in out])
    Phi_dot, lam_dot, _ = direct_solve(cache, lam, Phi, F, g)
    return Phi_dot, lam_dot


def _host_adjoint(cfg, Mv, Kv, Mi, Ki, lam, Phi, Phi_bar, lam_bar):
    cache = _host_cache(cfg, Mv, Kv, Mi, Ki)
    lam, Phi, Phi_bar, lam_bar = (np.asarray(a, dtype=float) for a in (lam, Phi, Phi_bar, lam_bar))
    if cfg.form == "bordered":
        out = [cache.bordered(lam[i], Phi[:, i]).solve_T(Phi_bar[:, i], lam_bar[i]) for i in range(cfg.r)]
        return np.stack([o[0] for o in out], axis=1), np.array([o[1] for o in out])
    Psi1, psi2, _ = adjoint_solve(cache, lam, Phi, Phi_bar, lam_bar)
    return Psi1, psi2


def _host_K_solve(cfg, Mv, Kv, Mi, Ki, B):
    return _host_cache(cfg, Mv, Kv, Mi, Ki).K_solve(np.asarray(B, dtype=float))


# ----------------------------------------------------------------------------- traced side
def _matmul(kind, rows, n, Av, Ai, X):
    """A X for A given by (kind, values, aux): dense, COO values on a pattern, or G^T diag(d) G."""
    if kind == "dense":
        return Av @ X
    if kind == "sparse":
        idx = Ai[0]
        return jax.ops.segment_sum(Av[:, None] * X[idx[1]], idx[0], num_segments=n)
    idx, g = Ai
    GX = jax.ops.segment_sum(g[:, None] * X[idx[1]], idx[0], num_segments=rows)
    return jax.ops.segment_sum(g[:, None] * (Av[:, None] * GX)[idx[0]], idx[1], num_segments=n)


def _M_mul(cfg, Mv, Mi, X):
    return _matmul(cfg.m_kind, cfg.m_rows, cfg.n, Mv, Mi, X)


def _K_mul(cfg, Kv, Ki, X):
    return _matmul(cfg.k_kind, cfg.k_rows, cfg.n, Kv, Ki, X)


#: entries per callback operand; PJRT copies host buffers this small synchronously
_CHUNK = 8192


def _unpacked(fn, cfg, treedef, specs, *chunks):
    """Host side of :func:`_callback`: the float64 chunks back into the callback's arrays."""
    flat = np.concatenate([np.asarray(c) for c in chunks])
    leaves, k = [], 0
    for shape, dtype in specs:
        size = int(np.prod(shape, dtype=np.int64))
        leaves.append(flat[k:k + size].reshape(shape).astype(dtype))
        k += size
    return fn(cfg, *jax.tree_util.tree_unflatten(treedef, leaves))


def _callback(fn, cfg, out, *args):
    """``fn(cfg, *args)`` on the host.  The operands travel as float64 chunks of at most 8192 entries (indices
    < 2^53 are exact): JAX re-places callback operands on the CPU device inside the callback, and for large
    buffers that copy waited on the thread running the callback (jax 0.10 on one core hung on the 10^5-DOF
    beam, nondeterministically, with one or several ~1e6-entry operands; reproduced with the chunking off: the
    callback thread blocked in np.asarray of an operand, benchmarks/eigen/README.md)."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    specs = tuple((tuple(a.shape), np.dtype(a.dtype)) for a in leaves)
    flat = jnp.concatenate([jnp.ravel(a).astype(jnp.float64) for a in leaves])
    chunks = [flat[k:k + _CHUNK] for k in range(0, flat.shape[0], _CHUNK)]
    return jax.pure_callback(partial(_unpacked, fn, cfg, treedef, specs), out, *chunks, vmap_method="sequential")


def _bordered_solve(cfg, Mv, Kv, Mi, Ki, lam, Phi, F, g):
    """(Phi_dot, lam_dot) = J^{-1} [F; g], J the bordered matrix of eq. (B.10), column i with (lambda_i, phi_i).

    Its transpose (reverse mode) is the adjoint equation (5.16), J^{-T}; both by host callbacks."""
    n, r = cfg.n, cfg.r
    KPhi = _K_mul(cfg, Kv, Ki, Phi)
    out = (jax.ShapeDtypeStruct((n, r), Phi.dtype), jax.ShapeDtypeStruct((r,), Phi.dtype))

    def matvec(x):  # J [phi_dot; lam_dot] = [(M - lam K) phi_dot - K phi lam_dot; 2 phi^T M phi_dot]
        P, ld = x
        MP = _M_mul(cfg, Mv, Mi, P)
        return MP - _K_mul(cfg, Kv, Ki, P) * lam[None, :] - KPhi * ld[None, :], 2.0 * jnp.sum(Phi * MP, axis=0)

    def solve(_, b):
        return _callback(_host_direct, cfg, out, Mv, Kv, Mi, Ki, lam, Phi, *b)

    def transpose_solve(_, b):
        return _callback(_host_adjoint, cfg, out, Mv, Kv, Mi, Ki, lam, Phi, *b)

    return jax.lax.custom_linear_solve(matvec, (F, g), solve, transpose_solve)


def _K_solve(cfg, Mv, Kv, Mi, Ki, B):
    """K^{-1} B (eq. (5.31)), symmetric, so forward and reverse use the same host solve."""
    out = jax.ShapeDtypeStruct(B.shape, B.dtype)
    return jax.lax.custom_linear_solve(
        lambda X: _K_mul(cfg, Kv, Ki, X), B,
        lambda _, b: _callback(_host_K_solve, cfg, out, Mv, Kv, Mi, Ki, b), symmetric=True)


def _f_matrix(lam):
    """F_ij = lambda_i / (lambda_j - lambda_i), F_ii = 0 (eq. (5.21))."""
    eye = jnp.eye(lam.shape[0], dtype=bool)
    D = jnp.where(eye, 1.0, lam[None, :] - lam[:, None])
    return jnp.where(eye, 0.0, lam[:, None] / D)


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _eigh(cfg, Mv, Kv, Mi, Ki):
    out = (jax.ShapeDtypeStruct((cfg.r,), Mv.dtype), jax.ShapeDtypeStruct((cfg.n, cfg.r), Mv.dtype))
    return _callback(_host_eigh, cfg, out, Mv, Kv, Mi, Ki)


@_eigh.defjvp
def _eigh_jvp(cfg, primals, tangents):
    """Tangents of eq. (5.1): (B.10) for "adjoint"/"direct", (5.21) for "modal", (5.29) for "improved_modal"."""
    Mv, Kv, Mi, Ki = primals
    dMv, dKv = tangents[0], tangents[1]
    lam, Phi = _eigh(cfg, Mv, Kv, Mi, Ki)
    MdPhi = _M_mul(cfg, dMv, Mi, Phi)
    KdPhi = _K_mul(cfg, dKv, Ki, Phi)
    if cfg.method in ("adjoint", "direct"):
        F = -MdPhi + KdPhi * lam[None, :]  # -(M_dot - lambda K_dot) phi, the R_1 rows of (B.10)
        g = -jnp.sum(Phi * MdPhi, axis=0)  # -phi^T M_dot phi, the normalization row
        Phi_dot, lam_dot = _bordered_solve(cfg, Mv, Kv, Mi, Ki, lam, Phi, F, g)
        return (lam, Phi), (lam_dot, Phi_dot)
    Sm = Phi.T @ MdPhi
    B = Sm - (Phi.T @ KdPhi) * lam[None, :]
    lam_dot = lam * jnp.diagonal(B)  # eq. (5.21), first line
    H = _f_matrix(lam)
    if cfg.method == "improved_modal":
        H = H - lam[:, None] / lam[None, :]  # F - G, eq. (5.29)
    Phi_dot = Phi @ (H * B - 0.5 * jnp.diag(jnp.diagonal(Sm)))
    if cfg.method == "improved_modal":
        Phi_dot = Phi_dot + _K_solve(cfg, Mv, Kv, Mi, Ki, -KdPhi + MdPhi / lam[None, :])
    return (lam, Phi), (lam_dot, Phi_dot)


def _unpack(name, A):
    """(values, aux, n, kind, rows) of a dense array, BCOO, SciPy sparse, SparseMatrix or FactoredMatrix."""
    if isinstance(A, FactoredMatrix):
        idx = jnp.stack([jnp.asarray(A.g_rows), jnp.asarray(A.g_cols)]).astype(jnp.int32)
        return jnp.asarray(A.d), (idx, jax.lax.stop_gradient(jnp.asarray(A.g_data))), A.n, "factored", A.m
    if sp.issparse(A):
        A = SparseMatrix.from_scipy(A)
    else:
        try:
            from jax.experimental import sparse as jsparse
        except ImportError:  # pragma: no cover
            jsparse = None
        if jsparse is not None and isinstance(A, jsparse.BCOO):
            A = SparseMatrix.from_bcoo(A)
    if isinstance(A, SparseMatrix):
        idx = jnp.stack([jnp.asarray(A.rows), jnp.asarray(A.cols)]).astype(jnp.int32)
        return jnp.asarray(A.data), (idx,), A.n, "sparse", 0
    A = jnp.asarray(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} must be a square n x n matrix, got shape {A.shape}")
    return A, (), int(A.shape[0]), "dense", 0


def jax_generalized_eigh(M, K, r: int, method: str = "adjoint", *, form: str = "deflated"):
    """The r eigenpairs of M phi = K phi lambda (eq. (5.1)) with the largest lambda, differentiable in M and K.

    Parameters
    ----------
    M, K : (n, n) symmetric positive definite, both dense arrays or both sparse: BCOO, :class:`SparseMatrix`
        (pattern + traced values), :class:`FactoredMatrix` (G^T diag(d) G, traced d; the better-conditioned
        derivative contraction for stiffness matrices) or SciPy sparse (constants); checked on the host.
    r : number of eigenpairs, static int in [1, n].
    method : derivative formula pair: "adjoint"/"direct" (eqs. (5.16), (5.20) / (B.10), exact), "modal"
        (eqs. (5.25) / (5.21)) or "improved_modal" (eqs. (5.30), (5.31) / (5.29)).
    form : how the bordered systems of the exact pair are solved: "deflated" (default, well conditioned, see
        :mod:`tsaero.eigen.deflated`) or "bordered" (LU of the matrix as written).

    Returns (lam (r,) descending, Phi (n, r) with Phi^T M Phi = I).  Cotangents of M, K are those of M, K taken as
    general matrices (eq. (5.20) is not symmetrized); for sparse input, on its pattern.  Repeated (or near-repeated,
    relative gap <= 1e-10) eigenvalues among the r + 1 largest raise a ValueError from the host.
    """
    if method not in JAX_METHODS:
        raise ValueError(f"method must be one of {JAX_METHODS}, got {method!r}")
    if form not in JAX_FORMS:
        raise ValueError(f"form must be one of {JAX_FORMS}, got {form!r}")
    Mv, Mi, n, m_kind, m_rows = _unpack("M", M)
    Kv, Ki, nk, k_kind, k_rows = _unpack("K", K)
    if (m_kind == "dense") != (k_kind == "dense"):
        raise ValueError("M and K must both be dense or both be sparse (BCOO, SparseMatrix, FactoredMatrix)")
    if nk != n:
        raise ValueError(f"K must have the same shape as M ({n} x {n}), got {nk} x {nk}")
    r = chk.check_r(r, n)
    dtype = jnp.result_type(Mv.dtype, Kv.dtype, jnp.float32)
    cfg = _Config(n=n, r=r, method=method, form=form, m_kind=m_kind, k_kind=k_kind, m_rows=m_rows, k_rows=k_rows)
    return _eigh(cfg, Mv.astype(dtype), Kv.astype(dtype), Mi, Ki)
