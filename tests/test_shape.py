"""Shape variables (issue 10, item 1): FFD → surface → IDW volume warp → residual, with exact derivatives."""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tsaero  # noqa: F401
from helpers import central_difference, jvp_fd_and_transpose_errors
from tsaero.flow.euler import FlowConditions
from tsaero.flow.problem import Motion, TimeSpectralFlow
from tsaero.geometry.ffd import FFD_LATTICES, FFDBox, bspline_basis, greville_abscissae
from tsaero.mesh import check_grid, make_ogrid
from tsaero.mesh.warp import DesignGrid


@pytest.fixture(scope="module")
def tiny():
    return make_ogrid("naca64a010", "tiny")


def test_bernstein_lattice_translates_and_ties_edges():
    box = FFDBox(n_chord=8)
    pts = np.array([[0.0, 0.0], [0.3, 0.05], [1.0, -0.01]])
    np.testing.assert_allclose(box.basis(pts).sum(axis=1), 1.0, rtol=1e-14)  # partition of unity
    np.testing.assert_allclose(np.asarray(box.displacement(pts, np.full(16, 0.003))), [[0.0, 0.003]] * 3, atol=1e-15)
    tied = FFDBox(n_chord=8, tie_edges=True)
    assert tied.n_design == 14  # the thesis's Table 7.3 set-up: 16 points, 14 independent
    T = tied.expansion()
    assert T.shape == (16, 14) and np.all(np.abs(T).sum(axis=1) == 1) and np.all(np.abs(T).sum(axis=0) >= 1)
    assert T[8, 0] == 1 and T[0, 0] == -1 and T[15, 1] == 1 and T[7, 1] == -1  # equal and opposite pairs
    with pytest.raises(ValueError, match="FFD box"):
        FFDBox(y_max=0.01).displacement(pts, np.zeros(8))


def test_cubic_bsplines_are_a_local_partition_of_unity_with_linear_precision():
    s = np.linspace(0.0, 1.0, 201)
    N = bspline_basis(s, 8)
    np.testing.assert_allclose(N.sum(axis=1), 1.0, rtol=1e-14)
    assert N.min() >= 0.0
    np.testing.assert_allclose(N @ greville_abscissae(8), s, atol=1e-14)  # control points at the Greville abscissae
    # uniform interior knots 0, 0.2, …, 1: N_i lives on spans i−3 … i only (a cubic B-spline's four spans)
    support = [(s[N[:, i] > 0].min(), s[N[:, i] > 0].max()) for i in range(8)]
    assert support[3][0] > 0.0 and support[3][1] < 0.8 + 1e-12 and support[4][0] > 0.2 - 1e-12
    assert np.allclose(bspline_basis(s, 3), [[(1 - v) ** 2, 2 * v * (1 - v), v**2] for v in s])  # degree n − 1 = 2


def test_body_fitted_lattice_follows_the_section(tiny):
    """The rows sit 0.01 c off the surface at each station, so each surface follows its own row almost alone:
    one upper interior control point moves the upper surface by far more than the box lattice's does."""
    wall = np.asarray(tiny.nodes)[:, 0]
    box = FFDBox(n_chord=8, lattice="body-fitted")
    with pytest.raises(ValueError, match="fitted"):
        box.basis(wall)
    fitted = box.fitted(wall)
    lower, upper = map(np.asarray, fitted.row_heights)
    top = wall[wall[:, 1] >= 0]
    top = top[np.argsort(top[:, 0])]
    # the symmetric NACA 64A010: rows ±(half-thickness + margin) at the stations (8 points need no lift)
    np.testing.assert_allclose(lower, -upper, atol=1e-12)
    np.testing.assert_allclose(upper, np.interp(fitted.stations(), top[:, 0], top[:, 1]) + 0.01, atol=1e-12)
    s, t = fitted.box_coordinates(wall)
    up = wall[:, 1] > 0.02
    assert t[up].min() > 0.75 and t[wall[:, 1] < -0.02].max() < 0.25
    B, B_box = fitted.basis(wall), FFDBox(n_chord=8).basis(wall)
    np.testing.assert_allclose(B.sum(axis=1), 1.0, rtol=1e-13)
    assert B[:, 8 + 3].max() > 0.55 and B[:, 8 + 3].max() > 1.8 * B_box[:, 8 + 3].max()


@pytest.mark.parametrize("lattice", FFD_LATTICES)
def test_uniform_displacement_moves_the_whole_grid_rigidly(tiny, lattice):
    """Every control point up by c: the wall moves by c, each surface normal keeps its direction, and the IDW
    average of equal translations is that translation: the whole volume grid moves by exactly c."""
    box = FFDBox(n_chord=5, lattice=lattice)
    grid = DesignGrid(tiny.nodes, box)
    moved = np.asarray(grid.nodes(jnp.full(box.n_design, 0.004)))
    np.testing.assert_allclose(moved - np.asarray(tiny.nodes), np.broadcast_to([0.0, 0.004], moved.shape), atol=1e-14)
    # the undeformed design reproduces the grid; a local bump's displacement is largest at the wall and decays
    # outward (to the area-weighted mean of the wall's motion, which IDW leaves at any distance)
    np.testing.assert_allclose(np.asarray(grid.nodes(jnp.zeros(box.n_design))), tiny.nodes, atol=1e-15)
    bump = np.zeros(box.n_design)
    bump[7] = 0.01  # an upper-row point near mid-chord
    dist = np.linalg.norm(np.asarray(grid.nodes(bump)) - tiny.nodes, axis=-1)
    assert dist.max() == dist[:, 0].max() and 0 < dist[:, -1].max() < 0.5 * dist[:, 0].max()


@pytest.mark.parametrize("rotations, lattice", [(True, "box"), (False, "box"), (False, "body-fitted")])
def test_chain_derivatives_match_finite_differences_and_transpose(tiny, rotations, lattice):
    box = FFDBox(n_chord=4, tie_edges=True, lattice=lattice)
    grid = DesignGrid(tiny.nodes, box, pivot_x=0.25, rotations=rotations)
    x = jnp.concatenate([0.002 * jnp.sin(jnp.arange(box.n_design)), jnp.asarray([0.5])])  # FFD y, then Δα (deg)
    f = jax.jit(lambda z: grid.nodes(z[:-1], z[-1]))
    v = jax.random.normal(jax.random.PRNGKey(0), x.shape) * jnp.concatenate([jnp.full(box.n_design, 1e-2), jnp.ones(1)])
    fd_err, dot_gap = jvp_fd_and_transpose_errors(f, x, v, 1e-5, 1)
    assert fd_err < 1e-7 and dot_gap <= 1e-12, (fd_err, dot_gap)


@pytest.mark.parametrize("lattice", FFD_LATTICES)
def test_warped_grids_stay_valid_at_the_design_box_corners(lattice):
    """|Δy| ≤ 0.01 c on the 14 tied FFD variables of Table 7.3 and Δα ∈ [−3°, 7°] (0° … 10° about α_m = 3.77°)."""
    grid = make_ogrid("naca64a010", "coarse")
    box = FFDBox(n_chord=8, tie_edges=True, lattice=lattice)
    design = DesignGrid(grid.nodes, box, pivot_x=-0.5)
    f = jax.jit(design.nodes)
    n = box.n_design
    patterns = [np.ones(n), -np.ones(n), np.r_[1, 1, -np.ones(6), np.ones(6)], np.r_[-1, -1, np.ones(6), -np.ones(6)],
                np.resize([1, -1], n), np.resize([1, 1, -1, -1], n)]
    for sign, alpha in itertools.product(patterns, (-3.0, 7.0)):
        stats = check_grid(np.asarray(f(0.01 * sign, alpha)), name=f"design {sign} α {alpha}")
        assert stats["min_area"] > 0


def test_residual_derivative_through_the_shape_chain(tiny):
    """dR/dx for the flow residual on the warped grid: jvp through FFD → warp → residual against central FD."""
    box = FFDBox(n_chord=4)
    flow = TimeSpectralFlow(tiny, FlowConditions(0.75, 0.01), n=3)
    t = 2 * np.pi * np.arange(3) / 3
    motion = Motion(jnp.asarray(0.3), jnp.asarray(0.02 * np.sin(t)), jnp.zeros(3))
    q = flow.freestream() * (1 + 0.01 * jax.random.uniform(jax.random.PRNGKey(2), flow.shape, minval=-1, maxval=1))
    grid = DesignGrid(tiny.nodes, box)
    f = jax.jit(lambda d: flow.residual(q, motion, grid.nodes(d)))
    d0, v = jnp.zeros(box.n_design), jnp.linspace(-1.0, 1.0, box.n_design) * 1e-2
    jv = np.asarray(jax.jvp(f, (d0,), (v,))[1])
    fd = central_difference(f, d0, v, eps=1e-4)
    assert np.linalg.norm(jv) > 0 and np.linalg.norm(jv - fd) / np.linalg.norm(jv) < 1e-6


@pytest.mark.parametrize("lattice", FFD_LATTICES)
def test_design_grid_of_the_optimizer_is_the_grid_simulate_marches(lattice):
    """The optimizer's design (LCODesign) and a problem definition carrying the same ShapeDesign (what `simulate
    --design` marches) build one grid; the area and thickness functions see the FFD move."""
    from tsaero.aeroelastic.design import LCODesign
    from tsaero.aeroelastic.system import build_system
    from tsaero.cases import ISOGAI
    from tsaero.problem import ProblemDefinition, ShapeDesign

    x = np.r_[np.linspace(-0.004, 0.006, 6), 0.7]
    definition = ProblemDefinition.from_case(ISOGAI, 0.6, "tiny")
    design = LCODesign(build_system(ISOGAI.section, definition, 3, np.radians(0.5)),
                       FFDBox(n_chord=4, tie_edges=True, lattice=lattice))
    shaped = definition.at(shape=ShapeDesign(8, True, tuple(x[:-1]), x[-1], lattice)).grid.nodes
    assert np.max(np.abs(np.asarray(design.nodes0(x)) - shaped)) < 1e-14
    g0, g = design.geometry(np.zeros(7)), design.geometry(x)
    assert g["area"] != g0["area"] and design.geometry(np.r_[np.zeros(6), 3.0])["area"] == pytest.approx(g0["area"])
    J = design.geometry_jacobian(x)
    for k in (0, 2, 5):
        e = np.eye(7)[k] * 1e-6
        gp, gm = design.geometry(x + e), design.geometry(x - e)
        assert abs(J["area"][k] - (gp["area"] - gm["area"]) / 2e-6) < 1e-9
        assert np.allclose(J["thickness"][:, k], (gp["thickness"] - gm["thickness"]) / 2e-6, atol=1e-9)
    assert J["area"][-1] == 0.0


def test_an_optimized_design_file_keeps_its_lattice(tmp_path, tiny):
    """design.json (what `simulate --design` reads) names the lattice: the same displacements move a body-fitted
    section differently from a box one, so a lost lattice would march another airfoil. Older files mean "box"."""
    import json

    from tsaero.analyses.design import load_design

    d = dict(ffd_points=16, tie_edges=True, displacements=np.eye(14)[10].tolist(), dalpha_deg=0.0)  # upper, i = 3
    (tmp_path / "old.json").write_text(json.dumps(d))
    (tmp_path / "new.json").write_text(json.dumps(dict(d, ffd_lattice="body-fitted")))
    old, new = load_design(tmp_path / "old.json")[0], load_design(tmp_path / "new.json")[0]
    assert old.ffd_lattice == "box" and new.ffd_lattice == "body-fitted"
    moved = [np.asarray(shape.nodes(tiny.nodes, 0.25))[:, 0] - np.asarray(tiny.nodes)[:, 0] for shape in (old, new)]
    assert 1.8 * np.abs(moved[0]).max() < np.abs(moved[1]).max() <= 1.0


@pytest.mark.parametrize("lattice", FFD_LATTICES)
def test_control_points_move_by_the_expanded_design(tiny, lattice):
    box = DesignGrid(tiny.nodes, FFDBox(n_chord=5, tie_edges=True, lattice=lattice)).ffd
    x = np.linspace(-0.01, 0.01, box.n_design)
    p0, p1 = box.control_points(), box.control_points(x)
    np.testing.assert_array_equal(p0[:, 0], p1[:, 0])
    np.testing.assert_allclose(p1[:, 1] - p0[:, 1], box.expansion() @ x, rtol=0, atol=1e-15)
    assert np.all(p0[:5, 1] < p0[5:, 1]) and p0[0, 0] == box.x_min and p0[4, 0] == box.x_max
