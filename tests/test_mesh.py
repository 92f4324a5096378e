import numpy as np
import pytest

from tsaero.geometry import get_airfoil
from tsaero.mesh import check_grid, make_ogrid
from tsaero.mesh.ogrid import cell_areas


@pytest.mark.parametrize("airfoil", ["naca0012", "naca64a010"])
@pytest.mark.parametrize("level", ["coarse", "medium", "fine"])
def test_grids_have_positive_areas_and_far_field_at_ten_chords(airfoil, level):
    g = make_ogrid(airfoil, level)
    stats = check_grid(g.nodes)
    assert stats["min_area"] > 0
    assert stats["max_neighbour_area_ratio"] < 5.0
    assert 9.5 < stats["far_field_radius"] < 11.0
    assert (g.ni, g.nj) == {"coarse": (96, 32), "medium": (192, 64), "fine": (384, 128)}[level]


def test_grids_are_nested():
    fine, medium = make_ogrid("naca0012", "fine"), make_ogrid("naca0012", "medium")
    np.testing.assert_array_equal(medium.nodes, fine.nodes[::2, ::2])


def test_wall_lies_on_the_airfoil_with_closed_trailing_edge():
    af = get_airfoil("naca64a010")
    g = make_ogrid("naca64a010", "medium")
    x, y = g.nodes[:, 0, 0], g.nodes[:, 0, 1]
    np.testing.assert_allclose(np.abs(y), af.half_thickness(x), atol=1e-12)
    assert g.nodes[0, 0, 0] == pytest.approx(1.0) and g.nodes[0, 0, 1] == 0.0
    assert af.half_thickness(1.0) == pytest.approx(0.0, abs=1e-12)
    # The tabulated ordinate at 40 % chord (0.0499) less the ramp that closes the 0.0013 c trailing edge.
    assert af.half_thickness(0.4) == pytest.approx(0.0499 - 0.4 * 0.0013, rel=1e-9)


def test_naca0012_thickness():
    af = get_airfoil("naca0012")
    xs = np.linspace(0, 1, 2001)
    assert 2 * af.half_thickness(xs).max() == pytest.approx(0.12, rel=2e-3)


def test_folded_grid_is_rejected():
    g = make_ogrid("naca0012", "coarse")
    bad = g.nodes.copy()
    bad[10, 5], bad[10, 6] = g.nodes[10, 6].copy(), g.nodes[10, 5].copy()
    assert (cell_areas(bad) <= 0).any()
    with pytest.raises(ValueError, match="non-positive area"):
        check_grid(bad)


def test_unknown_names():
    with pytest.raises(ValueError, match="allowed: naca0012, naca64a010"):
        get_airfoil("naca2412")
    with pytest.raises(ValueError, match="mesh: unknown level"):
        make_ogrid("naca0012", "huge")
