"""Coupled time-spectral aeroelastic system (thesis ch. 3): residual pieces, derivatives, preconditioners, Newton."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tsaero  # noqa: F401
from tsaero.aeroelastic.motion import first_harmonic, magnitude_phase, prescribed_motion_residual
from tsaero.aeroelastic.newton import CoupledNewtonKrylov, CoupledProblem, StructurePreconditioner
from tsaero.aeroelastic.system import AeroelasticState, Flattener, build_system, initial_state
from tsaero.problem import ProblemDefinition
from tsaero.structure.typical_section import TypicalSection, structural_residual
from tsaero.timespectral import spectral_derivative_matrix

ISOGAI = TypicalSection("isogai", a=-2.0, x_alpha=1.8, r_alpha2=3.48, omega_h_ratio=1.0, mu=60.0)


def permutation_q(n: int) -> np.ndarray:
    """Q of eq. (2.14): maps the instance-major [h₁/b, α₁, h₂/b, α₂, …] to [h₁/b … h_n/b, α₁ … α_n] (eq. A.2)."""
    Q = np.zeros((2 * n, 2 * n))
    for i in range(1, 2 * n + 1):
        for j in range(1, 2 * n + 1):
            # eq. (2.14) with the dof of column j being mod(j−1, 2) and the block of row i being ⌈i/n⌉ − 1
            if (j - 1) % 2 == math.ceil(i / n) - 1 and (j - 1) // 2 == (i - 1) % n:
                Q[i - 1, j - 1] = 1.0
    return Q


def ts_structural_matrix(section: TypicalSection, n: int, omega_ratio: float) -> np.ndarray:
    """Mⁿ D_Q(ω̄) + Kⁿ in the instance-major ordering of eq. (2.13): the reference S_TS is checked against."""
    D = np.asarray(spectral_derivative_matrix(n, omega_ratio))
    Q = permutation_q(n)
    DQ = Q.T @ np.kron(np.eye(2), D @ D) @ Q
    return np.kron(np.eye(n), section.mass) @ DQ + np.kron(np.eye(n), section.stiffness)


def tiny_system(mach, n, amplitude, **options):
    """The Isogai section on the tiny NACA 64A010 grid."""
    definition = ProblemDefinition("naca64a010", mach, "tiny", pivot_x=ISOGAI.pivot_x, **options)
    return build_system(ISOGAI, definition, n, amplitude)


@pytest.mark.parametrize("n", [3, 5, 7])
@pytest.mark.parametrize("phase", [0.0, 0.3, -0.7])
def test_prescribed_motion_of_a_sinusoid(n, phase):
    A = 0.0123
    phi = 2 * np.pi * np.arange(n) / n
    x = A * np.sin(phi + phase) + 0.004  # a mean does not enter the first harmonic
    if n >= 5:
        x = x + 0.002 * np.cos(2 * phi)  # nor does a second harmonic
    cc, cs = first_harmonic(jnp.asarray(x))
    assert float(cc) == pytest.approx(A * np.sin(phase), abs=1e-15)
    assert float(cs) == pytest.approx(A * np.cos(phase), abs=1e-15)
    mag, th = magnitude_phase(jnp.asarray(x))
    assert float(mag) == pytest.approx(A, rel=1e-13)
    assert float(th) == pytest.approx(phase, abs=1e-13)
    rm, rp = prescribed_motion_residual(jnp.asarray(x), 0.01, 0.1)
    assert float(rm) == pytest.approx(A - 0.01, abs=1e-15)
    assert float(rp) == pytest.approx(phase - 0.1, abs=1e-13)
    # the derivative of the magnitude: d|x₁|/dA = 1 along the sinusoid
    dm = jax.jvp(lambda y: magnitude_phase(y)[0], (jnp.asarray(x),), (jnp.asarray(np.sin(phi + phase)),))[1]
    assert float(dm) == pytest.approx(1.0, rel=1e-12)


def test_permutation_matches_appendix_a():
    Q = permutation_q(3)
    expected = np.zeros((6, 6))
    for r, c in enumerate([0, 2, 4, 1, 3, 5]):
        expected[r, c] = 1
    np.testing.assert_array_equal(Q, expected)


def test_structural_residual_matches_eq_2_13_and_free_vibration():
    n, w = 5, 0.83
    rng = np.random.default_rng(0)
    u = rng.standard_normal((2, n))
    cl, cm = rng.standard_normal(n), rng.standard_normal(n)
    S = np.asarray(structural_residual(ISOGAI, 1.3, w, jnp.asarray(u), jnp.asarray(cl), jnp.asarray(cm)))
    inst_major = u.T.reshape(-1)  # [h1, α1, h2, α2, …]
    f = np.stack([-cl, 2 * cm]).T.reshape(-1)
    S_ref = ts_structural_matrix(ISOGAI, n, w) @ inst_major - 1.3**2 / np.pi * f
    np.testing.assert_allclose(S.T.reshape(-1), S_ref, atol=1e-12)
    # an undamped natural mode, sampled at n = 3 instances, satisfies S_TS = 0 without loads
    from scipy.linalg import eigh

    lam, phi = eigh(ISOGAI.stiffness, ISOGAI.mass)
    wn = np.sqrt(lam[0])
    t = 2 * np.pi * np.arange(3) / 3
    um = np.outer(phi[:, 0], np.sin(t))
    S0 = structural_residual(ISOGAI, 1.0, wn, jnp.asarray(um), jnp.zeros(3), jnp.zeros(3))
    assert np.abs(np.asarray(S0)).max() < 1e-12


def test_bad_structural_input_names_the_field():
    with pytest.raises(ValueError, match="mu"):
        TypicalSection("bad", a=-2.0, x_alpha=1.8, r_alpha2=3.48, omega_h_ratio=1.0, mu=-60.0)
    with pytest.raises(ValueError, match="r_alpha2"):
        TypicalSection("bad", a=-2.0, x_alpha=1.8, r_alpha2=1.0, omega_h_ratio=1.0, mu=60.0)


def test_system_rejects_bad_amplitude_and_even_instances():
    with pytest.raises(ValueError, match="amplitude"):
        tiny_system(0.7, 3, 0.0)
    with pytest.raises(ValueError, match="instances"):
        tiny_system(0.7, 4, 0.01)


def _perturbed_state(system, seed=1):
    q0 = initial_state(system, 1.4, 1.3, plunge_ratio=-0.5 + 0.2j)
    rng = np.random.default_rng(seed)
    flow = q0.flow * (1 + 1e-3 * rng.standard_normal(q0.flow.shape))
    return q0._replace(flow=flow)


def test_coupled_jvp_matches_finite_differences():
    system = tiny_system(0.75, 3, np.radians(0.5))
    prob = CoupledProblem(system)
    x = np.asarray(prob.fl.flatten(_perturbed_state(system)))
    rng = np.random.default_rng(2)
    v = rng.standard_normal(x.size)
    v[prob.fl.n_struct:] *= 1e-2 * np.abs(x[prob.fl.n_struct:])  # a flow direction of a physical size
    v[2:prob.fl.n_struct] *= 1e-2  # h/b and α of the size of the motion
    v[:2] = [0.3, -0.2]  # V_f and ω̄ move the flow through k, and the structure through V_f²
    jv = prob.linearize(x)(v)
    errs = []
    for eps in (1e-3, 1e-4, 1e-5):  # the central difference's O(eps²) error should fall 100× per decade
        fd = (prob.residual(x + eps * v) - prob.residual(x - eps * v)) / (2 * eps)
        errs.append(np.linalg.norm(jv - fd) / np.linalg.norm(jv))
    assert min(errs) < 1e-6, errs
    assert errs[1] < 0.02 * errs[0] and errs[2] < 0.02 * errs[1], errs
    # each block separately: the V_f column reaches the flow residual (through the reduced frequency)
    e = np.zeros_like(x)
    e[0] = 1.0
    col = prob.linearize(x)(e)
    fd = (prob.residual(x + 1e-4 * e) - prob.residual(x - 1e-4 * e)) / 2e-4
    ns = prob.fl.n_struct
    assert np.linalg.norm(col[ns:]) > 0
    assert np.linalg.norm(col - fd) < 1e-7 * np.linalg.norm(col)
    assert np.linalg.norm(col[ns:] - fd[ns:]) < 1e-6 * np.linalg.norm(col[ns:])


def test_restrict_is_the_adjoint_average_of_prolong():
    from tsaero.flow.solve import prolong_cells, restrict_cells

    q = np.random.default_rng(4).standard_normal((3, 4, 6, 8))
    np.testing.assert_allclose(np.asarray(restrict_cells(prolong_cells(q))), q, rtol=1e-15)
    fine = np.random.default_rng(5).standard_normal((3, 4, 12, 16))
    # ⟨R f, c⟩ = ¼ ⟨f, P c⟩: R is the (scaled) adjoint of injection, i.e. the 2×2 average
    assert np.vdot(np.asarray(restrict_cells(fine)), q) == pytest.approx(0.25 * np.vdot(fine, np.asarray(prolong_cells(q))))
    with pytest.raises(ValueError, match="even"):
        restrict_cells(np.zeros((4, 5, 6)))


def test_two_level_warm_start_on_the_coarsest_grid_is_the_plain_warm_start():
    from tsaero.aeroelastic.sweeps import two_level_warm_start

    system = tiny_system(0.75, 3, np.radians(0.5))
    q = _perturbed_state(system)
    q2, info = two_level_warm_start(q, system)
    assert q2 is q and "single" in info["method"]


def test_flattener_round_trip():
    fl = Flattener(3, (3, 4, 6, 2))
    s = AeroelasticState(jnp.asarray(1.0), jnp.asarray(2.0), jnp.arange(3.0), jnp.arange(3.0) + 5,
                         jnp.arange(144.0).reshape(3, 4, 6, 2))
    back = fl.unflatten(fl.flatten(s))
    for a, b in zip(s, back):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_structure_preconditioners():
    system = tiny_system(0.75, 3, np.radians(0.5))
    prob = CoupledProblem(system)
    x = np.asarray(prob.fl.flatten(_perturbed_state(system)))
    Ps = prob.structure_block(x)
    assert Ps.shape == (8, 8)
    np.testing.assert_array_equal(Ps[:2, :2], 0.0)  # eq. (3.10): the motion rows do not see V_f, ω̄
    y = np.random.default_rng(3).standard_normal(8)
    direct = StructurePreconditioner(Ps, "direct")(y)
    np.testing.assert_allclose(Ps @ direct, y, atol=1e-10)
    np.testing.assert_allclose(StructurePreconditioner(Ps, "schur")(y), direct, rtol=1e-9, atol=1e-12)
    sps = StructurePreconditioner(Ps, "sps")(y)
    assert not np.allclose(sps, direct)
    np.testing.assert_allclose(Ps[2:, 2:] @ sps[2:], y[2:], atol=1e-10)  # the A block is inverted exactly
    np.testing.assert_array_equal(StructurePreconditioner(Ps, "none")(y), y)
    corr = StructurePreconditioner(Ps, "direct", correction=1e-4)
    np.testing.assert_allclose(corr.matrix[:2, :2], 1e-4 * np.eye(2))
    with pytest.raises(ValueError, match="precond"):
        StructurePreconditioner(Ps, "ilu")
    # the adjoint's transposed blocks: ⟨w, P⁻¹y⟩ = ⟨(P⁻¹)ᵀw, y⟩ for every kind, with and without the correction
    w = np.random.default_rng(4).standard_normal(8)
    for kind in ("direct", "schur", "sps", "none"):
        for eps in (0.0, 1e-3):
            P = StructurePreconditioner(Ps, kind, eps)
            assert abs(w @ P(y) - P.transpose(w) @ y) <= 1e-11 * max(1.0, abs(w @ P(y))), (kind, eps)


ORDER = 1


def test_newton_converges_quadratically_on_tiny_mesh():
    """Isogai at M = 0.7 from a nearby state: near-exact linear solves show r_{k+1} ≈ C r_k² at the end.

    First-order flow: with the second-order scheme the van Albada limiter's ε = 1e-8 (flow/euler.py) has large
    curvature where the flow is nearly uniform, and the tail is only superlinear (ratios 1e-2 … 1e-3 per step).
    """
    from tsaero.aeroelastic.sweeps import solve_point

    system = tiny_system(0.7, 3, np.radians(0.5), order=ORDER)
    q0 = initial_state(system, 1.45, 1.38, plunge_ratio=-0.6 + 0.2j)
    solver = CoupledNewtonKrylov(rtol=1e-11, forcing_initial=1e-8, forcing_max=1e-8, max_steps=25)  # near-exact steps
    sol, _ = solve_point(system, q0, solver, flow_rtol=1e-6)
    assert sol.converged, sol.message
    r = np.array([h["residual"] for h in sol.history])
    assert np.all(np.diff(r) < 0)
    # quadratic: near the solution r_{k+1} ≈ C r_k² with a bounded C, so the digits gained double each step
    tail = r[(r < 1e-2 * r[0]) & (r > 1e-12)]  # above the round-off floor (~5e-14 here)
    assert tail.size >= 3, r
    c = tail[1:] / tail[:-1] ** 2
    assert c.max() < 10 * c.min() + 1e3, (r, c)
    assert np.log(tail[-1] / r[0]) / np.log(tail[-2] / r[0]) > 1.6, r
    mag, th = magnitude_phase(sol.value.alpha)
    assert float(mag) == pytest.approx(np.radians(0.5), rel=1e-9) and abs(float(th)) < 1e-9
    assert float(sol.value.vf) > 0 and float(sol.value.omega_ratio) > 0


def test_failed_line_search_point_is_solved_again_pseudo_transiently():
    """`solve_point`: a coupled solve that stops short with the line search (here: 2 steps allowed) is rerun from
    the same start pseudo-transiently and reaches the line-search solve's answer; ptc_cfl=None leaves it failed."""
    from tsaero.aeroelastic.sweeps import solve_point

    system = tiny_system(0.7, 3, np.radians(0.5), order=ORDER)
    q0 = initial_state(system, 1.45, 1.38, plunge_ratio=-0.6 + 0.2j)
    ref, _ = solve_point(system, q0, CoupledNewtonKrylov(rtol=1e-10, max_steps=25), ptc_cfl=None)
    short = CoupledNewtonKrylov(rtol=1e-10, max_steps=2)
    failed, stats = solve_point(system, q0, short, ptc_cfl=None)
    assert not failed.converged and stats["globalization"] == "line-search" and stats["line_search_attempt"] is None
    sol, stats = solve_point(system, q0, short)
    assert sol.converged, sol.message
    assert stats["globalization"].startswith("pseudo-transient") and stats["line_search_attempt"]["steps"] == 2
    assert float(sol.value.vf) == pytest.approx(float(ref.value.vf), rel=1e-8)
    assert float(sol.value.omega_ratio) == pytest.approx(float(ref.value.omega_ratio), rel=1e-8)


def test_amplitude_step_without_the_flow_only_solve(monkeypatch):
    """`solve_point(flow_first=False)` (the LCO curve's continued points): the coupled solve straight from the
    neighbour's rescaled state reaches the flow-only-first answer with no flow-only step, with the line search or
    pseudo-transiently (``direct_cfl``); when it fails (here: one step allowed) or leaves the branch (its ω/ω_α
    moved too far) the flow-only-first sequence runs and the failed attempt is recorded."""
    from tsaero.aeroelastic import sweeps
    from tsaero.aeroelastic.sweeps import rescale_amplitude, solve_point

    solver = CoupledNewtonKrylov(rtol=1e-10, max_steps=25)
    small = tiny_system(0.7, 3, np.radians(0.5), order=ORDER)
    base, _ = solve_point(small, initial_state(small, 1.45, 1.38, plunge_ratio=-0.6 + 0.2j), solver)
    assert base.converged, base.message
    system = small.at(amplitude=np.radians(0.7))
    q0 = rescale_amplitude(base.value, 0.7 / 0.5)
    ref, ref_stats = solve_point(system, q0, solver)
    sol, stats = solve_point(system, q0, solver, flow_first=False)
    assert ref.converged and sol.converged, (ref.message, sol.message)
    assert ref_stats["flow_only_steps"] > 0 and stats["flow_only_steps"] == 0
    assert float(sol.value.vf) == pytest.approx(float(ref.value.vf), rel=1e-8)
    assert float(sol.value.omega_ratio) == pytest.approx(float(ref.value.omega_ratio), rel=1e-8)
    ptc, stats = solve_point(system, q0, solver, flow_first=False, direct_cfl=100.0)
    assert ptc.converged and stats["flow_only_steps"] == 0, ptc.message
    assert stats["globalization"] == "pseudo-transient from CFL 100 (no flow-only solve)"
    assert all(h["cfl"] is not None for h in ptc.history)
    assert float(ptc.value.vf) == pytest.approx(float(ref.value.vf), rel=1e-8)
    monkeypatch.setattr(sweeps, "DIRECT_MAX_STEPS", 1)
    back, stats = solve_point(system, q0, solver, flow_first=False)
    assert back.converged and stats["direct_attempt"]["steps"] == 1 and stats["flow_only_steps"] > 0
    assert float(back.value.vf) == pytest.approx(float(ref.value.vf), rel=1e-8)
    # the branch guard: a straight solve that converged but moved ω/ω_α by more than DIRECT_MAX_FREQUENCY_CHANGE
    # (here any move: the amplitude step moves it by ~1e-3) is discarded for the flow-only-first sequence
    monkeypatch.setattr(sweeps, "DIRECT_MAX_STEPS", 30)
    monkeypatch.setattr(sweeps, "DIRECT_MAX_FREQUENCY_CHANGE", 1e-9)
    guarded, stats = solve_point(system, q0, solver, flow_first=False, direct_cfl=100.0)
    assert guarded.converged and stats["flow_only_steps"] > 0, guarded.message
    assert "another branch" in stats["direct_attempt"]["message"], stats["direct_attempt"]
    assert float(guarded.value.vf) == pytest.approx(float(ref.value.vf), rel=1e-8)


def test_secant_predictor_starts_closer_than_the_rescaled_neighbour():
    """`amplitude_predictor`: through two converged points (0.5°, 0.7°) the secant start of 0.9° has a residual
    several times smaller than the last point rescaled, the coupled solve from it takes no more steps and reaches
    the same V_f; the start has the new |α₁| exactly, and with one point the secant falls back to the rescale."""
    from tsaero.aeroelastic.sweeps import amplitude_predictor, solve_point

    solver = CoupledNewtonKrylov(rtol=1e-10, max_steps=25)
    path = []
    q = initial_state(tiny_system(0.7, 3, np.radians(0.5), order=ORDER), 1.45, 1.38, plunge_ratio=-0.6 + 0.2j)
    for deg in (0.5, 0.7):
        system = tiny_system(0.7, 3, np.radians(deg), order=ORDER)
        if path:
            q = amplitude_predictor(path, system.amplitude, "rescale")[0]
        sol, _ = solve_point(system, q, solver)
        assert sol.converged, sol.message
        path.append((system, sol.value))
    target = path[-1][0].at(amplitude=np.radians(0.9))
    problem = solver.problem(target)
    starts = {k: amplitude_predictor(path, target.amplitude, k) for k in ("secant", "rescale")}
    assert starts["secant"][1]["method"].startswith("secant") and starts["rescale"][1] == {}
    res = {k: np.linalg.norm(problem.residual(problem.fl.flatten(q0))) for k, (q0, _) in starts.items()}
    assert res["secant"] < 0.3 * res["rescale"], res
    sols = {k: solve_point(target, q0, solver, flow_first=False)[0] for k, (q0, _) in starts.items()}
    assert all(s.converged for s in sols.values())
    assert len(sols["secant"].history) <= len(sols["rescale"].history)
    assert float(sols["secant"].value.vf) == pytest.approx(float(sols["rescale"].value.vf), rel=1e-8)
    q0 = starts["secant"][0]
    assert float(magnitude_phase(q0.alpha)[0]) == pytest.approx(target.amplitude, rel=1e-12)
    one = amplitude_predictor(path[-1:], target.amplitude, "secant")[0]
    np.testing.assert_array_equal(np.asarray(one.flow), np.asarray(starts["rescale"][0].flow))
    with pytest.raises(ValueError, match="predictor"):
        amplitude_predictor(path, target.amplitude, "quadratic")


def test_continuation_helpers_keep_the_harmonic():
    from tsaero.aeroelastic.sweeps import resample_instances, rescale_amplitude

    eps = 0.01
    phi3 = 2 * np.pi * np.arange(3) / 3
    q = AeroelasticState(jnp.asarray(1.0), jnp.asarray(0.8), jnp.asarray(0.3 * eps * np.cos(phi3)),
                         jnp.asarray(eps * np.sin(phi3)), jnp.ones((3, 4, 2, 2)) * (1 + 0.1 * np.sin(phi3))[:, None, None, None])
    q5 = resample_instances(q, 5)
    phi5 = 2 * np.pi * np.arange(5) / 5
    np.testing.assert_allclose(np.asarray(q5.alpha), eps * np.sin(phi5), atol=1e-15)
    np.testing.assert_allclose(np.asarray(q5.plunge_b), 0.3 * eps * np.cos(phi5), atol=1e-15)
    np.testing.assert_allclose(np.asarray(q5.flow)[:, 0, 0, 0], 1 + 0.1 * np.sin(phi5), atol=1e-14)
    q2 = rescale_amplitude(q5, 3.0)
    assert float(magnitude_phase(q2.alpha)[0]) == pytest.approx(3 * eps, rel=1e-12)


def test_full_flow_block_reaches_the_same_lco_and_is_carried_along_the_curve(monkeypatch):
    """The coupled solve with the "full" flow block (each instance's own first-order Jacobian, one LU) reaches the
    spectral block's V_f along a three-point `lco_curve`, and its points after the first start from the previous
    point's block instead of factorizing their own (one block per point would be three factorizations)."""
    import dataclasses

    from tsaero.aeroelastic import sweeps
    from tsaero.flow import solve as flow_solve

    spectral = CoupledNewtonKrylov(rtol=1e-10, max_steps=25)
    system = tiny_system(0.7, 3, np.radians(0.5), order=ORDER)
    base, _ = sweeps.solve_point(system, initial_state(system, 1.45, 1.38, plunge_ratio=-0.6 + 0.2j), spectral)
    assert base.converged, base.message
    builds = []
    whole_lu = flow_solve.time_spectral_lu_solver
    monkeypatch.setattr(flow_solve, "time_spectral_lu_solver", lambda *a, **k: builds.append(1) or whole_lu(*a, **k))
    full = dataclasses.replace(spectral, flow_time_coupling="full", refresh_every=20, refresh_krylov_iterations=60)
    curves = {name: sweeps.lco_curve(system, [0.5, 0.7, 0.9], solver=s, start_state=base.value)
              for name, s in (("spectral", spectral), ("full", full))}
    assert all(r["converged"] for recs in curves.values() for r in recs)
    for a, b in zip(curves["spectral"], curves["full"]):
        assert b["vf"] == pytest.approx(a["vf"], rel=1e-8)
        assert b["omega_ratio"] == pytest.approx(a["omega_ratio"], rel=1e-8)
    assert len(builds) == 1, builds


def test_an_inadmissible_secant_start_falls_back_to_the_rescaled_neighbour():
    """`amplitude_predictor`: where the line through the last two points leaves the physical states (here ρ
    halved over 0.2°, so it crosses ρ = 0 before 1.5°) the start is the last point rescaled, said in its method,
    instead of a start the coupled solve refuses (a medium H = 2 sweep stopped there); a mild pair keeps the secant."""
    from tsaero.aeroelastic.newton import admissible_state
    from tsaero.aeroelastic.sweeps import amplitude_predictor

    s0 = tiny_system(0.7, 3, np.radians(0.5), order=ORDER)
    s1 = s0.at(amplitude=np.radians(0.7))
    q0 = initial_state(s0, 1.45, 1.38, plunge_ratio=-0.6 + 0.2j)
    steep = q0._replace(flow=q0.flow * 0.5, alpha=q0.alpha * 1.4, plunge_b=q0.plunge_b * 1.4)
    q, info = amplitude_predictor([(s0, q0), (s1, steep)], np.radians(1.5), "secant")
    assert "not admissible" in info["method"] and admissible_state(s1, q)
    np.testing.assert_array_equal(np.asarray(q.flow), np.asarray(steep.flow))
    assert float(magnitude_phase(q.alpha)[0]) == pytest.approx(np.radians(1.5), rel=1e-12)
    mild = steep._replace(flow=q0.flow * 1.001)
    q, info = amplitude_predictor([(s0, q0), (s1, mild)], np.radians(1.5), "secant")
    assert info["method"].startswith("secant") and admissible_state(s1, q)
    assert not admissible_state(s1, q._replace(vf=-q.vf))


def test_the_lco_flow_block_by_instances_and_grid_size():
    """`lco_flow_block`: the full block up to n = 3 on any grid; above, only from the medium Euler grid's unknowns
    per instance and within the bound on all instances' unknowns (a fine grid at n = 5 would factorize 1e6
    unknowns at once); an explicit choice is kept, a wrong name is refused by its field."""
    from tsaero.analyses.aeroelastic import lco_flow_block
    from tsaero.mesh import MESH_SIZES

    per_instance = {level: 4 * ni * nj for level, (ni, nj) in MESH_SIZES.items()}
    assert all(lco_flow_block(3, None, m) == "full" for m in per_instance.values())
    assert [lco_flow_block(n, None, per_instance["medium"]) for n in (5, 7, 9)] == ["full", "full", "spectral"]
    assert lco_flow_block(5, None, per_instance["coarse"]) == "spectral"
    assert lco_flow_block(5, None, per_instance["fine"]) == "spectral"
    assert lco_flow_block(7, "spectral", per_instance["medium"]) == "spectral"
    with pytest.raises(ValueError, match="flow_block"):
        lco_flow_block(5, "lu", per_instance["medium"])
