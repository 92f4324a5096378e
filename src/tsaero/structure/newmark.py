"""Newmark-β integration of the typical section, eq. (2.8): M ü + K u = f, u = (h/b, α), time τ = ω_α t.

Average-acceleration variant (β = 1/4, γ = 1/2, the trapezoidal rule): unconditionally stable, second-order
accurate, no numerical damping, and for the free undamped linear structure it conserves the energy
½u̇ᵀMu̇ + ½uᵀKu exactly (up to round-off) — checked in tests. Other (β, γ) are accepted for experiments.

"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
