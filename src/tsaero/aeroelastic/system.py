"""The coupled time-spectral aeroelastic residual R(q) of eq. (3.1), q = (V_f, ω, uⁿ, ζⁿ) of eq. (3.2).

    R(q) = [R_m; R_p; S_TS; A_TS]:
      R_m, R_p  magnitude and phase of the first harmonic of the pitch αⁿ (eqs. 2.1–2.7),
      S_TS      the time-spectral typical section (eqs. 2.8–2.14) loaded by the flow's C_l, C_m,
      A_TS      the time-spectral Euler residual (eq. 2.29) on the grid moved by αⁿ, hⁿ.

Units: the flow is nondimensionalized by the free stream (ρ∞ = a∞ = c = 1, U∞ = M); the structure by ω_α. The
frequency unknown is ω̄ = ω/ω_α. V_f reaches the flow only through the reduced frequency
k = ω b/U∞ = ω̄/(V_f √μ), i.e. the flow's ω c/a∞ = 2kM, and the structure through the load factor V_f²/π (eq. 2.8).
The plunge unknown is h/b (positive down); the grid moves by h/b · b = h/(2c) chords.

The state and the residual are the same pytree, `AeroelasticState`, with the residual's slots holding
(R_m, R_p, S_TS[h], S_TS[α], A_TS); `Flattener` turns it into the one flat vector Newton works on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..flow.euler import FlowConditions
from ..flow.problem import Motion, TimeSpectralFlow
from .motion import prescribed_motion_residual
from .typical_section import TypicalSection, structural_residual


class AeroelasticState(NamedTuple):
    """q of eq. (3.2): V_f, ω̄ = ω/ω_α, h/b (n,), α (n,) rad, flow ζⁿ (n, 4, ni, nj). Also the residual's layout."""

    vf: jnp.ndarray
    omega: jnp.ndarray
    h: jnp.ndarray
    alpha: jnp.ndarray
    flow: jnp.ndarray


@dataclass(frozen=True, eq=False)
class AeroelasticSystem:
    """Static description of one coupled problem: section, flow problem, prescribed pitch magnitude and phase."""

    section: TypicalSection
    flow: TimeSpectralFlow
    amplitude: float  # ε₀ of eq. (2.7), rad
    phase: float = 0.0  # θ₀ of eq. (2.7), rad

    def __post_init__(self):
        if not (self.amplitude > 0 and np.isfinite(self.amplitude)):
            raise ValueError(f"amplitude: the prescribed pitch magnitude must be > 0, got {self.amplitude}")
        n = self.flow.n
        if n < 3 or n % 2 == 0:
            raise ValueError(f"instances: the coupled system needs an odd number of instances n = 2H+1 ≥ 3, got {n}")

    @property
    def n(self) -> int:
        return self.flow.n

    @property
    def mach(self) -> float:
        return self.flow.cond.mach

    def flow_omega(self, vf, omega_bar):
        """ω c/a∞ = 2 k M with k = ω̄/(V_f √μ)."""
        return 2.0 * self.mach * omega_bar / (vf * np.sqrt(self.section.mu))

    def motion(self, s: AeroelasticState) -> Motion:
        return Motion(self.flow_omega(s.vf, s.omega), s.alpha, 0.5 * s.h)

    def structure_residual(self, vf, omega, h, alpha, cl, cm):
        """(R_m, R_p, S_h (n,), S_α (n,)) for given loads: the rows the motion/CSD preconditioner block inverts."""
        rm, rp = prescribed_motion_residual(alpha, self.amplitude, self.phase)
        S = structural_residual(self.section, vf, omega, jnp.stack([h, alpha]), cl, cm)
        return rm, rp, S[0], S[1]

    def loads(self, s: AeroelasticState):
        """(n, 3) Cl, Cd, Cm (Cm about the elastic axis) per instance."""
        return self.flow.loads(s.flow, self.motion(s))

    def residual(self, s: AeroelasticState) -> AeroelasticState:
        """R(q), eq. (3.1)."""
        m = self.motion(s)
        A = self.flow.residual(s.flow, m)
        loads = self.flow.loads(s.flow, m)
        rm, rp, sh, sa = self.structure_residual(s.vf, s.omega, s.h, s.alpha, loads[:, 0], loads[:, 2])
        return AeroelasticState(rm, rp, sh, sa, A)


def build_system(section: TypicalSection, mach: float, grid, n: int, amplitude_rad: float, phase: float = 0.0,
                 gcl: bool = False, order: int = 2) -> AeroelasticSystem:
    """The coupled system of a section at Mach `mach` on `grid` with n instances (order 1: first-order flow)."""
    cond = FlowConditions(mach, float(np.radians(section.alpha_mean_deg)), order=order)
    p = section.pivot_x
    flow = TimeSpectralFlow(grid, cond, n=n, pivot_x=p, moment_ref=(p, 0.0), gcl=gcl)
    return AeroelasticSystem(section, flow, float(amplitude_rad), float(phase))


class Flattener:
    """The one place the coupled pytree becomes a flat vector: [V_f, ω̄, h/bⁿ, αⁿ, ζⁿ]."""

    def __init__(self, n: int, flow_shape):
        self.n = n
        self.flow_shape = tuple(flow_shape)
        self.n_struct = 2 + 2 * n
        self.size = self.n_struct + int(np.prod(flow_shape))

    def flatten(self, s: AeroelasticState):
        return jnp.concatenate([jnp.reshape(s.vf, (1,)), jnp.reshape(s.omega, (1,)), s.h, s.alpha, s.flow.reshape(-1)])

    def unflatten(self, x) -> AeroelasticState:
        n = self.n
        return AeroelasticState(x[0], x[1], x[2 : 2 + n], x[2 + n : 2 + 2 * n], x[self.n_struct :].reshape(self.flow_shape))


def harmonic_motion(n: int, amplitude: float, phase: float = 0.0, plunge_ratio: complex = 0.0):
    """αⁿ = ε sin(φᵢ + θ₀), φᵢ = 2πi/n, and h/bⁿ = Im(ĥ e^{i(φᵢ+θ₀)})·ε with ĥ the complex plunge/pitch ratio."""
    phi = 2.0 * np.pi * np.arange(n) / n + phase
    alpha = amplitude * np.sin(phi)
    h = amplitude * np.imag(complex(plunge_ratio) * np.exp(1j * phi))
    return alpha, h


def initial_state(system: AeroelasticSystem, vf: float, omega_bar: float, plunge_ratio: complex = 0.0,
                  flow_state=None) -> AeroelasticState:
    """A starting q: the prescribed pitch, the plunge from a complex ratio ĥ/α̂, and a flow state (free stream if None)."""
    if not (vf > 0):
        raise ValueError(f"vf: the starting speed index must be > 0, got {vf}")
    if not (omega_bar > 0):
        raise ValueError(f"omega: the starting frequency ratio ω/ω_α must be > 0, got {omega_bar}")
    alpha, h = harmonic_motion(system.n, system.amplitude, system.phase, plunge_ratio)
    q = system.flow.freestream() if flow_state is None else jnp.asarray(flow_state)
    return AeroelasticState(jnp.asarray(float(vf)), jnp.asarray(float(omega_bar)), jnp.asarray(h), jnp.asarray(alpha), q)
