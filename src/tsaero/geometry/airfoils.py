"""Airfoil sections with closed (sharp) trailing edges, fit with a spline (thesis §6.1.1).

The Euler meshes of the thesis use a sharp trailing edge (§6.1.1), so every section here is closed: a tabulated
open trailing edge is closed by removing a linear thickness ramp.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import numpy as np
from scipy.interpolate import CubicSpline


@dataclass(frozen=True)
class Airfoil:
    """A symmetric section y = ±t(x), 0 ≤ x ≤ 1 (chord 1), with a spline of t in u = √x.

    Fitting in u = √x makes the round leading edge (t ~ √x) a smooth, nearly linear function, so the cubic spline
    neither overshoots at the nose nor needs extra points there.
    """

    name: str
    x_data: np.ndarray
    t_data: np.ndarray

    def __post_init__(self):
        if self.x_data[0] != 0.0 or abs(self.x_data[-1] - 1.0) > 1e-12:
            raise ValueError(f"airfoil {self.name!r}: ordinates must run from x=0 to x=1")
        object.__setattr__(self, "_spline", CubicSpline(np.sqrt(self.x_data), self.t_data, bc_type="not-a-knot"))

    def half_thickness(self, x: np.ndarray) -> np.ndarray:
        x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        return self._spline(np.sqrt(x))

    def surface(self, n_cells: int) -> np.ndarray:
        """Surface nodes (n_cells, 2) for an O-grid: trailing edge first, then the lower surface to the leading edge
        and the upper surface back (clockwise), cosine-clustered at both edges."""
        if n_cells < 8 or n_cells % 2:
            raise ValueError(f"n_cells (around the airfoil) must be even and ≥ 8, got {n_cells}")
        theta = 2.0 * np.pi * np.arange(n_cells) / n_cells
        x = 0.5 * (1.0 + np.cos(theta))
        y = -np.sign(np.sin(theta)) * self.half_thickness(x)
        y[0] = 0.0
        y[n_cells // 2] = 0.0
        return np.stack([x, y], axis=-1)


def naca4_symmetric(thickness: float, x: np.ndarray) -> np.ndarray:
    """Half thickness of a symmetric NACA 4-digit section with the closed-trailing-edge coefficient (−0.1036)."""
    return 5.0 * thickness * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1036 * x**4)


def _naca0012() -> Airfoil:
    beta = np.linspace(0.0, np.pi, 201)
    x = 0.5 * (1.0 - np.cos(beta))
    x[-1] = 1.0
    return Airfoil("naca0012", x, naca4_symmetric(0.12, x))


def _tabulated_closed(name: str, filename: str) -> Airfoil:
    """A tabulated upper surface with its open trailing edge closed by removing the linear ramp x·t(1)."""
    text = resources.files("tsaero.data").joinpath(filename).read_text()
    xy = np.loadtxt(text.splitlines(), comments="#")
    x, t = xy[:, 0], xy[:, 1]
    return Airfoil(name, x, t - x * t[-1])


def _naca64a010() -> Airfoil:
    # The tabulated trailing edge is open (0.0013 c); the thesis's Euler mesh is sharp.
    return _tabulated_closed("naca64a010", "naca64a010_halfthickness.dat")


def _naca65a004() -> Airfoil:
    # AGARD 445.6 section (AGARD R-765 ordinates); its trailing edge is open by only 0.00009 c each side.
    return _tabulated_closed("naca65a004", "naca65a004_halfthickness.dat")


def _onera_m6() -> Airfoil:
    # The wind-tunnel model's streamwise section has a blunt base (±0.0007 c); the Euler grids here use a sharp one,
    # the same closure as NACA 64A010 (the change is < 0.0008 c, below the experiment's tap accuracy).
    return _tabulated_closed("onera_m6", "onera_m6_halfthickness.dat")


AIRFOILS = {"naca0012": _naca0012, "naca64a010": _naca64a010, "naca65a004": _naca65a004, "onera_m6": _onera_m6}


def get_airfoil(name: str) -> Airfoil:
    try:
        return AIRFOILS[name.lower()]()
    except KeyError:
        raise ValueError(f"airfoil: unknown {name!r}; allowed: {', '.join(sorted(AIRFOILS))}") from None
