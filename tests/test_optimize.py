"""The optimizer (issue 10, item 4): the move-limit SLSQP on a problem with a known KKT point and an injected
analysis failure, and the LCO-speed optimization on the tiny mesh with a failure injected in its loop and a resume."""
import dataclasses
import json

import numpy as np
import pytest

import tsaero
from tsaero.analyses.design import TRIM_CL_TOL
from tsaero.solvers.optimize import EvaluationFailed, move_limit_slsqp


def test_move_limit_slsqp_reaches_the_kkt_point_past_a_failed_analysis():
    failed = []

    def evaluate(x, gradients):
        if 0.2 < x[0] < 0.5 and not failed:
            failed.append(x)
            raise EvaluationFailed("injected")
        out = dict(f=(x[0] - 1) ** 2 + 2 * (x[1] - 0.5) ** 2 + x[2] ** 2, c_eq=[x[0] + x[1] - 1.2],
                   c_ineq=[1.0 - x[2] - x[0]])
        if gradients:
            out.update(df=np.array([2 * (x[0] - 1), 4 * (x[1] - 0.5), 2 * x[2]]), dc_eq=[[1, 1, 0]], dc_ineq=[[-1, 0, -1]])
        return out

    r = move_limit_slsqp(evaluate, [0, 0, 0.5], [-1] * 3, [2] * 3, move=0.1, max_move=0.5, ftol=1e-12)
    # min (x−1)² + 2(y−½)² + z² s.t. x + y = 1.2: x = 2y → (0.8, 0.4, 0)
    assert r.converged, r.message
    assert np.allclose(r.x, [0.8, 0.4, 0.0], atol=1e-5)
    assert len(failed) == 1 and len(r.failures) == 1
    assert r.failures[0]["x"] == np.round(failed[0], 11).tolist() and r.failures[0]["analysis_time_s"] >= 0.0
    assert any(p["move_limit_active"] for p in r.passes)


def test_move_limit_slsqp_interrupted_returns_the_last_accepted_design():
    calls, accepted = [], []

    def evaluate(x, gradients):
        calls.append(x)
        if len(calls) == 6:
            raise KeyboardInterrupt
        out = dict(f=float(np.sum((x - 1.0) ** 2)), c_eq=[], c_ineq=[])
        return dict(out, df=2 * (x - 1.0), dc_eq=np.zeros((0, 2)), dc_ineq=np.zeros((0, 2))) if gradients else out

    r = move_limit_slsqp(evaluate, [0.0, 0.0], [-2] * 2, [2] * 2, move=0.1, max_move=0.1,
                         on_accept=lambda a: accepted.append(a["x"].copy()))
    assert not r.converged and r.message.startswith("interrupted in pass")
    assert accepted and np.array_equal(r.x, accepted[-1]) and np.all(r.x > 0.0)  # moved, then stopped


@pytest.mark.slow
def test_max_vf_on_tiny_survives_an_injected_failure_and_resumes(tmp_path):
    out = tmp_path / "opt"
    kw = dict(mach=0.6, alpha_deg=2.0, amplitude_deg=0.5, mesh="tiny", ffd=8, cl_target=0.06, move=0.2, out=out)
    said = []
    r = tsaero.optimize("max-vf", "isogai", max_passes=3, inject_failure_at=3, progress=said.append, trim=True, **kw)
    s = r.summary
    # the baseline's C̄_l (0.0553) is off the target: the angle alone trims it before the first pass
    trimmed = [m for m in said if "lift trim" in m]
    assert trimmed and abs(float(trimmed[0].split("target")[1])) <= TRIM_CL_TOL
    assert s["lift_trim"]["analyses"] >= 1 and abs(s["lift_trim"]["cl_mean"] - kw["cl_target"]) <= TRIM_CL_TOL
    assert s["vf_ratio_lift_matched"] == pytest.approx(s["optimized"]["vf"] / s["lift_trim"]["vf"], rel=1e-12)
    assert {"baseline C̄_l", "V_f optimized / lift-matched baseline"} <= {c["quantity"] for c in s["comparison"]}
    assert len(s["failures"]) == 1 and "injected" in s["failures"][0]["message"]
    fail = s["failures"][0]  # the failed design, in the optimizer's scaling and in chords / degrees
    assert np.allclose(fail["design_x"], np.asarray(fail["x"]) * np.r_[np.full(len(fail["x"]) - 1, 0.01), 1.0])
    assert s["optimized"]["vf"] > s["baseline"]["vf"]
    assert s["max_ineq_violation"] <= 1e-8
    for f in ("summary.json", "history.csv", "history.png", "geometry.png", "cp_instances.png", "optimized_grid.vts"):
        assert (out / f).stat().st_size > 0
    saved = json.loads((tmp_path / "opt.checkpoint" / "accepted.json").read_text())
    # `lco --design --start-from`: the optimized section's LCO at the design amplitude is the optimizer's V_f (a lost
    # shape, lattice or angle would give another); a state of another grid is refused by name
    accepted = tmp_path / "opt.checkpoint" / "accepted_state.npz"
    curve = tsaero.lco("isogai", 0.6, (kw["amplitude_deg"],), (1, 2), "tiny", design=out, start_from=accepted)
    point = curve.summary["curves"]["1"][0]
    assert point["converged"] and point["vf"] == pytest.approx(s["optimized"]["vf"], rel=1e-6)
    # the optimum's harmonic check (n + 2 = 5 instances) is that LCO curve's H = 2 point
    check = s["harmonic_check"]
    assert check["converged"] and check["instances"] == 5 and check["vf_n"] == s["optimized"]["vf"]
    assert check["vf"] == pytest.approx(curve.summary["curves"]["2"][0]["vf"], rel=1e-6)
    assert check["omega_ratio"] == pytest.approx(curve.summary["curves"]["2"][0]["omega_ratio"], rel=1e-6)
    # … and its ratio is to the baseline's V_f with the same 5 instances (the baseline's own LCO at 0.5°)
    base5 = tsaero.lco("isogai", 0.6, (kw["amplitude_deg"],), (2,), "tiny", start_from=tmp_path / "opt.checkpoint" /
                       "baseline_state.npz", design=zero_design(out, tmp_path))
    assert check["vf_baseline"] == pytest.approx(base5.summary["curves"]["2"][0]["vf"], rel=1e-6)
    assert check["vf_ratio"] == pytest.approx(check["vf"] / check["vf_baseline"], rel=1e-12)
    assert any(c["quantity"] == "V_f optimized / baseline, n = 5" for c in s["comparison"])
    assert check["truncated"] == (abs(check["vf"] / check["vf_n"] - 1) > 0.01)
    assert curve.summary["design"]["ffd_lattice"] == "body-fitted"
    assert curve.summary["alpha_mean_deg"] == pytest.approx(json.loads((out / "design.json").read_text())["alpha_mean_deg"])
    with pytest.raises(ValueError, match="start_from: the state's flow has cells"):
        tsaero.lco("isogai", 0.6, (0.5,), (1,), "coarse", design=out, start_from=accepted)
    with pytest.raises(ValueError, match="cl_target"):  # another optimization's checkpoint is not resumed
        tsaero.optimize("max-vf", "isogai", max_passes=1, resume=True, **dict(kw, cl_target=0.1))
    r2 = tsaero.optimize("max-vf", "isogai", max_passes=1, resume=True, check_harmonics=False, **kw)
    assert r2["harmonic_check"] is None
    assert r2["passes"][0]["pass_"] == saved["pass"] + 1
    assert r2["optimized"]["vf"] >= s["optimized"]["vf"] - 1e-9
    # the totals of both runs (the first counted to its last accepted design), and every run's records
    tot = r2["all_runs"]
    assert tot["runs"] == 2 and r2["analyses"] < tot["analyses"] <= s["analyses"] + r2["analyses"]
    assert tot["wall_time_s"] - r2["wall_time_s"] == pytest.approx(saved["totals"]["wall_time_s"], rel=1e-9)
    assert 0 < saved["totals"]["wall_time_s"] <= s["wall_time_s"]
    rows = (out / "history.csv").read_text().splitlines()[1:]
    assert len(rows) > r2["analyses"] and [int(float(r.split(",")[0])) for r in rows] == list(range(1, len(rows) + 1))
    # stopped before any design was accepted: the saved baseline state, not a new baseline flutter analysis
    (tmp_path / "opt.checkpoint" / "accepted.json").unlink()
    baseline_written = (tmp_path / "opt.checkpoint" / "baseline_state.npz").stat().st_mtime_ns
    said = []
    r3 = tsaero.optimize("max-vf", "isogai", max_passes=1, resume=True, progress=said.append, check_harmonics=False,
                         **kw)
    assert any("resuming from the baseline state" in m for m in said)
    assert not any(m.startswith("M = ") for m in said)  # the baseline `flutter` analysis prints its Mach number
    assert abs(r3["baseline"]["vf"] - s["baseline"]["vf"]) <= 1e-9
    assert (tmp_path / "opt.checkpoint" / "baseline_state.npz").stat().st_mtime_ns == baseline_written  # read, not rewritten


@pytest.mark.slow  # a tiny baseline and five short coupled solves: ~60 s on a shared core
def test_design_analysis_falls_back_to_pseudo_transient_and_design_continuation():
    import dataclasses

    from tsaero.aeroelastic.design import DesignFailure, LCODesign
    from tsaero.aeroelastic.newton import CoupledNewtonKrylov
    from tsaero.analyses.aeroelastic import _system
    from tsaero.cases import ISOGAI
    from tsaero.geometry.ffd import FFDBox

    base = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5)
    design = LCODesign(_system(ISOGAI, 0.6, "tiny", 3, 0.5), FFDBox(n_chord=2), CoupledNewtonKrylov(rtol=1e-10))
    x0 = np.zeros(design.n_vars)
    q0, _ = design.solve(x0, base.solution)
    x = np.r_[0.01, -0.01, 0.01, 0.01, 1.0]  # the design-box corner of Table 7.3 and 1°
    ref, info_ref = design.solve(x, q0, direct_steps=40)  # the move in one line-search solve, given enough steps
    assert info_ref["method"] == "coupled" and info_ref["newton_steps"] > 2
    # one line-search step cannot reach it: the pseudo-transient solve does, to the same point
    q, info = design.solve(x, q0, direct_steps=1)
    assert info["method"] == "coupled, then pseudo-transient", info["method"]
    assert float(q.vf) == pytest.approx(float(ref.vf), rel=1e-9)
    # from then on a design starts with the pseudo-transient solve, not the line search that failed
    assert design.pseudo_transient_first
    q, info = design.solve(x, q0, direct_steps=1)
    assert info["method"] == "pseudo-transient", info["method"]
    assert float(q.vf) == pytest.approx(float(ref.vf), rel=1e-9)
    # with every solve cut short (four steps; the pseudo-transient one ≈ Newton from CFL 1e8), only the substeps
    # along the line from x0 get there (measured: 2 and 4 substeps fail, 8 converge) …
    design.solver = dataclasses.replace(design.solver, max_steps=3)
    kw = dict(direct_steps=4, ptc_steps=4, ptc_cfl=1e8, substeps=(2, 4, 8))
    with pytest.raises(DesignFailure):  # … so without start_x the analysis fails (and says so)
        design.solve(x, q0, **kw)
    # a step budget below what the continuation needs ends the chain there, every stage counted
    spent, direct = [], design._direct

    def counted(*a, **k):
        sol = direct(*a, **k)
        spent.append(sol.stats["steps"])
        return sol

    design._direct = counted
    with pytest.raises(DesignFailure, match="budget of 13 Newton steps spent"):
        design.solve(x, q0, start_x=x0, max_newton_steps=13, **kw)
    assert sum(spent) <= 13 and len(spent) >= 3, spent
    design._direct = direct
    q, info = design.solve(x, q0, start_x=x0, **kw)
    assert "continuation in the design" in info["method"] and info["substeps"][-1]["converged"], info
    assert float(q.vf) == pytest.approx(float(ref.vf), rel=1e-9)
    assert float(q.omega_ratio) == pytest.approx(float(ref.omega_ratio), rel=1e-9)


def test_a_checkpoint_of_the_box_lattice_is_not_resumed_with_the_body_fitted_one(tmp_path):
    """Checkpoints written before the lattice was a setting have no ``ffd_lattice``: they were box runs, and
    resuming one with the (default) body-fitted lattice would continue its designs on another shape basis."""
    from tsaero.analyses.design import _check_checkpoint_settings

    (tmp_path / "settings.json").write_text(json.dumps(dict(problem="max-vf", mesh="medium", ffd=16)))
    _check_checkpoint_settings(tmp_path, dict(problem="max-vf", mesh="medium", ffd=16, ffd_lattice="box"))
    with pytest.raises(ValueError, match="ffd_lattice"):
        _check_checkpoint_settings(tmp_path, dict(problem="max-vf", mesh="medium", ffd=16, ffd_lattice="body-fitted"))


def test_start_design_states_are_prolonged_to_this_grid(tmp_path):
    """A start design's saved optimum (optimized_state.npz of a coarser grid) becomes the first analysis's start
    on this grid by the nested prolongation, its branch state too (else the optimum's state resampled at the
    branch's amplitude); a state of another instance count or of a finer grid is not used."""
    from tsaero.aeroelastic.motion import magnitude_phase
    from tsaero.aeroelastic.sweeps import prolong_state, save_state
    from tsaero.aeroelastic.system import AeroelasticState
    from tsaero.analyses.aeroelastic import _system
    from tsaero.analyses.design import _start_design_states
    from tsaero.cases import ISOGAI

    tiny, coarse = (_system(ISOGAI, 0.6, mesh, 3, 1.0) for mesh in ("tiny", "coarse"))
    rng = np.random.default_rng(0)
    alpha = np.radians(1.0) * np.cos(2 * np.pi * np.arange(3) / 3)
    q = AeroelasticState(np.array(0.7), np.array(0.9), 0.1 * alpha, alpha, rng.standard_normal(tiny.flow.shape))
    save_state(tmp_path / "optimized_state.npz", q)
    q1, qb = _start_design_states(tmp_path, coarse)
    assert q1.flow.shape == coarse.flow.shape and qb is None
    assert np.array_equal(q1.flow, prolong_state(q).flow) and float(q1.vf) == 0.7
    q2, qb = _start_design_states(tmp_path / "design.json", coarse, coarse.at(amplitude=np.radians(1.25)))
    assert np.array_equal(q2.flow, q1.flow) and float(magnitude_phase(qb.alpha)[0]) == pytest.approx(np.radians(1.25))
    tmp_path.with_suffix(".checkpoint").mkdir()
    save_state(tmp_path.with_suffix(".checkpoint") / "accepted_branch_state.npz", q._replace(vf=np.array(0.8)))
    _, qb = _start_design_states(tmp_path, coarse, coarse.at(amplitude=np.radians(1.25)))
    assert float(qb.vf) == 0.8 and qb.flow.shape == coarse.flow.shape
    assert _start_design_states(tmp_path, _system(ISOGAI, 0.6, "coarse", 5, 1.0)) == (None, None)
    save_state(tmp_path / "optimized_state.npz", q1)
    assert _start_design_states(tmp_path, tiny) == (None, None)
    assert _start_design_states(tmp_path / "elsewhere", tiny) == (None, None)
    with pytest.raises(ValueError, match="flow_block"):  # named before the baseline's analysis
        tsaero.optimize("max-vf", "isogai", mach=0.6, mesh="tiny", ffd=8, flow_block="mean")


def test_design_analyses_factor_the_flow_block_in_double_precision_with_either_block(monkeypatch):
    """optimize's design analyses ask for double-precision flow factors (single failed analyses of a coarse max-vf
    run that double converged), also with the "full" block, whose LCO-curve settings carry single precision."""
    import tsaero.analyses.design as design_module

    asked, original = [], design_module.coupled_solver
    monkeypatch.setattr(design_module, "coupled_solver", lambda **kw: asked.append(kw) or original(**kw))
    r = tsaero.optimize("max-vf", "isogai", mach=0.6, mesh="tiny", ffd=8, max_passes=1, check_harmonics=False,
                        flow_block="full")
    assert r["flow_block"] == "full" and r["analyses"] >= 2
    assert asked and all(kw["flow_precision"] == "double" and kw["flow_block"] == "full" for kw in asked), asked


def test_design_solves_with_more_harmonics_cap_the_forcing_term(monkeypatch):
    """The optimizer's harmonic check and `lco --design` with n ≥ 5 cap the Eisenstat–Walker forcing term at
    DESIGN_HARMONIC_FORCING_MAX (the medium n = 5 solve of the coarse optimum stalled with 0.5 and converged with
    0.1); an n = 3 curve of the same design keeps the default."""
    from pathlib import Path

    import tsaero.analyses.aeroelastic as aeroelastic_module
    import tsaero.analyses.design as design_module
    from tsaero.aeroelastic.newton import CoupledNewtonKrylov
    from tsaero.analyses.aeroelastic import DESIGN_HARMONIC_FORCING_MAX

    class Stop(Exception):
        pass

    def check(*args, **kw):
        raise Stop(args[8])  # the solver

    monkeypatch.setattr(design_module, "harmonic_check", check)
    with pytest.raises(Stop) as stop:
        tsaero.optimize("max-vf", "isogai", mach=0.6, mesh="tiny", ffd=8, max_passes=1)
    assert stop.value.args[0].forcing_max == DESIGN_HARMONIC_FORCING_MAX < CoupledNewtonKrylov().forcing_max
    asked, original = [], aeroelastic_module.coupled_solver

    def solver(*args, **kw):
        asked.append(kw)
        if len(asked) == 2:
            raise Stop()
        return original(*args, **kw)

    monkeypatch.setattr(aeroelastic_module, "coupled_solver", solver)
    design = Path(__file__).parents[1] / "benchmarks/aeroelastic/designs/isogai_m085_maxvf_supercritical_coarse.json"
    with pytest.raises(Stop):
        tsaero.lco("isogai", mach=0.85, amplitudes_deg=(1.0,), harmonics=(1, 2), mesh="tiny", design=design)
    assert "forcing_max" not in asked[0] and asked[1]["forcing_max"] == DESIGN_HARMONIC_FORCING_MAX


def test_start_design_is_read_in_this_runs_angle_and_lattice(tmp_path):
    """A coarse optimum as the medium run's start: Δα re-referred to this run's mean angle; a design of another
    lattice or point count, or outside the box, is refused by name before any analysis."""
    from tsaero.analyses.design import _start_design, ffd_box

    d = dict(alpha_mean_deg=3.0, ffd_points=8, tie_edges=True, ffd_lattice="body-fitted",
             displacements=[0.01, -0.01, 0.002, 0.0, -0.003, 0.004], dalpha_deg=1.5)
    (tmp_path / "design.json").write_text(json.dumps(d))
    box = ffd_box(8, tie_edges=True, lattice="body-fitted")
    x = _start_design(tmp_path, box, 8, alpha_mean_deg=3.5)
    np.testing.assert_allclose(x, d["displacements"] + [1.0], rtol=0, atol=1e-15)  # 3.0 + 1.5 = 3.5 + 1.0
    with pytest.raises(ValueError, match=r"start_design: .* \(body-fitted, edges tied\); this run has 8 \(box"):
        _start_design(tmp_path, ffd_box(8, tie_edges=True, lattice="box"), 8, 3.5)
    (tmp_path / "design.json").write_text(json.dumps(dict(d, dalpha_deg=8.0)))
    with pytest.raises(ValueError, match="outside the design box"):
        _start_design(tmp_path, box, 8, 3.5)
    (tmp_path / "design.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="start_design: a run from a given design does not trim"):
        tsaero.optimize("max-vf", "isogai", mach=0.6, mesh="tiny", ffd=8, start_design=tmp_path, trim=True)


def test_the_stored_coarse_optimum_is_a_start_design_of_the_max_vf_set_up():
    """benchmarks/aeroelastic/designs/: the coarse supercritical max-vf optimum (the medium run's start) reads as
    a design of the Table 7.3 lattice inside the box, at its own angle (3.77° + 2.59°)."""
    from pathlib import Path

    from tsaero.analyses.design import _start_design, ffd_box

    path = Path(__file__).parents[1] / "benchmarks/aeroelastic/designs/isogai_m085_maxvf_supercritical_coarse.json"
    x = _start_design(path, ffd_box(16, tie_edges=True, lattice="body-fitted"), 16, alpha_mean_deg=3.77)
    assert x.shape == (15,) and np.abs(x[:-1]).max() <= 0.01 and 3.77 + x[-1] == pytest.approx(6.36055, abs=1e-5)
    # the medium run's last accepted pass of session 42 (its restart point where the run's folder is gone)
    x4 = _start_design(path.with_name("isogai_m085_maxvf_supercritical_medium_pass4.json"),
                       ffd_box(16, tie_edges=True, lattice="body-fitted"), 16, alpha_mean_deg=3.77)
    assert np.abs(x4[:-1]).max() <= 0.01 and 3.77 + x4[-1] == pytest.approx(6.66055, abs=1e-5)


def test_the_stored_medium_pass4_state_is_the_optimizers_root():
    """benchmarks/aeroelastic/designs/: the medium pass-4 design's n = 3, 1° state (reached in session 44 from the
    baseline by the design continuation) is a medium state with the V_f its design.json records."""
    from pathlib import Path

    from tsaero.aeroelastic.sweeps import load_state
    from tsaero.analyses.design import design_reference, design_root_check

    folder = Path(__file__).parents[1] / "benchmarks/aeroelastic/designs"
    q = load_state(folder / "isogai_m085_maxvf_supercritical_medium_pass4_state.npz")
    ref = design_reference(folder / "isogai_m085_maxvf_supercritical_medium_pass4.json")
    assert np.shape(q.flow) == (3, 4, 192, 64) and np.shape(q.alpha) == (3,)
    assert design_root_check(ref, 0.85, "medium", 1.0, 3, float(q.vf))["same_root"]


@pytest.mark.slow
def test_the_stored_medium_pass4_state_solves_its_designs_system():
    """The stored pass-4 state is a root of the medium system of that design (‖R‖ at the round-off floor)."""
    from pathlib import Path

    from tsaero.aeroelastic.newton import CoupledProblem
    from tsaero.aeroelastic.sweeps import load_state
    from tsaero.analyses.aeroelastic import _system
    from tsaero.analyses.design import design_case
    from tsaero.cases import ISOGAI

    folder = Path(__file__).parents[1] / "benchmarks/aeroelastic/designs"
    case, shape, _ = design_case(ISOGAI, folder / "isogai_m085_maxvf_supercritical_medium_pass4.json")
    problem = CoupledProblem(_system(case, 0.85, "medium", 3, 1.0, "euler", None, shape))
    q = load_state(folder / "isogai_m085_maxvf_supercritical_medium_pass4_state.npz")
    assert np.linalg.norm(problem.residual(problem.fl.flatten(q))) < 1e-12


def test_an_optimum_whose_vf_moves_with_one_more_harmonic_says_so():
    """The optimize message names the n + 2 V_f and the instances to use only when the check found it truncated."""
    from tsaero.analyses.design import _harmonic_warning

    moved = dict(truncated=True, vf=0.991076, instances=5, relative_difference=0.991076 / 1.051493 - 1)
    assert "0.991076 with n = 5 (-5.7% against n = 3)" in _harmonic_warning(moved, 3)
    assert "--instances 5" in _harmonic_warning(moved, 3)
    assert _harmonic_warning(dict(moved, truncated=False), 3) == "" and _harmonic_warning(None, 3) == ""


@pytest.mark.slow  # a tiny baseline at two amplitudes, a two-pass optimization and two FD analyses: ~90 s
def test_supercritical_constraint_is_the_branch_at_the_larger_amplitude(tmp_path):
    """`supercritical_deg`: every design also solved at the larger amplitude; V_f there − V_f at the design
    amplitude is a constraint ≥ 0 whose gradient (two adjoints) matches central differences, and the optimum's
    values are what `lco --design` gives at both amplitudes."""
    from tsaero.aeroelastic.design import LCODesign
    from tsaero.aeroelastic.newton import CoupledNewtonKrylov
    from tsaero.aeroelastic.sweeps import resampled_start
    from tsaero.analyses.aeroelastic import _system
    from tsaero.analyses.design import _Study
    from tsaero.cases import ISOGAI
    from tsaero.geometry.ffd import FFDBox

    base = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5)
    solver = CoupledNewtonKrylov(rtol=1e-11)
    design = LCODesign(_system(ISOGAI, 0.6, "tiny", 3, 0.5), FFDBox(n_chord=2), solver)
    branch = LCODesign(_system(ISOGAI, 0.6, "tiny", 3, 0.75), FFDBox(n_chord=2), solver)
    x0 = np.zeros(design.n_vars)
    q0, _ = design.solve(x0, base.solution)
    qb0, _ = branch.solve(x0, resampled_start(q0, 3, np.radians(0.75)))
    study = _Study(design, "max-vf", 0.06, q0, branch=branch, branch_start=qb0, branch_deg=0.75)
    z = np.r_[0.3, -0.2, 0.1, 0.2, 0.5]
    e = study(z, True)
    assert e["c_ineq"][-1] == pytest.approx(study.records[-1]["vf_branch"] - study.records[-1]["vf"], abs=1e-14)
    h = 1e-3
    for k in (0, 4):  # an FFD point and the angle
        dz = np.zeros_like(z)
        dz[k] = h
        fd = (study(z + dz, False)["c_ineq"][-1] - study(z - dz, False)["c_ineq"][-1]) / (2 * h)
        assert e["dc_ineq"][-1][k] == pytest.approx(fd, rel=2e-4, abs=1e-7), k

    out = tmp_path / "opt"
    r = tsaero.optimize("max-vf", "isogai", mach=0.6, alpha_deg=2.0, amplitude_deg=0.5, mesh="tiny", ffd=8,
                        cl_target=0.06, move=0.2, max_passes=2, out=out, check_harmonics=False,
                        supercritical_deg=0.75)
    sc = r["supercritical"]
    assert sc["amplitude_deg"] == 0.75 and sc["margin"] == pytest.approx(sc["vf_optimized"] - r["optimized"]["vf"])
    assert r["max_ineq_violation"] <= 1e-8
    header = (out / "history.csv").read_text().splitlines()[0]
    assert header.endswith("vf_branch")
    ck = tmp_path / "opt.checkpoint"
    for amp, vf, state in ((0.5, r["optimized"]["vf"], "accepted_state.npz"),
                           (0.75, sc["vf_optimized"], "accepted_branch_state.npz")):
        curve = tsaero.lco("isogai", 0.6, (amp,), (1,), "tiny", design=out, start_from=ck / state)
        assert curve.summary["curves"]["1"][0]["vf"] == pytest.approx(vf, rel=1e-6), amp


def test_move_limit_slsqp_returns_when_the_starting_design_fails():
    def evaluate(x, gradients):
        raise EvaluationFailed("adjoint did not converge (injected)")

    r = move_limit_slsqp(evaluate, [0.0, 0.0], [-1] * 2, [1] * 2)
    assert not r.converged and "starting design" in r.message and "injected" in r.message
    assert len(r.failures) == 1 and r.failures[0]["x"] == [0.0, 0.0] and not r.passes


def zero_design(out, folder):
    """The design.json of `out`'s baseline: its lattice and angle, every displacement zero."""
    d = json.loads((out / "design.json").read_text())
    d.update(displacements=[0.0] * len(d["displacements"]), dalpha_deg=0.0)
    path = folder / "baseline_design.json"
    path.write_text(json.dumps(d))
    return path


def test_flutter_of_an_optimized_section_is_the_design_analysis_point(tmp_path):
    """`flutter --design`: the point of a section given by a design.json (its shape on every level of the cold
    start, its angle) is the one `LCODesign` solves for that design from the baseline's state."""
    from tsaero.aeroelastic.design import LCODesign
    from tsaero.aeroelastic.newton import CoupledNewtonKrylov
    from tsaero.analyses.aeroelastic import _system
    from tsaero.cases import ISOGAI
    from tsaero.geometry.ffd import FFDBox

    disp = [0.004, -0.003, 0.002, 0.001]
    path = tmp_path / "design.json"
    path.write_text(json.dumps(dict(case="isogai", mach=0.6, mesh="tiny", alpha_mean_deg=1.0, ffd_points=4,
                                    tie_edges=False, ffd_lattice="box", displacements=disp, dalpha_deg=0.5)))
    r = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5, design=path)
    assert r["converged"] and r["design"]["displacements"] == disp and r["alpha_mean_deg"] == 1.0
    assert r["comparison"] == []  # the thesis's numbers are of the baseline section
    base = tsaero.flutter(dataclasses.replace(ISOGAI, alpha_mean_deg=1.0), mach=0.6, mesh="tiny", amplitude_deg=0.5)
    design = LCODesign(_system(dataclasses.replace(ISOGAI, alpha_mean_deg=1.0), 0.6, "tiny", 3, 0.5),
                       FFDBox(n_chord=2), CoupledNewtonKrylov(rtol=1e-11))
    q, _ = design.solve(np.r_[disp, 0.5], base.solution)
    assert r["vf"] == pytest.approx(float(q.vf), rel=1e-7) and abs(r["vf"] - base["vf"]) > 1e-4
    assert r["omega_ratio"] == pytest.approx(float(q.omega_ratio), rel=1e-7)
    assert "design_check" not in r.summary  # the file does not say the optimizer's set-up
    # a design.json that records the optimizer's point: another V_f at the same set-up is flagged as another root
    d = json.loads(path.read_text())
    path.write_text(json.dumps(dict(d, vf=1.5 * r["vf"], amplitude_deg=0.5, instances=3)))
    again = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5, design=path)
    check = again["design_check"]
    assert again["vf"] == pytest.approx(r["vf"], rel=1e-10)
    assert not check["same_root"] and check["relative_difference"] == pytest.approx(1.0 / 3.0, rel=1e-9)
    curve = tsaero.lco("isogai", mach=0.6, amplitudes_deg=(0.5,), harmonics=(1,), mesh="tiny", design=path,
                       start_from=again.solution)
    (point,) = curve["design_check"]
    assert point["harmonics"] == 1 and not point["same_root"]
    assert point["relative_difference"] == pytest.approx(1.0 / 3.0, rel=1e-7)


def test_design_root_check_compares_only_the_optimizers_own_set_up():
    """`design_root_check`: a point at the design's recorded (Mach, grid, amplitude, n) is the optimizer's root
    where V_f agrees to DESIGN_ROOT_RTOL; at another n or amplitude, or without a record, there is nothing to say."""
    from tsaero.analyses.design import DESIGN_ROOT_RTOL, design_root_check

    ref = dict(vf=1.2106469571075, mach=0.85, mesh="medium", amplitude_deg=1.0, instances=3)
    same = design_root_check(ref, 0.85, "medium", 1.0, 3, 1.2106469571064)
    assert same["same_root"] and same["relative_difference"] < 1e-11
    other = design_root_check(ref, 0.85, "medium", 1.0, 3, 0.5580)
    assert not other["same_root"] and other["relative_difference"] > 0.5
    assert not design_root_check(ref, 0.85, "medium", 1.0, 3, 1.2106469571075 * (1 + 2 * DESIGN_ROOT_RTOL))["same_root"]
    assert design_root_check(ref, 0.85, "medium", 1.0, 5, 1.068) is None
    assert design_root_check(ref, 0.85, "coarse", 1.0, 3, 1.186) is None
    assert design_root_check(ref, 0.85, "medium", 1.25, 3, 1.2) is None
    assert design_root_check(None, 0.85, "medium", 1.0, 3, 1.2) is None


def test_flutter_of_a_design_whose_cold_start_fails_continues_from_the_baseline(tmp_path, monkeypatch):
    """Where the cold start of an optimized section fails on a coarser level, `flutter --design` solves the
    baseline section's point and carries it to the design by the design continuation: the same point as the
    shaped cold start gives (the injected failure stands in for the tiny level the coarse max-vf optimum failed)."""
    from tsaero.analyses import aeroelastic
    from tsaero.solvers.solution import SolverError

    disp = [0.004, -0.003, 0.002, 0.001]
    path = tmp_path / "design.json"
    path.write_text(json.dumps(dict(case="isogai", mach=0.6, mesh="tiny", alpha_mean_deg=1.0, ffd_points=4,
                                    tie_edges=False, ffd_lattice="box", displacements=disp, dalpha_deg=0.5)))
    shaped = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5, design=path)
    cold = aeroelastic.first_start

    def failing(system, *args, **kwargs):
        if system.definition.shape is not None:
            raise SolverError("grid sequencing: the tiny level did not converge (injected)", [])
        return cold(system, *args, **kwargs)

    monkeypatch.setattr(aeroelastic, "first_start", failing)
    r = tsaero.flutter("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5, design=path)
    assert r["converged"] and "design continuation" in r["point"]["start"]["method"]
    assert r["vf"] == pytest.approx(shaped["vf"], rel=1e-7)
    assert r["omega_ratio"] == pytest.approx(shaped["omega_ratio"], rel=1e-7)
