"""Float64 accuracy of the long-beam eigenpairs and of their derivatives (issue 14): compensated residuals,
refined K solves, the factored stiffness, adjoint vs direct through jax_generalized_eigh, FD of the factored
problem."""
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, jax_generalized_eigh
from tsaero.eigen import compensated as cp
from tsaero.eigen.solve import FactorCache, generalized_eigh

#: beta_i L of the clamped-free Euler-Bernoulli beam (roots of cos b cosh b = -1)
BETA = np.array([1.8751040687119611, 4.6940911329741745, 7.8547574382376126])


def analytic_lambda(beam):
    EI = beam.E * beam.width * beam.height**3 / 12
    mu = beam.rho * beam.width * beam.height
    return beam.length**4 * mu / (BETA**4 * EI)


def test_compensated_residual_is_exact_where_float64_cancels():
    rng = np.random.default_rng(1)
    n = 120
    A = sp.random(n, n, density=0.05, random_state=2, format="csr") * 1e3 + sp.eye(n)
    X = rng.standard_normal((n, 2))
    B = A @ X + 1e-13 * rng.standard_normal((n, 2))  # the residual is ~1e-16 of the terms
    R = cp.residual(cp.PaddedCSR(A), X, B)
    Ac = A.tocoo()
    exact = [[Fraction(B[i, k]) for k in range(2)] for i in range(n)]
    for i, j, v in zip(Ac.row, Ac.col, Ac.data):
        for k in range(2):
            exact[i][k] -= Fraction(v) * Fraction(X[j, k])
    exact = np.array([[float(v) for v in row] for row in exact])
    # as if computed in twice float64 and rounded: eps |exact| + ~eps^2 sum |terms|
    assert np.max(np.abs(R - exact) / np.abs(exact)) <= 1e-13
    assert np.max(np.abs((B - A @ X) - exact) / np.abs(exact)) > 1e-3  # plain float64 is not
    p, e = cp.two_prod(np.array([1.0 + 2.0**-30]), np.array([1.0 - 2.0**-30]))
    assert p[0] == 1.0 and e[0] == -(2.0**-60)
    # factored residual = residual of the assembled matrix (both exact to rounding)
    G = sp.random(2 * n, n, density=0.03, random_state=3, format="csr")
    d = rng.uniform(1.0, 2.0, 2 * n)
    Kf = (G.T @ sp.diags(d) @ G).tocsr()
    Y = rng.standard_normal((n, 2))
    np.testing.assert_allclose(cp.residual(cp.FactoredResidual(G, d), Y, Kf @ Y), 0.0,
                               atol=1e-14 * np.abs(Kf @ Y).max())
    with pytest.raises(ValueError, match="d must have shape"):
        cp.FactoredResidual(G, d[:-1])


def test_long_beam_eigenvalues_match_the_analytic_cantilever():
    """2000-DOF beam: the plain LU left lambda_1 wrong by 1.7e-7; refined solves of the factored K match the
    continuum values to the FE error (2e-14, 7e-13, 5e-12 for modes 1-3), refined solves of the assembled K
    to <= 1e-9."""
    beam = CantileverBeam(n_elements=1000)
    M, K = beam.matrices(sparse=True)
    ref = analytic_lambda(beam)
    lam_f, _ = generalized_eigh(M, K, 3, cache=FactorCache(M, K, K_factors=beam.stiffness_factors()))
    lam_a, _ = generalized_eigh(M, K, 3, cache=FactorCache(M, K))
    lam_p, _ = generalized_eigh(M, K, 3, cache=FactorCache(M, K, refine=False))
    assert np.all(np.abs(lam_f - ref) / ref <= [1e-13, 2e-12, 1e-11])
    assert np.max(np.abs(lam_a - ref) / ref) <= 1e-9
    assert np.max(np.abs(lam_p - ref) / ref) >= 1e-8  # what the refinement removes
    with pytest.raises(ValueError, match="refine_iterations must be an integer >= 1"):
        generalized_eigh(M, K, 3, refine_iterations=0)


def test_refined_solve_reaches_float64_accuracy():
    beam = CantileverBeam(n_elements=1000)
    M, K = beam.matrices(sparse=True)
    cache = FactorCache(M, K)
    B = M @ np.random.default_rng(0).standard_normal((beam.n_dof, 2))
    X = cache.K_solve(B)
    R = cp.residual(cache.K_residual, X, B)  # exact residual of the returned X
    D = FactorCache(M, K, refine=False).K_solve(R)
    assert np.max(np.abs(D)) <= 8 * np.finfo(float).eps * np.max(np.abs(X))
    X0 = cache.K_solve(B, refine=False)
    assert np.max(np.abs(X0 - X)) >= 1e-9 * np.max(np.abs(X))  # the plain LU is ~1e-7 off


def _primitive(beam, factored, r=10):
    def f(x):
        return jax_generalized_eigh(*beam.matrices_jax(x, sparse=True, factored=factored), r, "adjoint")

    jvp = jax.jit(lambda x, xd: jax.jvp(f, (x,), (xd,)))
    vjp = jax.jit(lambda x, lb, pb: jax.vjp(f, x)[1]((lb, pb))[0])
    return jvp, vjp


def _seeds(beam, lam, seed, r=10):
    rng = np.random.default_rng(seed)
    xdot = rng.standard_normal(beam.n_x) * beam.x0()
    return xdot, rng.standard_normal(r) / float(lam[0]), rng.standard_normal((beam.n_dof, r))


def test_adjoint_vs_direct_through_the_primitive_2000_dof_factored():
    """Acceptance of issue 14: jvp (B.10) vs vjp (5.16) of jax_generalized_eigh on the 2000-DOF beam with the
    factored stiffness <= 1e-9 (5e-12 .. 1.8e-10 measured for seeds 0-5; 3e-9 .. 8e-8 before the fixes)."""
    beam = CantileverBeam(n_elements=1000)
    x0 = jnp.asarray(beam.x0())
    jvp, vjp = _primitive(beam, True)
    for seed in (1,):  # the seed with the smallest directional derivative (-23.7 against terms ~1e2)
        xdot = _seeds(beam, [1.0], seed)[0]
        (lam, Phi), (ld, Pd) = jvp(x0, jnp.asarray(xdot))
        _, lb, Pb = _seeds(beam, lam, seed)
        fwd = float(lb @ np.asarray(ld) + np.sum(Pb * np.asarray(Pd)))
        rev = float(np.asarray(vjp(x0, jnp.asarray(lb), jnp.asarray(Pb))) @ xdot)
        assert abs(fwd - rev) <= 1e-9 * abs(fwd)


@pytest.mark.slow
def test_fd_random_direction_2000_dof_factored():
    """Acceptance of issue 14: vjp of the factored primitive vs central FD of the same problem (x_factored,
    Richardson-extrapolated, best step) <= 1e-6 for seeds 0-2 (5e-11 .. 5e-9 measured in primitive_accuracy.py)."""
    from tsaero.eigen.study import fd_directional, richardson

    beam = CantileverBeam(n_elements=1000)
    x0 = jnp.asarray(beam.x0())
    jvp, vjp = _primitive(beam, True)
    steps = (2e-3, 1e-3, 5e-4)
    for seed in range(3):
        xdot = _seeds(beam, [1.0], seed)[0]
        (lam, Phi), _ = jvp(x0, jnp.asarray(xdot))
        _, lb, Pb = _seeds(beam, lam, seed)
        rev = float(np.asarray(vjp(x0, jnp.asarray(lb), jnp.asarray(Pb))) @ xdot)
        fds = richardson(fd_directional(beam, 10, lb, Pb, np.asarray(Phi), xdot, steps, kind="x_factored"))
        assert min(abs(v - rev) for v in fds.values()) <= 1e-6 * abs(rev)
