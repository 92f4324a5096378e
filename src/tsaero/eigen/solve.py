"""Generalized eigensolver for M phi = K phi lambda, Phi^T M Phi = I (thesis eq. (5.1), (5.4)).

lambda = 1/omega^2 (eq. (5.2)), so the r *largest* lambda are the r lowest natural
frequencies.  Dense arrays go to ``scipy.linalg.eigh``; scipy.sparse matrices to a
shift-invert Lanczos (``scipy.sparse.linalg.eigsh`` with sigma = 0) whose inverse
operator is the factorization of K kept in a :class:`FactorCache`, so the same
factorization serves the improved modal method (eq. (5.31)) afterwards (§5.4.2).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _checks as chk
from .compensated import FactoredResidual, PaddedCSR, refined_solve, residual


class _DenseSPD:
    """Cholesky factor of a dense SPD matrix; ValueError names the matrix if it is not SPD."""

    def __init__(self, name: str, A: np.ndarray):
        try:
            self._c = sla.cho_factor(A, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError(
                f"{name} must be symmetric positive definite: its Cholesky factorization failed "
                "(eigenvalues of "
                f"{name} must lie in (0, inf))"
            ) from None

    def solve(self, B):
        return sla.cho_solve(self._c, B, check_finite=False)


class _SparseSPD:
    """Sparse LU with diagonal pivoting (an LDL^T in disguise): the signs of U's diagonal
    give the inertia, so a non-positive pivot proves that A is not positive definite."""

    def __init__(self, name: str, A):
        A = sp.csc_matrix(A, dtype=float)
        try:
            self._lu = spla.splu(
                A,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options=dict(SymmetricMode=True),
            )
        except RuntimeError as exc:  # exactly singular
            raise ValueError(
                f"{name} must be symmetric positive definite: it is singular ({exc})"
            ) from None
        lu = self._lu
        d = lu.U.diagonal()
        if np.array_equal(lu.perm_r, lu.perm_c):
            if not np.all(d > 0):
                raise ValueError(
                    f"{name} must be symmetric positive definite: {int(np.sum(d <= 0))} "
                    "non-positive pivot(s) in its symmetric LDL^T factorization "
                    "(eigenvalues must lie in (0, inf))"
                )
        self.nnz = int(lu.L.nnz + lu.U.nnz)

    def solve(self, B):
        B = np.asarray(B, dtype=float)
        return self._lu.solve(B)


class _Bordered:
    """LU of the bordered matrix of eqs. (5.16) and (B.10),

        J = [[M - lambda K, -K phi], [2 phi^T M, 0]],

    stored in the equilibrated form J' = R^{-1} J C^{-1} = [[M - lambda K, -lambda K phi],
    [phi^T M, 0]] with R = diag(1, .., 1, 2), C = diag(1, .., 1, 1/lambda) (unknown
    lambda_dot/lambda instead of lambda_dot).  ``solve`` gives J^{-1} b (direct method,
    eq. (B.10)); ``solve_T`` gives J^{-T} g (adjoint, eq. (5.16)).  One factorization serves
    both directions and any number of right-hand sides (§5.4.2).
    """

    def __init__(self, M, K, lam_i: float, phi_i: np.ndarray):
        self.lam = float(lam_i)
        Kphi = K @ phi_i
        Mphi = M @ phi_i
        col = -self.lam * Kphi
        row = Mphi  # phi^T M (M symmetric)
        if sp.issparse(M) or sp.issparse(K):
            A = sp.csc_matrix(M) - self.lam * sp.csc_matrix(K)
            J = sp.bmat(
                [[A, sp.csc_matrix(col[:, None])], [sp.csc_matrix(row[None, :]), None]],
                format="csc",
            )
            try:
                lu = spla.splu(J)
            except RuntimeError as exc:
                raise ValueError(
                    f"the bordered adjoint matrix of eq. (5.16) for lambda = {self.lam:.6e} is "
                    f"singular ({exc}); lam must hold distinct (simple) eigenvalues"
                ) from None
            self._solve = lambda b, trans: lu.solve(b, trans="T" if trans else "N")
            self.matrix = J  # kept for condition estimates (benchmarks/eigen/conditioning.py)
        else:
            n = A_n = np.asarray(M).shape[0]
            J = np.empty((A_n + 1, A_n + 1))
            J[:n, :n] = np.asarray(M) - self.lam * np.asarray(K)
            J[:n, n] = col
            J[n, :n] = row
            J[n, n] = 0.0
            lu = sla.lu_factor(J, check_finite=False)
            if np.min(np.abs(np.diag(lu[0]))) <= 1e-15 * np.max(np.abs(np.diag(lu[0]))):
                raise ValueError(
                    f"the bordered adjoint matrix of eq. (5.16) for lambda = {self.lam:.6e} is "
                    "numerically singular; lam must hold distinct (simple) eigenvalues"
                )
            self._solve = lambda b, trans: sla.lu_solve(lu, b, trans=1 if trans else 0,
                                                        check_finite=False)
            self.matrix = J

    def solve(self, b_phi: np.ndarray, b_lam: float) -> tuple[np.ndarray, float]:
        """x = J^{-1} [b_phi; b_lam]  ->  (phi_dot, lambda_dot)  (eq. (B.10))."""
        rhs = np.append(b_phi, 0.5 * b_lam)
        y = self._solve(rhs, False)
        return y[:-1], y[-1] * self.lam

    def solve_T(self, g_phi: np.ndarray, g_lam: float) -> tuple[np.ndarray, float]:
        """psi = J^{-T} [g_phi; g_lam]  ->  (psi_R1, psi_R2)  (eq. (5.16))."""
        rhs = np.append(g_phi, g_lam * self.lam)
        y = self._solve(rhs, True)
        return y[:-1], 0.5 * y[-1]


#: largest dense K whose solves are refined: the compensated residual of a dense K loops over its n columns
#: in NumPy (0.75 s per 11-column block at n = 1000, against 0.1 s for the Cholesky); pass long beams sparse
DENSE_REFINE_MAX = 500


class FactorCache:
    """Factorizations of one (M, K) pair, built lazily and reused (§5.4.2, Recommendation 2).

    * ``K_solve(B)``: K^{-1} B from one Cholesky (dense) or sparse LDL^T-style LU of K; it
      serves the shift-invert Lanczos of :func:`generalized_eigh` and eq. (5.31) of the
      improved modal method for all r eigenpairs.  It is refined iteratively with compensated
      residuals (:mod:`tsaero.eigen.compensated`): the factorization alone is wrong by ~eps/(k L)^4 on
      smooth right-hand sides (1.5e-7 at n = 2000, 9e-5 at n = 10^4 on the beam), which the
      eigenpairs and every derivative formula inherit; ``refine=False`` gives the plain factorization
      (also what dense K with more than DENSE_REFINE_MAX rows gets).
      With ``K_factors=(G, d)`` (K = G^T diag(d) G, G sparse m x n) the residuals are formed from the
      factors, so the solves and eigenpairs are those of the factored K (well conditioned in d), not of
      its float64 assembly.
    * ``bordered(lam_i, phi_i)``: LU of the bordered matrix of eq. (5.16)/(B.10) for one
      eigenpair, kept for later calls (forward direct method and reverse adjoint reuse it).

    Build it once per (M, K) and pass it as ``cache=`` to :func:`generalized_eigh`,
    :func:`tsaero.eigen.eigh_vjp` and :func:`tsaero.eigen.eigh_jvp`.
    """

    def __init__(self, M, K, *, validate: bool = True, refine: bool = True, K_factors=None):
        if validate:
            self.n = chk.check_pair(M, K)
        else:
            self.n = M.shape[0]
        self.sparse = sp.issparse(M) or sp.issparse(K)
        if self.sparse:
            self.M = sp.csr_matrix(M, dtype=float)
            self.K = sp.csr_matrix(K, dtype=float)
        else:
            self.M = np.asarray(M, dtype=float)
            self.K = np.asarray(K, dtype=float)
        self._src = (M, K)
        self.refine = bool(refine) and (self.sparse or self.n <= DENSE_REFINE_MAX)
        self._K = None
        self._K_residual = None
        if K_factors is not None:  # K = G^T diag(d) G: residuals from the factors (compensated.FactoredResidual)
            self._K_residual = FactoredResidual(*K_factors)
            if self._K_residual.shape != (self.n, self.n):
                raise ValueError(f"K_factors must describe an n x n matrix (n = {self.n}), got G with "
                                 f"{self._K_residual.shape[0]} columns")
        self._M_checked = False
        self._bordered: dict[float, _Bordered] = {}
        self.stats = {"K_factorizations": 0, "bordered_factorizations": 0, "K_solves": 0, "K_refinements": 0}

    def matches(self, M, K) -> bool:
        return M is self._src[0] and K is self._src[1]

    # -- K -----------------------------------------------------------------------------
    @property
    def K_factor(self):
        if self._K is None:
            cls = _SparseSPD if self.sparse else _DenseSPD
            self._K = cls("K", self.K)
            self.stats["K_factorizations"] += 1
        return self._K

    def K_solve(self, B, refine: bool | None = None, guess=None):
        """K^{-1} B, B (n,) or (n, k); refined to float64 accuracy (class docstring) unless ``refine=False``;
        ``guess`` an optional start of the refinement (one compensated residual instead of ~4 when it is close).

        The plain factorization's error on K^{-1} b scales with the low-mode part of the solution and reaches
        every mode, so a right-hand side with low-mode content needs the refined solve even when the low modes
        are projected out afterwards (measured: unrefined right-hand sides in
        :func:`tsaero.eigen.deflated.complement_solve` cost three decades of adjoint/direct agreement at
        n = 2000); M x for x in the M-orthogonal complement of the computed modes does not."""
        self.stats["K_solves"] += 1 if np.ndim(B) == 1 else np.shape(B)[1]
        if not (self.refine if refine is None else (refine and self.refine)):
            return self.K_factor.solve(B)
        X, steps = refined_solve(self.K_factor.solve, self.K_residual, B, X0=guess)
        self.stats["K_refinements"] += steps
        return X

    @property
    def K_residual(self):
        """The compensated residual operator of K (:mod:`tsaero.eigen.compensated`): from the factors G, d when
        given (``K_factors``), else from the stored entries of K."""
        if self._K_residual is None:
            self._K_residual = PaddedCSR(self.K)
        return self._K_residual

    def K_mul_compensated(self, V):
        """K V correctly rounded to ~eps in every entry (:func:`tsaero.eigen.compensated.residual`), even where
        its terms cancel (K v of a smooth mode)."""
        V = np.asarray(V, dtype=float)
        return -residual(self.K_residual, V, np.zeros((self.n,) + V.shape[1:]))

    def check_M_spd(self) -> None:
        if not self._M_checked:
            (_SparseSPD if self.sparse else _DenseSPD)("M", self.M)
            self._M_checked = True

    # -- bordered ----------------------------------------------------------------------
    def bordered(self, lam_i: float, phi_i: np.ndarray) -> _Bordered:
        key = float(lam_i)
        b = self._bordered.get(key)
        if b is None:
            b = _Bordered(self.M, self.K, key, phi_i)
            self._bordered[key] = b
            self.stats["bordered_factorizations"] += 1
        return b


def get_cache(M, K, cache: FactorCache | None) -> FactorCache:
    if cache is None:
        return FactorCache(M, K)
    if not isinstance(cache, FactorCache):
        raise ValueError(f"cache must be a FactorCache or None, got {type(cache).__name__}")
    if not cache.matches(M, K):
        raise ValueError("cache was built for a different (M, K) pair; build a new FactorCache(M, K)")
    return cache


def fix_signs(Phi: np.ndarray) -> np.ndarray:
    """Sign convention: the largest-magnitude component of each eigenvector is positive
    (first one on ties).  Returns a new array."""
    Phi = np.array(Phi, dtype=float, copy=True)
    idx = np.argmax(np.abs(Phi), axis=0)
    s = np.sign(Phi[idx, np.arange(Phi.shape[1])])
    s[s == 0] = 1.0
    return Phi * s


def align_signs(Phi: np.ndarray, Phi_ref: np.ndarray) -> np.ndarray:
    """Flip columns of Phi so that each has a non-negative dot product with Phi_ref
    (used when comparing perturbed solutions, e.g. in finite-difference checks)."""
    s = np.sign(np.sum(Phi * Phi_ref, axis=0))
    s[s == 0] = 1.0
    return Phi * s


#: block inverse iterations after the Lanczos solve, and the eigenpairs beyond r carried through them
REFINE_ITERATIONS = 2
GUARD_VECTORS = 1


def _refine(cache: FactorCache, V: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One block inverse iteration X = K^{-1} M V plus Rayleigh-Ritz on span(X): (Ritz vectors, Ritz values
    lambda, descending).  ``lam`` (estimates of lambda for the columns of V) starts the refined solve at
    V diag(lam).

    Dense eigh(K, M) leaves ~eps*omega_n^2/gap errors (~1e-10 on the beam's first mode),
    which finite-difference checks would see as noise; one step with the factorization of
    K already held by the cache brings the low modes to the accuracy of the Lanczos path.
    The Ritz Gram matrix X^T K X is formed as X^T (M V) (K X = M V) to avoid cancellation.
    """
    MV = cache.M @ V
    X = cache.K_solve(MV, guess=V * np.asarray(lam)[None, :])
    # Unit columns first: the columns of K^{-1} M V scale like lambda_i (1 .. 1.6e-5 over ten beam modes), which
    # would otherwise spread the scales of the Ritz Gram matrices (no accuracy change measured on the beam).
    s = 1.0 / np.sqrt(np.sum(X * (cache.M @ X), axis=0))
    X = X * s
    A = X.T @ (cache.M @ X)
    B = (X.T @ MV) * s[None, :]  # X^T K X = X^T M V diag(s), K X = M V diag(s)
    A = 0.5 * (A + A.T)
    B = 0.5 * (B + B.T)
    mu, C = sla.eigh(A, B, check_finite=False)
    return X @ C[:, ::-1], mu[::-1]


def _check_omega2(w):
    if not np.all(w > 0):
        raise ValueError("K must be positive definite: got omega^2 <= 0, allowed range (0, inf)")


def generalized_eigh(M, K, r: int, *, cache: FactorCache | None = None,
                     gap_rtol: float = chk.GAP_RTOL, refine_iterations: int | None = None,
                     guard_vectors: int | None = None):
    """The r eigenpairs of M phi = K phi lambda (eq. (5.1)) with the largest lambda = 1/omega^2.

    Parameters
    ----------
    M, K : (n, n) symmetric positive definite mass and stiffness matrices, dense NumPy
        arrays or scipy.sparse matrices (then a shift-invert Lanczos is used).
    r : number of eigenpairs, 1 <= r <= n.
    cache : optional :class:`FactorCache` built from the same (M, K); its factorization
        of K is (re)used by the sparse Lanczos and later by the derivative formulae.
    gap_rtol : eigenvalues closer than gap_rtol * max|lambda| are "repeated" -> ValueError.
    refine_iterations, guard_vectors : sparse path: block inverse iterations after the Lanczos solve (integer
        >= 1, default :data:`REFINE_ITERATIONS`) and eigenpairs beyond r carried through them (integer >= 1,
        default :data:`GUARD_VECTORS`); the eigenvector error outside the block falls by
        lambda_{r+guard+1} / lambda_i per iteration (finite-difference references use more of both).

    Returns
    -------
    lam : (r,) eigenvalues lambda_1 > ... > lambda_r > 0 (descending).
    Phi : (n, r) eigenvectors, Phi^T M Phi = I, largest-magnitude component of each column
        positive (:func:`fix_signs`).
    """
    cache = get_cache(M, K, cache)
    n = cache.n
    r = chk.check_r(r, n)
    k = min(r + 1, n)  # one extra pair to check that lambda_r is separated from lambda_{r+1}
    iters = REFINE_ITERATIONS if refine_iterations is None else refine_iterations
    guards = GUARD_VECTORS if guard_vectors is None else guard_vectors
    for name, v in (("refine_iterations", iters), ("guard_vectors", guards)):
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    kg = min(r + guards, n - 2)
    _ = cache.K_factor  # proves K SPD (ValueError otherwise)
    cache.check_M_spd()
    if cache.sparse and k < n - 1 and n > 2:
        OPinv = spla.LinearOperator((n, n), matvec=cache.K_factor.solve, dtype=float)
        # A fixed start vector: ARPACK's own random start advances with every call in the process, which made
        # the converged eigenvectors (and tight comparisons downstream) depend on what ran before.
        v0 = np.random.default_rng(0).standard_normal(n)
        w, V = spla.eigsh(cache.K, k=max(k, kg), M=cache.M, sigma=0.0, which="LM", OPinv=OPinv, v0=v0)
        _check_omega2(w)
        # ARPACK runs on the plain LU of K, whose error on smooth vectors left lambda_1 of the 2000-DOF beam
        # wrong by ~1e-7 and of the 10^4-DOF beam by ~1e-4, and its eigenvectors jitter between nearby (M, K).
        # Two block inverse iterations with refined K solves (FactorCache.K_solve) bring the eigenvalues to
        # ~1e-15 and the eigen-residuals to ~1e-12 (n = 2000) / ~4e-10 (n = 10^4, mode 10; the out-of-block
        # error falls by lambda_{r+2}/lambda_r per iteration).
        lam_est = 1.0 / w
        for _ in range(iters):
            V, lam_est = _refine(cache, V, lam_est)
    else:
        Md = cache.M.toarray() if cache.sparse else cache.M
        Kd = cache.K.toarray() if cache.sparse else cache.K
        # Eigenvectors from K phi = M phi omega^2 (accurate for all modes), eigenvalues from
        # the Rayleigh quotient below: 1/omega^2 straight from eigh(K, M) would carry an
        # absolute error ~eps*omega_n^2, i.e. ~1e-8 relative on omega_1^2 for the beam.
        w, V = sla.eigh(Kd, Md, subset_by_index=[0, k - 1], check_finite=False)
        _check_omega2(w)
        if k < n:
            V = _refine(cache, V, 1.0 / w)[0]
    MV = cache.M @ V
    if cache.refine:
        # Rayleigh quotient with K V formed by compensated products: v^T K v sums entries ~1e12 down to ~1e3 on
        # the 2000-DOF beam in plain float64; this costs one sparse product instead of a K solve.
        lam_all = np.sum(V * MV, axis=0) / np.sum(V * cache.K_mul_compensated(V), axis=0)
    elif k < n:
        # Rayleigh quotient of K^{-1} M in the M inner product: v^T K v sums entries ~1e12 down to ~1e3 on the
        # 2000-DOF beam (relative noise ~1e-9 that central differences divide by the step); this form cancels
        # nothing and is still second order in the eigenvector error.
        lam_all = np.sum(MV * cache.K_solve(MV), axis=0) / np.sum(V * MV, axis=0)
    else:
        lam_all = np.sum(V * MV, axis=0) / np.sum(V * (cache.K @ V), axis=0)  # Rayleigh quotient, eq. (5.1)
    order = np.argsort(-lam_all)
    lam_all, V = lam_all[order], V[:, order]
    if not np.all(lam_all > 0):
        raise ValueError("M must be positive definite: got lambda <= 0, allowed range (0, inf)")
    chk.check_distinct(lam_all[:k], rtol=gap_rtol)
    lam = lam_all[:r]
    Phi = V[:, :r]
    MPhi = cache.M @ Phi
    Phi = Phi / np.sqrt(np.sum(Phi * MPhi, axis=0))
    return lam, fix_signs(Phi)
