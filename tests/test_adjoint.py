"""The coupled adjoint (issue 10, item 2, first part): dV_f/dx and d(mean C_l)/dx on the tiny mesh against
central finite differences of converged coupled solves, through the FFD → warp chain."""
import jax
import jax.numpy as jnp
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
    Jv = np.asarray(jax.jvp(F, (jnp.asarray(x),), (jnp.asarray(v),))[1])
    JTw = np.asarray(jax.vjp(F, jnp.asarray(x))[1](jnp.asarray(w))[0])
    assert abs(w @ Jv - JTw @ v) < 1e-10 * abs(w @ Jv)


def test_design_gradients_match_finite_differences(point):
    system, solver, q = point
    box = FFDBox(n_chord=3)
    grid = DesignGrid(system.flow.grid.nodes, box, pivot_x=system.section.pivot_x)
    d0 = np.zeros(box.n_design)
    prob = solver.problem(system)
    prob.nodes0 = grid.nodes(d0, 0.0)
    x = prob.fl.flatten(q)
    adj = coupled_adjoint(prob, x, ("vf", "cl_mean"))
    for name in ("vf", "cl_mean"):
        assert adj[name]["converged"] and adj[name]["residual"] <= 1e-8, adj[name]["residual"]
    # a direction in (FFD y of two points, Δα): the FD of converged solves on the perturbed grids
    direction = np.zeros(box.n_design)
    direction[[1, 4]] = [1.0, -0.5]
    g = {name: design_gradient(adj[name]["d_nodes0"], grid, d0, 0.0) for name in ("vf", "cl_mean")}
    for comp, (dv, da) in (("ffd", (direction, 0.0)), ("alpha", (d0, 1.0))):
        vals = {}
        for sgn in (1, -1):
            p = solver.problem(system)
            p.nodes0 = grid.nodes(d0 + sgn * 1e-5 * dv, sgn * 1e-5 * da)
            sol = solver.solve(p, q)
            assert sol.converged, sol.message
            vals[sgn] = (float(sol.value.vf), float(np.mean(np.asarray(system.loads(sol.value, p.nodes0))[:, 0])))
        for k, name in enumerate(("vf", "cl_mean")):
            fd = (vals[1][k] - vals[-1][k]) / 2e-5
            ad = float(g[name][0] @ dv + g[name][1] * da)
            # measured: 1e-7 … 6e-7 per FFD variable and Δα at this step (the FD error falls 100× per decade)
            assert abs(ad - fd) <= 1e-5 * abs(fd), (comp, name, ad, fd)
