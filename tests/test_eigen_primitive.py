"""jax_generalized_eigh as a JAX primitive: jvp and vjp (check_grads), sparse input, vmap, the deflated bordered
solves (eqs. (5.16), (B.10)) and the end-to-end design gradient."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import sparse as jsparse
from jax.test_util import check_grads

from tsaero.eigen import CantileverBeam, FactorCache, eigh_jvp, eigh_vjp, generalized_eigh, jax_generalized_eigh
from tsaero.eigen.deflated import adjoint_solve, direct_solve
from tsaero.eigen.example import FrequencyShapeDesign, objective_from_modes
from tsaero.eigen.jax_wrap import SparseMatrix
from tsaero.eigen.study import jax_dense_eigh


def random_spd_pair(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, n))
    return A @ A.T / n + np.eye(n), B @ B.T / n + np.eye(n)


def symmetrized(method, r):
    """The primitive's domain is symmetric pairs; check_grads perturbs in any direction."""
    def f(M, K):
        return jax_generalized_eigh(0.5 * (M + M.T), 0.5 * (K + K.T), r, method)
    return f


@pytest.mark.parametrize("method,r", [("adjoint", 6), ("modal", 30), ("improved_modal", 30)])
def test_check_grads_random_spd_pairs(method, r):
    """The modal formulae are exact only with the full basis (r = n); the adjoint pair for any r."""
    M, K = random_spd_pair(30, 0)
    check_grads(jax.jit(symmetrized(method, r)), (M, K), order=1, modes=("fwd", "rev"), eps=1e-6)


def test_check_grads_beam_sparse():
    beam = CantileverBeam(n_elements=15)
    x0 = beam.x0()

    def f(s):  # heights in units of x0, so that check_grads' step is a relative one
        M, K = beam.matrices_jax(x0 * s, sparse=True)
        lam, Phi = jax_generalized_eigh(M, K, 4)
        return lam / lam[0], Phi

    check_grads(jax.jit(f), (np.ones(beam.n_x),), order=1, modes=("fwd", "rev"), eps=1e-6)


@pytest.mark.parametrize("method", ["adjoint", "modal", "improved_modal"])
def test_forward_and_reverse_are_transposes_truncated(method):
    """Eq. (5.22): <lam_bar, lam_dot> + <Phi_bar, Phi_dot> = <M_bar, M_dot> + <K_bar, K_dot> with r < n, where
    the modal pairs are not the exact derivative (so FD cannot check them) but must still be transposes, and the
    tangents are the host formulae (5.21)/(5.29)/(B.10)."""
    beam = CantileverBeam(n_elements=25)
    M, K = beam.matrices_jax(beam.x0(), sparse=True)
    rng = np.random.default_rng(3)
    dM = rng.standard_normal(M.data.shape) * np.abs(M.data)
    dK = rng.standard_normal(K.data.shape) * np.abs(K.data)
    r = 5

    def f(mv, kv):
        return jax_generalized_eigh(SparseMatrix(mv, M.rows, M.cols, M.n), SparseMatrix(kv, K.rows, K.cols, K.n),
                                    r, method)

    lb, Pb = rng.standard_normal(r), rng.standard_normal((beam.n_dof, r))

    @jax.jit
    def both(a, b):  # one compilation for the two modes
        (lam, Phi), tangents = jax.jvp(f, (a, b), (dM, dK))
        return lam, Phi, tangents, jax.vjp(f, a, b)[1]((lb / lam[0], jnp.asarray(Pb)))

    lam, Phi, (lam_dot, Phi_dot), (Mb, Kb) = both(M.data, K.data)
    lb = lb / lam[0]
    lhs = float(lb @ lam_dot + jnp.sum(Pb * Phi_dot))
    rhs = float(Mb @ dM + Kb @ dK)
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs)
    Ms, Ks = beam.matrices(sparse=True)
    host = "direct" if method == "adjoint" else method
    Md = SparseMatrix(jnp.asarray(dM), M.rows, M.cols, M.n).todense()
    Kd = SparseMatrix(jnp.asarray(dK), K.rows, K.cols, K.n).todense()
    ld, Pd = eigh_jvp(Ms, Ks, np.asarray(lam), np.asarray(Phi), np.asarray(Md), np.asarray(Kd), host)
    np.testing.assert_allclose(lam_dot, ld, rtol=1e-9)
    np.testing.assert_allclose(Phi_dot, Pd, atol=1e-9 * np.abs(Pd).max())


def test_deflated_solves_invert_the_bordered_matrix():
    """J J^{-1} b = b and J^T J^{-T} g = g for the matrix of eqs. (5.16)/(B.10), rows premultiplied by K^{-1}
    (J itself multiplies round-off in the stiff modes by ~1e9 even on this 80-DOF beam)."""
    M, K = CantileverBeam().matrices()
    r = 6
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, r, cache=cache)
    rng = np.random.default_rng(0)
    F, g = rng.standard_normal((80, r)) * np.abs(M @ Phi), rng.standard_normal(r)
    Pd, ld, _ = direct_solve(cache, lam, Phi, F, g)
    top = M @ Pd - (K @ Pd) * lam - (K @ Phi) * ld
    assert np.linalg.norm(cache.K_solve(top - F)) <= 1e-10 * np.linalg.norm(cache.K_solve(F))
    np.testing.assert_allclose(2 * np.sum(Phi * (M @ Pd), axis=0), g, rtol=1e-10)
    Pb, lb = rng.standard_normal((80, r)), rng.standard_normal(r) / lam[0]
    psi1, psi2, _ = adjoint_solve(cache, lam, Phi, Pb, lb)
    top_T = M @ psi1 - (K @ psi1) * lam + 2 * (M @ Phi) * psi2
    assert np.linalg.norm(cache.K_solve(top_T - Pb)) <= 1e-10 * np.linalg.norm(cache.K_solve(Pb))
    # the last row -phi^T K psi, as -phi^T M psi / lambda (K phi = M phi / lambda): K's scale would swamp it;
    # to round-off on phi^T M psi, whose complement part is large for a random seed
    last = -np.sum(Phi * (M @ psi1), axis=0) / lam
    assert np.all(np.abs(last - lb) <= 1e-12 * np.sqrt(np.sum(psi1 * (M @ psi1), axis=0)) / lam)


def test_adjoint_and_direct_agree_on_2000_dof_beam():
    """Acceptance of issue 14: deflated adjoint (5.16) and direct (B.10) derivatives agree to 1e-9 (the LU of the
    bordered matrix as written: 2e-9 for these seeds, 6e-7 for others)."""
    beam = CantileverBeam(n_elements=1000)
    x0 = beam.x0()
    M, K = beam.matrices(x0, sparse=True)
    r = 10
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, r, cache=cache)
    rng = np.random.default_rng(0)
    lb, Pb = rng.standard_normal(r) / lam[0], rng.standard_normal((beam.n_dof, r))
    dM, dK = beam.sensitivities(x0)
    xdot = rng.standard_normal(beam.n_x) * x0
    Md, Kd = dM.apply(xdot), dK.apply(xdot)
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint", cache=cache)
    adj = Mb.inner(Md) + Kb.inner(Kd)
    ld, Pdot = eigh_jvp(M, K, lam, Phi, Md, Kd, "direct", cache=cache)
    direct = lb @ ld + np.sum(Pb * Pdot)
    assert abs(adj - direct) <= 1e-9 * abs(direct)


def test_vmap_bcoo_and_dense_agree():
    """A batch of beams by vmap over the values equals the loop; BCOO and dense input give the same eigenpairs and
    gradients (the sparse cotangent is the dense one gathered on the pattern)."""
    beam = CantileverBeam(n_elements=12)
    r = 3
    xs = beam.x0()[None, :] * (1 + 0.2 * np.random.default_rng(1).standard_normal((3, beam.n_x)))

    def f(x, sparse):
        lam, Phi = jax_generalized_eigh(*beam.matrices_jax(x, sparse=sparse), r)
        return jnp.sum(lam) / lam[0] + jnp.sum(Phi[-2] ** 2)

    grad = jax.grad(lambda x: f(x, True))
    g = jax.jit(jax.vmap(grad))(xs)
    g_one = jax.jit(grad)
    for x, gi in zip(xs, g):
        np.testing.assert_allclose(gi, g_one(x), rtol=1e-12)
    M, K = beam.matrices_jax(xs[0], sparse=True)
    Md, Kd = M.todense(), K.todense()
    Mb = jsparse.BCOO((M.data, jnp.stack([M.rows, M.cols], axis=1)), shape=M.shape)  # duplicates add
    Kb = jsparse.BCOO((K.data, jnp.stack([K.rows, K.cols], axis=1)), shape=K.shape)

    def h(A, B):
        lam, Phi = jax_generalized_eigh(A, B, r)
        return lam[1] / 1e-5 + jnp.sum(Phi[::3]), (lam, Phi)

    (_, (lam_s, Phi_s)), gs = jax.jit(jax.value_and_grad(
        lambda data: h(jsparse.BCOO((data, Mb.indices), shape=Mb.shape), Kb), has_aux=True))(Mb.data)
    (_, (lam_d, Phi_d)), gd = jax.jit(jax.value_and_grad(lambda A: h(A, Kd), has_aux=True))(Md)
    np.testing.assert_allclose(lam_s, lam_d, rtol=1e-11)
    np.testing.assert_allclose(Phi_s, Phi_d, atol=1e-10 * np.abs(Phi_d).max())
    np.testing.assert_allclose(gs, gd[Mb.indices[:, 0], Mb.indices[:, 1]], rtol=1e-9, atol=1e-9 * np.abs(gs).max())


def test_factored_stiffness_matches_assembled():
    """K = G^T diag(E I / L^3) G (FactoredMatrix) is the assembled K."""
    import scipy.sparse as sp

    beam = CantileverBeam(n_elements=10)
    x = beam.x0() * (1 + 0.2 * np.random.default_rng(4).standard_normal(beam.n_x))
    rows, cols, data = beam.strain_operator()
    G = sp.csr_matrix((data, (rows, cols)), shape=(2 * beam.n_elements, beam.n_dof))
    d = np.repeat(beam.E * beam.width * x**3 / 12 / beam.element_length**3, 2)
    K = beam.matrices(x)[1]
    np.testing.assert_allclose((G.T @ sp.diags(d) @ G).toarray(), K, atol=1e-14 * np.abs(K).max())
    # C annihilates the two rigid motions of an element (the cancellation it removes from the contractions)
    rigid = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, beam.element_length, 1.0]]).T
    C = G[2:4].toarray()[:, 0:4]
    assert np.abs(C @ rigid).max() <= 1e-12 * np.abs(C).max()


@pytest.mark.slow
def test_factored_stiffness_gradient():
    """The FactoredMatrix path (its own matmul and transposition) gives the gradient of the COO path."""
    beam = CantileverBeam(n_elements=10)
    x = beam.x0() * (1 + 0.2 * np.random.default_rng(4).standard_normal(beam.n_x))

    def f(x, factored):
        lam, Phi = jax_generalized_eigh(*beam.matrices_jax(x, sparse=True, factored=factored), 3)
        return jnp.sum(lam) / lam[0] + jnp.sum(Phi[::2] ** 2)

    g = jax.jit(jax.grad(lambda x: f(x, True)))(x)
    np.testing.assert_allclose(g, jax.jit(jax.grad(lambda x: f(x, False)))(x), rtol=1e-9)


def test_repeated_eigenvalues_raise():
    M = jnp.diag(jnp.array([3.0, 3.0, 2.0, 1.0]))
    with pytest.raises(Exception, match="repeated eigenvalues"):
        jax.jit(lambda a, b: jax_generalized_eigh(a, b, 2))(M, jnp.eye(4))
    with pytest.raises(ValueError, match="method must be one of"):
        jax_generalized_eigh(M, jnp.eye(4), 1, "lanczos")
    with pytest.raises(ValueError, match="form must be one of"):
        jax_generalized_eigh(M, jnp.eye(4), 1, form="lu")


def test_end_to_end_design_gradient_vs_fd_and_dense_reference():
    """heights -> JAX assembly -> eigenpairs -> frequency/MAC objective -> jax.grad, against central FD and the
    dense JAX reference of Table 5.3 (AD through Cholesky + jnp.linalg.eigh)."""
    beam = CantileverBeam()
    design = FrequencyShapeDesign(beam, r=6)
    targets = design.targets()
    x0 = beam.x0()
    J = jax.jit(lambda x: design(x, targets))
    value, g = jax.jit(jax.value_and_grad(lambda x: design(x, targets)))(x0)

    def J_ref(x):
        lam, Phi = jax_dense_eigh(*beam.matrices_jax(x), design.r)
        return objective_from_modes(lam, Phi, *targets, design.weight)

    value_ref, g_ref = jax.jit(jax.value_and_grad(J_ref))(x0)
    np.testing.assert_allclose(float(value), float(value_ref), rtol=1e-9)
    assert np.linalg.norm(g - g_ref) <= 1e-8 * np.linalg.norm(g_ref)
    xdot = np.random.default_rng(2).standard_normal(beam.n_x) * x0
    h = 1e-4
    fd = (float(J(x0 + h * xdot)) - float(J(x0 - h * xdot))) / (2 * h)
    assert abs(fd - g @ xdot) <= 1e-6 * abs(fd)


@pytest.mark.slow
def test_fd_random_direction_2000_dof_beam():
    """Acceptance of issue 14: adjoint vs central FD along a random direction <= 1e-6 (best step), the FD of the
    float64 matrices moved along (dM/dx xdot, dK/dx xdot) in extended precision (study.fd_directional)."""
    from tsaero.eigen.study import fd_directional

    beam = CantileverBeam(n_elements=1000)
    x0 = beam.x0()
    M, K = beam.matrices(x0, sparse=True)
    r = 10
    lam, Phi = generalized_eigh(M, K, r)
    rng = np.random.default_rng(0)
    lb, Pb = rng.standard_normal(r) / lam[0], rng.standard_normal((beam.n_dof, r))
    xdot = rng.standard_normal(beam.n_x) * x0
    dM, dK = beam.sensitivities(x0)
    Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint")
    adj = Mb.inner(dM.apply(xdot)) + Kb.inner(dK.apply(xdot))
    fds = fd_directional(beam, r, lb, Pb, Phi, xdot, (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6))
    assert min(abs(fd - adj) / abs(fd) for fd in fds.values()) <= 1e-6
