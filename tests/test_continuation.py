"""Pseudo-arclength continuation in Mach (issue 10: the Table 7.2 point M = 0.825 lies on the steep rise of V_f(M)):
the residual's Mach derivative against central differences, and the continuation landing on the fixed-Mach
solution where that one converges too (tiny mesh, Thomas section, 0.1°, n = 3)."""
import jax.numpy as jnp
import numpy as np
import pytest

from tsaero.aeroelastic import continuation
from tsaero.aeroelastic.continuation import _jvp_m, _residual_m, branch_points, mach_arclength, with_mach
from tsaero.aeroelastic.newton import CoupledNewtonKrylov, coupled_residual
from tsaero.aeroelastic.sweeps import arclength_rescue, check_arclength_options, flutter_boundary
from tsaero.aeroelastic.system import build_system, initial_state
from tsaero.cases import THOMAS_LCO
from tsaero.problem import ProblemDefinition


def _system(mach):
    return build_system(THOMAS_LCO.section, ProblemDefinition.from_case(THOMAS_LCO, mach, "tiny"), 3, np.radians(0.1))


def test_with_mach_changes_only_the_mach_number_and_its_residual_derivative_matches_fd():
    s = _system(0.80)
    s2 = with_mach(s, 0.81)
    assert s2.mach == 0.81 and s.mach == 0.80 and s2.flow.grid is s.flow.grid
    fl = CoupledNewtonKrylov().problem(s).fl
    q = initial_state(s, 0.7, 0.65, 0.1 + 0.2j)
    x = fl.flatten(q._replace(flow=q.flow * (1 + 0.01 * np.random.default_rng(0).standard_normal(q.flow.shape))))
    # the replaced system is the one `at` would build: the same residual
    r_at = np.asarray(coupled_residual(s.at(mach=0.81), x, s.flow.nodes0))
    assert np.allclose(np.asarray(_residual_m(s, x, jnp.float64(0.81), s.flow.nodes0)), r_at, rtol=0, atol=1e-13)
    zero = jnp.zeros_like(x)
    d = np.asarray(_jvp_m(s, x, jnp.float64(0.80), zero, jnp.float64(1.0), s.flow.nodes0))
    h = 1e-6
    fd = (np.asarray(_residual_m(s, x, jnp.float64(0.80 + h), s.flow.nodes0))
          - np.asarray(_residual_m(s, x, jnp.float64(0.80 - h), s.flow.nodes0))) / (2 * h)
    assert np.linalg.norm(d) > 1e-3  # the far field, the load factor and the reduced frequency all carry M
    assert np.linalg.norm(d - fd) <= 1e-6 * np.linalg.norm(d)


@pytest.mark.slow  # two sweep points (cold start through the Mach continuation on tiny), continuation, one solve
def test_arclength_continuation_lands_on_the_fixed_mach_solution():
    solver = CoupledNewtonKrylov(rtol=1e-10)
    recs = flutter_boundary(_system(0.80), [0.80, 0.805, 0.81], solver, warm_start="single")
    assert all(r["converged"] for r in recs)
    pts = branch_points(recs)[:2]
    sol, rec = mach_arclength(_system(0.81), pts, 0.81, solver, ds=0.3)
    assert sol.converged, sol.message
    assert len(rec["points"]) >= 3 and not rec["folds"]
    # the continuation's point at 0.81 is the fixed-Mach sweep's (warm-started from 0.805), to solver accuracy
    assert float(sol.value.vf) == pytest.approx(recs[2]["vf"], rel=1e-9)
    assert float(sol.value.omega_ratio) == pytest.approx(recs[2]["omega_ratio"], rel=1e-9)
    # correctors cut to two line-search steps fail and are rerun pseudo-transient: the same point
    sol2, rec2 = mach_arclength(_system(0.81), pts, 0.81, solver, ds=0.3, corrector_steps=2, ptc_cfl=1e3)
    assert sol2.converged and float(sol2.value.vf) == pytest.approx(recs[2]["vf"], rel=1e-9)
    with pytest.raises(ValueError, match="points"):
        mach_arclength(_system(0.80), pts, 0.80, solver)


def test_arclength_step_controls_are_checked_and_reach_the_continuation(monkeypatch):
    with pytest.raises(ValueError, match="unknown option"):
        check_arclength_options(dict(step=0.1))
    with pytest.raises(ValueError, match="arclength.ds_min"):
        check_arclength_options(dict(ds_min=-1.0))
    with pytest.raises(ValueError, match="arclength.ds_max: must be ≥ the first step"):
        check_arclength_options(dict(ds=1.0, ds_max=0.5))
    assert check_arclength_options(dict(ds=0.1, ds_min=None, max_points=5)) == dict(ds=0.1, max_points=5)
    seen = {}

    def stop(system, points, target, solver, progress=None, **options):
        seen.update(options, points=[m for m, _ in points], target=target)
        raise continuation.ContinuationError("stopped", [], dict(points=[], folds=[], rejected=[]))

    monkeypatch.setattr(continuation, "mach_arclength", stop)
    records = [dict(mach=m, converged=c, state=f"q{m}") for m, c in ((0.78, True), (0.79, True), (0.80, False))]
    sol, info = arclength_rescue(records, _system(0.80), None, options=dict(ds=0.1, max_points=5))
    assert sol is None and "failed" in info["method"]
    assert seen == dict(ds=0.1, max_points=5, points=[0.78, 0.79], target=0.80)
