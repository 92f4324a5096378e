"""Viscous (Navier–Stokes) and SA-neg residual: exact derivatives (jvp vs central differences, dot-product test)
with the turbulence variable and the moving no-slip wall, exactness for a linear shear, uniform-flow consistency on
a moving grid, the Euler core as the inviscid limit, the coloured preconditioner Jacobian with five variables, wall
distance, grids and bad input."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import check_sa_jvp, jvp_fd_and_transpose_errors
from tsaero.flow.euler import FlowConditions
from tsaero.flow.problem import Motion, TimeSpectralFlow, steady_motion
from tsaero.flow.rans import (
    RansConditions,
    TimeSpectralRansFlow,
    flow_conditions,
    flow_skin_friction,
    grid_boundaries,
    wall_distance,
)
from tsaero.flow.solve import FlowSystem
from tsaero.flow.viscous import cell_centres
from tsaero.mesh import deform_grid, make_ogrid
from tsaero.mesh.plate import PLATE_LEVELS, make_plate_grid

# Module-level jits taking the problem as a pytree: flows that differ only in Mach, angle or Reynolds number (traced
# leaves) share one compilation, which is what keeps this file fast.
RES = jax.jit(lambda flow, q, motion: flow.residual(q, motion))


JVP = jax.jit(lambda flow, q, v, motion: jax.jvp(lambda x: flow.residual(x, motion), (q,), (v,))[1])
VJP = jax.jit(lambda flow, q, w, motion: jax.vjp(lambda x: flow.residual(x, motion), q)[1](w)[0])


@pytest.fixture(scope="module")
def tiny():
    return make_ogrid("naca0012", "tiny")


@pytest.fixture(scope="module")
def plate():
    return make_plate_grid("tiny")


def pitch_plunge(n, omega=0.3):
    t = 2 * np.pi / omega * np.arange(n) / n
    return Motion(jnp.asarray(omega), jnp.asarray(0.03 * np.sin(omega * t)), jnp.asarray(0.01 * np.cos(omega * t)))


def turbulent_state(flow, seed=0):
    """The free stream perturbed by 2 %, with ν̃/ν∞ drawn from [−2, 40]: both SA-neg branches, boundary-layer
    sized eddy viscosity."""
    q = flow.freestream()
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    q = q * (1.0 + 0.02 * jax.random.uniform(k1, q.shape, minval=-1, maxval=1))
    if q.shape[1] == 5:
        nt = jax.random.uniform(k2, q[:, 4].shape, minval=-2.0, maxval=40.0)
        q = q.at[:, 4].set(q[:, 0] * nt)
    return q


def _moving_sa_problem(tiny):
    motion = pitch_plunge(3)
    flow = TimeSpectralRansFlow(tiny, RansConditions(0.5, 0.01, reynolds=2e4), n=3)
    inviscid = TimeSpectralRansFlow(tiny, RansConditions(0.5, 0.01, reynolds=1e30), n=3)
    q = turbulent_state(flow)
    v = jax.random.normal(jax.random.PRNGKey(3), q.shape) * jnp.abs(q)
    return motion, flow, inviscid, q, v


def test_jvp_with_sa_on_moving_tiny_grid(tiny):
    """J v against central differences on the pitching and plunging grid, for the mean-flow rows and the SA rows
    separately, and for the viscous + SA part alone (the residual at Re minus the same residual at Re = 1e30), so
    an error in the small viscous derivatives cannot hide behind the Euler part."""
    motion, flow, inviscid, q, v = _moving_sa_problem(tiny)
    # the FD step 1e-7: the truncation error is O(ε²), measured 1e-3, 1e-5, 1e-7 relative at ε = 1e-5, 1e-6, 1e-7
    check_sa_jvp(JVP, RES, flow, inviscid, q, v, motion)


@pytest.mark.slow
def test_transpose_with_sa_on_moving_tiny_grid(tiny):
    """The dot-product test ⟨w, J v⟩ = ⟨Jᵀ w, v⟩ (the adjoint's vjp), whole residual and viscous + SA part alone.
    Slow only for its compilation (the vjp of the time-spectral RANS residual: minutes on a loaded core)."""
    motion, flow, inviscid, q, v = _moving_sa_problem(tiny)
    w = jax.random.normal(jax.random.PRNGKey(4), q.shape)
    wn, vn = np.asarray(w), np.asarray(v)
    jv, jv0 = np.asarray(JVP(flow, q, v, motion)), np.asarray(JVP(inviscid, q, v, motion))
    jtw, jtw0 = np.asarray(VJP(flow, q, w, motion)), np.asarray(VJP(inviscid, q, w, motion))
    lhs = float(np.vdot(wn, jv))
    assert abs(lhs - float(np.vdot(jtw, vn))) < 1e-11 * abs(lhs)
    lhs = float(np.vdot(wn, jv - jv0))
    assert abs(lhs - float(np.vdot(jtw - jtw0, vn))) < 1e-10 * abs(lhs)


def test_uniform_flow_and_inviscid_limit_on_moving_grid(tiny):
    """On the pitching/plunging grid: (a) the mean-flow part of the residual at Re → ∞ is the Euler core's, for a
    perturbed turbulent state (both share the Roe/MUSCL fluxes and the walls); (b) for a uniform stream the
    viscous residual vanishes in every cell off the no-slip wall (uniform fields carry no stress on deforming
    cells) and does not at the wall."""
    motion = pitch_plunge(3)
    euler = TimeSpectralFlow(tiny, FlowConditions(0.5, 0.01), n=3)
    flow = TimeSpectralRansFlow(tiny, RansConditions(0.5, 0.01, reynolds=2e4), n=3)
    inviscid = TimeSpectralRansFlow(tiny, RansConditions(0.5, 0.01, reynolds=1e30), n=3)
    q5 = turbulent_state(flow, seed=4)
    Re = np.asarray(RES(euler, q5[:, :4], motion))
    Rr = np.asarray(RES(inviscid, q5, motion))[:, :4]
    np.testing.assert_allclose(Rr, Re, rtol=1e-12, atol=1e-14)
    qf = flow.freestream()
    visc = np.asarray(RES(flow, qf, motion))[:, :4] - np.asarray(RES(euler, qf[:, :4], motion))
    assert np.abs(visc[..., 2:]).max() < 1e-14
    assert np.abs(visc[:, 1:3, :, 0]).max() > 1e-4


def test_linear_shear_is_exact_on_stretched_grid(plate):
    """u = a·y, v = 0, uniform ρ and p (Couette flow over the wall at rest) on the wall-clustered, stretched plate
    grid: the face gradients are exact, so the viscous momentum residual vanishes in every cell over the plate not
    touching the outer boundaries, wall cells included, and the wall shear is μ a exactly."""
    cond = RansConditions(0.2, 0.0, reynolds=1e3, turbulence="laminar")
    flow = TimeSpectralRansFlow(plate, cond, n=1)
    inviscid = TimeSpectralRansFlow(plate, RansConditions(0.2, 0.0, reynolds=1e30, turbulence="laminar"), n=1)
    a = 0.2
    yc = np.asarray(cell_centres(jnp.asarray(plate.nodes), False))[1]
    rho = np.ones_like(yc)
    q = jnp.stack([rho, rho * a * yc, 0 * yc, (1 / 1.4) / 0.4 + 0.5 * (a * yc) ** 2])[None]
    i0 = plate.wall_faces[0]
    visc = np.asarray(RES(flow, q, steady_motion()) - RES(inviscid, q, steady_motion()))[0]
    mu = 0.2 / 1e3
    dx = np.diff(plate.nodes[:, 0, 0])
    scale = mu * a * dx[:, None]  # one face's shear force
    inner = visc[1:3, i0 + 1:-1, :-1] / scale[None, i0 + 1:-1]
    assert inner.size > 100 and np.abs(inner).max() < 1e-8
    cf = np.asarray(flow_skin_friction(flow, q, steady_motion()))[0]
    np.testing.assert_allclose(cf[i0:], mu * a / (0.5 * 0.2**2), rtol=1e-10)
    assert np.all(cf[:i0] == 0.0)  # the symmetry plane carries no friction
    # the energy equation sees the viscous dissipation μa² > 0 as work done on the fluid (a negative residual)
    assert (visc[3, i0 + 1:-1, 1:-1] < 0).all()


@pytest.mark.slow
def test_shape_derivative_through_wall_distance(tiny):
    """∂R/∂x₀ (grid nodes, wall distance included) against central differences, and its transpose."""
    flow = TimeSpectralRansFlow(tiny, RansConditions(0.5, 0.0, reynolds=2e4), n=1)
    q = turbulent_state(flow, seed=2)
    x0 = flow.nodes0
    dx = 1e-3 * jax.random.normal(jax.random.PRNGKey(5), x0.shape)
    f = jax.jit(lambda x: flow.residual(q, steady_motion(), x))
    err, gap = jvp_fd_and_transpose_errors(f, x0, dx, eps=1e-4)
    assert err < 1e-5 and gap < 1e-11


@pytest.mark.slow
def test_coloured_jacobian_with_five_variables_matches_jvp(plate, tiny):
    """The coloured first-order Jacobian (5 variables; the bounded plate grid and the periodic O-grid with 3
    instances) reproduces the jvp of the compact first-order residual: its stencil fits the colouring."""
    for grid, motion, n in ((plate, steady_motion(), 1), (tiny, pitch_plunge(3), 3)):
        flow = TimeSpectralRansFlow(grid, RansConditions(0.3, 0.0, reynolds=1e4), n=n)
        system = FlowSystem(flow, motion)
        q = turbulent_state(flow, seed=5)
        mats = system.jacobian.matrices(q, flow, motion, flow.nodes0)
        v = jax.random.normal(jax.random.PRNGKey(6), q.shape)
        jv = np.asarray(jax.jit(lambda x, v: jax.jvp(lambda y: flow.local_residual(y, motion), (x,), (v,))[1])(q, v))
        vv = np.asarray(v).reshape(n, -1)
        Jv = np.stack([mats[k] @ vv[k] for k in range(n)]).reshape(jv.shape)
        assert np.linalg.norm(Jv - jv) < 1e-11 * np.linalg.norm(jv)


def test_wall_distance_on_plate_and_rigid_motion(plate, tiny):
    """Above the plate d = y of the cell centre, ahead of it the distance to the leading edge; on the O-grid the
    distance of the rigidly moved near-wall grid equals that of the undeformed one."""
    distance = jax.jit(wall_distance, static_argnums=1)
    bnd = grid_boundaries(plate)
    d = np.asarray(distance(jnp.asarray(plate.nodes), bnd))
    c = np.asarray(cell_centres(jnp.asarray(plate.nodes), False))
    i0 = plate.wall_faces[0]
    np.testing.assert_allclose(d[i0:], c[1, i0:], rtol=1e-12)
    np.testing.assert_allclose(d[:i0], np.hypot(c[0, :i0], c[1, :i0]), rtol=1e-12)
    bo = grid_boundaries(tiny)
    x0 = jnp.asarray(tiny.nodes)
    moved = jax.jit(deform_grid)(x0, jnp.asarray([0.1]), jnp.asarray([0.05]))[0]
    d0, d1 = np.asarray(distance(x0, bo)), np.asarray(distance(moved, bo))
    near = d0 < 0.5  # the blending weight is one within a chord of the wall: the grid moves rigidly there
    assert near.sum() > 100
    np.testing.assert_allclose(d1[near], d0[near], rtol=1e-10, atol=1e-13)


def test_plate_levels_are_nested():
    fine, coarse = make_plate_grid("coarse"), make_plate_grid("tiny")
    np.testing.assert_array_equal(fine.nodes[::2, ::2], coarse.nodes)
    assert fine.wall_faces[0] == 2 * coarse.wall_faces[0]
    assert fine.nodes[fine.wall_faces[0], 0, 0] == 0.0 and fine.nodes[-1, 0, 0] == pytest.approx(2.0)
    assert PLATE_LEVELS[0] == "tiny"


def test_bad_input():
    with pytest.raises(ValueError, match="reynolds"):
        RansConditions(0.5, reynolds=-1.0)
    with pytest.raises(ValueError, match="turbulence"):
        RansConditions(0.5, reynolds=1e6, turbulence="k-omega")
    with pytest.raises(ValueError, match="reynolds"):
        flow_conditions("rans", 0.5)
    with pytest.raises(ValueError, match="model"):
        flow_conditions("les", 0.5, reynolds=1e6)
    with pytest.raises(ValueError, match="mesh"):
        make_plate_grid("huge")
    with pytest.raises(ValueError, match="cond"):
        TimeSpectralRansFlow(make_plate_grid("tiny"), FlowConditions(0.2))
    assert type(flow_conditions("euler", 0.5)) is FlowConditions
    assert flow_conditions("rans", 0.5, reynolds=1e6).nvar == 5


def test_problem_definition_and_cli_take_the_model():
    """`ProblemDefinition(model="rans")` builds the viscous problem on the RANS O-grid; bad combinations name the
    field; the steady command takes --model and --reynolds."""
    from tsaero.cli import build_parser
    from tsaero.problem import ProblemDefinition

    d = ProblemDefinition("naca64a010", 0.796, "tiny", model="rans", reynolds=12.56e6)
    flow = d.time_spectral(1)
    assert isinstance(flow, TimeSpectralRansFlow) and flow.shape == (1, 5, 68, 16)
    assert flow.grid.level == "rans-tiny" and flow.cond.reynolds == 12.56e6
    assert flow.grid.nodes[0, 0, 0] == 1.0 and abs(flow.grid.nodes[0, 0, 1]) < 1e-15  # middle of the blunt base
    assert type(ProblemDefinition("naca0012", 0.7, "tiny").time_spectral(1)) is TimeSpectralFlow
    with pytest.raises(ValueError, match="reynolds"):
        ProblemDefinition("naca0012", 0.7, "tiny", model="rans")
    with pytest.raises(ValueError, match="model"):
        ProblemDefinition("naca0012", 0.7, "tiny", model="k-epsilon", reynolds=1e6)
    with pytest.raises(ValueError, match="farfield"):
        ProblemDefinition("naca0012", 0.7, "tiny", model="rans", reynolds=1e6, vortex_correction=True)
    from tsaero.flow.rans import TimeAccurateRansFlow

    assert isinstance(d.time_accurate(), TimeAccurateRansFlow)  # the dual-time reference of the same problem
    a = build_parser().parse_args(["steady", "--mach", "0.7", "--model", "rans", "--reynolds", "6.5e6"])
    assert a.model == "rans" and a.reynolds == 6.5e6


def test_rans_ogrid_levels_are_nested_with_blunt_base():
    """Table 6.2: 136×32, 272×64, 544×128 nested, first cell 1e-6 c on the fine level, a blunt base at x = 1 of
    height 2·t(0.99)/0.99."""
    from tsaero.geometry import get_airfoil
    from tsaero.mesh.ogrid import RANS_MESH_SIZES, make_rans_ogrid

    assert RANS_MESH_SIZES["coarse"] == (136, 32) and RANS_MESH_SIZES["fine"] == (544, 128)
    coarse, medium = make_rans_ogrid("naca0012", "coarse"), make_rans_ogrid("naca0012", "medium")
    np.testing.assert_array_equal(medium.nodes[::2, ::2], coarse.nodes)
    wall = coarse.nodes[:, 0]
    base = np.isclose(wall[:, 0], 1.0)
    h = get_airfoil("naca0012").half_thickness(0.99) / 0.99
    assert base.sum() == 2 * 2 + 1 and np.isclose(wall[base, 1].max(), h) and np.isclose(wall[base, 1].min(), -h)
    assert wall[:, 0].min() == 0.0


def test_ct6_carries_its_reynolds_number():
    from tsaero.cases import CT6, ISOGAI
    from tsaero.problem import ProblemDefinition

    assert CT6.reynolds == 12.56e6
    d = ProblemDefinition.from_case(CT6, mesh="tiny", model="rans")
    assert d.reynolds == 12.56e6 and d.time_spectral(3).cond.reynolds == 12.56e6
    assert ProblemDefinition.from_case(ISOGAI, mesh="tiny", model="rans").reynolds == 12.56e6  # assumed: CT6's
    with pytest.raises(ValueError, match="reynolds"):  # a case without a Reynolds number: say so
        ProblemDefinition.from_case(dataclasses.replace(ISOGAI, reynolds=None), mesh="tiny", model="rans")


def test_cli_rans_without_reynolds_names_the_option(tmp_path, capsys):
    from tsaero.cli import main

    out = tmp_path / "run"
    assert main(["steady", "--mach", "0.5", "--model", "rans", "--mesh", "tiny", "--out", str(out)]) == 2
    assert "--reynolds" in capsys.readouterr().err
    assert not out.exists()


def test_sa_upwinding_is_c1_at_zero_mass_flux():
    """The SA convection's |ṁ| is Harten's parabola within δ of ṁ = 0 (the residual C¹ there, as the Roe flux's
    entropy fix keeps the mean flow's): equal to plain upwinding for |ṁ| ≥ δ, its derivative in ṁ continuous
    through 0 and at ±δ; δ = sa_upwind_fix·|n|, off at 0 (the default); a negative value is refused."""
    from tsaero.flow.rans import _upwind, _upwind_delta

    left, right, delta = 3.0, 1000.0, 1e-5
    m = jnp.array([-2e-5, -1e-5, 1e-5, 3e-5])
    np.testing.assert_allclose(_upwind(m, left, right, delta), _upwind(m, left, right), rtol=1e-13)
    d = jax.vmap(jax.grad(lambda x: _upwind(x, left, right, delta)))
    eps = 1e-12
    for x0 in (0.0, delta, -delta):
        lo, hi = d(jnp.array([x0 - eps, x0 + eps]))
        assert abs(float(hi - lo)) < 1e-3 * abs(right - left)
    plain = jax.grad(lambda x: _upwind(x, left, right))
    assert abs(float(plain(eps) - plain(-eps))) == pytest.approx(right - left)  # the kink it removes
    normal = jnp.array([[3e-3], [4e-3]])
    on = RansConditions(0.5, reynolds=1e6, sa_upwind_fix=1e-3)
    assert float(_upwind_delta(normal, on)[0]) == pytest.approx(1e-3 * 5e-3)
    assert _upwind_delta(normal, RansConditions(0.5, reynolds=1e6)) is None
    with pytest.raises(ValueError, match="sa_upwind_fix"):
        RansConditions(0.5, reynolds=1e6, sa_upwind_fix=-1e-3)
