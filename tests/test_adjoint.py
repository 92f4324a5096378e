"""The coupled adjoint (issue 10, item 2, first part): dV_f/dx and d(mean C_l)/dx on the tiny mesh against
central finite differences of converged coupled solves, through the FFD → warp chain."""
import jax
import numpy as np
import pytest

import tsaero
from tsaero.aeroelastic.adjoint import coupled_adjoint, design_gradient
from tsaero.aeroelastic.newton import CoupledNewtonKrylov
from tsaero.aeroelastic.system import build_system
from tsaero.cases import ISOGAI
from tsaero.geometry.ffd import FFDBox
from tsaero.mesh.warp import DesignGrid
from tsaero.problem import ProblemDefinition


@pytest.fixture(scope="module")
def point():
    system = build_system(ISOGAI.section, ProblemDefinition.from_case(ISOGAI, 0.6, "tiny"), 3, np.radians(0.5))
    r = tsaero.flutter(ISOGAI, mach=0.6, mesh="tiny")
    assert r.converged
    solver = CoupledNewtonKrylov(rtol=1e-12)
    return system, solver, r.solution


def test_adjoint_matvec_is_the_transpose_of_the_jvp(point):
    system, solver, q = point
    prob = solver.problem(system)
    x = np.asarray(prob.fl.flatten(q))
    F = lambda y: prob.fl.flatten(system.residual(prob.fl.unflatten(y)))  # noqa: E731
    v, w = (np.random.default_rng(k).standard_normal(x.size) for k in (0, 1))
    Jv = np.asarray(jax.jit(lambda a, b: jax.jvp(F, (a,), (b,))[1])(x, v))
    JTw = np.asarray(jax.jit(lambda a, b: jax.vjp(F, a)[1](b)[0])(x, w))
    assert abs(w @ Jv - JTw @ v) < 1e-10 * abs(w @ Jv)


def test_design_gradients_match_finite_differences(point):
    system, solver, q = point
    box = FFDBox(n_chord=3)
    grid = DesignGrid(system.flow.grid.nodes, box, pivot_x=system.section.pivot_x)
    d0 = np.zeros(box.n_design)
    prob = solver.problem(system)  # one problem for all solves: the grid nodes are an argument, nothing retraces
    prob.nodes0 = grid.nodes(d0, 0.0)
    x = prob.fl.flatten(q)
    adj = coupled_adjoint(prob, x, ("vf", "cl_mean"))
    for name in ("vf", "cl_mean"):
        assert adj[name]["converged"] and adj[name]["residual"] <= 1e-8, adj[name]["residual"]
    g = {name: design_gradient(adj[name]["d_nodes0"], grid, d0, 0.0) for name in ("vf", "cl_mean")}
    # one direction in (FFD y of two points, Δα): the FD of converged coupled solves on the perturbed grids
    dv, da = np.zeros(box.n_design), 0.7
    dv[[1, 4]] = [1.0, -0.5]
    vals = {}
    for sgn in (1, -1):
        prob.nodes0 = grid.nodes(d0 + sgn * 1e-5 * dv, sgn * 1e-5 * da)
        sol = solver.solve(prob, q)
        assert sol.converged, sol.message
        vals[sgn] = (float(sol.value.vf), float(np.mean(np.asarray(system.loads(sol.value, prob.nodes0))[:, 0])))
    for k, name in enumerate(("vf", "cl_mean")):
        fd = (vals[1][k] - vals[-1][k]) / 2e-5
        ad = float(g[name][0] @ dv + g[name][1] * da)
        # measured: 1e-7 … 6e-7 per FFD variable and Δα at this step (the FD error falls 100× per decade)
        assert abs(ad - fd) <= 1e-5 * abs(fd), (name, ad, fd)
