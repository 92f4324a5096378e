"""The Spalart–Allmaras one-equation model, in its "SA-neg" form (Spalart & Allmaras, La Recherche Aérospatiale 1,
1994 / AIAA 92-0439; the negative branch and the S̃ limiter of Allmaras, Johnson & Spalart, ICCFD7-1902, 2012).

Why SA-neg: Newton's method takes large steps early on, and a step that drives ν̃ slightly negative somewhere
(the edge of the boundary layer, the wake) is normal; the standard model is ill-posed there (S̃ can vanish or turn
negative, f_w blows up), while clipping ν̃ at zero makes the residual non-differentiable and stalls quadratic
convergence. SA-neg keeps the standard model wherever ν̃ ≥ 0 — the converged solution is the standard SA
solution — and continues it for ν̃ < 0 by an equation whose solution decays back to zero, with μ_t = 0 there. The
modified vorticity S̃ is kept from falling below 0.3 Ω by the 2012 paper's smooth limiter instead of a clip.
Included: the f_t2 term (TMR's "SA" baseline, not "SA-noft2"); no trip term.

Scaling: the state carries ρν̃/ν∞ (ν∞ = μ∞/ρ∞ = M/Re, so its free-stream value is 3, TMR's ν̃∞ = 3ν∞), and the
SA residual is divided by ν∞, so both are O(1) next to the mean-flow unknowns (ν∞ is ~1e-7 at Re = 5e6).
"""
from __future__ import annotations

import jax.numpy as jnp

CB1 = 0.1355
CB2 = 0.622
SIGMA = 2.0 / 3.0
KAPPA = 0.41
CW1 = CB1 / KAPPA**2 + (1.0 + CB2) / SIGMA
CW2 = 0.3
CW3 = 2.0
CV1 = 7.1
CT3 = 1.2
CT4 = 0.5
CV2 = 0.7
CV3 = 0.9
CN1 = 16.0
R_MAX = 10.0
NU_TILDE_FREESTREAM_RATIO = 3.0  # ν̃∞/ν∞


def fv1(chi):
    """f_v1(χ) = χ³/(χ³ + c_v1³) for χ ≥ 0; 0 for χ < 0 (SA-neg: no eddy viscosity from a negative ν̃)."""
    c3 = jnp.maximum(chi, 0.0) ** 3
    return c3 / (c3 + CV1**3)


def eddy_viscosity_ratio(rho, nt, mu_ratio):
    """μ_t/μ∞ = ρ ν̃ f_v1 / μ∞ from ρ, ``nt`` = ν̃/ν∞ and μ/μ∞ (χ = ν̃/ν = ρ nt/(μ/μ∞))."""
    chi = rho * nt / mu_ratio
    return rho * jnp.maximum(nt, 0.0) * fv1(chi)


def diffusion_coefficient_ratio(rho, nt, mu_ratio):
    """(μ + ρν̃ f_n)/μ∞: f_n = 1 for ν̃ ≥ 0, (c_n1 + χ³)/(c_n1 − χ³) for ν̃ < 0 (positive for every χ < 0)."""
    chi = rho * nt / mu_ratio
    cn = jnp.minimum(chi, 0.0) ** 3
    fn = jnp.where(chi >= 0.0, 1.0, (CN1 + cn) / (CN1 - cn))
    return mu_ratio + rho * nt * fn


def source(rho, nt, mu_ratio, vorticity, grad_nt, distance, nu_inf):
    """The SA source per unit volume divided by ν∞, for the equation of ρν̃/ν∞:

        ρ[P − D]/ν∞ + (c_b2/σ) ρ |∇ν̃|²/ν∞,

    with ``nt`` = ν̃/ν∞, ``vorticity`` Ω = |∂v/∂x − ∂u/∂y|, ``grad_nt`` (2, …) = ∇(ν̃/ν∞), ``distance`` the wall
    distance d and ``nu_inf`` = M/Re. ν̃ ≥ 0: P = c_b1(1 − f_t2) S̃ ν̃, D = (c_w1 f_w − c_b1 f_t2/κ²)(ν̃/d)²;
    ν̃ < 0 (SA-neg): P = c_b1(1 − c_t3) Ω ν̃, D = −c_w1 (ν̃/d)².
    """
    nu = mu_ratio / rho  # ν/ν∞
    chi = nt / nu
    f1 = fv1(chi)
    fv2 = 1.0 - chi / (1.0 + chi * f1)
    kd2 = (KAPPA * distance) ** 2
    s_bar = nu_inf * nt * fv2 / kd2
    # S̃ = Ω + S̄, continued smoothly below S̄ = −c_v2 Ω so that S̃ ≥ 0.3 Ω (2012 paper, eq. 11)
    den = (CV3 - 2.0 * CV2) * vorticity - s_bar
    safe_den = jnp.where(s_bar >= -CV2 * vorticity, 1.0, den)
    s_tilde = jnp.where(s_bar >= -CV2 * vorticity, vorticity + s_bar,
                        vorticity + vorticity * (CV2**2 * vorticity + CV3 * s_bar) / safe_den)
    ft2 = CT3 * jnp.exp(-CT4 * chi * chi)
    positive_s = s_tilde > 0.0
    r = jnp.where(positive_s, nu_inf * nt / (jnp.where(positive_s, s_tilde, 1.0) * kd2), R_MAX)
    r = jnp.minimum(r, R_MAX)
    g = r + CW2 * (r**6 - r)
    fw = g * ((1.0 + CW3**6) / (g**6 + CW3**6)) ** (1.0 / 6.0)
    production_pos = CB1 * (1.0 - ft2) * s_tilde * nt
    destruction_pos = (CW1 * fw - CB1 * ft2 / KAPPA**2) * nu_inf * nt * nt / (distance * distance)
    production_neg = CB1 * (1.0 - CT3) * vorticity * nt
    destruction_neg = -CW1 * nu_inf * nt * nt / (distance * distance)
    pos = nt >= 0.0
    production = jnp.where(pos, production_pos, production_neg)
    destruction = jnp.where(pos, destruction_pos, destruction_neg)
    cross = CB2 / SIGMA * nu_inf * (grad_nt[0] ** 2 + grad_nt[1] ** 2)
    return rho * (production - destruction + cross)
