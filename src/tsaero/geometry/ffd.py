"""Free-form deformation of an airfoil section (thesis §7.1.3): the shape variables of the design problems.

A lattice of control points around the section — a lower and an upper row of ``n_chord`` points each. A point at
lattice coordinates (s, t) ∈ [0, 1]² moves by

    Δy(s, t) = Σ_i Σ_k N_i(s) B_k^1(t) ΔY_ik,      Δx = 0,

where ΔY_ik is the y-displacement of control point i of row k (k = 0 lower, 1 upper) and B_k^1 the linear
Bernstein pair (1 − t, t). Two lattices (``lattice``):

- ``"box"``: a rectangle [x_min, x_max] × [y_min, y_max], N_i the Bernstein polynomials of degree n − 1 in s and
  t = (y − y_min)/(y_max − y_min). Global: every control point moves the whole chord.
- ``"body-fitted"`` (the thesis's Fig. 7.3 lattice): the rows follow the section, each control point a
  ``margin`` above the upper / below the lower surface at its station (a row lifted where the spline between
  stations would come nearer the surface than half the margin), N_i the clamped uniform cubic B-splines in
  s (local: with 8 points an interior N_i lives on four of the five knot spans and peaks at 0.58–0.67, a
  Bernstein one of degree 7 at 0.29–0.40), and t = (y − y_l(s))/(y_u(s) − y_l(s)) between the rows
  y_k(s) = Σ N_i(s) Y_ik. The upper surface then follows the upper row almost alone (t ≈ 0.9 at the thickest
  station of a 10 % section, 0.75 in the ±0.1 c box), so the box's bound |ΔY| ≤ 0.01 c moves it nearly 0.01 c
  where the box lattice reaches a quarter of that. Its rows are fitted to a surface (`FFDBox.fitted`), done by
  `tsaero.mesh.warp.DesignGrid` from the undeformed wall.

Both bases are partitions of unity (every control point up by c moves the section by c). With ``tie_edges`` the
leading- and trailing-edge pairs move equal and opposite (ΔY_0,lower = −ΔY_0,upper, the same at the trailing
edge), as in the thesis's Table 7.3 set-up (16 points, 14 independent). Pure jnp, so the surface displacement has
exact jvp/vjp in the design variables.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import comb

import jax.numpy as jnp
import numpy as np

from .. import checks

FFD_LATTICES = ("box", "body-fitted")
BODY_FITTED_MARGIN = 0.01  # chords between a surface and its row of control points
BSPLINE_DEGREE = 3


def _clamped_knots(n: int, degree: int) -> tuple[int, np.ndarray]:
    """(p, knots): the degree actually used (at most n − 1) and the clamped uniform knot vector on [0, 1]."""
    p = min(degree, n - 1)
    return p, np.r_[np.zeros(p), np.linspace(0.0, 1.0, n - p + 1), np.ones(p)]


def bspline_basis(s, n: int, degree: int = BSPLINE_DEGREE) -> np.ndarray:
    """(m, n): the clamped uniform B-splines of `degree` (at most n − 1) with n control points at s ∈ [0, 1]
    (Cox–de Boor); s = 1 belongs to the last span, so the rows sum to one there too."""
    p, knots = _clamped_knots(n, degree)
    s = np.asarray(s, float)
    N = np.zeros((s.size, len(knots) - 1))
    span = np.clip(np.searchsorted(knots, s, side="right") - 1, p, n - 1)
    N[np.arange(s.size), span] = 1.0
    for d in range(1, p + 1):
        new = np.zeros((s.size, len(knots) - 1 - d))
        for i in range(len(knots) - 1 - d):
            left, right = knots[i + d] - knots[i], knots[i + d + 1] - knots[i + 1]
            if left > 0:
                new[:, i] += (s - knots[i]) / left * N[:, i]
            if right > 0:
                new[:, i] += (knots[i + d + 1] - s) / right * N[:, i + 1]
        N = new
    return N


def greville_abscissae(n: int, degree: int = BSPLINE_DEGREE) -> np.ndarray:
    """The s of each control point of `bspline_basis` (knot averages): Σ_i N_i(s) s_i = s."""
    p, knots = _clamped_knots(n, degree)
    return np.array([knots[i + 1:i + p + 1].mean() for i in range(n)])


def _surface_sides(surface):
    """(lower, upper) y of a closed section curve as functions of x (the two chains between its x-extremes)."""
    c = np.asarray(surface, float)
    i0, i1 = int(np.argmin(c[:, 0])), int(np.argmax(c[:, 0]))
    lo, hi = sorted((i0, i1))
    chains = [c[lo:hi + 1], np.r_[c[hi:], c[:lo + 1]]]
    chains = [ch[np.argsort(ch[:, 0])] for ch in chains]
    chains.sort(key=lambda ch: ch[:, 1].mean())
    return [lambda x, ch=ch: np.interp(x, ch[:, 0], ch[:, 1]) for ch in chains]


@dataclass(frozen=True)
class FFDBox:
    """An FFD lattice of 2 × n_chord control points over [x_min, x_max] (chords): the rectangle [y_min, y_max]
    (``lattice="box"``) or rows fitted a ``margin`` off the section (``"body-fitted"``; `fitted` sets
    ``row_heights``, the (lower, upper) y of the control points)."""

    n_chord: int = 4
    x_min: float = -0.02
    x_max: float = 1.02
    y_min: float = -0.1
    y_max: float = 0.1
    tie_edges: bool = False
    lattice: str = "box"
    margin: float = BODY_FITTED_MARGIN
    row_heights: tuple | None = None

    def __post_init__(self):
        checks.integer(self.n_chord, "n_chord", 2)
        checks.one_of(self.lattice, FFD_LATTICES, "ffd_lattice")
        checks.number(self.margin, "margin", 0.0, 1.0, open_low=True)
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f"ffd box: need x_min < x_max and y_min < y_max, got {self}")

    def stations(self) -> np.ndarray:
        """The x of each column of control points."""
        s = greville_abscissae(self.n_chord) if self.lattice == "body-fitted" else np.linspace(0, 1, self.n_chord)
        return self.x_min + s * (self.x_max - self.x_min)

    def fitted(self, surface) -> FFDBox:
        """This lattice with its rows placed on the closed section curve `surface` (m, 2): a body-fitted lattice's
        control points a margin below the lower and above the upper surface at each station; a box is returned
        as it is."""
        if self.lattice != "body-fitted":
            return self
        lower, upper = _surface_sides(surface)
        x = self.stations()
        y_lower, y_upper = lower(x) - self.margin, upper(x) + self.margin
        # the spline between the stations cuts the corners of a curved surface (by 0.0008 c with 5 control points,
        # by the whole margin with 4): lift a row by its shortfall where it comes nearer than half the margin
        xs = np.linspace(self.x_min, self.x_max, 2001)
        Ns = self.chord_basis((xs - self.x_min) / (self.x_max - self.x_min))
        y_lower -= max(0.0, np.max(Ns @ y_lower - lower(xs)) + 0.5 * self.margin)
        y_upper += max(0.0, np.max(upper(xs) - Ns @ y_upper) + 0.5 * self.margin)
        return dataclasses.replace(self, row_heights=(tuple(map(float, y_lower)), tuple(map(float, y_upper))))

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

    def control_points(self, design=None) -> np.ndarray:
        """(2·n_chord, 2): the control points [lower row, upper row], moved by `design` (n_design,) if given."""
        if self.lattice == "body-fitted":
            if self.row_heights is None:
                raise ValueError("ffd box: a body-fitted lattice needs its rows fitted to the section (FFDBox.fitted)")
            y = np.r_[self.row_heights[0], self.row_heights[1]]
        else:
            y = np.r_[np.full(self.n_chord, self.y_min), np.full(self.n_chord, self.y_max)]
        if design is not None:
            y = y + self.expansion() @ np.asarray(design, float)
        return np.stack([np.tile(self.stations(), 2), y], axis=1)

    def chord_basis(self, s) -> np.ndarray:
        """(m, n_chord): N_i(s), the lattice's chordwise weights."""
        if self.lattice == "body-fitted":
            return bspline_basis(s, self.n_chord)
        n = self.n_chord - 1
        return np.stack([comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1)], axis=1)

    def box_coordinates(self, points):
        """(s, t) of points (m, 2) in the lattice; a point outside it raises."""
        p = np.asarray(points)
        s = (p[:, 0] - self.x_min) / (self.x_max - self.x_min)
        if self.lattice == "body-fitted":
            if self.row_heights is None:
                raise ValueError("ffd box: a body-fitted lattice needs its rows fitted to the section (FFDBox.fitted)")
            Ns = self.chord_basis(np.clip(s, 0.0, 1.0))
            y_lower, y_upper = Ns @ np.asarray(self.row_heights[0]), Ns @ np.asarray(self.row_heights[1])
            t = (p[:, 1] - y_lower) / (y_upper - y_lower)
        else:
            t = (p[:, 1] - self.y_min) / (self.y_max - self.y_min)
        if np.any((s < 0) | (s > 1) | (t < 0) | (t > 1)):
            raise ValueError("ffd box: the surface does not lie inside the FFD box; enlarge it")
        return s, t

    def basis(self, points) -> np.ndarray:
        """(m, 2·n_chord): the weights of every control point [lower row, upper row] at each point."""
        s, t = self.box_coordinates(points)
        Ns = self.chord_basis(s)
        return np.concatenate([Ns * (1 - t)[:, None], Ns * t[:, None]], axis=1)

    def displacement(self, points, design):
        """(m, 2) displacement of the (undeformed, concrete) points for the design variables (n_design,)."""
        dy = jnp.asarray(self.basis(points) @ self.expansion()) @ jnp.asarray(design)
        return jnp.stack([jnp.zeros_like(dy), dy], axis=-1)
