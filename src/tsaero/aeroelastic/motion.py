"""Prescribed-motion residuals: magnitude and phase of the first harmonic of the pitch (thesis §2.1, eqs. 2.1–2.7).

The n instance values xⁿ of one displacement are the samples x(tᵢ), tᵢ = iT/n, of a periodic signal. Their DFT
(eq. 2.2) gives the harmonic coefficients c_k; the first harmonic, written C_c cos ωt + C_s sin ωt (eqs. 2.3–2.4), is
|x₁| sin(ωt + θ₁) with |x₁| = √(C_c² + C_s²) and θ₁ = asin(C_c/|x₁|) (eqs. 2.5–2.6). The two extra equations of the
coupled system (eq. 2.7) fix |x₁| = ε₀ and θ₁ = θ₀; for the airfoil the constrained displacement is the pitch αⁿ.

Everything is a pure JAX function of the instance values (differentiable; the DFT is written as a real matrix
product so jvp/vjp stay real).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..timespectral import instance_times


def _first_harmonic_rows(n: int):
    """Rows (cos, sin) with C_c = cos_row·x and C_s = sin_row·x (eq. 2.4 from the DFT of eq. 2.2)."""
    phase = instance_times(n, 1.0)
    # c_{±1} = (1/n) Σ_j x_j e^{∓iφ_j}; C_c = Re c₁ + Re c₋₁ = (2/n) Σ x_j cos φ_j, C_s = −Im c₁ + Im c₋₁ = (2/n) Σ x_j sin φ_j
    return 2.0 / n * np.cos(phase), 2.0 / n * np.sin(phase)


def first_harmonic(x):
    """(C_c, C_s) of eq. (2.4) for instance samples x (n,), n ≥ 3."""
    n = x.shape[0]
    if n < 3:
        raise ValueError(f"instances: the first harmonic needs n ≥ 3 instances, got {n}")
    rc, rs = _first_harmonic_rows(n)
    return jnp.dot(jnp.asarray(rc), x), jnp.dot(jnp.asarray(rs), x)


def magnitude_phase(x):
    """(|x₁|, θ₁) of eq. (2.6): x(t) ≈ … + |x₁| sin(ωt + θ₁) + …"""
    cc, cs = first_harmonic(x)
    mag = jnp.sqrt(cc * cc + cs * cs)
    return mag, jnp.arcsin(cc / mag)


def prescribed_motion_residual(x, magnitude: float, phase: float = 0.0):
    """(R_m, R_p) of eq. (2.7): |x₁| − ε₀ and θ₁ − θ₀."""
    mag, theta = magnitude_phase(x)
    return mag - magnitude, theta - phase
