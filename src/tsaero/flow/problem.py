"""The time-spectral flow residual A_TS = D(ω)ζⁿ + R(ζⁿ) on a moving grid, all instances at once (eqs. 2.29–2.31).

`TimeSpectralFlow` holds what is static (grid, flow conditions, n, options); the motion — ω and the section's pitch
αⁿ and plunge hⁿ — is an input pytree, so the aeroelastic system can later drive it with its own unknowns and
differentiate through it. The state ζ has shape (n, 4, ni, nj).

The time term of each cell is d(Aq)/dt = A·(Dq) + q·Ȧ, with the area rate Ȧ from D(ω)Aⁿ (eq. 2.40) or, with
``gcl=True``, from the areas swept by the cell's edges (eq. 2.42), which keeps a uniform flow exactly uniform on
the moving grid.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..mesh.motion import blending_weight, deform_grid
from ..mesh.ogrid import OGrid
from .euler import (
    FlowConditions,
    face_geometry,
    gcl_area_rate,
    pressure_coefficient,
    spatial_residual,
    spectral_radius_sum,
    surface_loads,
)
from .gas import freestream_state
from .timespectral import apply_instances, spectral_derivative_matrix


class Motion(NamedTuple):
    """Inputs that move the grid: ω (nondimensional, per c/a∞), pitch αⁿ (rad), plunge hⁿ (chords, down)."""

    omega: jnp.ndarray
    alpha: jnp.ndarray
    plunge: jnp.ndarray


def sinusoidal_pitch(n: int, omega: float, alpha_amplitude: float, alpha_mean: float = 0.0) -> Motion:
    """αⁿ = α_m + α₁ sin(ω tⁿ), hⁿ = 0 at the n instances (the CT6 forced motion)."""
    t = 2.0 * np.pi / omega * np.arange(n) / n if omega > 0 else np.zeros(n)
    return Motion(jnp.asarray(float(omega)), jnp.asarray(alpha_mean + alpha_amplitude * np.sin(omega * t)), jnp.zeros(n))


def steady_motion(alpha: float = 0.0) -> Motion:
    return Motion(jnp.asarray(0.0), jnp.asarray([alpha]), jnp.zeros(1))


@dataclass(frozen=True, eq=False)
class TimeSpectralFlow:
    """Static description of a time-spectral (n ≥ 1) Euler problem on an O-grid."""

    grid: OGrid
    cond: FlowConditions
    n: int = 1
    pivot_x: float = 0.25
    moment_ref: tuple = (0.25, 0.0)  # body frame; it moves with the section
    gcl: bool = False
    nodes0: np.ndarray = field(init=False, repr=False)
    weight: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"instances: n must be a positive integer, got {self.n!r}")
        object.__setattr__(self, "nodes0", np.asarray(self.grid.nodes, dtype=float))
        object.__setattr__(self, "weight", jnp.asarray(blending_weight(self.grid.nodes)))

    @property
    def shape(self):
        return (self.n, 4, self.grid.ni, self.grid.nj)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    # ---- geometry per instance ----
    def nodes(self, motion: Motion):
        return deform_grid(self.nodes0, self.weight, motion.alpha, motion.plunge, self.pivot_x)

    def geometry(self, motion: Motion):
        nodes = self.nodes(motion)
        D = spectral_derivative_matrix(self.n, motion.omega)
        vel = apply_instances(D, nodes)
        return nodes, jax.vmap(face_geometry)(nodes, vel), D

    # ---- residuals ----
    def residual(self, q, motion: Motion):
        """A_TS(ζⁿ; ω, αⁿ, hⁿ), eq. (2.29): (n, 4, ni, nj)."""
        nodes, geom, D = self.geometry(motion)
        R = jax.vmap(lambda qq, gg, xx: spatial_residual(qq, gg, self.cond, xx))(q, geom, nodes)
        if self.n == 1:
            return R
        return self._time_term(q, geom, D) + R

    def _time_term(self, q, geom, D):
        area = geom.area
        area_rate = jax.vmap(gcl_area_rate)(geom) if self.gcl else apply_instances(D, area)
        return area[:, None] * apply_instances(D, q) + q * area_rate[:, None]

    def local_residual(self, q, motion: Motion):
        """The instance-local part of a first-order residual: what the preconditioner is assembled from.

        It drops the off-diagonal D coupling between instances and keeps the diagonal q·Ȧ term.
        """
        cond = _with_order(self.cond, 1)
        nodes, geom, D = self.geometry(motion)
        R = jax.vmap(lambda qq, gg, xx: spatial_residual(qq, gg, cond, xx, freeze_circulation=True))(q, geom, nodes)
        if self.n == 1:
            return R
        area_rate = jax.vmap(gcl_area_rate)(geom) if self.gcl else apply_instances(D, geom.area)
        return R + q * area_rate[:, None]

    def pseudo_time_scale(self, q, motion: Motion):
        """A/Δt at CFL = 1 for each cell (n, ni, nj): Δt = CFL·A / Σ(|U_rel| + c)|S|."""
        _, geom, _ = self.geometry(motion)
        return jax.vmap(lambda qq, gg: spectral_radius_sum(qq, gg, self.cond))(q, geom)

    def loads(self, q, motion: Motion):
        """(n, 3): Cl, Cd, Cm per instance, Cm about the moment reference carried with the section."""
        nodes, geom, _ = self.geometry(motion)
        ref = self._moment_ref(motion)
        return jax.vmap(lambda qq, gg, xx, rr: surface_loads(qq, gg, xx, self.cond, rr))(q, geom, nodes, ref)

    def _moment_ref(self, motion: Motion):
        mx, my = self.moment_ref
        a, h = motion.alpha, motion.plunge
        dx = mx - self.pivot_x
        return jnp.stack([self.pivot_x + jnp.cos(a) * dx + jnp.sin(a) * my, -jnp.sin(a) * dx + jnp.cos(a) * my - h], -1)

    def wall_cp(self, q, motion: Motion):
        _, geom, _ = self.geometry(motion)
        return jax.vmap(lambda qq, gg: pressure_coefficient(qq, gg, self.cond))(q, geom)

    def freestream(self):
        return jnp.broadcast_to(freestream_state(self.cond.mach, self.cond.alpha_inf, self.shape[2:]), self.shape)


def _with_order(cond: FlowConditions, order: int) -> FlowConditions:
    if cond.order == order:
        return cond
    return dataclasses.replace(cond, order=order)
