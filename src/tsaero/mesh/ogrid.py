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

import jax.numpy as jnp
import numpy as np

from ..geometry import get_airfoil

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
    """Signed quadrilateral areas (ni, nj) by the cross product of the diagonals (jnp: also inside residuals)."""
    xr = jnp.roll(nodes, -1, axis=0)
    d1 = xr[:, 1:] - nodes[:, :-1]
    d2 = nodes[:, 1:] - xr[:, :-1]
    return 0.5 * (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])


def check_grid(nodes: np.ndarray, name: str = "grid", max_neighbour_ratio: float = 20.0) -> dict:
    """Check that every cell has a positive area and that neighbouring cells do not jump in size.

    Raises ValueError naming the first offending cell. Returns quality statistics.
    """
    area = np.asarray(cell_areas(jnp.asarray(nodes)))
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


def march_ogrid(surface: np.ndarray, nj: int, first_spacing: float, far_field: float) -> np.ndarray:
    """Extrude a closed surface outward layer by layer along smoothed normals (hyperbolic-style marching).

    Near the wall the normals are barely smoothed (orthogonal cells); farther out the layers are smoothed
    increasingly so the grid relaxes toward a circle with evenly spaced nodes and cannot fold behind the sharp
    trailing edge.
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
        x_new = _smooth_periodic(x_new, 0.05 + 0.45 * frac, 1 + int(4 * frac))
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
