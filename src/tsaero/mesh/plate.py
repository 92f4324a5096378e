"""Zero-pressure-gradient flat-plate grids (NASA Turbulence Modeling Resource verification case "2DZP").

The TMR case: M = 0.2, Re = 5e6 per unit length, a plate on 0 ≤ x ≤ 2 at y = 0, a symmetry plane on
−1/3 ≤ x < 0 ahead of it, the domain 0 ≤ y ≤ 1 (Rumsey, https://turbmodels.larc.nasa.gov/flatplate.html). The
grids here are our own family, not TMR's files: one finest grid, coarsened by taking every second / fourth / ...
node, so the levels are nested (a grid-convergence study and grid sequencing across them are meaningful).

Spacing: geometric growth in y from the wall spacing ``FINEST_WALL_SPACING`` (y⁺ ≈ 0.2 at x = 1 on the finest
level, about 0.4, 0.8, 1.7 on the coarser ones); geometric growth in x away from the leading edge both ways (the
boundary layer starts there).

Node array layout (like the O-grids, but not periodic): ``nodes[i, j] = (x, y)``, ``i = 0 … ni`` from inflow to
outflow, ``j = 0 … nj`` from the wall (or symmetry plane) up to the top boundary; cell ``(i, j)`` has corners
``(i, j), (i+1, j), (i+1, j+1), (i, j+1)``, counter-clockwise. Wall faces are ``wall_faces[0] ≤ i < wall_faces[1]``
of the row j = 0; the others on that row are the symmetry plane.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .ogrid import _growth_ratio

# Cells (ni, nj), coarsest first. ni is divisible by 3 on every level (the Jacobian colouring needs it).
PLATE_SIZES = {"tiny": (18, 12), "coarse": (36, 24), "medium": (72, 48), "fine": (144, 96), "finest": (288, 192)}
PLATE_LEVELS = tuple(PLATE_SIZES)
PLATE_LENGTH = 2.0
INFLOW_X = -1.0 / 3.0
TOP_Y = 1.0
FINEST_WALL_SPACING = 5e-7  # y of the first node off the wall on the finest level
FINEST_LEADING_EDGE_SPACING = 2.5e-4  # Δx at x = 0 on the finest level
INFLOW_FRACTION = 1.0 / 6.0  # of the i cells ahead of the plate


@dataclass(frozen=True)
class PlateGrid:
    """A flat-plate grid: nodes (ni+1, nj+1, 2), ni cells along (not periodic), nj cells up; the wall faces
    ``wall_faces[0] ≤ i < wall_faces[1]`` of the row j = 0."""

    nodes: np.ndarray
    level: str
    wall_faces: tuple
    airfoil: str = "flat-plate"  # what `tsaero.flow.problem.grid_key` reads
    periodic: bool = False

    @property
    def ni(self) -> int:
        return self.nodes.shape[0] - 1

    @property
    def nj(self) -> int:
        return self.nodes.shape[1] - 1


def check_plate_level(level: str, field: str = "mesh") -> str:
    if level not in PLATE_LEVELS:
        raise ValueError(f"{field}: unknown flat-plate level {level!r}; allowed: {', '.join(PLATE_LEVELS)}")
    return level


def _geometric(n: int, length: float, first: float) -> np.ndarray:
    """n+1 node positions on [0, length], spacing growing geometrically from `first` at 0 (nested under
    coarsening by taking every other node, and smooth: one growth ratio)."""
    r = _growth_ratio(first, length, n)
    dx = first * r ** np.arange(n)
    return np.concatenate([[0.0], np.cumsum(dx * (length / dx.sum()))])


@lru_cache(maxsize=2)
def _finest() -> tuple:
    ni, nj = PLATE_SIZES["finest"]
    n_up = int(round(ni * INFLOW_FRACTION))
    n_plate = ni - n_up
    x_plate = _geometric(n_plate, PLATE_LENGTH, FINEST_LEADING_EDGE_SPACING)
    x_up = -_geometric(n_up, -INFLOW_X, FINEST_LEADING_EDGE_SPACING)[::-1]
    x = np.concatenate([x_up[:-1], x_plate])
    r = _growth_ratio(FINEST_WALL_SPACING, TOP_Y, nj)
    y = np.concatenate([[0.0], np.cumsum(FINEST_WALL_SPACING * r ** np.arange(nj))])
    y *= TOP_Y / y[-1]
    nodes = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)
    return nodes, n_up


def make_plate_grid(level: str = "medium") -> PlateGrid:
    """The flat-plate grid of a level ("tiny" for tests, "coarse", "medium", "fine", "finest"), nested."""
    check_plate_level(level)
    nodes, n_up = _finest()
    step = PLATE_SIZES["finest"][0] // PLATE_SIZES[level][0]
    sub = np.ascontiguousarray(nodes[::step, ::step])
    ni = sub.shape[0] - 1
    return PlateGrid(nodes=sub, level=level, wall_faces=(n_up // step, ni))


def first_cell_height(grid) -> float:
    """The wall-normal height of the first cell row at the middle of the wall (chords / unit lengths)."""
    i = (grid.wall_faces[0] + grid.wall_faces[1]) // 2 if hasattr(grid, "wall_faces") else 0
    return float(np.linalg.norm(grid.nodes[i, 1] - grid.nodes[i, 0]))
