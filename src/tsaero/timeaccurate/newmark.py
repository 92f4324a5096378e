"""Newmark-β integration of the typical section, eq. (2.8): M ü + K u = f, u = (h/b, α), time τ = ω_α t.

Average-acceleration variant (β = 1/4, γ = 1/2, the trapezoidal rule): unconditionally stable, second-order
accurate, no numerical damping, and for the free undamped linear structure it conserves the energy
½u̇ᵀMu̇ + ½uᵀKu exactly (up to round-off) — checked in tests. Other (β, γ) are accepted for experiments.

The typical-section parameters live in `TypicalSection`; they duplicate what tsaero.aeroelastic.cases defines for
the time-spectral solver (to be unified).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TypicalSection:
    """Pitch–plunge section of eq. (2.8). a: elastic axis in semichords aft of mid-chord; b = c/2."""

    name: str
    a: float
    x_alpha: float
    r_alpha2: float
    omega_ratio: float  # ω_h / ω_α
    mu: float
    omega_alpha: float = 100.0  # rad/s, only to convert Δt in seconds (Table 6.7)

    def __post_init__(self):
        if self.r_alpha2 <= self.x_alpha**2:
            raise ValueError(f"{self.name}: r_alpha2 must exceed x_alpha² (positive-definite mass), got {self.r_alpha2}")
        if self.mu <= 0 or self.omega_ratio <= 0 or self.omega_alpha <= 0:
            raise ValueError(f"{self.name}: mu, omega_ratio and omega_alpha must be > 0")

    @property
    def pivot_x(self) -> float:
        """Elastic axis in chords from the leading edge: (1 + a)/2."""
        return 0.5 * (1.0 + self.a)

    @property
    def mass(self) -> np.ndarray:
        return np.array([[1.0, self.x_alpha], [self.x_alpha, self.r_alpha2]])

    @property
    def stiffness(self) -> np.ndarray:
        return np.diag([self.omega_ratio**2, self.r_alpha2])

    def omega_alpha_nd(self, mach: float, vf: float) -> float:
        """ω_α in flow units a∞/c: V_f = U∞/(b ω_α √μ), U∞ = M a∞, b = c/2 ⇒ ω_α c/a∞ = 2M/(V_f √μ)."""
        if vf <= 0:
            raise ValueError(f"vf: speed index must be > 0, got {vf}")
        return 2.0 * mach / (vf * np.sqrt(self.mu))

    def force(self, vf: float, cl: float, cm: float) -> np.ndarray:
        """Right-hand side of eq. (2.8): (V_f²/π)[−Cl, 2Cm] (Cm about the elastic axis, nose-up)."""
        return (vf * vf / np.pi) * np.array([-cl, 2.0 * cm])


THOMAS_LCO = TypicalSection("thomas-lco", a=-0.6, x_alpha=0.25, r_alpha2=0.75, omega_ratio=0.5, mu=75.0)
ISOGAI_A = TypicalSection("isogai", a=-2.0, x_alpha=1.8, r_alpha2=3.48, omega_ratio=1.0, mu=60.0)
SECTIONS = {"thomas-lco": THOMAS_LCO, "isogai": ISOGAI_A}


def get_section(name: str) -> TypicalSection:
    try:
        return SECTIONS[name.lower()]
    except KeyError:
        raise ValueError(f"case: unknown typical section {name!r}; allowed: {', '.join(sorted(SECTIONS))}") from None


@dataclass
class NewmarkState:
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Newmark:
    """u^{m+1} = u + Δτ v + Δτ²[(½−β)a + β a^{m+1}],  v^{m+1} = v + Δτ[(1−γ)a + γ a^{m+1}],
    with M a^{m+1} + K u^{m+1} = f^{m+1}."""

    def __init__(self, M, K, dtau: float, beta: float = 0.25, gamma: float = 0.5):
        if not (np.isfinite(dtau) and dtau > 0):
            raise ValueError(f"dt: structural time step must be > 0, got {dtau!r}")
        self.M, self.K = np.asarray(M, float), np.asarray(K, float)
        self.dtau, self.beta, self.gamma = float(dtau), float(beta), float(gamma)
        self._lhs = np.linalg.inv(self.M + self.beta * self.dtau**2 * self.K)

    def initial(self, u0, v0, f0) -> NewmarkState:
        u0, v0 = np.asarray(u0, float), np.asarray(v0, float)
        return NewmarkState(u0, v0, np.linalg.solve(self.M, np.asarray(f0, float) - self.K @ u0))

    def predict(self, s: NewmarkState) -> np.ndarray:
        """Displacement at m+1 if a^{m+1} = a^m (the starting guess of the coupling iterations)."""
        return s.u + self.dtau * s.v + 0.5 * self.dtau**2 * s.a

    def step(self, s: NewmarkState, f_new) -> NewmarkState:
        dt, b, g = self.dtau, self.beta, self.gamma
        u_star = s.u + dt * s.v + dt * dt * (0.5 - b) * s.a
        a_new = self._lhs @ (np.asarray(f_new, float) - self.K @ u_star)
        return NewmarkState(u_star + b * dt * dt * a_new, s.v + dt * ((1.0 - g) * s.a + g * a_new), a_new)

    def energy(self, s: NewmarkState) -> float:
        return float(0.5 * s.v @ self.M @ s.v + 0.5 * s.u @ self.K @ s.u)
