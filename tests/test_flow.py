"""Flow residual: conservation, free-stream preservation, derivatives, Jacobian assembly, and a converged solve."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import central_difference, jvp_fd_and_transpose_errors
from tsaero.flow.euler import FlowConditions
from tsaero.flow.problem import Motion, TimeSpectralFlow, sinusoidal_pitch, steady_motion
from tsaero.flow.solve import FlowSystem, solve_flow
from tsaero.mesh import make_ogrid
from tsaero.solvers.jacobian import StructuredJacobian, nested_dissection_order
from tsaero.solvers.newton import KRYLOV_RATE_MIN_ITERATIONS, NewtonKrylov
from tsaero.timespectral import apply_instances


@pytest.fixture(scope="module")
def tiny():
    return make_ogrid("naca64a010", "tiny")


def perturbed_state(flow, seed=0, size=0.02):
    q = flow.freestream()
    return q * (1.0 + size * jax.random.uniform(jax.random.PRNGKey(seed), q.shape, minval=-1, maxval=1))


def pitch_plunge(n, omega=0.32):
    t = 2 * np.pi / omega * np.arange(n) / n
    return Motion(jnp.asarray(omega), jnp.asarray(0.02 * np.sin(omega * t)), jnp.asarray(0.01 * np.cos(omega * t)))


def test_face_normals_close_every_cell(tiny):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.7), n=3)
    _, geom, _ = flow.geometry(pitch_plunge(3))
    ni_n, nj_n = np.asarray(geom.ni_normal), np.asarray(geom.nj_normal)
    closure = np.roll(ni_n, -1, axis=2) - ni_n + nj_n[..., 1:] - nj_n[..., :-1]
    assert np.abs(closure).max() < 1e-14
    assert (np.asarray(geom.area) > 0).all()


def test_gcl_preserves_free_stream_on_moving_grid(tiny):
    motion = pitch_plunge(5)
    gcl = TimeSpectralFlow(tiny, FlowConditions(0.7), n=5, gcl=True)
    plain = TimeSpectralFlow(tiny, FlowConditions(0.7), n=5, gcl=False)
    r_gcl = np.asarray(gcl.residual(gcl.freestream(), motion))[..., 2:]  # away from the wall, whose flux differs
    r_plain = np.asarray(plain.residual(plain.freestream(), motion))[..., 2:]
    assert np.abs(r_gcl).max() < 1e-13
    assert np.abs(r_plain).max() > 1e-8  # without eq. (2.42) the deforming cells do see a source


def test_interior_fluxes_cancel(tiny):
    """Summed over all cells, only boundary fluxes remain: the wall has no mass flux, so the domain's mass
    residual equals the far-field mass flux."""
    from tsaero.flow.euler import face_geometry, farfield_state, roe_flux
    from tsaero.flow.gas import primitive

    cond = FlowConditions(0.7, 0.02)
    flow = TimeSpectralFlow(tiny, cond, n=1)
    q = perturbed_state(flow)
    R = np.asarray(flow.residual(q, steady_motion()))[0]
    nodes = jnp.asarray(tiny.nodes)
    geom = face_geometry(nodes, jnp.zeros_like(nodes))
    W = jnp.stack(primitive(q[0]))
    n_far = geom.nj_normal[:, :, -1]
    Wb = jnp.stack(farfield_state(W[:, :, -1], n_far, geom.nj_vg[:, -1], cond))
    far_flux = np.asarray(roe_flux(W[:, :, -1], Wb, n_far, geom.nj_vg[:, -1], cond)).sum(axis=1)
    np.testing.assert_allclose(R[0].sum(), far_flux[0], rtol=1e-10, atol=1e-15)


def test_face_fluxes_equal_one_roe_flux_per_face_set():
    """The residual's one flux call over concatenated face sets returns each set's own fluxes, in its shape."""
    from tsaero.flow.euler import face_fluxes, roe_flux

    cond = FlowConditions(0.8, 0.01)
    rng = np.random.default_rng(3)

    def face_set(*shape):
        W = np.stack([1 + 0.1 * rng.random(shape), 0.5 + 0.1 * rng.random(shape), 0.1 * rng.random(shape),
                      0.7 + 0.1 * rng.random(shape)])
        W2 = W * (1 + 0.05 * rng.random(W.shape))
        return jnp.asarray(W), jnp.asarray(W2), jnp.asarray(rng.standard_normal((2, *shape))), jnp.asarray(
            0.1 * rng.standard_normal(shape))

    sets = (face_set(6, 4), face_set(6, 3), face_set(6))
    for got, fs in zip(face_fluxes(sets, cond), sets, strict=True):
        want = roe_flux(*fs, cond)
        assert got.shape == want.shape
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("d", [2, 3])
def test_stored_jacobian_flux_has_the_roe_flux_vjp(d):
    """The adjoint's Roe flux (per-face Jacobians stored by its forward pass) has the plain flux's values and vjp,
    in 2-D and 3-D, with an entropy-fixed eigenvalue among the faces."""
    from tsaero.flow.euler import _roe_flux_stored_jacobians, _RoeConstants, roe_flux, stored_flux_jacobians

    rng = np.random.default_rng(5)
    shape = (3, 7)
    vel = 0.5 + 0.1 * rng.random((d, *shape))
    W = np.concatenate([1 + 0.1 * rng.random((1, *shape)), vel, np.full((1, *shape), 1 / 1.4)])
    WR = W * (1 + 0.05 * rng.random(W.shape))
    normal = np.eye(d)[0][:, None, None] + 0.1 * rng.standard_normal((d, *shape))
    vgn = 0.1 * rng.standard_normal(shape)
    # face (0, 0): the same state both sides moving along a fixed x-normal at 1.01 c, so u_n − c lies within
    # Harten's δ = 0.05 c of zero (the entropy fix's parabola)
    W[1:, 0, 0] = 0.0
    W[1, 0, 0] = 1.01 * np.sqrt(1.4 * W[-1, 0, 0] / W[0, 0, 0])
    W[-1, 0, 0] = 1 / 1.4
    WR[:, 0, 0], normal[:, 0, 0], vgn[0, 0] = W[:, 0, 0], np.eye(d)[0], 0.0
    args = tuple(jnp.asarray(a) for a in (W, WR, normal, vgn))
    c = _RoeConstants(1.4, 0.05)
    ct = jnp.asarray(rng.standard_normal((d + 2, *shape)))
    F, f = jax.vjp(lambda *a: roe_flux(*a, c), *args)
    with stored_flux_jacobians():
        G, g = jax.vjp(lambda *a: _roe_flux_stored_jacobians(*a, c), *args)
    np.testing.assert_allclose(np.asarray(G), np.asarray(F), rtol=1e-15, atol=1e-15)
    for want, got in zip(f(ct), g(ct), strict=True):
        assert got.shape == want.shape
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("vortex", [False, True])
def test_jvp_matches_central_differences_on_moving_grid(tiny, vortex):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.01, vortex_correction=vortex), n=3)
    motion = pitch_plunge(3)
    q = perturbed_state(flow)
    v = jax.random.normal(jax.random.PRNGKey(3), q.shape) * flow.freestream()
    f = jax.jit(lambda x: flow.residual(x, motion))
    jv = np.asarray(jax.jvp(f, (q,), (v,))[1])
    fd = central_difference(f, q, v, eps=1e-6)
    assert np.linalg.norm(jv - fd) / np.linalg.norm(jv) < 1e-6


def test_jvp_through_the_motion_matches_finite_differences(tiny):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75), n=3)
    motion = pitch_plunge(3)
    q = perturbed_state(flow)
    dm = Motion(jnp.asarray(0.1), jnp.asarray([0.01, -0.02, 0.005]), jnp.asarray([0.003, 0.0, -0.004]))
    g = lambda s: flow.residual(q, jax.tree_util.tree_map(lambda a, b: a + s * b, motion, dm))  # noqa: E731
    jv = np.asarray(jax.jvp(g, (0.0,), (1.0,))[1])
    fd = (np.asarray(g(1e-6)) - np.asarray(g(-1e-6))) / 2e-6
    assert np.linalg.norm(jv - fd) / np.linalg.norm(jv) < 1e-6


def test_dot_product_jvp_vjp(tiny):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.01, vortex_correction=True), n=3)
    motion = pitch_plunge(3)
    q = perturbed_state(flow)
    f = lambda x: flow.residual(x, motion)  # noqa: E731
    v = jax.random.normal(jax.random.PRNGKey(4), q.shape)
    w = jax.random.normal(jax.random.PRNGKey(5), q.shape)
    Jv = jax.jvp(f, (q,), (v,))[1]
    (JTw,) = jax.vjp(f, q)[1](w)
    lhs, rhs = float(jnp.vdot(w, Jv)), float(jnp.vdot(JTw, v))
    assert abs(lhs - rhs) / abs(lhs) < 1e-10


def test_grid_nodes_are_an_input_of_the_residual(tiny):
    """∂R/∂x₀ (the undeformed nodes, what a shape adjoint needs) from the residual's own jvp and vjp, against
    central differences and by the dot-product test; the default nodes are the grid's."""
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.01), n=3)
    motion = pitch_plunge(3)
    q = perturbed_state(flow)
    x0 = flow.nodes0
    f = jax.jit(lambda x: flow.residual(q, motion, x))
    np.testing.assert_allclose(np.asarray(f(x0)), np.asarray(jax.jit(flow.residual)(q, motion)), rtol=0, atol=1e-13)
    fd_err, dot_gap = jvp_fd_and_transpose_errors(f, x0, jax.random.normal(jax.random.PRNGKey(7), x0.shape), 1e-6, 8)
    assert fd_err < 1e-6 and dot_gap < 1e-10, (fd_err, dot_gap)


def test_coloured_assembly_equals_jvp(tiny):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.01, vortex_correction=True), n=3)
    motion = pitch_plunge(3)
    q = perturbed_state(flow)
    mats = StructuredJacobian(flow.local_residual, flow.shape).matrices(q, motion)
    v = jax.random.normal(jax.random.PRNGKey(6), q.shape)
    ref = np.asarray(jax.jvp(lambda x: flow.local_residual(x, motion), (q,), (v,))[1]).reshape(3, -1)
    got = np.stack([mats[k] @ np.asarray(v).reshape(3, -1)[k] for k in range(3)])
    assert np.abs(got - ref).max() < 1e-13 * np.abs(ref).max()


def test_nested_dissection_is_a_permutation():
    order = nested_dissection_order(96, 32)
    np.testing.assert_array_equal(np.sort(order), np.arange(96 * 32))


@pytest.mark.parametrize("coupling", ["spectral", "block_jacobi"])
def test_time_spectral_solve_converges_ten_orders(tiny, coupling):
    cond = FlowConditions(0.75)
    flow = TimeSpectralFlow(tiny, cond, n=3)
    motion = sinusoidal_pitch(3, 0.3, np.radians(1.0))
    system = FlowSystem(flow, motion, time_coupling=coupling)
    sol = solve_flow(flow, motion, solver=NewtonKrylov(rtol=1e-10), system=system)
    assert sol.converged, sol.message
    r = np.asarray(flow.residual(jnp.asarray(sol.value), motion))
    assert np.linalg.norm(r) <= 1e-10 * sol.stats["initial_residual"] * 1.0001
    # Newton's end game: the last residual ratios show faster-than-linear convergence.
    res = [h["residual"] for h in sol.history]
    assert res[-1] / res[-2] < 0.05
    loads = np.asarray(flow.loads(jnp.asarray(sol.value), motion))
    # A symmetric section pitching about zero mean: the lift follows the motion with equal and opposite peaks.
    assert loads[:, 0].max() > 0 > loads[:, 0].min()


def test_full_time_coupling_inverts_the_first_order_time_spectral_jacobian(tiny):
    """FlowSystem's "full" flow block is the inverse of the whole first-order time-spectral Jacobian — the
    instance-local first-order residual plus V·D q (eq. 2.29) — at a pitch large enough that the instances differ,
    where the "spectral" block (their mean) is off; its transpose is the exact transpose; bad settings are named."""
    flow = TimeSpectralFlow(tiny, FlowConditions(0.8), n=3)
    motion = sinusoidal_pitch(3, 0.3, np.radians(3.0))
    q = perturbed_state(flow, seed=2)

    def first_order_ts(x):
        _, geom, D = flow.geometry(motion)
        return flow.local_residual(x, motion) + geom.area[:, None] * apply_instances(D, x)

    v = jax.random.normal(jax.random.PRNGKey(3), q.shape)
    w = np.asarray(jax.random.normal(jax.random.PRNGKey(4), q.shape)).reshape(-1)
    Jv = np.asarray(jax.jvp(first_order_ts, (q,), (v,))[1]).reshape(-1)
    v = np.asarray(v).reshape(-1)
    system = FlowSystem(flow, motion, precision="double")  # exact to round-off (the default may be single)
    u = np.asarray(q).reshape(-1)
    full = system.preconditioner(u, None, time_coupling="full")
    assert np.linalg.norm(full(Jv) - v) < 1e-9 * np.linalg.norm(v)
    JTw = np.asarray(jax.vjp(first_order_ts, q)[1](jnp.asarray(w.reshape(q.shape)))[0]).reshape(-1)
    assert np.linalg.norm(full(JTw, "T") - w) < 1e-9 * np.linalg.norm(w)
    spectral = system.preconditioner(u, None)
    assert np.linalg.norm(spectral(Jv) - v) > 1e-3 * np.linalg.norm(v)
    with pytest.raises(ValueError, match="time_coupling"):
        system.preconditioner(u, None, time_coupling="exact")
    with pytest.raises(ValueError, match="local_solver"):
        FlowSystem(flow, motion, local_solver="ilu").preconditioner(u, None, time_coupling="full")


def test_non_convergence_is_reported(tiny):
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.02), n=1)
    sol = solve_flow(flow, steady_motion(), solver=NewtonKrylov(max_steps=3))
    assert not sol.converged
    assert "not converged" in sol.message and len(sol.history) == 4


@pytest.mark.parametrize("kwargs, field", [(dict(mach=0.0), "mach"), (dict(mach=1.2), "mach"),
                                           (dict(mach=0.5, order=3), "order")])
def test_bad_flow_conditions(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FlowConditions(**kwargs)


def _rate_rule_problem(poor_builds):
    """A small nonlinear system whose first ``poor_builds`` preconditioners are the identity (slow GMRES), the
    later ones the exact Jacobian inverse; counts its builds."""
    rng = np.random.default_rng(0)
    n = 200
    A = np.diag(np.linspace(1.0, 1e3, n)) + 0.1 * rng.standard_normal((n, n)) / np.sqrt(n)
    b = rng.standard_normal(n)

    class Problem:
        builds = 0

        def residual(self, u):
            return A @ u + 0.1 * u**3 - b

        def linearize(self, u):
            return lambda v: A @ v + 0.3 * u**2 * v

        def admissible(self, u):
            return True

        def preconditioner(self, u, shift, reuse):
            if reuse is not None:
                return reuse
            self.builds += 1
            if self.builds <= poor_builds:
                return lambda v: v  # a poor preconditioner
            M = A + np.diag(0.3 * u**2)
            return lambda v: np.linalg.solve(M, v)

    return Problem(), n


def test_a_residual_held_at_a_floor_stops_as_stalled_and_a_converging_one_does_not():
    """NewtonKrylov(stall_steps=10): a residual kept at ≈ 6e-6 by a term its Jacobian leaves out (as limiter
    chatter does) ends as stalled within a few steps of pseudo time ceasing to matter, not after max_steps; the same
    system without that term converges with the rule on."""
    n = 50
    A, b = np.diag(np.linspace(1.0, 10.0, n)), np.random.default_rng(1).standard_normal(n)

    class Problem:
        def __init__(self, noise):
            self.noise = noise

        def residual(self, u):
            return A @ u - b + self.noise * np.sin(1e7 * u)

        def linearize(self, u):
            return lambda v: A @ v

        def admissible(self, u):
            return True

        def time_scale(self, u):
            return np.ones(n)

        def preconditioner(self, u, shift, reuse):
            M = A + np.diag(np.broadcast_to(0.0 if shift is None else shift, n))
            return lambda v: np.linalg.solve(M, v)

    plain = NewtonKrylov(rtol=1e-12, max_steps=60).solve(Problem(1e-6), np.zeros(n))
    assert not plain.converged and len(plain.history) - 1 == 60
    ruled = NewtonKrylov(rtol=1e-12, max_steps=60, stall_steps=10).solve(Problem(1e-6), np.zeros(n))
    assert not ruled.converged and "stalled" in ruled.message and len(ruled.history) - 1 < 25
    assert min(h["cfl"] for h in ruled.history[-11:]) >= NewtonKrylov().cfl_matters
    clean = NewtonKrylov(rtol=1e-12, max_steps=60, stall_steps=10).solve(Problem(0.0), np.zeros(n))
    assert clean.converged, clean.message


def test_a_shifted_block_is_rebuilt_on_cfl_growth_only_below_cfl_matters():
    """Pseudo time (CFL 100, growing 1.5× a step while the residual falls slowly): a shifted preconditioner is
    rebuilt when the CFL number has grown 10× since its build, as long as it was built below ``cfl_matters``;
    one built at or above it is kept to the end (the coupled solver's 1e3: the flutter point's third
    factorization)."""
    n = 30
    lam = np.geomspace(1e-4, 10.0, n)
    b = np.ones(n)

    def build_cfls(cfl_matters):
        built = []

        class Problem:
            def residual(self, u):
                return lam * u - b

            def linearize(self, u):
                return lambda v: lam * v

            def admissible(self, u):
                return True

            def time_scale(self, u):
                return np.ones(n)

            def preconditioner(self, u, shift, reuse):
                if reuse is not None:
                    return reuse
                built.append(1.0 / float(shift[0]))
                return lambda v: v / (lam + shift)

        sol = NewtonKrylov(rtol=1e-12, max_steps=80, cfl_initial=100.0, refresh_every=10**6,
                           cfl_matters=cfl_matters).solve(Problem(), np.zeros(n))
        assert sol.converged, sol.message
        return built, [h["cfl"] for h in sol.history]

    low, cfls = build_cfls(1e3)
    assert low[0] == pytest.approx(100.0) and max(cfls) > 1e6
    assert len(low) == 2 and 1e3 < low[1] < 1e4  # none after the block built above 1e3
    high, _ = build_cfls(1e4)
    assert len(high) == 3 and high[:2] == pytest.approx(low) and high[2] > 10.0 * high[1]


def test_a_lagged_preconditioner_is_rebuilt_by_its_krylov_rate():
    """NewtonKrylov(refresh_krylov_rate=r): after a linear solve that took more than r GMRES iterations per order
    of reduction the preconditioner is rebuilt, long before its iteration count reaches refresh_krylov_iterations;
    without the rate the poor one is kept to the end."""
    for rate, builds in ((None, 1), (10.0, 2)):
        problem, n = _rate_rule_problem(poor_builds=1)
        solver = NewtonKrylov(globalization="line-search", rtol=1e-10, refresh_every=100, refresh_krylov_iterations=1000,
                              refresh_krylov_rate=rate, krylov=(100, 300))
        sol = solver.solve(problem, np.zeros(n))
        assert sol.converged, sol.message
        assert problem.builds == builds
        if rate is not None:
            # step 1's solve (7 iterations) is too short to judge; step 2's (49) is slow; the rebuilt one is exact
            gmres = [h["gmres"] for h in sol.history]
            assert gmres[2] > 20 and all(g <= 2 for g in gmres[3:]), gmres


def test_a_preconditioner_slow_when_fresh_is_not_rebuilt_for_its_rate():
    """The rate rule rebuilds a preconditioner that has gone stale, not one that is slow from its first solve: with
    every build as poor as the last (the identity), a rate threshold below what any of them reaches rebuilds once
    (the first judgeable solve, whose block's first solve was too short to measure) and then keeps the block, whose
    later solves are no slower than its first; without the KRYLOV_RATE_STALE_FACTOR comparison it was rebuilt
    after every solve."""
    problem, n = _rate_rule_problem(poor_builds=10**6)
    solver = NewtonKrylov(globalization="line-search", rtol=1e-8, refresh_every=100, refresh_krylov_iterations=1000,
                          refresh_krylov_rate=1.0, krylov=(100, 300))
    sol = solver.solve(problem, np.zeros(n))
    assert sol.converged, sol.message
    judged = [h["gmres"] for h in sol.history[1:] if h["gmres"] > KRYLOV_RATE_MIN_ITERATIONS]
    assert len(judged) >= 3, sol.history
    assert problem.builds == 2, (problem.builds, [h["gmres"] for h in sol.history])
