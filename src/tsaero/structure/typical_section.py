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
D_Q reduces to applying D² to each series (the instance-major matrices of eqs. 2.13–2.14 are built in the tests).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .. import checks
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
    omega_alpha_rad_s: float = 100.0  # rad/s, only for reporting dimensional frequencies and time steps

    def __post_init__(self):
        for key in ("a", "x_alpha"):
            checks.number(getattr(self, key), f"{key} (section {self.name})")
        for key in ("r_alpha2", "omega_h_ratio", "mu", "omega_alpha_rad_s"):
            checks.positive(getattr(self, key), f"{key} (section {self.name})")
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
