"""Time-accurate flow (BDF2 dual time), Newmark-β and the aeroelastic march (tsaero.timeaccurate)."""
import jax.numpy as jnp
import numpy as np
import pytest

from tsaero.analyses.flow import steady_start
from tsaero.cases import CT6, THOMAS_LCO, get_case
from tsaero.flow.bdf import BDF1, BDF2, TimeAccurateFlow, bdf_coefficients, bdf_time_term
from tsaero.flow.euler import FlowConditions
from tsaero.mesh import make_ogrid
from tsaero.problem import ProblemDefinition
from tsaero.structure import Newmark, TypicalSection
from tsaero.timeaccurate.coupled import AeroelasticMarcher, analyse_response
from tsaero.timeaccurate.dualtime import DualTimeStepper, step_solver


# ---------------------------------------------------------------- BDF: order on a problem with a known solution
def _march_ode(n_steps, T, gcl):
    """d(A y)/dt + k y = g(t), A(t) = 1 + 0.3 sin 2t, exact y = cos 3t · e^{−t/2}; BDF1 first step, BDF2 after,
    with the same `bdf_time_term` the flow residual uses (conservative or GCL form)."""
    k = 0.7
    A = lambda t: 1.0 + 0.3 * np.sin(2 * t)  # noqa: E731
    Ad = lambda t: 0.6 * np.cos(2 * t)  # noqa: E731
    y = lambda t: np.cos(3 * t) * np.exp(-0.5 * t)  # noqa: E731
    yd = lambda t: (-3 * np.sin(3 * t) - 0.5 * np.cos(3 * t)) * np.exp(-0.5 * t)  # noqa: E731
    g = lambda t: Ad(t) * y(t) + A(t) * yd(t) + k * y(t)  # noqa: E731
    dt = T / n_steps
    ys, ts = [y(0.0)], [0.0]
    for m in range(n_steps):
        t1 = ts[-1] + dt
        coef = bdf_coefficients(1 if m == 0 else 2)
        yp, tp = ys[-1], ts[-1]
        ypp, tpp = (ys[-2], ts[-2]) if m else (yp, tp)
        rate = Ad(t1) if gcl else None
        # the residual is affine in y: solve r(y) = 0 from two evaluations
        r = lambda yy: float(bdf_time_term(coef, dt, A(t1), yy, A(tp), yp, A(tpp), ypp, rate)) + k * yy - g(t1)  # noqa: E731
        r0, r1 = r(0.0), r(1.0)
        ys.append(-r0 / (r1 - r0))
        ts.append(t1)
    return abs(ys[-1] - y(T))


@pytest.mark.parametrize("gcl", [False, True])
def test_bdf2_is_second_order_on_known_solution(gcl):
    errs = [_march_ode(n, 2.0, gcl) for n in (40, 80, 160, 320)]
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(3.6 < r < 4.4 for r in ratios[1:]), ratios


def test_bdf_coefficients_are_consistent():
    for c in (BDF1, BDF2):
        assert abs(sum(c)) < 1e-15  # constant → zero derivative
        assert abs(c[0] * 1 + c[1] * 0 + c[2] * (-1) - 1) < 1e-15  # linear exactly
    with pytest.raises(ValueError, match="order"):
        bdf_coefficients(3)


# ---------------------------------------------------------------- flow: GCL on the moving grid
TINY_CT6 = ProblemDefinition("naca64a010", CT6.mach, "tiny")


@pytest.fixture(scope="module")
def tiny_flow():
    return make_ogrid("naca64a010", "tiny"), FlowConditions(CT6.mach, 0.0)


def test_gcl_option_keeps_uniform_flow_uniform_on_moving_grid(tiny_flow):
    grid, cond = tiny_flow
    out = {}
    for gcl in (True, False):
        flow = TimeAccurateFlow(grid, cond, pivot_x=0.25, gcl=gcl)
        q = jnp.broadcast_to(jnp.asarray([1.0, cond.mach, 0.0, 1 / (cond.gamma * 0.4) + 0.5 * cond.mach**2])[:, None, None],
                             flow.shape)
        # a large pitch-and-plunge step, BDF2, with the grid deforming in the blending zone
        a3, h3 = jnp.asarray([0.05, 0.02, -0.01]), jnp.asarray([0.03, 0.0, -0.02])
        res = flow.step_residual(q, jnp.stack([q, q]), a3, h3, jnp.asarray(BDF2), jnp.asarray(0.1))
        # the slip wall and far-field boundaries are not satisfied by a uniform state: measure cells off them
        out[gcl] = float(jnp.max(jnp.abs(res[:, :, 2:-2])))
    assert out[True] < 1e-12, out
    assert out[False] > 1e3 * out[True]  # without the GCL the deforming cells see a spurious source


# ---------------------------------------------------------------- Newmark
def test_newmark_average_acceleration_conserves_energy_of_free_structure():
    s = THOMAS_LCO.section
    nm = Newmark(s.mass, s.stiffness, 0.08)
    st = nm.initial([0.01, 0.02], [0.0, -0.01], [0.0, 0.0])
    e0 = nm.energy(st)
    es = []
    for _ in range(2000):
        st = nm.step(st, [0.0, 0.0])
        es.append(nm.energy(st))
    assert max(abs(e - e0) for e in es) / e0 < 1e-12
    # a damped member of the family (γ > 1/2) does lose energy: the check above can fail
    nd = Newmark(s.mass, s.stiffness, 0.08, beta=0.3025, gamma=0.6)
    st = nd.initial([0.01, 0.02], [0.0, -0.01], [0.0, 0.0])
    for _ in range(2000):
        st = nd.step(st, [0.0, 0.0])
    assert nd.energy(st) < 0.9 * e0


def test_newmark_frequency_and_order():
    """Free pitch–plunge motion vs the modal solution: error falls ≈ 4× per halving of Δτ."""
    s = THOMAS_LCO.section
    M, K = s.mass, s.stiffness
    lam, V = np.linalg.eig(np.linalg.solve(M, K))
    w = np.sqrt(lam.real)
    u0 = np.array([0.0, 0.02])
    c = np.linalg.solve(V.real, u0)
    T = 10.0
    exact = V.real @ (c * np.cos(w * T))
    errs = []
    for n in (200, 400, 800):
        nm = Newmark(M, K, T / n)
        st = nm.initial(u0, [0.0, 0.0], [0.0, 0.0])
        for _ in range(n):
            st = nm.step(st, [0.0, 0.0])
        errs.append(np.max(np.abs(st.u - exact)))
    assert 3.6 < errs[0] / errs[1] < 4.4 and 3.6 < errs[1] / errs[2] < 4.4, errs


def test_section_parameters_and_time_scaling():
    s = get_case("thomas-lco").section
    assert s.pivot_x == pytest.approx(0.2)
    # V_f = U∞/(b ω_α √μ) with U∞ = M, b = 1/2 (flow units) ⇒ ω_α = 2M/(V_f √μ)
    w = s.omega_alpha_flow(0.8, 0.716)
    assert 0.8 / (0.5 * w * np.sqrt(75.0)) == pytest.approx(0.716)
    with pytest.raises(ValueError, match="case"):
        get_case("nope")
    with pytest.raises(ValueError, match="section"):
        get_case("ct6", "section")
    with pytest.raises(ValueError, match="r_alpha2"):
        TypicalSection("bad", a=0, x_alpha=1.0, r_alpha2=0.5, omega_h_ratio=0.5, mu=10)


# ---------------------------------------------------------------- response analysis
def test_analyse_response_growth_and_periodic():
    tau = np.arange(0, 200, 0.05)
    grow = 0.01 * np.exp(0.01 * tau) * np.sin(0.6 * tau)
    r = analyse_response(tau, grow)
    assert r["state"] == "growing" and r["growth_rate"] == pytest.approx(0.01, rel=0.05)
    lco = np.radians(2.0) * np.sin(0.6 * tau + 0.3)
    r = analyse_response(tau, lco)
    assert r["state"] == "periodic" and r["periodic"]
    assert r["alpha1_deg"] == pytest.approx(2.0, rel=2e-3) and r["frequency_ratio"] == pytest.approx(0.6, rel=1e-3)
    r = analyse_response(tau, 0.01 * np.exp(-0.02 * tau) * np.sin(0.6 * tau))
    assert r["state"] == "decaying" and r["damping"] == pytest.approx(0.02 / 0.6, rel=0.05)


def test_analyse_response_counts_a_two_hump_cycle_once():
    """A large transonic LCO's pitch has strong higher harmonics (two local maxima a period about a mean offset:
    the optimized section at 0.95 V_f, benchmarks/README.md). Pairing every local maximum with the next minimum
    called such a settled 2.4° LCO "decaying" at 3.1 ω_α; a cycle is mean crossing to mean crossing."""
    tau = np.arange(0, 150, 0.08)
    w = 1.03
    grow = 1 - 0.6 * np.exp(-0.08 * tau)  # from 0.4 of the final height to a settled LCO
    alpha = np.radians(-3.35 + 2.4 * grow * (np.sin(w * tau) + 0.35 * np.sin(3 * w * tau + 0.4)))
    r = analyse_response(tau, alpha)
    assert r["state"] == "periodic" and r["frequency_ratio"] == pytest.approx(w, rel=2e-3)
    assert r["alpha1_deg"] == pytest.approx(2.4, rel=5e-3)
    assert len(r["peak_tau"]) == pytest.approx(2 * 150 * w / (2 * np.pi), abs=3)  # one cycle per half period
    r = analyse_response(tau[tau < 40], alpha[tau < 40])  # still rising: growing, not decaying
    assert r["state"] == "growing" and r["growth_rate"] > 0


# ---------------------------------------------------------------- forced motion: time accurate vs time spectral
@pytest.fixture(scope="module")
def tiny_forced():
    from tsaero import forced as run_forced
    from tsaero import forced_time_accurate as run_forced_time_accurate

    ta = run_forced_time_accurate(CT6, "tiny", 32, 3)
    ts = run_forced(CT6, "tiny", 2)
    return ta, ts


def test_forced_time_accurate_matches_time_spectral_on_tiny_mesh(tiny_forced):
    ta, ts = tiny_forced
    assert ta["converged"] and ta["steps"] == 96
    info = (ta["max_cl"], ts["max_cl"], ta["max_cm"], ts["max_cm"], ta["last_period_max_cl_change"])
    print(info)
    # stated tolerance on the 48×16 mesh, N = 32, third period, vs TS2: 3 % in max Cl, 10 % in max Cm
    assert abs(ta["max_cl"] - ts["max_cl"]) / ts["max_cl"] < 0.03, info
    assert abs(ta["max_cm"] - ts["max_cm"]) / ts["max_cm"] < 0.10, info
    assert ta["last_period_max_cl_change"] < 0.05, info  # the start-up transient has nearly died out


def test_forced_march_from_time_spectral_start_has_no_startup_transient(tiny_forced):
    from tsaero import forced_time_accurate as run_forced_time_accurate

    _, ts = tiny_forced
    ta = run_forced_time_accurate(CT6, "tiny", 32, 1, start="time-spectral", start_harmonics=2)
    assert ta["converged"] and ta["start"] == "time-spectral"
    first = ta["per_period"][0]["max_cl"]
    # From the steady start the first period's max Cl overshoots (coarse mesh: 0.1241 vs 0.1056); from the periodic
    # TS2 history it is already within 1.5 % of TS2 (measured 0.6 %: the N = 32 step and TS2 truncation).
    assert abs(first - ts["max_cl"]) / ts["max_cl"] < 0.015, (first, ts["max_cl"])
    # The start's own maxima are the `forced` analysis's (the same TS2 solve), and the TS-vs-TA percentage is theirs.
    assert abs(ta["start_max_cl"] - ts["max_cl"]) < 1e-7 * ts["max_cl"], (ta["start_max_cl"], ts["max_cl"])
    assert abs(ta["start_max_cm"] - ts["max_cm"]) < 1e-7 * abs(ts["max_cm"])
    assert np.isclose(ta["start_vs_ta_pct"]["max_cl"], 100 * (ta["start_max_cl"] / ta["max_cl"] - 1))


def test_sigterm_ends_a_march_after_its_step_and_restores_the_handler():
    """A march in the background (SIGINT ignored by the shell) is ended by SIGTERM: after the step it arrives in,
    reported as interrupted, and the process's own SIGTERM handling is back once the march returns."""
    import os
    import signal

    from tsaero.analyses.timeaccurate import _march

    done = []

    def step(k):
        if k == 3:
            os.kill(os.getpid(), signal.SIGTERM)
        done.append(k)
        return ""

    before = signal.getsignal(signal.SIGTERM)
    assert _march(10, "test", False, step) is True
    assert done == [1, 2, 3]
    assert signal.getsignal(signal.SIGTERM) is before
    assert _march(4, "test", False, lambda k: "") is False


def test_resumed_march_continues_the_checkpointed_one_exactly(tmp_path):
    from tsaero import forced_time_accurate as run_forced_time_accurate

    # A fresh factorization every step (reuse 1), so the resumed run does the same arithmetic as the straight one.
    kw = dict(reuse_preconditioner=1)
    straight = run_forced_time_accurate(CT6, "tiny", 8, 2, **kw)
    out = tmp_path / "ta"
    first = run_forced_time_accurate(CT6, "tiny", 8, 1, out=out, **kw)
    assert first["steps"] == 8 and (tmp_path / "ta.checkpoint" / "march.npz").exists()
    resumed = run_forced_time_accurate(CT6, "tiny", 8, 2, out=out, resume=True, **kw)
    assert resumed["resumed_from_step"] == 8 and resumed["steps"] == 16 and resumed["converged"]
    a = np.array([r["loads"] for r in straight.history])
    b = np.array([r["loads"] for r in resumed.history])
    assert np.abs(a - b).max() < 1e-12, np.abs(a - b).max()
    assert resumed["per_period"] == straight["per_period"]
    assert resumed["factorizations"] == straight["factorizations"]
    # A checkpoint of another march is refused, naming what differs; resume needs a folder.
    with pytest.raises(ValueError, match="steps_per_period=8"):
        run_forced_time_accurate(CT6, "tiny", 16, 2, out=out, resume=True, **kw)
    with pytest.raises(ValueError, match="resume: needs out"):
        run_forced_time_accurate(CT6, "tiny", 8, 2, resume=True)


def test_resumed_aeroelastic_march_continues_the_checkpointed_one_exactly(tmp_path):
    from tsaero import simulate

    # reuse 1: a fresh factorization every step, so the resumed march does the straight one's arithmetic
    kw = dict(mach=0.8, vf=0.75, mesh="tiny", dtau=0.4, alpha0_deg=0.5, reuse_preconditioner=1)
    straight = simulate(THOMAS_LCO, periods=1.5, **kw)
    out = tmp_path / "sim"
    first = simulate(THOMAS_LCO, periods=0.75, out=out, **kw)
    assert first["steps"] == 12 and (tmp_path / "sim.checkpoint" / "march.npz").exists()
    resumed = simulate(THOMAS_LCO, periods=1.5, out=out, resume=True, **kw)
    assert resumed["resumed_from_step"] == 12 and resumed["steps"] == straight["steps"] == 24
    for name in ("alpha", "plunge_b", "cl", "cm"):
        a, b = (np.array([r[name] for r in run.history]) for run in (straight, resumed))
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max(), (name, np.abs(a - b).max())
    assert resumed["converged"] and resumed["growth_rate"] == straight["growth_rate"]
    # the march's stepping time counts both runs; this run's wall time only the second
    assert resumed["march_wall_time_s"] > first["march_wall_time_s"] > 0
    # pitch periods marched, 24 steps of Δτ 0.4, whatever --periods the last run was given
    assert abs(resumed["periods_marched"] - 24 * 0.4 / (2 * np.pi)) < 1e-12
    # another V_f's checkpoint is refused, naming it; resume needs a folder
    with pytest.raises(ValueError, match="vf=0.75"):
        simulate(THOMAS_LCO, periods=1.5, out=out, resume=True, **dict(kw, vf=0.8))
    with pytest.raises(ValueError, match="resume: needs out"):
        simulate(THOMAS_LCO, periods=1.5, resume=True, **kw)


def test_a_chattering_physical_step_stops_after_the_stall_steps_not_max_steps():
    """step_solver: a step whose residual chatters at a floor its Jacobian does not see (as the hard steps of a
    transonic march do) ends as stalled after about STEP_STALL_STEPS Newton steps, not its 30; a clean one
    converges with the rule on."""
    from types import SimpleNamespace

    from tsaero.timeaccurate.dualtime import STEP_STALL_STEPS

    n = 40
    d = np.linspace(2.0, 20.0, n)
    b = np.cos(np.arange(n))

    def step_system(floor):
        return SimpleNamespace(residual=lambda u: d * u - b + floor * np.sin(1e7 * u),
                               linearize=lambda u: (lambda v: d * v), admissible=lambda u: True,
                               time_scale=lambda u: np.ones(n),
                               preconditioner=lambda u, shift, reuse: (lambda v: v / (d + shift)))

    chatter = step_solver(1e-9).solve(step_system(1e-4), np.zeros(n))
    assert not chatter.converged and "stalled" in chatter.message
    assert len(chatter.history) - 1 <= STEP_STALL_STEPS + 3 < step_solver().max_steps
    clean = step_solver(1e-9).solve(step_system(0.0), np.zeros(n))
    assert clean.converged, clean.message


def test_periodic_start_interpolates_a_harmonic_state_exactly():
    from tsaero.aeroelastic.system import AeroelasticState
    from tsaero.analyses.timeaccurate import periodic_start

    n, om, dtau = 5, 0.65, 0.08
    tau = 2 * np.pi * np.arange(n) / (om * n)
    h = 0.1 * np.sin(om * tau + 0.3)
    a = 0.02 * np.sin(om * tau)
    flow = np.stack([np.full((4, 3, 2), 1.0 + 0.1 * np.sin(om * t)) for t in tau])
    st = AeroelasticState(jnp.asarray(0.7), jnp.asarray(om), jnp.asarray(h), jnp.asarray(a), jnp.asarray(flow))
    q0, u0, v0, (qp, up), info = periodic_start(st, (4, 3, 2), dtau)
    np.testing.assert_allclose(u0, [0.1 * np.sin(0.3), 0.0], atol=1e-14)
    np.testing.assert_allclose(v0, [0.1 * om * np.cos(0.3), 0.02 * om], rtol=1e-12)
    np.testing.assert_allclose(up, [0.1 * np.sin(-om * dtau + 0.3), 0.02 * np.sin(-om * dtau)], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(qp), 1.0 + 0.1 * np.sin(-om * dtau), rtol=1e-12)
    assert info["alpha1_deg"] == pytest.approx(np.degrees(0.02), rel=1e-12) and info["vf"] == 0.7
    with pytest.raises(ValueError, match="start_state"):
        periodic_start(st, (4, 6, 2), dtau)


def test_failed_step_with_a_reused_factorization_is_retried_with_a_fresh_one(tiny_flow):
    from dataclasses import replace

    grid, cond = tiny_flow
    flow = TimeAccurateFlow(grid, cond)
    st = DualTimeStepper(flow, 0.5, solver=step_solver(1e-6), reuse_preconditioner=8)
    st.start(steady_start(TINY_CT6).value[0])
    st.step(np.radians(0.1))
    n_fact = st.stats["factorizations"]
    st.solver = replace(st.solver, max_steps=1)  # one pseudo-time step cannot converge a 3° jump
    sol = st.solve_step(np.radians(3.0))
    assert not sol.converged and st.stats.get("retries") == 1
    assert st.stats["factorizations"] == n_fact + 1  # the retry factorized afresh
    assert len(sol.history) == 4  # both attempts' histories are kept (1 + 1 steps each)


# ---------------------------------------------------------------- coupled march
def test_coupled_march_subiterations_converge_and_free_structure_limit(tiny_flow):
    grid, cond = tiny_flow
    s = THOMAS_LCO.section
    q0 = steady_start(TINY_CT6.at(pivot_x=s.pivot_x)).value[0]
    flow = TimeAccurateFlow(grid, cond, pivot_x=s.pivot_x, moment_ref=(s.pivot_x, 0.0))
    m = AeroelasticMarcher(s, flow, cond.mach, 0.716, 0.08, stepper_kwargs=dict(solver=step_solver(1e-6),
                                                                                  reuse_preconditioner=8))
    m.start(q0, (0.0, 0.0), v0=(0.0, 0.01))  # pitch-rate kick
    for _ in range(6):
        H = m.step()
    assert all(H.coupling_converged) and all(H.flow_converged)
    assert max(H.subiterations) <= 4
    # the aerodynamic moment opposes the pitch-up motion of a released section at this speed (Cm < 0 once α > 0)
    assert H.alpha[-1] > 0 and H.cm[-1] < 0
    with pytest.raises(ValueError, match="pivot_x"):
        AeroelasticMarcher(s, TimeAccurateFlow(grid, cond, pivot_x=0.25), cond.mach, 0.716, 0.08)


def test_variable_step_bdf2_is_exact_for_quadratics_and_refuses_unstable_ratios():
    for ratio in (0.5, 1.0, 2.0):
        dt = 0.3
        t = np.array([0.0, dt / ratio, dt / ratio + dt])  # t^{m−1}, t^m, t^{m+1}
        y = 1.0 + 2.0 * t - 3.0 * t**2
        c0, c1, c2 = bdf_coefficients(2, ratio)
        assert (c0 * y[2] + c1 * y[1] + c2 * y[0]) / dt == pytest.approx(2.0 - 6.0 * t[2], rel=1e-13)
    assert bdf_coefficients(2, 1.0) == BDF2
    with pytest.raises(ValueError, match="ratio"):
        bdf_coefficients(2, 2.5)


def test_a_failed_coupled_step_is_done_again_as_two_half_steps(tiny_flow):
    """A step whose flow solve fails is not accepted: it is replaced by two steps of Δτ/2 (variable-step BDF2,
    Newmark at Δτ/2); the history keeps one record per Δτ, and the motion stays that of the plain march to the
    time-discretization error of the one step that was split."""
    grid, cond = tiny_flow
    s = THOMAS_LCO.section
    q0 = steady_start(TINY_CT6.at(pivot_x=s.pivot_x)).value[0]
    flow = TimeAccurateFlow(grid, cond, pivot_x=s.pivot_x, moment_ref=(s.pivot_x, 0.0))

    def march(fail_step=None):
        m = AeroelasticMarcher(s, flow, cond.mach, 0.716, 0.08, stepper_kwargs=dict(solver=step_solver(1e-8),
                                                                                      reuse_preconditioner=1))
        m.start(q0, (0.0, 0.0), v0=(0.0, 0.01))
        nominal, solve = m.stepper.dt, m.stepper.solve_step

        def solve_step(*a, **k):
            sol = solve(*a, **k)
            if len(m.history.tau) == fail_step and m.stepper.dt == nominal:
                sol.converged = False  # this step fails at its full size
            return sol

        m.stepper.solve_step = solve_step
        for _ in range(8):
            H = m.step()
        return m, H

    (plain, Hp), (split, Hs) = march(), march(fail_step=3)
    assert plain.halved_steps == 0 and split.halved_steps == 1
    assert len(Hs.tau) == len(Hp.tau) == 9 and np.allclose(np.diff(Hs.tau), 0.08)
    assert all(Hs.coupling_converged) and all(Hs.flow_converged)
    assert split.stepper.t == pytest.approx(plain.stepper.t, rel=1e-14)
    a_p, a_s = np.asarray(Hp.alpha), np.asarray(Hs.alpha)
    assert 0 < np.abs(a_s - a_p).max() < 3e-4 * np.abs(a_p).max(), np.abs(a_s - a_p).max() / np.abs(a_p).max()


# ---------------------------------------------------------------- CLI
def test_cli_wiring_and_bad_input(tmp_path):
    from tsaero.cli import build_parser, main

    p = build_parser()
    a = p.parse_args(["forced", "--case", "ct6", "--time-accurate", "--steps-per-period", "64", "--periods", "6"])
    assert a.time_accurate and a.steps_per_period == 64 and a.periods == 6
    assert main(["forced", "--time-accurate", "--steps-per-period", "2", "--mesh", "tiny", "--out",
                 str(tmp_path / "f")]) == 2
    assert main(["forced", "--time-accurate", "--mesh", "nope", "--out", str(tmp_path / "f")]) == 2
    assert main(["simulate", "--mach", "0.8", "--vf", "0.716", "--dt", "-1", "--out", str(tmp_path / "s")]) == 2
    assert main(["simulate", "--mach", "0.8", "--vf", "-0.7", "--mesh", "tiny", "--out", str(tmp_path / "s")]) == 2
    assert main(["simulate", "--mach", "0.8", "--mesh", "tiny", "--out", str(tmp_path / "s")]) == 2  # no V_f
    assert main(["simulate", "--mach", "0.8", "--mesh", "tiny", "--start-from", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "s")]) == 2
    assert main(["forced", "--resume", "--mesh", "tiny", "--out", str(tmp_path / "f")]) == 2  # TS: nothing to resume
    assert not (tmp_path / "f").exists() and not (tmp_path / "s").exists()


@pytest.mark.slow
def test_flow_march_is_second_order_in_time(tiny_flow):
    """Richardson: Cl after a quarter period of CT6 pitching with N, 2N, 4N steps; differences fall ≈ 4×.

    Started from the TS3 periodic solution (BDF2 history from its interpolant): released from rest the flow has an
    impulsive start-up transient that these steps do not resolve (ratio 2.2 measured for N = 16, 32, 64), which
    says nothing about the scheme's order. Measured from the smooth start: 3.58 (order 1.84).
    """
    grid, cond = tiny_flow
    from tsaero.analyses.flow import solve_forced
    from tsaero.timespectral import trigonometric_interpolation

    ts, _, _ = solve_forced(CT6, "tiny", 3)
    a1, w = np.radians(CT6.forcing.alpha_amplitude_deg), CT6.forcing.omega_flow(CT6.mach)
    flow = TimeAccurateFlow(grid, cond, pivot_x=CT6.pivot_x, moment_ref=(CT6.pivot_x, 0.0))
    T = 2 * np.pi / w
    cls = []
    for n in (32, 64, 128):
        dt = 0.25 * T / n
        qp = trigonometric_interpolation(np.asarray(ts.value), w, [-dt])[0]
        st = DualTimeStepper(flow, dt, solver=step_solver(1e-9, max_steps=60))
        st.start(ts.value[0], 0.0, 0.0, previous=(qp, a1 * np.sin(-w * dt), 0.0))
        for k in range(1, n + 1):
            rec = st.step(a1 * np.sin(w * k * dt))
        assert st.all_converged
        cls.append(rec.loads[0])
    r = (cls[0] - cls[1]) / (cls[1] - cls[2])
    assert 3.0 < r < 5.0, (cls, r)
