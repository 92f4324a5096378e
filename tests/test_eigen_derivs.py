"""Reverse (eq. (5.10)) and forward derivatives of the generalized eigenproblem."""
import numpy as np
import pytest
import scipy.sparse as sp

from tsaero.eigen import (
    CantileverBeam,
    FactorCache,
    LowRank,
    align_signs,
    eigh_jvp,
    eigh_vjp,
    f_matrix,
    frobenius_inner,
    generalized_eigh,
)

PAIRS = [("adjoint", "direct"), ("modal", "modal"), ("improved_modal", "improved_modal")]


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b))


def rsym(rng, n, scale):
    A = rng.standard_normal((n, n))
    return scale * (A + A.T)


@pytest.fixture(scope="module")
def beam_full():
    M, K = CantileverBeam().matrices()
    lam, Phi = generalized_eigh(M, K, 80)
    return M, K, lam, Phi


@pytest.mark.parametrize("rev,fwd", PAIRS)
def test_dot_product_full_basis_beam(beam_full, rev, fwd):
    """Table 5.2: <lam_bar, lam_dot> + <Phi_bar, Phi_dot> = <M_bar, M_dot> + <K_bar, K_dot>."""
    M, K, lam, Phi = beam_full
    rng = np.random.default_rng(1)
    lb, Pb = rng.standard_normal(80), rng.standard_normal((80, 80))
    Md, Kd = rsym(rng, 80, np.abs(M).max()), rsym(rng, 80, np.abs(K).max())
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, rev)
    ld, Pd = eigh_jvp(M, K, lam, Phi, Md, Kd, fwd)
    lhs = lb @ ld + np.sum(Pb * Pd)
    rhs = frobenius_inner(Mb, Md) + frobenius_inner(Kb, Kd)
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs)


@pytest.mark.parametrize("rev,fwd", PAIRS)
def test_dot_product_truncated_basis(rev, fwd):
    beam = CantileverBeam(n_elements=30)
    M, K = beam.matrices(sparse=True)
    lam, Phi = generalized_eigh(M, K, 5)
    rng = np.random.default_rng(2)
    lb, Pb = rng.standard_normal(5), rng.standard_normal((60, 5))
    Md = sp.csr_matrix(rsym(rng, 60, 1e-3))
    Kd = sp.csr_matrix(rsym(rng, 60, 1e6))
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, rev)
    ld, Pd = eigh_jvp(M, K, lam, Phi, Md, Kd, fwd)
    lhs = lb @ ld + np.sum(Pb * Pd)
    rhs = Mb.inner(Md) + Kb.inner(Kd)
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs)


def test_full_basis_methods_agree(beam_full):
    M, K, lam, Phi = beam_full
    rng = np.random.default_rng(3)
    lb, Pb = rng.standard_normal(80), rng.standard_normal((80, 80))
    Ma, Ka = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint", dense=True)
    Mm, Km = eigh_vjp(M, K, lam, Phi, lb, Pb, "modal", dense=True)
    Mi, Ki = eigh_vjp(M, K, lam, Phi, lb, Pb, "improved_modal", dense=True)
    assert rel(Mm, Ma) < 1e-10 and rel(Km, Ka) < 1e-9
    # improved modal: exact in theory, but its G-term/K^{-1} cancellation costs digits
    assert rel(Mi, Ma) < 1e-6 and rel(Ki, Ka) < 1e-6


@pytest.mark.parametrize("sparse", [False, True])
def test_adjoint_matches_central_fd_random_seeds(sparse):
    beam = CantileverBeam(n_elements=30)
    M, K = beam.matrices(sparse=sparse)
    r = 6
    lam, Phi = generalized_eigh(M, K, r)
    rng = np.random.default_rng(4)
    lb, Pb = rng.standard_normal(r) / lam[0], rng.standard_normal((60, r))
    # directions: the matrices of a randomly perturbed beam (same sparsity as M, K)
    Md, Kd = beam.matrices(beam.x0() * (1 + 0.3 * rng.standard_normal(beam.n_x)), sparse=sparse)
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint")
    pred = frobenius_inner(Mb, Md) + frobenius_inner(Kb, Kd)

    def J(t):
        lt, Pt = generalized_eigh(M + t * Md, K + t * Kd, r)
        return lb @ lt + np.sum(Pb * align_signs(Pt, Phi))

    h = 1e-4
    fd = (J(h) - J(-h)) / (2 * h)
    assert abs(fd - pred) <= 1e-6 * abs(pred)
    # and the direct forward method (B.10) agrees with both
    ld, Pd = eigh_jvp(M, K, lam, Phi, Md, Kd, "direct")
    assert abs(lb @ ld + np.sum(Pb * Pd) - pred) <= 1e-10 * abs(pred)


@pytest.mark.parametrize("r", [1, 4, 12, 20])
def test_eigenvalue_seeds_exact_for_any_r(r):
    """§5.3.2.2: with Phi_bar = 0 the modal formulae have no truncation error."""
    M, K = CantileverBeam().matrices()
    lam, Phi = generalized_eigh(M, K, r)
    lb = np.random.default_rng(5).standard_normal(r)
    Ma, Ka = eigh_vjp(M, K, lam, Phi, lb, None, "adjoint", dense=True)
    for method in ("modal", "improved_modal"):
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, None, method, dense=True)
        assert rel(Mb, Ma) <= 1e-9 and rel(Kb, Ka) <= 1e-9
    # closed form: M_bar = Phi diag(lam lam_bar) Phi^T
    np.testing.assert_allclose(Ma, Phi @ np.diag(lam * lb) @ Phi.T, atol=1e-9 * np.abs(Ma).max())


def test_eigenvector_seed_truncation_behaviour():
    """Fig. 5.4: modal ~1e-2 at r ~ 10, improved modal < 1e-6 at r = 10."""
    M, K = CantileverBeam().matrices()
    lam_all, Phi_all = generalized_eigh(M, K, 20)
    pb = np.random.default_rng(0).standard_normal(80)
    errs = {}
    for r in (2, 6, 10, 20):
        lam, Phi = lam_all[:r], Phi_all[:, :r]
        Pb = np.zeros((80, r))
        Pb[:, 0] = pb
        Ma, Ka = eigh_vjp(M, K, lam, Phi, None, Pb, "adjoint", dense=True)
        for method in ("modal", "improved_modal"):
            Mb, Kb = eigh_vjp(M, K, lam, Phi, None, Pb, method, dense=True)
            errs[method, r] = max(rel(Mb, Ma), rel(Kb, Ka))
    assert 1e-3 < errs["modal", 10] < 0.2
    assert errs["improved_modal", 10] < 1e-6
    for method in ("modal", "improved_modal"):
        assert errs[method, 2] > errs[method, 6] > errs[method, 10] > errs[method, 20]
    assert errs["improved_modal", 6] < 1e-3 * errs["modal", 6]


def test_modal_truncation_error_matches_eq_5_27(beam_full):
    M, K, lam_all, Phi_all = beam_full
    r = 7
    rng = np.random.default_rng(6)
    Pb = rng.standard_normal((80, r))
    Mh, Kh = eigh_vjp(M, K, lam_all[:r], Phi_all[:, :r], None, Pb, "modal", dense=True)
    Mf, Kf = eigh_vjp(M, K, lam_all, Phi_all, None, np.hstack([Pb, np.zeros((80, 80 - r))]),
                      "modal", dense=True)
    F2 = f_matrix(lam_all)[r:, :r]
    Pt, Ph, Lh = Phi_all[:, r:], Phi_all[:, :r], np.diag(lam_all[:r])
    dM = Pt @ (F2 * (Pt.T @ Pb)) @ Ph.T
    dK = -Pt @ (F2 * (Pt.T @ Pb)) @ Lh @ Ph.T
    assert rel(Mh + dM, Mf) < 1e-9 and rel(Kh + dK, Kf) < 1e-9


@pytest.mark.parametrize("method", ["adjoint", "modal", "improved_modal"])
def test_low_rank_form(method):
    beam = CantileverBeam(n_elements=25)
    M, K = beam.matrices(sparse=True)
    r = 5
    lam, Phi = generalized_eigh(M, K, r)
    rng = np.random.default_rng(7)
    lb, Pb = rng.standard_normal(r), rng.standard_normal((50, r))
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, method)
    Md, Kd = eigh_vjp(M.toarray(), K.toarray(), lam, Phi, lb, Pb, method, dense=True)
    assert isinstance(Mb, LowRank) and Mb.left.shape == (50, r) and Mb.nbytes == 2 * 50 * r * 8
    np.testing.assert_allclose(Mb.to_dense(), Md, atol=1e-10 * np.abs(Md).max())
    np.testing.assert_allclose(Kb.to_dense(), Kd, atol=1e-10 * np.abs(Kd).max())
    v = rng.standard_normal(50)
    np.testing.assert_allclose(Kb.matvec(v), Kd @ v, atol=1e-10 * np.abs(Kd @ v).max())
    dM, dK = beam.sensitivities()
    g_low = Mb.contract(dM) + Kb.contract(dK)
    g_dense = dM.contract(Md) + dK.contract(Kd)
    g_cols = np.array([frobenius_inner(Md, dM.column(k)) + frobenius_inner(Kd, dK.column(k))
                       for k in range(beam.n_x)])
    np.testing.assert_allclose(g_low, g_cols, rtol=1e-9, atol=1e-12 * np.abs(g_cols).max())
    np.testing.assert_allclose(g_dense, g_cols, rtol=1e-9, atol=1e-12 * np.abs(g_cols).max())


def test_factorizations_are_reused():
    beam = CantileverBeam(n_elements=30)
    M, K = beam.matrices(sparse=True)
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, 6, cache=cache)
    rng = np.random.default_rng(8)
    Pb = rng.standard_normal((60, 6))
    eigh_vjp(M, K, lam, Phi, None, Pb, "improved_modal", cache=cache)
    eigh_jvp(M, K, lam, Phi, M, K, "improved_modal", cache=cache)
    assert cache.stats["K_factorizations"] == 1
    # the deflated form (default) solves with the factorization of K only
    eigh_vjp(M, K, lam, Phi, None, Pb, "adjoint", cache=cache)
    eigh_jvp(M, K, lam, Phi, M, K, "direct", cache=cache)
    assert cache.stats["K_factorizations"] == 1 and cache.stats["bordered_factorizations"] == 0
    eigh_vjp(M, K, lam, Phi, None, Pb, "adjoint", cache=cache, form="bordered")
    eigh_jvp(M, K, lam, Phi, M, K, "direct", cache=cache, form="bordered")
    eigh_vjp(M, K, lam, Phi, np.ones(6), None, "adjoint", cache=cache, form="bordered")
    assert cache.stats["bordered_factorizations"] == 6  # one per eigenpair, shared fwd/rev
    with pytest.raises(ValueError, match="different \\(M, K\\) pair"):
        eigh_vjp(M.copy(), K, lam, Phi, None, Pb, "adjoint", cache=cache)


@pytest.mark.parametrize("seed", ["eigval", "eigvec"])
def test_total_design_derivative_vs_fd_and_fad(seed):
    beam = CantileverBeam(n_elements=20)
    x0 = beam.x0()
    M, K = beam.matrices(sparse=True)
    r = 5
    lam, Phi = generalized_eigh(M, K, r)
    rng = np.random.default_rng(9)
    lb = np.zeros(r)
    Pb = np.zeros((beam.n_dof, r))
    if seed == "eigval":
        lb[1] = 1.0 / lam[1]
    else:
        Pb[:, 1] = rng.standard_normal(beam.n_dof)
    dM, dK = beam.sensitivities()
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint")
    g = Mb.contract(dM) + Kb.contract(dK)
    fad = np.array([
        (lambda t: lb @ t[0] + np.sum(Pb * t[1]))(
            eigh_jvp(M, K, lam, Phi, dM.column(k), dK.column(k), "direct"))
        for k in range(beam.n_x)])
    assert rel(g, fad) < 1e-9
    xdot = rng.standard_normal(beam.n_x) * x0

    def J(x):
        Mx, Kx = beam.matrices(x, sparse=True)
        lx, Px = generalized_eigh(Mx, Kx, r)
        return lb @ lx + np.sum(Pb * align_signs(Px, Phi))

    h = 1e-4
    fd = (J(x0 + h * xdot) - J(x0 - h * xdot)) / (2 * h)
    assert abs(fd - g @ xdot) < 1e-6 * abs(fd)
