"""The pitch–plunge typical section and its time-spectral form (thesis §2.2.1, eqs. 2.8–2.14, Appendix A).

Equation of motion in the time τ = ω_α t (eq. 2.8), h positive down, α nose-up about the elastic axis at x = b(1+a)
from the leading edge:

    [1  x_α; x_α  r_α²] [h''/b; α''] + [(ω_h/ω_α)²  0; 0  r_α²] [h/b; α] = (V_f²/π) [−C_l; 2C_m],

with V_f = U∞/(b ω_α √μ), C_l and C_m (about the elastic axis, per chord c = 2b) from the flow.

Units: h/b (`plunge_b`) and ω/ω_α (`omega_ratio`) here; the flow's chords and a∞/c. The two conversions live in
this module only: `plunge_chords` (h/c = ½ h/b) and `TypicalSection.omega_alpha_flow` (ω_α c/a∞ = 2M/(V_f √μ)). The time-spectral
form (eq. 2.12) replaces d²/dτ² by D(ω̄)², ω̄ = ω/ω_α, at the n instances:

    S_TS = Mⁿ D_Q(ω̄) uⁿ + Kⁿ uⁿ − (V_f²/π) f̄ⁿ,   D_Q = Qᵀ diag(D², D²) Q   (eqs. 2.13–2.14).

Here uⁿ is stored per degree of freedom — h/b over the instances, then α — which is exactly Q uⁿ of eq. (A.2), so
D_Q reduces to applying D² to each series. `permutation_q` and `ts_structural_matrix` build the instance-major
matrices of eqs. (2.13)–(2.14) for the tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..timespectral import spectral_derivative_matrix

SEMICHORD = 0.5  # b/c


def plunge_chords(plunge_b):
    """h/c from h/b: the one conversion of the plunge between the structure and the flow grid."""
    return SEMICHORD * plunge_b


@dataclass(frozen=True)
class TypicalSection:
    """Structural parameters of a typical section (Tables 6.7, 6.8). Validated on construction."""

    name: str
    a: float  # elastic axis at x = b(1 + a) from the leading edge
    x_alpha: float  # static unbalance S_α/(m b)
    r_alpha2: float  # squared radius of gyration I_α/(m b²)
    omega_h_ratio: float  # ω_h/ω_α
    mu: float  # mass ratio m/(π ρ∞ b²)
    omega_alpha: float = 100.0  # rad/s, only for reporting dimensional frequencies and time steps

    def __post_init__(self):
        for key in ("a", "x_alpha", "r_alpha2", "omega_h_ratio", "mu", "omega_alpha"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{self.name}: {key} must be a finite number, got {v!r}")
        if self.mu <= 0:
            raise ValueError(f"{self.name}: mu (mass ratio) must be > 0, got {self.mu}")
        if self.r_alpha2 <= 0:
            raise ValueError(f"{self.name}: r_alpha2 (squared radius of gyration) must be > 0, got {self.r_alpha2}")
        if self.omega_h_ratio <= 0:
            raise ValueError(f"{self.name}: omega_h_ratio (ω_h/ω_α) must be > 0, got {self.omega_h_ratio}")
        if self.omega_alpha <= 0:
            raise ValueError(f"{self.name}: omega_alpha must be > 0, got {self.omega_alpha}")
        if self.r_alpha2 - self.x_alpha**2 <= 0:
            raise ValueError(f"{self.name}: r_alpha2 must exceed x_alpha² so the mass matrix is positive definite "
                             f"(got r_alpha2={self.r_alpha2}, x_alpha={self.x_alpha})")

    @property
    def pivot_x(self) -> float:
        """Elastic axis in chords from the leading edge: b(1 + a) with b = 1/2."""
        return SEMICHORD * (1.0 + self.a)

    @property
    def mass(self) -> np.ndarray:
        """M of eq. (2.10)."""
        return np.array([[1.0, self.x_alpha], [self.x_alpha, self.r_alpha2]])

    @property
    def stiffness(self) -> np.ndarray:
        """K of eq. (2.10)."""
        return np.array([[self.omega_h_ratio**2, 0.0], [0.0, self.r_alpha2]])

    def omega_alpha_flow(self, mach, vf):
        """ω_α in flow units a∞/c: V_f = U∞/(b ω_α √μ), U∞ = M a∞, b = c/2 ⇒ ω_α c/a∞ = 2M/(V_f √μ).

        (jnp-traceable: the coupled residual calls it with the unknown V_f.)"""
        return mach / (SEMICHORD * vf * np.sqrt(self.mu))

    def force(self, vf: float, cl: float, cm: float) -> np.ndarray:
        """Right-hand side of eq. (2.8) at one instant: (V_f²/π)[−Cl, 2Cm] (Cm about the elastic axis, nose-up)."""
        return (vf * vf / np.pi) * np.array([-cl, 2.0 * cm])

    def natural_frequencies(self) -> np.ndarray:
        """In-vacuo frequencies ω/ω_α of K φ = ω² M φ, ascending."""
        from scipy.linalg import eigh

        return np.sqrt(eigh(self.stiffness, self.mass, eigvals_only=True))


def load_vector(cl, cm):
    """f̄ⁿ = [−C_l, 2C_m] per instance (eq. 2.11), as (2, n)."""
    return jnp.stack([-cl, 2.0 * cm])


def structural_residual(section: TypicalSection, vf, omega_ratio, u, cl, cm):
    """S_TS of eq. (2.12) for u = [h/b; α] of shape (2, n) (degree of freedom first), ω̄ = ω/ω_α; returns (2, n)."""
    n = u.shape[1]
    D = spectral_derivative_matrix(n, omega_ratio)
    udd = u @ (D @ D).T  # D² applied along the instances of each dof: (Q uⁿ) ↦ diag(D², D²) Q uⁿ
    M, K = jnp.asarray(section.mass), jnp.asarray(section.stiffness)
    return M @ udd + K @ u - vf**2 / jnp.pi * load_vector(cl, cm)


def permutation_q(n: int) -> np.ndarray:
    """Q of eq. (2.14): maps the instance-major [h₁/b, α₁, h₂/b, α₂, …] to [h₁/b … h_n/b, α₁ … α_n] (eq. A.2)."""
    Q = np.zeros((2 * n, 2 * n))
    for i in range(1, 2 * n + 1):
        for j in range(1, 2 * n + 1):
            # eq. (2.14) with the dof of column j being mod(j−1, 2) and the block of row i being ⌈i/n⌉ − 1
            if (j - 1) % 2 == math.ceil(i / n) - 1 and (j - 1) // 2 == (i - 1) % n:
                Q[i - 1, j - 1] = 1.0
    return Q


def ts_structural_matrix(section: TypicalSection, n: int, omega_ratio: float) -> np.ndarray:
    """Mⁿ D_Q(ω̄) + Kⁿ in the instance-major ordering of eq. (2.13)."""
    D = np.asarray(spectral_derivative_matrix(n, omega_ratio))
    Q = permutation_q(n)
    DQ = Q.T @ np.kron(np.eye(2), D @ D) @ Q
    return np.kron(np.eye(n), section.mass) @ DQ + np.kron(np.eye(n), section.stiffness)
