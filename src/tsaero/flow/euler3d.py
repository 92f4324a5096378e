"""Cell-centred finite-volume Euler residual on a moving structured O-H wing grid (thesis §2.3 in 3-D, eqs. 2.29,
2.35–2.42).

The scheme is the 2-D one (`tsaero.flow.euler`) applied face by face in three index directions: the same Roe
flux with Harten's entropy fix and the same MUSCL reconstruction of the primitive variables with van Albada's
limiter (both written per face on arrays and shared, not copied). ALE: every face moves with the mean of its four
nodes' velocities, which come from D(ω) applied to the node coordinates (eq. 2.39); the swept-volume rate of a
cell is the sum of its faces' v̄·S (the 3-D form of eq. 2.42), so a uniform flow stays uniform on a moving grid.

Boundaries (index directions of `tsaero.mesh.wing`):
  i   periodic around the section;
  j=0 slip wall on the wing and its tip cap (pressure-only flux moving with the wall, wall pressure extrapolated
      linearly from the first two cells, as in 2-D); past the cap, where the section has collapsed to a slit, a
      conservative interface: one Roe flux between cell i and its mirror ni−1−i, added to one and subtracted from
      the other;
  j=nj characteristic far field (`farfield_state`, sub- and supersonic);
  k=0 symmetry plane (Roe flux against the mirror state, which carries no mass through the plane);
  k=nk characteristic far field.

Layout: a state is (5, ni, nj, nk) (variables first); nodes are (ni, nj+1, nk+1, 3). Nondimensionalisation as in
2-D (ρ∞ = a∞ = 1, lengths in root chords).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..mesh.wing import cell_volumes, face_area_vectors
from ..pytree import is_concrete, register_problem_pytree
from .euler import _slopes, face_fluxes, farfield_state
from .gas import GAMMA, dot, primitive

# The wing's van Albada ε (the airfoil's is `tsaero.flow.euler.LIMITER_EPS` = 1e-8). With 1e-8 the ONERA M6
# medium solve stalled at ‖R‖ ≈ 1.5e-6 (4.4 orders), the residual in ten wall cells at a weak lower-surface
# compression near the tip where the primitive differences change sign at 1e-3–1e-2: there the limited residual
# is so curved that Newton's step (0.8 % of the state in the patch's own dense Newton) overshoots. ε = 1e-6
# (√ε = 1e-3, the size of those differences) smooths it; shocks, with jumps ≫ 1e-3, stay limited. Measured in
# benchmarks/README.md (M6 medium).
WING_LIMITER_EPS = 1e-6


@dataclass(frozen=True)
class WingFlowConditions:
    """3-D flow conditions: free-stream Mach number and angle of attack α∞ (rad, in the x–z plane) are traced
    leaves (a sweep over Mach reuses one compilation), the gas constant and scheme options static."""

    mach: float
    alpha_inf: float = 0.0
    gamma: float = GAMMA
    order: int = 2  # 1: piecewise constant; 2: MUSCL / van Albada
    entropy_fix: float = 0.05  # Harten's δ as a fraction of the Roe-averaged sound speed
    limiter_eps: float = WING_LIMITER_EPS  # van Albada's ε (on primitive differences)
    # > 0: the far field's inflow/outflow choice blended over |u_n| ≲ farfield_blend·c∞ (`farfield_state`); 0: switched
    farfield_blend: float = 0.0

    def __post_init__(self):
        if is_concrete(self.mach):
            checks.number(self.mach, "mach", 0.0, 5.0)
        checks.number(self.limiter_eps, "limiter_eps", 0.0, 1.0)
        checks.number(self.farfield_blend, "farfield_blend", 0.0, 0.5, open_low=False)
        if is_concrete(self.alpha_inf):
            checks.number(self.alpha_inf, "alpha_inf", -0.5, 0.5, open_low=False, open_high=False)
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order}")

    def freestream_primitive(self):
        """(ρ, u, v, w, p) of the free stream: velocity M(cos α, 0, sin α)."""
        return (1.0, self.mach * jnp.cos(self.alpha_inf), 0.0, self.mach * jnp.sin(self.alpha_inf), 1.0 / self.gamma)


register_problem_pytree(WingFlowConditions, ("mach", "alpha_inf"))


def freestream_state3d(cond: WingFlowConditions, shape):
    """Uniform conservative state (5, *shape)."""
    rho, u, v, w, p = cond.freestream_primitive()
    ones = jnp.ones(shape)
    E = p / (cond.gamma - 1.0) + 0.5 * rho * (u * u + v * v + w * w)
    return jnp.stack([rho * ones, rho * u * ones, rho * v * ones, rho * w * ones, E * ones])


class FaceGeometry3D(NamedTuple):
    """Face area vectors (pointing to increasing index, variables first) and normal grid speeds v̄·S, one instance."""

    Si: jnp.ndarray  # (3, ni, nj, nk): i-face i between cells i−1 and i (periodic)
    Sj: jnp.ndarray  # (3, ni, nj+1, nk): j = 0 wall / slit, j = nj far field
    Sk: jnp.ndarray  # (3, ni, nj, nk+1): k = 0 symmetry plane, k = nk far field
    vgi: jnp.ndarray  # (ni, nj, nk)
    vgj: jnp.ndarray  # (ni, nj+1, nk)
    vgk: jnp.ndarray  # (ni, nj, nk+1)
    volume: jnp.ndarray  # (ni, nj, nk)


def _face_mean(v):
    """Mean of the four nodes of every i-, j- and k-face of a nodal field (ni, nj+1, nk+1, d)."""
    vr = jnp.roll(v, -1, axis=0)
    vi = 0.25 * (v[:, :-1, :-1] + v[:, 1:, :-1] + v[:, 1:, 1:] + v[:, :-1, 1:])
    vj = 0.25 * (v[:, :, :-1] + v[:, :, 1:] + vr[:, :, 1:] + vr[:, :, :-1])
    vk = 0.25 * (v[:, :-1] + vr[:, :-1] + vr[:, 1:] + v[:, 1:])
    return vi, vj, vk


def face_geometry3d(nodes, node_velocity) -> FaceGeometry3D:
    """Face area vectors, face grid speeds (mean node velocity · S) and cell volumes of one instance."""
    Si, Sj, Sk = face_area_vectors(nodes)
    vi, vj, vk = _face_mean(node_velocity)
    return FaceGeometry3D(
        jnp.moveaxis(Si, -1, 0), jnp.moveaxis(Sj, -1, 0), jnp.moveaxis(Sk, -1, 0),
        jnp.sum(vi * Si, axis=-1), jnp.sum(vj * Sj, axis=-1), jnp.sum(vk * Sk, axis=-1),
        cell_volumes(nodes),
    )


def gcl_volume_rate(geom: FaceGeometry3D):
    """dV/dt of every cell as the sum of the volumes swept by its faces (eq. 2.42 in 3-D): GCL by construction."""
    return (jnp.roll(geom.vgi, -1, axis=0) - geom.vgi + geom.vgj[:, 1:] - geom.vgj[:, :-1]
            + geom.vgk[:, :, 1:] - geom.vgk[:, :, :-1])


def symmetry_state(W, normal, vgn):
    """The mirror image of the primitive state W (5, ...) in a plane with area vector `normal` moving at vgn."""
    n = tuple(normal[m] for m in range(3))
    length = jnp.sqrt(dot(n, n))
    n = tuple(c / length for c in n)
    vel = tuple(W[1 + m] for m in range(3))
    un_rel = dot(vel, n) - vgn / length
    return jnp.stack([W[0], *(vel[m] - 2.0 * un_rel * n[m] for m in range(3)), W[4]])


def _wall_heights(geom: FaceGeometry3D):
    length = jnp.sqrt(jnp.sum(geom.Sj[:, :, 0] ** 2, axis=0))
    return geom.volume[:, 0] / length, geom.volume[:, 1] / length


def wall_pressure3d(W, geom: FaceGeometry3D):
    """Pressure on the j = 0 faces (ni, nk), linear extrapolation from the first two cells along the grid line."""
    p0, p1 = W[4][:, 0], W[4][:, 1]
    h0, h1 = _wall_heights(geom)
    return p0 - (p1 - p0) * h0 / (h0 + h1)


def spatial_residual3d(q, geom: FaceGeometry3D, cond: WingFlowConditions, interface, freeze_interface=False):
    """R(q): the sum of outward fluxes of every cell, (5, ni, nj, nk), for one instance.

    ``interface`` (nk,) marks the spanwise layers whose j = 0 faces are the slit interface (static, NumPy).
    ``freeze_interface`` cuts the mirror cell's state out of the derivative, which keeps the Jacobian
    stencil-local (7-point) for the coloured preconditioner assembly; the residual's value changes only by
    round-off.
    """
    W = jnp.stack(primitive(q, cond.gamma))  # (5, ni, nj, nk)
    ni = W.shape[1]
    iface = jnp.asarray(np.asarray(interface, dtype=bool))[None, None, :]
    # Cell i ↔ ni−1−i across the collapsed section: a reversal of the i axis (a flip, not a gather).
    W_across = jnp.flip(W[:, :, 0], axis=1)  # (5, ni, nk): the cell on the other side of the slit
    if freeze_interface:
        W_across = jax.lax.stop_gradient(W_across)
    W_inf = cond.freestream_primitive()

    # One far-field state and one Roe flux call for all faces of the block, boundaries included (left and right
    # states concatenated, flattened): the flux is the bulk of the compiled program, and every separate call of it
    # adds compile time (measured: three calls compile the vjp in 16 s on the tiny grid, one in about half that).
    nj, nk = W.shape[2], W.shape[3]
    Wff = jnp.stack(farfield_state(
        jnp.concatenate([W[:, :, -1].reshape(5, -1), W[..., -1].reshape(5, -1)], axis=1),
        jnp.concatenate([geom.Sj[:, :, -1].reshape(3, -1), geom.Sk[..., -1].reshape(3, -1)], axis=1),
        jnp.concatenate([geom.vgj[:, -1].reshape(-1), geom.vgk[..., -1].reshape(-1)]), cond, W_inf))
    Wb = Wff[:, : ni * nk].reshape(5, ni, nk)  # outside state of the j = nj faces
    Wbk = Wff[:, ni * nk:].reshape(5, ni, nj)  # outside state of the k = nk faces
    S_sym, vg_sym = geom.Sk[:, :, :, 0], geom.vgk[:, :, 0]

    if cond.order == 2:
        Wp = jnp.concatenate([W[:, -1:], W, W[:, :1]], axis=1)  # i periodic
        si = _slopes(Wp, axis=1, eps=cond.limiter_eps)
        ghost = jnp.where(iface, W_across, 2.0 * W[:, :, 0] - W[:, :, 1])  # across the slit, or extrapolated
        sj = _slopes(jnp.concatenate([ghost[:, :, None], W, Wb[:, :, None]], axis=2), axis=2, eps=cond.limiter_eps)
        Wp = jnp.concatenate([symmetry_state(W[..., 0], S_sym, vg_sym)[..., None], W, Wbk[..., None]], axis=3)
        sk = _slopes(Wp, axis=3, eps=cond.limiter_eps)
        # the reconstruction at each cell's + and − face along each direction
        Wi_p, Wi_m = W + 0.5 * si, W - 0.5 * si
        Wj_p, Wj_m = W + 0.5 * sj, W - 0.5 * sj
        Wk_p, Wk_m = W + 0.5 * sk, W - 0.5 * sk
    else:
        Wi_p = Wi_m = Wj_p = Wj_m = Wk_p = Wk_m = W

    # i faces: face i between cells i−1 and i
    WLi, WRi = jnp.roll(Wi_p, 1, axis=1), Wi_m
    # j faces: j = 0 the slit's other side (its flux is used only on the slit), j = nj the far-field state
    W_face0_across = jnp.flip(Wj_m[:, :, 0], axis=1)  # the mirror cell's reconstruction at the same face
    if freeze_interface:
        W_face0_across = jax.lax.stop_gradient(W_face0_across)
    WLj = jnp.concatenate([W_face0_across[:, :, None], Wj_p[:, :, :-1], W[:, :, -1:]], axis=2)
    WRj = jnp.concatenate([Wj_m, Wb[:, :, None]], axis=2)
    # k faces: k = 0 the mirror state (symmetry plane), k = nk the far-field state
    W_sym = symmetry_state(Wk_m[..., 0], S_sym, vg_sym)
    WLk = jnp.concatenate([W_sym[..., None], Wk_p[..., :-1], W[..., -1:]], axis=3)
    WRk = jnp.concatenate([Wk_m, Wbk[..., None]], axis=3)

    Fi, Fj, Fk = face_fluxes(((WLi, WRi, geom.Si, geom.vgi), (WLj, WRj, geom.Sj, geom.vgj),
                              (WLk, WRk, geom.Sk, geom.vgk)), cond)

    # j = 0: slip wall (pressure only), or the slit interface: one flux per pair, ± to the two cells
    S_w, vg_w = geom.Sj[:, :, 0], geom.vgj[:, 0]
    pw = wall_pressure3d(W, geom)
    F_wall = jnp.stack([jnp.zeros_like(pw), pw * S_w[0], pw * S_w[1], pw * S_w[2], pw * vg_w])
    if freeze_interface:
        F_slit = Fj[:, :, 0]  # each cell its own flux (equal to round-off): no dependence on the mirror's state
    else:
        half = ni // 2
        F_pair = Fj[:, :half, 0]
        F_slit = jnp.concatenate([F_pair, -jnp.flip(F_pair, axis=1)], axis=1)  # cell ni−1−i: same flux, −normal
    Fj = jnp.concatenate([jnp.where(iface, F_slit, F_wall)[:, :, None], Fj[:, :, 1:]], axis=2)

    return (jnp.roll(Fi, -1, axis=1) - Fi) + (Fj[:, :, 1:] - Fj[:, :, :-1]) + (Fk[..., 1:] - Fk[..., :-1])


def spectral_radius_sum3d(q, geom: FaceGeometry3D, cond: WingFlowConditions):
    """Σ over the three grid directions of (|U_rel| + c)|S̄| per cell, for local pseudo-time steps."""
    r, u, v, w, p = primitive(q, cond.gamma)
    c = jnp.sqrt(cond.gamma * p / r)
    vel = (u, v, w)

    def lam(S, vg):
        return jnp.abs(dot(vel, tuple(S[m] for m in range(3))) - vg) + c * jnp.sqrt(jnp.sum(S * S, axis=0))

    Si = 0.5 * (geom.Si + jnp.roll(geom.Si, -1, axis=1))
    vgi = 0.5 * (geom.vgi + jnp.roll(geom.vgi, -1, axis=0))
    Sj = 0.5 * (geom.Sj[:, :, 1:] + geom.Sj[:, :, :-1])
    vgj = 0.5 * (geom.vgj[:, 1:] + geom.vgj[:, :-1])
    Sk = 0.5 * (geom.Sk[..., 1:] + geom.Sk[..., :-1])
    vgk = 0.5 * (geom.vgk[..., 1:] + geom.vgk[..., :-1])
    return lam(Si, vgi) + lam(Sj, vgj) + lam(Sk, vgk)


# ---------------------------------------------------------------------------------------------------------------
# Loads: the wall faces (j = 0 outside the slit) only


def wall_face_forces(q, geom: FaceGeometry3D, cond: WingFlowConditions, interface):
    """Force of the fluid on every j = 0 face, −(p_w − p∞) S (3, ni, nk); zero on the slit (no body there)."""
    W = jnp.stack(primitive(q, cond.gamma))
    dp = wall_pressure3d(W, geom) - 1.0 / cond.gamma
    wall = jnp.asarray(~np.asarray(interface, dtype=bool))[None, :]
    return -jnp.where(wall, dp, 0.0)[None] * geom.Sj[:, :, 0]


def wall_pressure_coefficient(q, geom: FaceGeometry3D, cond: WingFlowConditions):
    """C_p = (p_w − p∞)/q∞ on every j = 0 face (ni, nk) (the slit's values are meaningless)."""
    W = jnp.stack(primitive(q, cond.gamma))
    return (wall_pressure3d(W, geom) - 1.0 / cond.gamma) / (0.5 * cond.mach**2)


def wing_loads(q, geom: FaceGeometry3D, nodes, cond: WingFlowConditions, interface, ref_area, ref_chord,
               moment_ref):
    """(C_L, C_D, C_M) of one instance: forces over q∞ S_ref, C_M about `moment_ref` (3,) over q∞ S_ref c_ref,
    positive nose up (about +y). Lift ⟂ and drag ∥ to the free stream in the x–z plane."""
    f = wall_face_forces(q, geom, cond, interface)  # (3, ni, nk)
    xr = jnp.roll(nodes[:, 0], -1, axis=0)
    centre = 0.25 * (nodes[:, 0, :-1] + nodes[:, 0, 1:] + xr[:, 1:] + xr[:, :-1])  # (ni, nk, 3)
    rx = centre[..., 0] - moment_ref[0]
    rz = centre[..., 2] - moment_ref[2]
    Fx, Fz = f[0].sum(), f[2].sum()
    My = (rz * f[0] - rx * f[2]).sum()
    qinf = 0.5 * cond.mach**2
    ca, sa = jnp.cos(cond.alpha_inf), jnp.sin(cond.alpha_inf)
    cl = (-Fx * sa + Fz * ca) / (qinf * ref_area)
    cd = (Fx * ca + Fz * sa) / (qinf * ref_area)
    cm = My / (qinf * ref_area * ref_chord)
    return jnp.stack([cl, cd, cm])


def sectional_lift(q, geom: FaceGeometry3D, cond: WingFlowConditions, interface, span_nodes, chords):
    """Sectional C_l of every spanwise layer: lift per unit span over q∞ c(y) (nk,), zero on the slit."""
    f = wall_face_forces(q, geom, cond, interface)
    ca, sa = jnp.cos(cond.alpha_inf), jnp.sin(cond.alpha_inf)
    lift = (-f[0] * sa + f[2] * ca).sum(axis=0)
    dy = jnp.diff(jnp.asarray(span_nodes))
    return lift / (0.5 * cond.mach**2 * dy * jnp.asarray(chords))


def generalized_forces(q, geom: FaceGeometry3D, cond: WingFlowConditions, interface, surface_modes):
    """Q_m = Σ_faces f·φ̄_m: the work of the wall pressure on the nodal mode shapes φ_m, the discrete
    −∫ (p − p∞) n·φ_m dA with n out of the body (what the modal structure of eqs. 2.15–2.28 needs).

    surface_modes: (m, ni, nk+1, 3) wall-node shapes; φ̄ is the mean of a face's four nodes. Free-stream units
    (pressure in ρ∞a∞², areas in root chords²).
    """
    f = wall_face_forces(q, geom, cond, interface)
    phi = jnp.asarray(surface_modes)
    pr = jnp.roll(phi, -1, axis=1)
    face = 0.25 * (phi[:, :, :-1] + phi[:, :, 1:] + pr[:, :, 1:] + pr[:, :, :-1])  # (m, ni, nk, 3)
    return jnp.einsum("mikd,dik->m", face, f)
