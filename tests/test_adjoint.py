"""The coupled adjoint (issue 10): dV_f/dx and d(mean C_l)/dx on the tiny mesh against central finite differences
of converged coupled solves through the FFD → warp chain (the `adjoint` analysis, Table 7.2 layout), the adjoint
matvec as the transpose of the jvp, and the OpenMDAO component's totals against OpenMDAO's own FD."""
import json

import jax.numpy as jnp
import numpy as np
import pytest

import tsaero
from tsaero.aeroelastic.design import LCODesign
from tsaero.aeroelastic.newton import CoupledNewtonKrylov
from tsaero.aeroelastic.system import build_system
from tsaero.cases import ISOGAI
from tsaero.geometry.ffd import FFDBox
from tsaero.problem import ProblemDefinition


@pytest.fixture(scope="module")
def adjoint_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("adjoint")
    r = tsaero.adjoint("isogai", mach=0.6, mesh="tiny", amplitude_deg=0.5, ffd=4, functions="vf,cl_mean",
                       verify_fd=[1e-5], out=out)
    return r, out


def test_adjoint_gradients_match_finite_differences(adjoint_run):
    r, out = adjoint_run
    assert r.converged, r.message
    for name in ("vf", "cl_mean"):
        a = r["adjoint"][name]
        assert a["converged"] and a["residual"] <= 1e-8, a
        rows = r["fd_check"]["rows"][name]
        assert [row["variable"] for row in rows] == ["ffd_1", "ffd_2", "ffd_3", "ffd_4", "alpha_deg"]
        # measured at h = 1e-5: V_f 7e-8 … 1.5e-6 (the angle), mean C_l ≤ 7e-9
        for row in rows:
            assert row["relative_error"] <= 1e-5, (name, row)
    saved = json.loads((out / "summary.json").read_text())
    assert saved["fd_check"]["max_relative_error"] == pytest.approx(r["fd_check"]["max_relative_error"])
    for f in ("gradients.csv", "adjoint_history.csv", "adjoint_convergence.png"):
        assert (out / f).stat().st_size > 0


def test_adjoint_matvec_is_the_transpose_of_the_jvp(adjoint_run):
    # the FD check above fails too if the vjp is not the jvp's transpose; this isolates the adjoint's stored
    # linearization (the Roe flux's per-face Jacobians) against the jvp and against the plain recomputing vjp
    q = adjoint_run[0].solution
    system = build_system(ISOGAI.section, ProblemDefinition.from_case(ISOGAI, 0.6, "tiny"), 3, np.radians(0.5))
    prob = CoupledNewtonKrylov().problem(system)
    x = np.asarray(prob.fl.flatten(q))
    v, w = (np.random.default_rng(k).standard_normal(x.size) for k in (0, 1))
    Jv = np.asarray(prob._residual_jvp(jnp.asarray(x), jnp.asarray(v), prob.nodes0)[1])
    JTw = prob.transpose_linearize(x)(w)
    assert abs(w @ Jv - JTw @ v) < 1e-10 * abs(w @ Jv)
    assert np.allclose(JTw, np.asarray(prob._vjp(jnp.asarray(x), jnp.asarray(w), prob.nodes0)), rtol=1e-12,
                       atol=1e-13 * np.abs(JTw).max())


def test_openmdao_component_totals_match_fd(adjoint_run):
    om = pytest.importorskip("openmdao.api")
    from tsaero.mdao import LCOComponent

    system = build_system(ISOGAI.section, ProblemDefinition.from_case(ISOGAI, 0.6, "tiny"), 3, np.radians(0.5))
    design = LCODesign(system, FFDBox(n_chord=2), CoupledNewtonKrylov(rtol=1e-12))
    p = om.Problem(reports=False)
    p.model.add_subsystem("lco", LCOComponent(design=design, start=adjoint_run[0].solution), promotes=["*"])
    p.model.add_design_var("shape", lower=-0.01, upper=0.01)
    p.model.add_design_var("dalpha", lower=-1.0, upper=1.0)
    p.model.add_objective("vf", scaler=-1.0)
    p.model.add_constraint("cl_mean", equals=0.0)
    p.model.add_constraint("area", lower=0.0)
    p.setup(force_alloc_complex=False)
    p.run_model()
    assert p.get_val("vf")[0] == pytest.approx(adjoint_run[0]["functions_values"]["vf"], rel=1e-9)
    data = p.check_totals(method="fd", form="central", step=1e-5, out_stream=None)
    assert len(data) == 6  # (V_f, C̄_l, S) × (shape, Δα)
    for key, d in data.items():
        J, J_fd = np.asarray(d["J_rev"]), np.asarray(d["J_fd"])
        err = np.max(np.abs(J - J_fd)) / max(np.max(np.abs(J_fd)), 1e-12)
        assert err <= 1e-4, (key, J, J_fd)


def test_adjoint_gradients_do_not_depend_on_the_flow_block(adjoint_run):
    """The design analysis with the "full" flow block (`optimize --flow-block full`) reaches the same point, and its
    adjoint (the transposed full block as preconditioner) the same gradients as the spectral block's, to the
    solver tolerances: the preconditioner changes the iterations, not the answer."""
    from tsaero.analyses.aeroelastic import LCO_FULL_BLOCK, coupled_solver

    r = adjoint_run[0]
    system = build_system(ISOGAI.section, ProblemDefinition.from_case(ISOGAI, 0.6, "tiny"), 3, np.radians(0.5))
    x = np.array([0.002, -0.001, 0.001, 0.0005, 0.2])
    grads = {}
    for block, settings in (("spectral", {}), ("full", LCO_FULL_BLOCK)):
        design = LCODesign(system, FFDBox(n_chord=2), coupled_solver(rtol=1e-12, flow_block=block, **settings))
        q, _ = design.solve(x, r.solution)
        grads[block] = (float(q.vf), design.gradients(x, q, ("vf", "cl_mean"))[0])
    assert grads["full"][0] == pytest.approx(grads["spectral"][0], rel=1e-9)
    for name in ("vf", "cl_mean"):
        g_full, g_spec = grads["full"][1][name], grads["spectral"][1][name]
        assert np.linalg.norm(g_full - g_spec) <= 1e-6 * np.linalg.norm(g_spec), name
