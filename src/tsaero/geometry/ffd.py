"""Free-form deformation of an airfoil section (thesis §7.1.3): the shape variables of the design problems.

A lattice of control points in a box around the section — a lower and an upper row of ``n_chord`` points each —
with a Bernstein basis: a point at box coordinates (s, t) ∈ [0, 1]² moves by

    Δy(s, t) = Σ_i Σ_k B_i^{n−1}(s) B_k^1(t) ΔY_ik,      Δx = 0,

where ΔY_ik is the y-displacement of control point i of row k (k = 0 lower, 1 upper). With ``tie_edges`` the
leading- and trailing-edge pairs move equal and opposite (ΔY_0,lower = −ΔY_0,upper, the same at the trailing
edge), as in the thesis's Table 7.3 set-up (16 points, 14 independent). Pure jnp, so the surface displacement has
exact jvp/vjp in the design variables.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import comb

import jax.numpy as jnp
import numpy as np

from .. import checks


@dataclass(frozen=True)
class FFDBox:
    """An FFD lattice of 2 × n_chord control points over the box [x_min, x_max] × [y_min, y_max] (chords)."""

    n_chord: int = 4
    x_min: float = -0.02
    x_max: float = 1.02
    y_min: float = -0.1
    y_max: float = 0.1
    tie_edges: bool = False

    def __post_init__(self):
        checks.integer(self.n_chord, "n_chord", 2)
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f"ffd box: need x_min < x_max and y_min < y_max, got {self}")

    @property
    def n_design(self) -> int:
        return 2 * self.n_chord - (2 if self.tie_edges else 0)

    def expansion(self) -> np.ndarray:
        """T (2·n_chord × n_design): the control-point displacements [lower row, upper row] = T · design."""
        n = self.n_chord
        if not self.tie_edges:
            return np.eye(2 * n)
        # columns: the leading- and trailing-edge pairs (upper +1, lower −1), then the lower and upper interiors
        T = np.zeros((2 * n, self.n_design))
        T[[n, 0], 0] = 1.0, -1.0
        T[[2 * n - 1, n - 1], 1] = 1.0, -1.0
        interior = [i for i in range(1, n - 1)] + [n + i for i in range(1, n - 1)]
        T[interior, 2 + np.arange(len(interior))] = 1.0
        return T

    def box_coordinates(self, points):
        """(s, t) of points (m, 2) in the box; a point outside the box raises."""
        p = np.asarray(points)
        s = (p[:, 0] - self.x_min) / (self.x_max - self.x_min)
        t = (p[:, 1] - self.y_min) / (self.y_max - self.y_min)
        if np.any((s < 0) | (s > 1) | (t < 0) | (t > 1)):
            raise ValueError("ffd box: the surface does not lie inside the FFD box; enlarge it")
        return s, t

    def basis(self, points) -> np.ndarray:
        """(m, 2·n_chord): the Bernstein weights of every control point [lower row, upper row] at each point."""
        s, t = self.box_coordinates(points)
        n = self.n_chord - 1
        Bs = np.stack([comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1)], axis=1)
        return np.concatenate([Bs * (1 - t)[:, None], Bs * t[:, None]], axis=1)

    def displacement(self, points, design):
        """(m, 2) displacement of the (undeformed, concrete) points for the design variables (n_design,)."""
        dy = jnp.asarray(self.basis(points) @ self.expansion()) @ jnp.asarray(design)
        return jnp.stack([jnp.zeros_like(dy), dy], axis=-1)
