"""AGARD 445.6 modal structure and the coupled wing residual (thesis §2.2.2, §2.4, §6.2.1; issue 12), tiny grid."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsaero.aeroelastic.newton import _coupled_residual_jvp, coupled_residual
from tsaero.aeroelastic.wing import (
    WingAeroelasticSystem,
    harmonic_modal_motion,
    initial_wing_state,
    k_method_crossings,
)
from tsaero.mesh.wing import check_grid3d
from tsaero.problem import WingProblemDefinition
from tsaero.structure.modal import (
    LBF_S2_PER_IN_KG,
    MODE_SCALE,
    SLUG_FT3_KG_M3,
    TABLE_ROOT_CHORD_IN,
    YATES_MASS_RATIOS,
    agard445_modal,
    fit_mode,
    frustum_volume,
    modal_residual,
    polynomial_terms,
    read_mode_table,
)
from tsaero.timespectral import instance_times, spectral_derivative_matrix


@pytest.fixture(scope="module")
def system():
    st = agard445_modal(4)
    mu = st.mass_ratio(YATES_MASS_RATIOS[0.499][1] * SLUG_FT3_KG_M3)
    return WingAeroelasticSystem(st, WingProblemDefinition("agard445.6", 0.499, "tiny"), 3, mu, 0.01)


def test_unit_conversion_and_normalization_follow_eqs_6_1_to_6_5():
    # 1 lbf·s²/in = 175.127 kg and c = 1/√175.127 = 0.075565 (thesis eqs. 6.1, 6.4, 6.5)
    assert LBF_S2_PER_IN_KG == pytest.approx(175.127, abs=5e-4)
    assert MODE_SCALE == pytest.approx(0.075565, abs=1e-6)
    st = agard445_modal(5)
    # Φᵀ(M/m₀)Φ = c² m₀ Φ̃ᵀMΦ̃ / m₀ = c² · 175.127 kg = I: the scaled table shapes are the fit's data
    assert MODE_SCALE**2 * LBF_S2_PER_IN_KG == pytest.approx(1.0, rel=1e-12)
    pts_in, shapes = read_mode_table()
    phi = MODE_SCALE * np.sqrt(st.mass_kg) * shapes[0, :, 2]
    fit = np.asarray(st.shapes(pts_in[:, 0] / TABLE_ROOT_CHORD_IN, pts_in[:, 1] / TABLE_ROOT_CHORD_IN))[0]
    assert np.abs(fit - phi).max() <= 0.01 * np.abs(phi).max()
    # the four subsonic points of Yates give one wing mass m₀ = μρV₀ (eq. 2.28)
    V0 = frustum_volume(0.559, 0.369, 0.762)
    masses = [mu * rho * SLUG_FT3_KG_M3 * V0 for mu, rho in YATES_MASS_RATIOS.values()]
    assert np.ptp(masses) / np.mean(masses) < 1e-4
    assert st.mass_ratio(YATES_MASS_RATIOS[0.954][1] * SLUG_FT3_KG_M3) == pytest.approx(225.82, rel=1e-4)
    assert st.frequency_ratios[1] == 1.0 and st.frequency_ratios[0] == pytest.approx(60.3135 / 239.7976)


def test_speed_index_gives_the_experiments_flutter_speed():
    from tsaero.analyses.wing_flutter import freestream_at_flutter, wing_system

    # Yates at M = 0.499: V_f = 0.4459 ↔ U_f = 565.8 ft/s (ρ∞ 0.000830 slug/ft³); ours uses ω₂ = 239.80 rad/s where
    # the experiment's V_f used the measured 239.3 (0.2 %), so U∞ agrees to 0.5 % (§2.3.5)
    fs = freestream_at_flutter(wing_system("agard445.6", 0.499, "tiny", 4, 3, 0.01), 0.4459)
    assert fs["U_m_s"] == pytest.approx(565.8 * 0.3048, rel=5e-3)
    assert fs["rho_kg_m3"] == pytest.approx(0.000830 * SLUG_FT3_KG_M3, rel=1e-9)
    assert fs["U_m_s"] / fs["a_m_s"] == pytest.approx(0.499)


def test_polynomial_fit_is_exact_for_a_quartic_and_reproduces_the_table():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1.5, (60, 2))
    coef = rng.standard_normal(15)
    assert polynomial_terms(pts[:, 0], pts[:, 1]).shape == (60, 15)
    assert np.allclose(fit_mode(pts, polynomial_terms(pts[:, 0], pts[:, 1]) @ coef), coef, atol=1e-9)
    st = agard445_modal(5)
    # measured fit residual (largest |fit − table| over the mode's max |Φ|): 0.5 %, 2.5 %, 5.3 %, 8.4 %, 32 %
    limits = (0.01, 0.03, 0.06, 0.09, 0.35)
    assert all(e <= lim for e, lim in zip(st.fit_max, limits)), st.fit_max
    assert all(r <= e for r, e in zip(st.fit_rms, st.fit_max))


def test_modal_residual_is_exact_in_vacuo_and_its_jvp_matches_fd():
    st = agard445_modal(3)
    n = 5
    D1 = jnp.asarray(spectral_derivative_matrix(n, 1.0))
    phi = instance_times(n, 1.0)
    # without air, each mode oscillating at its own natural frequency solves eq. (2.27)
    for m in range(st.r):
        eta = np.zeros((st.r, n))
        eta[m] = 0.3 * np.sin(phi + 0.2)
        S = modal_residual(st, 0.4, st.frequency_ratios[m], jnp.asarray(eta), jnp.zeros((st.r, n)), D1)
        assert np.abs(np.asarray(S)).max() < 1e-12
    rng = np.random.default_rng(1)
    args = (0.45, 0.6, rng.standard_normal((st.r, n)), rng.standard_normal((st.r, n)))
    tang = (0.3, -0.7, rng.standard_normal((st.r, n)), rng.standard_normal((st.r, n)))
    f = lambda vf, om, eta, gaf: modal_residual(st, vf, om, eta, gaf, D1)  # noqa: E731
    jv = np.asarray(jax.jvp(f, tuple(jnp.asarray(a) for a in args), tuple(jnp.asarray(t) for t in tang))[1])
    h = 1e-6
    fd = (np.asarray(f(*[a + h * t for a, t in zip(args, tang)])) - np.asarray(f(*[a - h * t for a, t in
                                                                                      zip(args, tang)]))) / (2 * h)
    assert np.linalg.norm(jv - fd) <= 1e-8 * np.linalg.norm(jv)


def test_mode_transfer_moves_the_wall_keeps_the_far_field_and_the_slit_closed(system):
    vol, surf = np.asarray(system.volume_shapes), np.asarray(system.surface_shapes)
    b = system.structure.semichord_chords
    assert np.allclose(vol[:, :, 0], surf * b)  # the wall moves by Φ̌₃ η̄ b (eq. 2.51), the loads see the same Φ̌₃
    assert np.abs(vol[:, :, -1]).max() == 0.0  # the far field stays put
    assert np.abs(vol[..., :2]).max() == 0.0  # only u₃ (the thesis neglects u₁, u₂)
    grid = system.flow.grid
    nodes = np.asarray(grid.nodes)
    for m in range(system.r):  # every mode at a peak displacement of 0.1 root chord keeps every cell positive
        moved = nodes + 0.1 / np.abs(vol[m]).max() * vol[m]
        check_grid3d(moved, f"mode {m + 1}")
        slit = ~np.asarray(grid.wall)
        k_slit = np.nonzero(slit)[0] + 1  # node layers past the tip cap: upper and lower wall nodes coincide
        w = moved[:, 0]
        ni = w.shape[0]
        for i in range(1, ni // 2):
            assert np.allclose(w[i, k_slit[1:]], w[ni - i, k_slit[1:]], atol=1e-12)


def test_coupled_wing_residual_jvp_matches_central_differences(system):
    fl = system.flattener()
    eta = harmonic_modal_motion(3, 0.01, [1.0, -0.2 + 0.2j, 0.07 - 0.03j, 0.005])
    q0 = initial_wing_state(system, 0.43, 0.6, eta_b=eta)
    rng = np.random.default_rng(2)
    x = np.array(fl.flatten(q0))
    x[fl.n_struct:] += 1e-2 * rng.standard_normal(x.size - fl.n_struct)  # a non-uniform flow
    F = lambda y: np.asarray(coupled_residual(system, y, system.flow.nodes0))  # noqa: E731
    assert np.isfinite(F(x)).all()
    for block in ("structure", "flow"):
        v = np.zeros_like(x)
        sl = slice(0, fl.n_struct) if block == "structure" else slice(fl.n_struct, None)
        v[sl] = rng.standard_normal(v[sl].size)
        jv = np.asarray(_coupled_residual_jvp(system, jnp.asarray(x), jnp.asarray(v), system.flow.nodes0)[1])
        # the limiter's smoothing makes the flow's FD step-sensitive: the best of two steps
        err = min(np.linalg.norm(jv - (F(x + h * v) - F(x - h * v)) / (2 * h)) for h in (1e-6, 1e-7))
        assert err <= 2e-6 * np.linalg.norm(jv), (block, err / np.linalg.norm(jv))
        if block == "structure":  # the structure unknowns reach every row: motion, loads and the grid
            assert np.linalg.norm(jv[fl.n_struct:]) > 0 and np.linalg.norm(jv[:fl.n_struct]) > 0


def test_k_method_crossing_is_bisected_on_a_bending_branch_through_a_reordered_eigensolver():
    """A branch whose Im λ = (k − 0.3)³ bends between two scan points: the linear interpolation of the scan alone
    lands 0.021 off in k; the bisected crossing within 1e-3, on the right branch although eig's order flips."""
    calls = []

    def eigen(k):
        calls.append(k)
        lam = np.array([1.0 + 0.5 * k + 1j * (k - 0.3) ** 3, 9.0 + 0.1j * (k - 0.6) * (k - 0.15)])
        return (lam[::-1], np.eye(2)[:, ::-1]) if k < 0.5 else (lam, np.eye(2))

    ks = np.geomspace(1.0, 0.04, 11)
    plain, _ = k_method_crossings(eigen, ks, bisections=0)
    found, scan = k_method_crossings(eigen, ks)
    assert [c["branch"] for c in found] == [1, 0, 1] and all(c["bisected"] for c in found)
    x = found[1]
    assert abs(plain[1]["k"] - 0.3) > 0.02 and abs(x["k"] - 0.3) < 1e-3
    assert x["omega2"] == pytest.approx(1.15, abs=1e-3) and np.allclose(np.abs(x["vector"]), [1.0, 0.0])
    assert len(scan) == ks.size
    # bisecting only until the lowest ω̄/k is a bisected crossing: here branch 0's alone (4 more eigensolves)
    calls.clear()
    reported = []
    lazy, _ = k_method_crossings(eigen, ks, lowest=lambda c: np.sqrt(c["omega2"]) / c["k"],
                                 report=lambda k, lam: reported.append((k, lam[0])))
    assert len(calls) == ks.size + 4 and [c["bisected"] for c in lazy] == [False, True, False]
    assert [k for k, _ in reported] == calls and all(abs(l0.real - 1 - 0.5 * k) < 1e-12 for k, l0 in reported)
    assert lazy[1]["k"] == x["k"]


@pytest.mark.slow  # ~2 min: the k-method scan, the flow-only and coupled solves on the tiny wing
def test_tiny_wing_flutter_point_converges_near_the_experiment(tmp_path):
    from tsaero.analyses.wing_flutter import wing_flutter

    r = wing_flutter("agard445.6", 0.499, "tiny", modes=4, out=tmp_path / "agard")
    assert r.converged, r.summary["message"]
    s = r.summary
    # measured on the tiny grid (24×16×6 cells): V_f 0.4271, ω/ω_α 0.6125 (Yates: 0.4459, 0.5353); the k-method
    # estimate within 3 % of the coupled solution
    assert abs(s["vf"] / 0.4459 - 1) < 0.10 and abs(s["omega_ratio"] / 0.5353 - 1) < 0.2
    assert abs(s["estimate"]["vf"] / s["vf"] - 1) < 0.05
    assert s["modal_first_harmonic"][0]["magnitude"] == pytest.approx(0.01, rel=1e-8)
    names = {p.name for p in (tmp_path / "agard").iterdir()}
    assert {"summary.json", "residual_history.csv", "modal_motion.csv", "wall_cp.csv", "k_method_scan.csv",
            "flow_instance0.vts", "mode_shapes.png"} <= names


@pytest.mark.slow  # ~2 min: a forced tiny-wing solve, its steady flow and one linearized solve
def test_forced_first_bending_tends_to_the_linearized_generalized_forces(tmp_path):
    """At a small amplitude the first harmonic of the nonlinear time-spectral generalized forces per unit η̄₁ is the
    first column of Â(k) from the linearized flow (measured at η̄ = 1e-4: 8.4e-5 apart; at 1e-3: 2.1e-3)."""
    from tsaero.aeroelastic.wing import generalized_aerodynamic_matrix
    from tsaero.analyses.wing import forced_wing
    from tsaero.flow.solve import solve_flow
    from tsaero.flow.wing import steady_wing_motion

    r = forced_wing(mach=0.499, mesh="tiny", mode=1, amplitude=1e-4, reduced_frequency=0.1, rtol=1e-11,
                    max_steps=60, out=tmp_path / "forced")
    assert r.converged and r.summary["orders_of_reduction"] > 10, r.message
    g = r.summary["gaf_first_harmonic_per_eta"]
    g = np.array(g["real"]) + 1j * np.array(g["imag"])
    st = agard445_modal(1)
    sysw = WingAeroelasticSystem(st, WingProblemDefinition("agard445.6", 0.499, "tiny"), 3, 33.465, 0.01)
    steady = solve_flow(sysw.definition.time_spectral(1), steady_wing_motion(sysw.flow.grid))
    A, _ = generalized_aerodynamic_matrix(sysw, steady.value, 0.1, rtol=1e-9)
    assert abs(g[0] - A[0, 0]) < 1e-3 * abs(A[0, 0])
    assert {"summary.json", "instances.csv", "wall_cp.csv", "flow_instance2.vts", "cp_stations_instance0.png",
            "sectional_loads.csv"} <= {p.name for p in (tmp_path / "forced").iterdir()}


@pytest.mark.slow  # ~4 min: two tiny flutter points through the command line
def test_cli_wing_boundary_writes_each_point_and_the_sweep(tmp_path):
    import json

    from tsaero.cli import main

    out = tmp_path / "boundary"
    rc = main(["flutter-boundary", "--case", "agard445.6", "--mach", "0.499,0.678", "--mesh", "tiny", "--modes", "3",
               "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0 and summary["n_converged"] == 2
    assert (out / "M0.499" / "summary.json").exists() and (out / "M0.678" / "flow_instance2.vts").exists()
    assert (out / "points.csv").read_text().count("\n") == 3 and (out / "sweep.png").exists()
    vf = [p["vf"] for p in summary["points"]]
    assert vf[1] < vf[0]  # V_f falls toward the transonic dip (Yates: 0.4459 → 0.4174)


def test_wing_lco_curve_resumes_from_its_checkpoint_and_rescales_the_last_state(tmp_path, monkeypatch):
    """The LCO curve's bookkeeping, with stand-in solves (the first point V_f = 0.3 + amplitude; each continued
    point's coupled solve adds 0.03 to its start): each next point starts from the last state with η̄ rescaled to
    the new magnitude; a rerun over more amplitudes takes the finished points from <out>.checkpoint/ and solves
    only the new one; a rerun with other modes, or over a point recorded unconverged, solves again."""
    import importlib
    import json

    from tsaero.aeroelastic.wing import WingAeroelasticState
    from tsaero.solvers.solution import Solution

    wf = importlib.import_module("tsaero.analyses.wing_flutter")  # the module, not the function of that name
    calls = []

    def first(system, start_level, start, rtol, max_steps, progress, checkpoint=None):
        calls.append(("first", system.amplitude))
        eta = jnp.full((system.r, system.n), system.amplitude)
        q = WingAeroelasticState(jnp.asarray(0.3 + system.amplitude), jnp.asarray(0.4), eta, jnp.zeros((2, 2)))
        return Solution(q, True, "converged", [{}, {}]), [dict(converged=True, vf=float(q.vf))], None

    def flow_only(sys_a, flow, s, rtol, progress, steady_start=None):
        calls.append(("continued", sys_a.amplitude, float(s.vf), np.asarray(s.eta_b)))
        return Solution(np.asarray(flow) + 1.0, True, "converged")

    class Coupled:
        def __init__(self, **kw):
            pass

        def solve(self, system, s):
            return Solution(s._replace(vf=s.vf + 0.03), True, "converged", [{}, {}, {}])

    monkeypatch.setattr(wf, "solve_wing_point", first)
    monkeypatch.setattr(wf, "_flow_only", flow_only)
    monkeypatch.setattr(wf, "CoupledNewtonKrylov", Coupled)
    folders = []

    def write_point(folder, system, sol, stages, wall):
        folders.append((folder.name, system.amplitude, float(sol.value.vf)))
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "summary.json").write_text("{}")

    monkeypatch.setattr(wf, "_write_lco_point", write_point)
    out, kw = tmp_path / "lco", dict(mach=0.954, mesh="tiny", modes=4)
    r1 = wf.wing_lco(amplitudes=(0.01, 0.04), out=out, **kw)
    assert [c[:3] for c in calls] == [("first", 0.01), ("continued", 0.04, pytest.approx(0.31))]
    np.testing.assert_allclose(calls[1][3], 0.04)  # η̄ of 0.01 scaled by 0.04/0.01
    assert [p["vf"] for p in r1.summary["points"]] == pytest.approx([0.31, 0.34])
    assert folders == [("eta0.01", 0.01, pytest.approx(0.31)), ("eta0.04", 0.04, pytest.approx(0.34))]
    calls.clear()
    r2 = wf.wing_lco(amplitudes=(0.01, 0.04, 0.07), out=out, **kw)
    assert [c[:3] for c in calls] == [("continued", 0.07, pytest.approx(0.34))]  # from the saved state of 0.04
    assert folders[2:] == [("eta0.07", 0.07, pytest.approx(0.37))]  # the resumed points' folders are not rewritten
    np.testing.assert_allclose(calls[0][3], 0.07)
    assert [p["vf"] for p in r2.summary["points"]] == pytest.approx([0.31, 0.34, 0.37])
    assert r2.summary["branch"] == "supercritical" and r2.summary["converged"] and r2.summary["resumed_points"] == 2
    assert r2.summary["turning_between"] == []
    rise_fall = [dict(amplitude=a, vf=v) for a, v in ((0.01, 0.3264), (0.04, 0.3281), (0.07, 0.3272), (0.1, 0.3260))]
    assert wf._lco_branch(rise_fall) == ("supercritical", [[0.01, 0.07]])
    assert wf._lco_branch(rise_fall[1:]) == ("subcritical", [])
    assert "amplitude |η̄₁| = 0.04: already done" in (tmp_path / "lco.checkpoint" / "progress.log").read_text()
    rows = (tmp_path / "lco.checkpoint" / "points.csv").read_text().splitlines()
    assert rows[0].startswith("key,mach,amplitude") and len(rows) == 4
    import shutil

    shutil.rmtree(out / "eta0.04")  # a resumed point without its folder: written from the saved state, not solved
    calls.clear()
    wf.wing_lco(amplitudes=(0.01, 0.04, 0.07), out=out, **kw)
    assert calls == [] and folders[3:] == [("eta0.04", 0.04, pytest.approx(0.34))]
    calls.clear()
    wf.wing_lco(amplitudes=(0.01, 0.04), out=out, **dict(kw, modes=3))
    assert [c[0] for c in calls] == ["first", "continued"]
    rec_path = tmp_path / "lco.checkpoint" / "point_eta0p04.json"
    rec = json.loads(rec_path.read_text())
    rec_path.write_text(json.dumps(dict(rec, converged=False)))
    calls.clear()
    wf.wing_lco(amplitudes=(0.01, 0.04), out=out, **dict(kw, modes=3))
    assert [c[:2] for c in calls] == [("continued", 0.04)]


def test_wing_flutter_boundary_rerun_takes_the_converged_points_of_the_same_settings(tmp_path, monkeypatch):
    """With a stand-in point solve (V_f = M/2, the second Mach number unconverged the first time): a rerun takes
    the converged point from its folder and solves only the other; a rerun with other modes solves both."""
    import importlib
    import json

    from tsaero.analyses.result import Result

    wf = importlib.import_module("tsaero.analyses.wing_flutter")
    calls = []

    def point(case, mach, mesh, modes, n, amplitude, start_level, rtol, max_steps, farfield_blend, out, progress, log):
        calls.append((mach, modes))
        ok = not (mach == 0.678 and len(calls) == 2)
        summary = dict(case=case, mach=mach, mesh=mesh, modes=modes, instances=n, amplitude_eta1=amplitude, rtol=rtol,
                       farfield_blend=farfield_blend, converged=ok, vf=mach / 2, omega_ratio=0.5, wall_time_s=1.0,
                       message="")
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary))
        return Result(summary, [], None)

    monkeypatch.setattr(wf, "wing_flutter", point)
    out, kw = tmp_path / "boundary", dict(machs=(0.499, 0.678), mesh="tiny", modes=3)
    r1 = wf.wing_flutter_boundary(out=out, **kw)
    assert calls == [(0.499, 3), (0.678, 3)] and r1.summary["n_converged"] == 1
    calls.clear()
    r2 = wf.wing_flutter_boundary(out=out, **kw)
    assert calls == [(0.678, 3)] and r2.summary["n_converged"] == 2
    assert "already done: V_f 0.24950" in (tmp_path / "boundary.checkpoint" / "progress.log").read_text()
    calls.clear()
    wf.wing_flutter_boundary(out=out, **dict(kw, modes=4))  # both folders hold converged 3-mode points
    assert calls == [(0.499, 4), (0.678, 4)]


def test_the_wing_coupled_tolerance_grows_as_the_root_of_the_unknowns():
    """The round-off floor of ‖R‖ is a 2-norm over the unknowns: WING_ATOL up to the coarse grid at n = 5, then
    ×√(unknowns) — the medium grid's (8× the cells) at n = 3 is √(8·3/5) × WING_ATOL."""
    from types import SimpleNamespace

    from tsaero.analyses.wing_flutter import WING_ATOL, wing_atol

    def stand_in(cells, n):
        return SimpleNamespace(flow=SimpleNamespace(shape=(n, 5, *cells)))

    assert wing_atol(stand_in((24, 16, 6), 5)) == WING_ATOL
    assert wing_atol(stand_in((48, 32, 12), 5)) == WING_ATOL
    assert wing_atol(stand_in((48, 32, 12), 3)) == WING_ATOL
    assert np.isclose(wing_atol(stand_in((96, 64, 24), 3)), WING_ATOL * np.sqrt(8 * 3 / 5))


def test_a_wing_point_rerun_resumes_after_its_last_saved_level(tmp_path, monkeypatch):
    """The level checkpoint of `solve_wing_point`, with stand-in solves (flow-only adds 1 to the flow, the coupled
    solve 0.01 to V_f): tiny → coarse writes each level's flow-only state and coupled solution; a rerun solves
    nothing and returns the same V_f; with the coarse coupled record gone, only the coarse coupled solve runs,
    from the saved flow-only state; other settings (rtol) solve every stage again."""
    import importlib

    from tsaero.solvers.solution import Solution

    wf = importlib.import_module("tsaero.analyses.wing_flutter")
    calls = []

    def steady(sysl):
        q = jnp.zeros(sysl.flow.shape)
        return q[:1], q

    def flow_only(sysl, q0, s, rtol, progress, steady_start=None):
        calls.append(("flow-only", sysl.definition.mesh, rtol))
        return Solution(jnp.asarray(q0) + 1.0, True, "converged", [{}, {}, {}],
                        dict(attempts=[dict(start="injected state", converged=True)], wall_time=0.0))

    class Coupled:
        def __init__(self, **kw):
            pass

        def solve(self, sysl, s):
            calls.append(("coupled", sysl.definition.mesh, float(s.vf), float(jnp.max(s.flow))))
            history = [dict(residual=jnp.asarray(1e-3)), {}]  # a jax scalar, as a traced solver may leave
            return Solution(s._replace(vf=s.vf + 0.01), True, "converged", history, dict(gmres_total=3))

    monkeypatch.setattr(wf, "_steady_level_flow", steady)
    monkeypatch.setattr(wf, "_flow_only", flow_only)
    monkeypatch.setattr(wf, "CoupledNewtonKrylov", Coupled)
    system = wf.wing_system("agard445.6", 0.954, "coarse", 3, 3, 0.01)
    ck = wf._level_checkpoint(tmp_path / "point")
    start = dict(vf=0.3, omega_ratio=0.4)
    sol, stages, _ = wf.solve_wing_point(system, "tiny", start, 1e-9, 5, None, checkpoint=ck)
    assert [c[:2] for c in calls] == [("flow-only", "tiny"), ("coupled", "tiny"), ("flow-only", "coarse"),
                                      ("coupled", "coarse")]
    assert float(sol.value.vf) == pytest.approx(0.32) and calls[3][3] == pytest.approx(2.0)  # injected, +1 again
    assert (calls[0][2], calls[2][2]) == (wf.FLOW_ONLY_RTOL, wf.FLOW_ONLY_RTOL_INJECTED)  # looser once injected
    assert sorted(p.name for p in ck.folder.glob("*.npz")) == [
        "point_coarse-flow-only.npz", "point_coarse.npz", "point_tiny-flow-only.npz", "point_tiny.npz"]
    calls.clear()
    sol2, stages2, _ = wf.solve_wing_point(system, "tiny", start, 1e-9, 5, None, checkpoint=ck)
    assert calls == [] and float(sol2.value.vf) == pytest.approx(0.32) and sol2.converged
    assert sol2.history == [dict(residual=1e-3), {}]  # the coupled solve's history, saved with its level
    assert [s["level"] for s in stages2] == ["tiny", "coarse"] and stages2[1]["vf"] == pytest.approx(0.32)
    assert all(s["resumed"] for s in stages2) and not any(s.get("resumed") for s in stages)
    (ck.folder / "point_coarse.json").unlink()
    sol3, stages3, _ = wf.solve_wing_point(system, "tiny", start, 1e-9, 5, None, checkpoint=ck)
    assert calls == [("coupled", "coarse", pytest.approx(0.31), pytest.approx(2.0))]
    assert float(sol3.value.vf) == pytest.approx(0.32) and stages3[1]["flow_only_steps"] == 2
    assert stages3[1]["flow_only_resumed"] and not stages[1]["flow_only_resumed"]
    calls.clear()
    wf.solve_wing_point(system, "tiny", start, 1e-8, 5, None, checkpoint=ck)
    assert [c[0] for c in calls] == ["flow-only", "coupled", "flow-only", "coupled"]
    import json

    estimate = dict(vf=0.3, omega_ratio=0.4, k=0.1, modal_ratio=np.ones(3, complex),
                    scan=[dict(k=0.5, eigenvalues=[1 + 2j, 3 - 1j])])  # the k-method's, kept with a level
    back = wf._resumed_estimate(json.loads(json.dumps(wf._saved_estimate(estimate))))
    assert back["scan"] == [dict(k=0.5, eigenvalues=[1 + 2j, 3 - 1j])] and "modal_ratio" not in back
