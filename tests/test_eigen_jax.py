"""JAX custom_vjp wrapper: jax.grad flows through (lam, Phi) to M(x), K(x)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsaero.eigen import CantileverBeam, align_signs, eigh_vjp, generalized_eigh, jax_generalized_eigh

BEAM = CantileverBeam(n_elements=20)
R = 4
PB = np.random.default_rng(0).standard_normal((BEAM.n_dof, R))
W = np.array([1.0, -0.5, 0.25, 2.0])


def f_jax(x, method):
    M, K = BEAM.matrices_jax(x)
    lam, Phi = jax_generalized_eigh(M, K, R, method)
    return jnp.sum(W * lam) / 1e-4 + jnp.sum(PB * Phi)


def f_np(x, Phi_ref):
    M, K = BEAM.matrices(x)
    lam, Phi = generalized_eigh(M, K, R)
    return np.sum(W * lam) / 1e-4 + np.sum(PB * align_signs(Phi, Phi_ref))


def test_forward_values_match_host_solver():
    x0 = BEAM.x0()
    M, K = BEAM.matrices(x0)
    lam, Phi = generalized_eigh(M, K, R)
    Mj, Kj = BEAM.matrices_jax(x0)
    np.testing.assert_allclose(np.asarray(Mj), M, rtol=1e-14, atol=1e-20)
    lj, Pj = jax_generalized_eigh(Mj, Kj, R)
    # JAX and SciPy assemble K in different orders; lambda_1 feels that round-off at ~1e-11
    np.testing.assert_allclose(np.asarray(lj), lam, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(Pj), Phi, atol=1e-12)


def test_grad_adjoint_matches_fd_and_host_contraction():
    x0 = BEAM.x0()
    g = np.asarray(jax.jit(jax.grad(f_jax), static_argnums=1)(x0, "adjoint"))
    M, K = BEAM.matrices(x0)
    lam, Phi = generalized_eigh(M, K, R)
    dM, dK = BEAM.sensitivities(x0)
    Mb, Kb = eigh_vjp(M, K, lam, Phi, W / 1e-4, PB, "adjoint")
    np.testing.assert_allclose(g, Mb.contract(dM) + Kb.contract(dK), rtol=1e-9, atol=1e-9 * np.abs(g).max())
    xdot = np.random.default_rng(1).standard_normal(BEAM.n_x) * x0
    h = 1e-4
    fd = (f_np(x0 + h * xdot, Phi) - f_np(x0 - h * xdot, Phi)) / (2 * h)
    assert abs(g @ xdot - fd) < 1e-6 * abs(fd)


@pytest.mark.parametrize("method", ["modal", "improved_modal"])
def test_grad_other_methods_are_the_host_formulae(method):
    x0 = BEAM.x0()
    g = np.asarray(jax.grad(f_jax)(x0, method))
    M, K = BEAM.matrices(x0)
    lam, Phi = generalized_eigh(M, K, R)
    dM, dK = BEAM.sensitivities(x0)
    Mb, Kb = eigh_vjp(M, K, lam, Phi, W / 1e-4, PB, method)
    np.testing.assert_allclose(g, Mb.contract(dM) + Kb.contract(dK), rtol=1e-9, atol=1e-9 * np.abs(g).max())


def test_bad_method_rejected():
    M, K = BEAM.matrices_jax(BEAM.x0())
    with pytest.raises(ValueError, match="method must be one of"):
        jax_generalized_eigh(M, K, 2, "lanczos")
    with pytest.raises(ValueError, match="r must be an integer"):
        jax_generalized_eigh(M, K, 0)
