"""The time-spectral Euler problem on a deforming O-H wing grid, A_TS = D(ω)(Vζ)ⁿ + R(ζⁿ) (eqs. 2.29–2.31 in 3-D).

The motion is an input pytree: ω c_r/a∞ and the node displacements of every instance (n, ni, nj+1, nk+1, 3), so
a modal structure can drive the flow with its own unknowns (displacements = Σ_m ηᵐ φ_m) and get ∂R/∂η from the
same jvp/vjp. The node velocities are D(ω) applied to the node coordinates (eq. 2.39). The time term of each cell
is V·(Dq) + q·V̇, with V̇ = D(ω)Vⁿ (eq. 2.40) or, with ``gcl=True``, the faces' swept volumes (eq. 2.42 in 3-D).

The state has shape (n, 5, ni, nj, nk). The class follows `tsaero.flow.problem.TimeSpectralFlow` method for
method (residual, local_residual, pseudo_time_scale, freestream, cell_measure), so the flat-vector `FlowSystem`
and the Newton–Krylov driver serve both unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..mesh.wing import WingGrid
from ..pytree import register_problem_pytree
from ..timespectral import apply_instances, instance_times, spectral_derivative_matrix
from .euler3d import (
    WingFlowConditions,
    face_geometry3d,
    freestream_state3d,
    gcl_volume_rate,
    generalized_forces,
    sectional_lift,
    spatial_residual3d,
    spectral_radius_sum3d,
    wall_pressure_coefficient,
    wing_loads,
)


class WingMotion(NamedTuple):
    """Inputs that move the wing grid: ω c_r/a∞ and the node displacements (n, ni, nj+1, nk+1, 3), root chords."""

    omega_flow: jnp.ndarray
    displacement: jnp.ndarray


def steady_wing_motion(grid: WingGrid) -> WingMotion:
    return WingMotion(jnp.asarray(0.0), jnp.zeros((1,) + grid.nodes.shape))


def modal_motion(n: int, omega_flow: float, mode, amplitude: float, phase: float = 0.0) -> WingMotion:
    """One volume mode shape (ni, nj+1, nk+1, 3) oscillating as amplitude·sin(ω tⁿ + phase) at n instances."""
    t = instance_times(n, omega_flow) if omega_flow > 0 else np.zeros(n)
    eta = amplitude * np.sin(omega_flow * t + phase)
    return WingMotion(jnp.asarray(float(omega_flow)), jnp.asarray(eta)[:, None, None, None, None] * jnp.asarray(mode))


@dataclass(frozen=True, eq=False)
class TimeSpectralWingFlow:
    """The time-spectral (n ≥ 1; n = 1 is steady) Euler problem on a wing's O-H grid."""

    grid: WingGrid
    cond: WingFlowConditions
    n: int = 1
    gcl: bool = False
    moment_ref: tuple = (0.25, 0.0, 0.0)  # root chords; C_M about it, nose up
    nodes0: jnp.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"instances: n must be a positive integer, got {self.n!r}")
        if len(self.moment_ref) != 3:
            raise ValueError(f"moment_ref: must be a point (x, y, z), got {self.moment_ref!r}")
        object.__setattr__(self, "nodes0", jnp.asarray(self.grid.nodes, dtype=float))

    @property
    def shape(self):
        return (self.n, 5, self.grid.ni, self.grid.nj, self.grid.nk)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def interface(self) -> np.ndarray:
        return self.grid.interface

    def conditions(self, order: int | None = None) -> WingFlowConditions:
        if order is None or order == self.cond.order:
            return self.cond
        return replace(self.cond, order=order)  # every other field (ε, entropy fix, traced Mach) carried over

    def nodes(self, motion: WingMotion, nodes0=None):
        """Nodes (n, ni, nj+1, nk+1, 3) of every instance."""
        x0 = self.nodes0 if nodes0 is None else nodes0
        return x0[None] + motion.displacement

    def geometry(self, motion: WingMotion, nodes0=None):
        """Nodes, face geometry (grid speeds from D(ω) applied to the nodes, eq. 2.39) and D(ω)."""
        nodes = self.nodes(motion, nodes0)
        D = spectral_derivative_matrix(self.n, motion.omega_flow)
        return nodes, jax.vmap(face_geometry3d)(nodes, apply_instances(D, nodes)), D

    @staticmethod
    def cell_measure(geom):
        """The cell volumes (n, ni, nj, nk): the mass matrix of the time term."""
        return geom.volume

    def _spatial(self, q, geom, order=None, freeze_interface=False):
        cond = self.conditions(order)
        iface = self.interface
        return jax.vmap(lambda qq, gg: spatial_residual3d(qq, gg, cond, iface, freeze_interface))(q, geom)

    def _volume_rate(self, geom, D):
        return jax.vmap(gcl_volume_rate)(geom) if self.gcl else apply_instances(D, geom.volume)

    def residual(self, q, motion: WingMotion, nodes0=None):
        """A_TS(ζⁿ; ω, displacements, x₀), eq. (2.29) in 3-D: (n, 5, ni, nj, nk)."""
        _, geom, D = self.geometry(motion, nodes0)
        R = self._spatial(q, geom)
        if self.n == 1:
            return R
        return geom.volume[:, None] * apply_instances(D, q) + q * self._volume_rate(geom, D)[:, None] + R

    def local_residual(self, q, motion: WingMotion, nodes0=None):
        """The instance-local first-order residual the preconditioner is assembled from: no D coupling between
        instances (the diagonal q·V̇ term kept) and the slit's mirror coupling frozen (a 7-point stencil)."""
        _, geom, D = self.geometry(motion, nodes0)
        R = self._spatial(q, geom, order=1, freeze_interface=True)
        return R if self.n == 1 else R + q * self._volume_rate(geom, D)[:, None]

    def pseudo_time_scale(self, q, motion: WingMotion, nodes0=None):
        """V/Δt at CFL = 1 for each cell (n, ni, nj, nk)."""
        _, geom, _ = self.geometry(motion, nodes0)
        return jax.vmap(lambda qq, gg: spectral_radius_sum3d(qq, gg, self.cond))(q, geom)

    def _static_geometry(self, motion, nodes0):
        # Loads see the instantaneous wall, never the grid speeds.
        nodes = self.nodes(motion, nodes0)
        return nodes, jax.vmap(face_geometry3d)(nodes, jnp.zeros_like(nodes))

    def loads(self, q, motion: WingMotion, nodes0=None):
        """(n, 3): C_L, C_D, C_M per instance on the half wing's planform area and mean aerodynamic chord."""
        nodes, geom = self._static_geometry(motion, nodes0)
        pf = self.grid.wing.planform
        ref = jnp.asarray(self.moment_ref, dtype=float)
        return jax.vmap(lambda qq, gg, xx: wing_loads(qq, gg, xx, self.cond, self.interface, pf.area,
                                                      pf.mean_aerodynamic_chord, ref))(q, geom, nodes)

    def wall_cp(self, q, motion: WingMotion, nodes0=None):
        """C_p on the j = 0 faces (n, ni, nk); only the layers with ``grid.wall`` are wing surface."""
        _, geom = self._static_geometry(motion, nodes0)
        return jax.vmap(lambda qq, gg: wall_pressure_coefficient(qq, gg, self.cond))(q, geom)

    def sectional_cl(self, q, motion: WingMotion, nodes0=None):
        """(n, nk) sectional lift coefficients of the spanwise layers (mid-layer stations: `span_stations`)."""
        _, geom = self._static_geometry(motion, nodes0)
        ys = self.grid.span_nodes
        chords = self.grid.wing.planform.chord(0.5 * (ys[1:] + ys[:-1]))
        return jax.vmap(lambda qq, gg: sectional_lift(qq, gg, self.cond, self.interface, ys, chords))(q, geom)

    def span_stations(self) -> np.ndarray:
        ys = self.grid.span_nodes
        return 0.5 * (ys[1:] + ys[:-1])

    def generalized_forces(self, q, motion: WingMotion, surface_modes, nodes0=None):
        """(n, m): Σ f·φ̄_m per instance for wall-node mode shapes (m, ni, nk+1, 3)."""
        _, geom = self._static_geometry(motion, nodes0)
        return jax.vmap(lambda qq, gg: generalized_forces(qq, gg, self.cond, self.interface, surface_modes))(q, geom)

    def freestream(self):
        return jnp.broadcast_to(freestream_state3d(self.cond, self.shape[2:]), self.shape)


# A pytree so the shared FlowSystem can pass it to its jitted functions: the conditions (Mach, angle) and the
# nodes are traced, so a sweep in Mach compiles once per grid level and instance count.
register_problem_pytree(TimeSpectralWingFlow, ("cond", "nodes0"),
                        static_keys={"grid": lambda g: (g.wing, g.level, tuple(g.nodes.shape))})
