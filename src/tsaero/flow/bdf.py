"""The physical-time step of the time-accurate Euler reference: BDF2 (BDF1 first) on the moving grid.

The semi-discrete ALE equations of §2.3 per cell, d(A q)/dt + R(q) = 0 (the same spatial residual R, eqs.
2.35–2.37, that the time-spectral residual eq. 2.29 uses), are discretized in physical time by the backward
difference formula

    (c₀ A^{m+1} q^{m+1} + c₁ A^m q^m + c₂ A^{m−1} q^{m−1}) / Δt + R(q^{m+1}; x^{m+1}, ẋ^{m+1}) = 0,

BDF2: (c₀, c₁, c₂) = (3/2, −2, 1/2); the very first step (one level of history only) is BDF1, (1, −1, 0). The
node velocities ẋ^{m+1} are the same BDF of the node positions, so grid and flow are advanced by one formula.

With ``gcl=True`` the time term is written as A^{m+1}·(BDF of q) + q^{m+1}·Ȧ, with the area rate Ȧ the sum of the
areas swept by the cell's edges at the face grid speeds (eq. 2.42) — the same choice the time-spectral residual
makes for its GCL option — so a uniform flow stays exactly uniform on the moving grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh import cell_areas
from .euler import face_geometry, gcl_area_rate, spatial_residual, spectral_radius_sum
from .problem import MovingGridFlow, register_flow_problem

BDF1 = (1.0, -1.0, 0.0)
BDF2 = (1.5, -2.0, 0.5)


def bdf_coefficients(order: int, ratio: float = 1.0) -> tuple:
    """(c₀, c₁, c₂) of d(·)/dt ≈ (c₀ y^{m+1} + c₁ y^m + c₂ y^{m−1})/Δt for BDF1 or BDF2; ``ratio`` ω =
    Δt/Δt_prev, the step over the previous one: variable-step BDF2, (1+2ω)/(1+ω), −(1+ω), ω²/(1+ω) — exact
    for quadratics (ω = 1: 3/2, −2, 1/2); zero-stable for ω < 1 + √2."""
    if order == 1:
        return BDF1
    if order == 2:
        if not (0.0 < ratio < 1.0 + np.sqrt(2.0)):
            raise ValueError(f"ratio: a BDF2 step over the previous one must be in (0, 1 + √2), got {ratio!r}")
        w = float(ratio)
        return ((1.0 + 2.0 * w) / (1.0 + w), -(1.0 + w), w * w / (1.0 + w))
    raise ValueError(f"order: BDF order must be 1 or 2, got {order!r}")


def bdf_derivative(coef, dt, y_new, y_prev, y_prev2):
    """(c₀ y^{m+1} + c₁ y^m + c₂ y^{m−1}) / Δt — the one BDF formula used for states, areas×states and nodes."""
    return (coef[0] * y_new + coef[1] * y_prev + coef[2] * y_prev2) / dt


def bdf_time_term(coef, dt, area_new, q_new, area_prev, q_prev, area_prev2, q_prev2, area_rate=None):
    """The physical-time term of one cell equation.

    Conservative: BDF of (A q). With ``area_rate`` (the GCL option): A^{m+1}·BDF(q) + q^{m+1}·Ȧ.
    """
    if area_rate is None:
        return bdf_derivative(coef, dt, area_new * q_new, area_prev * q_prev, area_prev2 * q_prev2)
    return area_new * bdf_derivative(coef, dt, q_new, q_prev, q_prev2) + q_new * area_rate


@dataclass(frozen=True, eq=False)
class TimeAccurateFlow(MovingGridFlow):
    """One physical step of the time-accurate Euler problem; grid, motion and loads are `MovingGridFlow`'s, so the
    time-accurate and time-spectral solutions see the same moving grids. α nose-up (rad), plunge in chords, down."""

    @property
    def shape(self):
        return (4, self.grid.ni, self.grid.nj)

    def _levels(self, alpha3, plunge3, coef, dt, nodes0=None):
        x = self.nodes(alpha3, plunge3, nodes0)  # levels m+1, m, m−1
        return x, face_geometry(x[0], bdf_derivative(coef, dt, x[0], x[1], x[2]))

    def step_residual(self, q, q_prev, alpha3, plunge3, coef, dt, order=None, freeze_circulation=False, nodes0=None):
        """R*(q^{m+1}) of one physical step, (4, ni, nj).

        q_prev (2, 4, ni, nj): q^m, q^{m−1}; alpha3, plunge3 (3,): the section at m+1, m, m−1; coef (3,): BDF
        coefficients; dt: the physical step (a traced scalar, so one compiled function serves every step).
        """
        x, geom = self._levels(alpha3, plunge3, coef, dt, nodes0)
        R = spatial_residual(q, geom, self.conditions(order), x[0], freeze_circulation=freeze_circulation)
        rate = gcl_area_rate(geom) if self.gcl else None
        T = bdf_time_term(coef, dt, geom.area, q, cell_areas(x[1]), q_prev[0], cell_areas(x[2]), q_prev[1], rate)
        return T + R

    def local_residual(self, qn, q_prev, alpha3, plunge3, coef, dt):
        """First-order, circulation-frozen step residual on a (1, 4, ni, nj) state: the preconditioner's source."""
        return self.step_residual(qn[0], q_prev, alpha3, plunge3, coef, dt, order=1, freeze_circulation=True)[None]

    def pseudo_time_scale(self, q, alpha3, plunge3, coef, dt):
        _, geom = self._levels(alpha3, plunge3, coef, dt)
        return spectral_radius_sum(q, geom, self.cond)

    def loads(self, q, alpha, plunge_c):
        """[Cl, Cd, Cm] at one position; Cm about the moment reference carried with the section."""
        return self.loads_at(q[None], alpha, plunge_c)[0]


register_flow_problem(TimeAccurateFlow)
