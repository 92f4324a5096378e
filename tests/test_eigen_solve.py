"""generalized_eigh (eq. (5.1)) and input validation."""
import numpy as np
import pytest
import scipy.sparse as sp

from tsaero.eigen import CantileverBeam, eigh_jvp, eigh_vjp, generalized_eigh


def spd_pair(n, seed=0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, n))
    return A @ A.T + n * np.eye(n), B @ B.T + n * np.eye(n)


def test_dense_eigenpairs_satisfy_eq_5_1():
    M, K = spd_pair(25)
    lam, Phi = generalized_eigh(M, K, 6)
    assert np.all(np.diff(lam) < 0)
    np.testing.assert_allclose(Phi.T @ M @ Phi, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(M @ Phi, K @ Phi * lam, atol=1e-12 * np.abs(M).max())
    # the r largest lambda of the full spectrum
    lam_all = np.sort(np.linalg.eigvals(np.linalg.solve(K, M)).real)[::-1]
    np.testing.assert_allclose(lam, lam_all[:6], rtol=1e-10)
    # sign convention: largest-magnitude component positive
    idx = np.argmax(np.abs(Phi), axis=0)
    assert np.all(Phi[idx, np.arange(6)] > 0)


def test_beam_first_frequency_matches_euler_bernoulli():
    beam = CantileverBeam()
    M, K = beam.matrices()
    assert M.shape == (80, 80)
    lam, _ = generalized_eigh(M, K, 3)
    EI = beam.E * beam.width * beam.height**3 / 12
    rhoA = beam.rho * beam.width * beam.height
    omega_exact = np.array([1.8751040687, 4.6940911330, 7.8547574382]) ** 2 * np.sqrt(EI / rhoA)
    np.testing.assert_allclose(1 / np.sqrt(lam), omega_exact, rtol=1e-4)


def test_sparse_lanczos_agrees_with_dense():
    beam = CantileverBeam(n_elements=60)
    Md, Kd = beam.matrices()
    Ms, Ks = beam.matrices(sparse=True)
    lam_d, Phi_d = generalized_eigh(Md, Kd, 8)
    lam_s, Phi_s = generalized_eigh(Ms, Ks, 8)
    np.testing.assert_allclose(lam_s, lam_d, rtol=1e-9)
    np.testing.assert_allclose(Phi_s, Phi_d, atol=1e-8 * np.abs(Phi_d).max())


@pytest.mark.parametrize("which", ["M", "K"])
def test_non_symmetric_input_rejected(which):
    M, K = spd_pair(8)
    bad = M.copy() if which == "M" else K.copy()
    bad[0, 1] += 1.0
    args = (bad, K) if which == "M" else (M, bad)
    with pytest.raises(ValueError, match=f"{which} must be symmetric"):
        generalized_eigh(*args, 2)


@pytest.mark.parametrize("which", ["M", "K"])
@pytest.mark.parametrize("sparse", [False, True])
def test_indefinite_input_rejected(which, sparse):
    M, K = spd_pair(8)
    bad = (M if which == "M" else K) - 200.0 * np.eye(8)
    assert np.linalg.eigvalsh(bad).min() < 0
    if sparse:
        bad, M, K = sp.csr_matrix(bad), sp.csr_matrix(M), sp.csr_matrix(K)
    args = (bad, K) if which == "M" else (M, bad)
    with pytest.raises(ValueError, match=f"{which} must be symmetric positive definite"):
        generalized_eigh(*args, 2)


@pytest.mark.parametrize("r", [0, 9, 2.5, True])
def test_bad_r_rejected(r):
    M, K = spd_pair(8)
    with pytest.raises(ValueError, match=r"r must be an integer in \[1, n=8\]"):
        generalized_eigh(M, K, r)


def test_shape_mismatch_rejected():
    M, _ = spd_pair(8)
    _, K = spd_pair(7)
    with pytest.raises(ValueError, match="K must have the same shape"):
        generalized_eigh(M, K, 2)


def test_repeated_eigenvalues_rejected():
    Q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((6, 6)))
    M = Q @ np.diag([3.0, 3.0, 2.0, 1.5, 1.2, 1.0]) @ Q.T
    K = np.eye(6)
    M = 0.5 * (M + M.T)
    with pytest.raises(ValueError, match="repeated eigenvalues"):
        generalized_eigh(M, K, 3)
    # the derivative formulae refuse them too
    lam = np.array([3.0, 3.0, 2.0])
    Phi = Q[:, :3]
    with pytest.raises(ValueError, match="repeated eigenvalues"):
        eigh_vjp(M, K, lam, Phi, np.ones(3), None, "modal")
    with pytest.raises(ValueError, match="repeated eigenvalues"):
        eigh_jvp(M, K, lam, Phi, M, None, "direct")


def test_bad_method_and_seed_shapes_rejected():
    M, K = spd_pair(8)
    lam, Phi = generalized_eigh(M, K, 3)
    with pytest.raises(ValueError, match="method must be one of"):
        eigh_vjp(M, K, lam, Phi, np.ones(3), None, "lanczos")
    with pytest.raises(ValueError, match="Phi_bar must have shape"):
        eigh_vjp(M, K, lam, Phi, None, np.ones((8, 2)))
    with pytest.raises(ValueError, match="lam_bar must have shape"):
        eigh_vjp(M, K, lam, Phi, np.ones(4), None)
