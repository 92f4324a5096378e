"""The library API end to end on the tiny (48×16) and coarse meshes: the paths a user runs, each checked for a
physical property (converged, V_f within a bracket, decay below and growth above the flutter speed)."""
import json

import numpy as np
import pytest

import tsaero
from tsaero.cases import load_case_file

# Isogai case A, coarse mesh, 0.5°, n = 3, measured with this code (a regression reference, to 0.1 %); the thesis
# gives V_f = 1.32 at M = 0.70 on its medium mesh, where ours is 1.3406.
ISOGAI_COARSE = {0.60: 1.7255, 0.62: 1.6643}


@pytest.fixture(scope="module")
def isogai_boundary(tmp_path_factory):
    """The first point by the Theodorsen estimate on the tiny grid, sequenced up to coarse; the second by the
    two-level warm start through the tiny grid; written as they finish."""
    out = tmp_path_factory.mktemp("fb") / "boundary"
    return out, tsaero.flutter_boundary("isogai", [0.60, 0.62], mesh="coarse", amplitude_deg=0.5, out=out)


@pytest.mark.slow  # 2-3 min from an empty XLA cache (two Mach numbers on two levels): `make test-slow`
def test_sequenced_cold_start_and_two_level_warm_start(isogai_boundary):
    out, r = isogai_boundary
    assert r.converged, [p["message"] for p in r["points"]]
    first, second = r["points"]
    assert "theodorsen" in first["start"]["method"] and first["start"]["sequenced_from"] == ["tiny"]
    assert "two-level warm start through tiny" in second["start"]["method"] and second["start"]["coarse_converged"]
    for p in r["points"]:
        assert p["vf"] == pytest.approx(ISOGAI_COARSE[p["mach"]], rel=1e-3), p["vf"]
    assert second["vf"] < first["vf"]  # the flutter speed falls toward the transonic dip
    assert (out / "flutter_boundary.png").stat().st_size > 0
    assert len((out.parent / "boundary.checkpoint" / "points.csv").read_text().splitlines()) == 3


@pytest.mark.slow  # ~1 min from an empty XLA cache
def test_mach_continuation_cold_start_on_tiny(tmp_path):
    r = tsaero.flutter("isogai", mach=0.65, mesh="tiny", out=tmp_path / "f")
    assert r.converged, r.message
    assert "continued in Mach through [0.6]" in r["point"]["start"]["method"]
    # between the coarse V_f(0.62) and the tiny V_f(0.70) = 1.5045, each within 10 %
    assert 0.9 * 1.5045 < r["vf"] < 1.1 * ISOGAI_COARSE[0.62] and 0 < r["omega_ratio"] < 2
    for name in ("summary.json", "convergence.png", "motion.png", "cl_alpha_loop.png", "cp_instances.png",
                 "motion.csv", "flow_instance0.vts", "flow_instance2.vts"):
        assert (tmp_path / "f" / name).stat().st_size > 0, name
    assert json.loads((tmp_path / "f" / "summary.json").read_text())["mach"] == 0.65


@pytest.mark.slow  # ~1 min from an empty XLA cache
def test_user_start_and_lco_continuation_in_amplitude(tmp_path):
    """A user (V_f, ω/ω_α) is used as given (no Mach continuation at M = 0.8); the curve continues in amplitude."""
    r = tsaero.lco("thomas-lco", amplitudes_deg=[0.5, 1.0], harmonics=[1], mesh="tiny", vf=0.68, omega_ratio=0.66,
                   out=tmp_path / "lco")
    assert r.converged, [p["message"] for c in r["curves"].values() for p in c]
    c = r["curves"]["1"]
    assert "from the user" in c[0]["start"]["method"] and c[1]["start"]["method"].startswith("continued from")
    # tiny mesh (measured): V_f 0.6823 at 0.5°, 0.6897 at 1.0°; coarse H = 3: 0.6959 at 2°: supercritical
    assert 0.6 < c[0]["vf"] < c[1]["vf"] < 0.75 and c[1]["amplitude_deg"] == 1.0
    assert (tmp_path / "lco" / "lco_alpha_vf.png").exists() and (tmp_path / "lco" / "motion.png").exists()
    # the progress went to the checkpoint folder as it came: every Newton step of both points, and the ETA line
    log = (tmp_path / "lco.checkpoint" / "progress.log").read_text()
    assert log.count("Newton") >= sum(p["newton_steps"] for p in c) and "point 1/2, ETA" in log


def test_steady_solve_converges_with_positive_lift(tmp_path):
    r = tsaero.steady("naca0012", 0.8, 1.25, mesh="tiny", out=tmp_path / "s")
    assert r.converged and r["orders_of_reduction"] >= 10
    assert 0.2 < r["cl"] < 0.5 and r["cd"] > 0  # coarse (96×32): Cl 0.3490, Cd 0.02375
    assert (tmp_path / "s" / "cp.png").exists() and (tmp_path / "s" / "flow.vts").exists()


def test_own_case_file_time_spectral_and_time_accurate_bracket_flutter(tmp_path):
    """A NACA 0012 section at a mean angle of 1°: the time-accurate march of the same problem decays at 0.9 V_f and
    grows at 1.1 V_f of the time-spectral flutter point (started from its flutter mode)."""
    case_file = tmp_path / "mine.toml"
    case_file.write_text('[case]\nname = "naca0012-section"\nairfoil = "naca0012"\nalpha_mean_deg = 1.0\nmach = 0.5\n'
                         "[section]\na = -0.6\nx_alpha = 0.25\nr_alpha2 = 0.75\nomega_h_ratio = 0.5\nmu = 75\n")
    case = load_case_file(case_file)
    assert case.airfoil == "naca0012" and case.alpha_mean_deg == 1.0
    ts = tsaero.flutter(case, mesh="tiny", amplitude_deg=0.5)
    assert ts.converged, ts.message
    vf = ts["vf"]
    assert abs(np.mean(ts["point"]["cl"])) > 0.05  # the mean angle is in the problem: a mean lift
    rates = {}
    for f in (0.9, 1.1):
        sim = tsaero.simulate(case, vf=f * vf, mesh="tiny", dtau=0.4, periods=4, start_from=ts.solution)
        assert sim.converged and sim["airfoil"] == "naca0012" and sim["alpha_mean_deg"] == 1.0
        rates[f] = sim["growth_rate"]
    assert rates[0.9] < 0 < rates[1.1], rates


def test_user_start_works_where_the_linear_estimate_fails(monkeypatch):
    """The estimate's failure message sends the user to vf/omega_ratio: with both given, the cold start needs no
    estimate (pure pitch start); without them the failure names the fields."""
    from tsaero.aeroelastic import sweeps
    from tsaero.aeroelastic.system import build_system
    from tsaero.cases import ISOGAI
    from tsaero.problem import ProblemDefinition

    def no_crossing(section, mach):
        raise ValueError("isogai: the linear estimate found no flutter crossing; give vf and omega_ratio")

    monkeypatch.setattr(sweeps, "theodorsen_estimate", no_crossing)
    system = build_system(ISOGAI.section, ProblemDefinition.from_case(ISOGAI, 0.7, "tiny"), 3, np.radians(0.5))
    q, info = sweeps.cold_start(system, vf=1.3, omega_ratio=1.2)
    assert float(q.vf) == 1.3 and float(q.omega_ratio) == 1.2 and "no linear estimate" in info["method"]
    np.testing.assert_array_equal(np.asarray(q.plunge_b), 0.0)
    with pytest.raises(ValueError, match="omega_ratio"):
        sweeps.cold_start(system)


def test_solver_failures_reach_the_user_as_exit_status_1(monkeypatch, capsys, tmp_path):
    from tsaero import analyses
    from tsaero.cli import main
    from tsaero.solvers.solution import SolverError

    def fails(*args, **kwargs):
        raise SolverError("grid sequencing: the tiny level did not converge: line search failed", [])

    monkeypatch.setattr(analyses, "flutter", fails)
    assert main(["flutter", "--mach", "0.7", "--out", str(tmp_path / "f")]) == 1
    assert "did not converge: line search failed" in capsys.readouterr().err
