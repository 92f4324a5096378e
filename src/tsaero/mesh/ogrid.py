"""Structured O-grids by hyperbolic-style normal marching with smoothing (thesis §6.1.1, Table 6.2).

Node array layout: ``nodes[i, j] = (x, y)`` with ``i`` running clockwise around the airfoil (periodic, ``ni`` nodes,
node 0 at the trailing edge) and ``j`` outward from the wall (``j = 0``) to the far field (``j = nj``). Cell
``(i, j)`` has corners ``(i, j), (i+1, j), (i+1, j+1), (i, j+1)``, which is counter-clockwise, so its area is
positive.

The thesis's family (coarse 96×32, medium 192×64, fine 384×128) is built here as one fine grid coarsened by taking
every second / fourth node, so the three grids are nested and a Richardson extrapolation across them is meaningful.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..geometry import get_airfoil
from ..pytree import array_module

# The Table 6.2 family plus a tiny level for tests, coarsest first: the one list of mesh levels.
MESH_SIZES = {"tiny": (48, 16), "coarse": (96, 32), "medium": (192, 64), "fine": (384, 128)}
MESH_LEVELS = tuple(MESH_SIZES)
# Fine-grid wall spacing (chords). Coarsening by 2 and 4 gives ≈ 1e-3 c and 2.3e-3 c on medium and coarse.
FINE_WALL_SPACING = 4.5e-4
FAR_FIELD_DISTANCE = 10.0


@dataclass(frozen=True)
class OGrid:
    """A structured O-grid: nodes (ni, nj+1, 2); ni cells around (periodic) and nj cells outward."""

    nodes: np.ndarray
    airfoil: str
    level: str

    @property
    def ni(self) -> int:
        return self.nodes.shape[0]

    @property
    def nj(self) -> int:
        return self.nodes.shape[1] - 1


def check_level(level: str, field: str = "mesh") -> str:
    if level not in MESH_LEVELS:
        raise ValueError(f"{field}: unknown level {level!r}; allowed: {', '.join(MESH_LEVELS)}")
    return level


def coarser_level(level: str) -> str | None:
    """The next coarser nested level, None on the coarsest."""
    k = MESH_LEVELS.index(check_level(level))
    return MESH_LEVELS[k - 1] if k else None


def cell_areas(nodes):
    """Signed quadrilateral areas (ni, nj) by the cross product of the diagonals: NumPy for a NumPy array (grid
    checks, no XLA compilation per grid shape), jnp otherwise (inside residuals)."""
    xr = array_module(nodes).roll(nodes, -1, axis=0)
    d1 = xr[:, 1:] - nodes[:, :-1]
    d2 = nodes[:, 1:] - xr[:, :-1]
    return 0.5 * (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])


def check_grid(nodes: np.ndarray, name: str = "grid", max_neighbour_ratio: float = 20.0) -> dict:
    """Check that every cell has a positive area and that neighbouring cells do not jump in size.

    Raises ValueError naming the first offending cell. Returns quality statistics.
    """
    area = cell_areas(np.asarray(nodes, dtype=float))
    if not np.all(np.isfinite(area)):
        raise ValueError(f"{name}: non-finite node coordinates")
    bad = np.argwhere(area <= 0.0)
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"{name}: {len(bad)} cells with non-positive area, first at (i={i}, j={j}), area={area[i, j]:.3e}")
    ratio_i = np.maximum(area / np.roll(area, 1, axis=0), np.roll(area, 1, axis=0) / area)
    ratio_j = np.maximum(area[:, 1:] / area[:, :-1], area[:, :-1] / area[:, 1:])
    worst = float(max(ratio_i.max(), ratio_j.max()))
    if worst > max_neighbour_ratio:
        raise ValueError(f"{name}: neighbouring cell areas differ {worst:.1f}× (allowed ≤ {max_neighbour_ratio})")
    # Wall orthogonality: angle between the first j-line and the wall tangent.
    t = np.roll(nodes[:, 0], -1, axis=0) - np.roll(nodes[:, 0], 1, axis=0)
    e = nodes[:, 1] - nodes[:, 0]
    cosang = np.abs(np.sum(t * e, axis=-1)) / (np.linalg.norm(t, axis=-1) * np.linalg.norm(e, axis=-1))
    return {
        "min_area": float(area.min()),
        "max_area": float(area.max()),
        "max_neighbour_area_ratio": worst,
        "max_wall_skew_deg": float(np.degrees(np.arcsin(np.clip(cosang.max(), 0, 1)))),
        "far_field_radius": float(np.linalg.norm(nodes[:, -1] - np.array([0.5, 0.0]), axis=-1).mean()),
    }


def _growth_ratio(first: float, total: float, n: int) -> float:
    """r with first·(rⁿ − 1)/(r − 1) = total (bisection; the sum is monotone in r)."""
    lo, hi = 1.0 + 1e-12, 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        s = first * (mid**n - 1.0) / (mid - 1.0)
        lo, hi = (mid, hi) if s < total else (lo, mid)
    return 0.5 * (lo + hi)


def _outward_normals(x: np.ndarray) -> np.ndarray:
    t = np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return np.stack([-t[:, 1], t[:, 0]], axis=-1)  # clockwise ordering → outward is the tangent turned this way


def _smooth_periodic(v: np.ndarray, eps: float, passes: int) -> np.ndarray:
    for _ in range(passes):
        v = (1.0 - eps) * v + 0.5 * eps * (np.roll(v, 1, axis=0) + np.roll(v, -1, axis=0))
    return v


def march_ogrid(surface: np.ndarray, nj: int, first_spacing: float, far_field: float,
                position_smoothing_length: float | None = None) -> np.ndarray:
    """Extrude a closed surface outward layer by layer along smoothed normals (hyperbolic-style marching).

    Near the wall the normals are barely smoothed (orthogonal cells); farther out the layers are smoothed
    increasingly so the grid relaxes toward a circle with evenly spaced nodes and cannot fold behind the sharp
    trailing edge. ``position_smoothing_length``: the positions are smoothed in proportion to min(1, Δs/length) of
    the layer step Δs — a RANS grid's 1e-6 c layers would otherwise be folded by moving the nodes along the wall
    (around a blunt base's corners above all); None: smoothed fully from the first layer (the Euler grids).
    """
    r = _growth_ratio(first_spacing, far_field, nj)
    nodes = np.empty((surface.shape[0], nj + 1, 2))
    nodes[:, 0] = surface
    x = surface.copy()
    for k in range(nj):
        frac = k / max(nj - 1, 1)
        n = _outward_normals(x)
        n = _smooth_periodic(n, 0.5, 2 + int(30 * frac))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        ds = first_spacing * r**k
        x_new = x + ds * n
        eps = 0.05 + 0.45 * frac
        if position_smoothing_length is not None:
            eps *= min(1.0, ds / position_smoothing_length)
        x_new = _smooth_periodic(x_new, eps, 1 + int(4 * frac))
        nodes[:, k + 1] = x_new
        x = x_new
    return nodes


@lru_cache(maxsize=8)
def _fine_nodes(airfoil: str) -> np.ndarray:
    ni, nj = MESH_SIZES["fine"]
    surf = get_airfoil(airfoil).surface(ni)
    return march_ogrid(surf, nj, FINE_WALL_SPACING, FAR_FIELD_DISTANCE)


def make_ogrid(airfoil: str = "naca0012", level: str = "medium") -> OGrid:
    """The O-grid of Table 6.2 at the given level ("coarse", "medium", "fine", or "tiny" for tests)."""
    check_level(level)
    fine = _fine_nodes(airfoil.lower())
    step = MESH_SIZES["fine"][0] // MESH_SIZES[level][0]
    nodes = np.ascontiguousarray(fine[::step, ::step])
    check_grid(nodes, name=f"{airfoil} {level} O-grid")
    return OGrid(nodes=nodes, airfoil=airfoil.lower(), level=level)


# ---- RANS O-grids (Table 6.2): blunt trailing edge, first cell 1e-6 c on the fine level ----
# A "tiny" level (every 8th node of the fine grid) for tests, then the thesis's three, coarsest first.
RANS_MESH_SIZES = {"tiny": (68, 16), "coarse": (136, 32), "medium": (272, 64), "fine": (544, 128)}
RANS_MESH_LEVELS = tuple(RANS_MESH_SIZES)
RANS_FINE_WALL_SPACING = 1e-6
RANS_CUT_CHORD = 0.99  # §6.1.1: the section is cut at 99 % chord and rescaled to unit chord
RANS_HALF_BASE_CELLS = 8  # cells on each half of the blunt base on the fine level (one on the tiny level)


def check_rans_level(level: str, field: str = "mesh") -> str:
    if level not in RANS_MESH_LEVELS:
        raise ValueError(f"{field}: unknown RANS level {level!r}; allowed: {', '.join(RANS_MESH_LEVELS)}")
    return level


def blunt_surface(airfoil: str, n_cells: int, half_base: int, cut: float = RANS_CUT_CHORD) -> np.ndarray:
    """Surface nodes (n_cells, 2) of the section cut at x = `cut` and rescaled to unit chord (§6.1.1): node 0 at the
    middle of the blunt base, down the base (``half_base`` cells) to the lower corner, the lower surface to the
    leading edge, the upper surface back and down the base (clockwise, like `Airfoil.surface`). The chordwise
    nodes are cosine-clustered toward both edges, so the cells next to the base corners are small."""
    foil = get_airfoil(airfoil)
    n_side = n_cells // 2 - half_base  # cells from a base corner to the leading edge
    theta = np.pi * np.arange(n_side + 1) / n_side
    x_cut = cut * 0.5 * (1.0 + np.cos(theta))  # from the cut (corner) to the leading edge
    t = foil.half_thickness(x_cut) / cut
    X = x_cut / cut
    t[-1] = 0.0
    h = t[0]
    base_lo = np.stack([np.ones(half_base), -h * np.arange(half_base) / half_base], -1)
    lower = np.stack([X, -t], -1)  # corner → leading edge
    upper = np.stack([X[::-1], t[::-1]], -1)[1:]  # leading edge (excluded) → upper corner
    base_up = np.stack([np.ones(half_base - 1), h * (1.0 - np.arange(1, half_base) / half_base)], -1)
    surf = np.concatenate([base_lo, lower, upper, base_up])
    assert surf.shape[0] == n_cells, surf.shape
    return surf


@lru_cache(maxsize=8)
def _rans_fine_nodes(airfoil: str) -> np.ndarray:
    ni, nj = RANS_MESH_SIZES["fine"]
    surf = blunt_surface(airfoil, ni, RANS_HALF_BASE_CELLS)
    return march_ogrid(surf, nj, RANS_FINE_WALL_SPACING, FAR_FIELD_DISTANCE, position_smoothing_length=1e-2)


def make_rans_ogrid(airfoil: str = "naca0012", level: str = "coarse") -> OGrid:
    """The RANS O-grid of Table 6.2 (136×32, 272×64, 544×128; "tiny" 68×16 for tests), blunt trailing edge, first
    cell 1e-6 c on the fine level (2e-6·(1+r)… on the coarser ones: every 2nd / 4th node), nested. Its ``level`` is
    "rans-<level>", so the compiled residuals never mix it up with the Euler grid of the same name."""
    check_rans_level(level)
    fine = _rans_fine_nodes(airfoil.lower())
    step = RANS_MESH_SIZES["fine"][0] // RANS_MESH_SIZES[level][0]
    nodes = np.ascontiguousarray(fine[::step, ::step])
    check_grid(nodes, name=f"{airfoil} RANS {level} O-grid")
    return OGrid(nodes=nodes, airfoil=airfoil.lower(), level=f"rans-{level}")
