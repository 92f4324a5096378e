"""Cell-centred finite-volume Euler residual on a moving structured O-grid (thesis §2.3, eqs. 2.29, 2.35–2.42).

Spatial scheme: Roe's approximate Riemann solver with Harten's entropy fix, second order by MUSCL reconstruction of
the primitive variables with van Albada's smooth limiter. Chosen over JST scalar dissipation because every piece
is differentiable (van Albada has no max/min switch, the entropy fix is C¹), which Newton's method needs to reach
quadratic convergence, and because the upwind flux resolves the shock in fewer cells on the coarse grids.

ALE: fluxes use the velocity relative to the face (eqs. 2.35–2.37); the face velocity is the mean of its two
nodes' velocities, which come from spectral differentiation of the node coordinates over the instances
(eq. 2.39). The semi-discrete form per cell is d(A q)/dt + R(q) = 0 with R the sum of outward fluxes.

Boundaries: slip wall (j = 0) with the wall's own velocity — the wall flux is pressure only, with the wall pressure
extrapolated linearly from the first two cells; characteristic (Riemann-invariant) far field (j = nj).

Layout: a state is (4, ni, nj) (variables first so each operation runs on contiguous planes); the grid is nodes
(ni, nj+1, 2), i periodic around the airfoil.
"""
from __future__ import annotations

import contextlib
import contextvars
import itertools
import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..mesh import cell_areas
from ..pytree import is_concrete, register_problem_pytree
from .gas import GAMMA, dot, freestream_primitive, primitive

LIMITER_EPS = 1e-8


@dataclass(frozen=True)
class FlowConditions:
    """Flow conditions: the Mach number and free-stream angle are traced leaves (a sweep over them reuses one
    compilation), the gas constant and scheme options static (`tsaero.pytree`)."""

    mach: float
    alpha_inf: float = 0.0  # free-stream angle (rad)
    gamma: float = GAMMA
    order: int = 2  # 1: piecewise constant; 2: MUSCL / van Albada
    entropy_fix: float = 0.05  # Harten's δ as a fraction of the Roe-averaged sound speed
    vortex_correction: bool = False  # far-field free stream corrected by the lifting airfoil's point vortex

    def __post_init__(self):
        if is_concrete(self.mach) and not (0.0 < self.mach < 1.0):
            raise ValueError(f"mach must be in (0, 1) for this subsonic far field, got {self.mach}")
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order}")


register_problem_pytree(FlowConditions, ("mach", "alpha_inf"))


class FaceGeometry(NamedTuple):
    """Face normals (length-weighted, pointing +i / +j) and normal grid speeds vg·n, for one instance."""

    ni_normal: jnp.ndarray  # (2, ni, nj): i-face k between cell k−1 and k
    nj_normal: jnp.ndarray  # (2, ni, nj+1): j-face k between cell k−1 and k; k = 0 wall, k = nj far field
    ni_vg: jnp.ndarray  # (ni, nj)
    nj_vg: jnp.ndarray  # (ni, nj+1)
    area: jnp.ndarray  # (ni, nj)
    far_mid: jnp.ndarray  # (2, ni): midpoints of the far-field faces


def face_geometry(nodes, node_velocity) -> FaceGeometry:
    """Face normals, face grid speeds and cell areas of one instance from its nodes and node velocities."""
    x = nodes
    xr = jnp.roll(x, -1, axis=0)
    di = x[:, 1:] - x[:, :-1]  # i-face edge (i, j) → (i, j+1)
    dj = xr - x  # j-face edge (i, j) → (i+1, j)
    ni_normal = jnp.stack([di[..., 1], -di[..., 0]])
    nj_normal = jnp.stack([-dj[..., 1], dj[..., 0]])
    v = node_velocity
    vi = 0.5 * (v[:, 1:] + v[:, :-1])
    vj = 0.5 * (jnp.roll(v, -1, axis=0) + v)
    ni_vg = vi[..., 0] * ni_normal[0] + vi[..., 1] * ni_normal[1]
    nj_vg = vj[..., 0] * nj_normal[0] + vj[..., 1] * nj_normal[1]
    area = cell_areas(x)
    far_mid = (0.5 * (x[:, -1] + xr[:, -1])).T
    return FaceGeometry(ni_normal, nj_normal, ni_vg, nj_vg, area, far_mid)


def gcl_area_rate(geom: FaceGeometry):
    """dA/dt of every cell as the sum of the areas swept by its edges, eq. (2.42): GCL holds by construction."""
    return jnp.roll(geom.ni_vg, -1, axis=0) - geom.ni_vg + geom.nj_vg[:, 1:] - geom.nj_vg[:, :-1]


def _van_albada(a, b, eps=LIMITER_EPS):
    return (a * (b * b + eps) + b * (a * a + eps)) / (a * a + b * b + 2.0 * eps)


def _abs_entropy_fixed(lam, delta):
    """Harten's entropy fix: |λ| away from 0, a parabola (C¹ joined) within δ of it."""
    a = jnp.abs(lam)
    return jnp.where(a < delta, 0.5 * (lam * lam + delta * delta) / delta, a)


def roe_flux(WL, WR, normal, vgn, cond: FlowConditions):
    """Roe flux through faces with area-weighted normal `normal` (d, ...) moving at normal speed vgn (·|n|).

    WL, WR are the primitive states (ρ, u_1 … u_d, p) on either side (axis 0), d = 2 or 3; only ``cond.gamma``
    and ``cond.entropy_fix`` are read, so the 2-D and 3-D residuals share this one flux (eqs. 2.35–2.37).
    """
    g = cond.gamma
    d = normal.shape[0]
    rl, pl, ul = WL[0], WL[d + 1], tuple(WL[1 + m] for m in range(d))
    rr, pr, ur = WR[0], WR[d + 1], tuple(WR[1 + m] for m in range(d))
    n = tuple(normal[m] for m in range(d))
    length = jnp.sqrt(dot(n, n))
    n = tuple(c / length for c in n)
    vg = vgn / length

    unl = dot(ul, n)
    unr = dot(ur, n)
    El = pl / (g - 1.0) + 0.5 * rl * dot(ul, ul)
    Er = pr / (g - 1.0) + 0.5 * rr * dot(ur, ur)
    Hl = (El + pl) / rl
    Hr = (Er + pr) / rr
    ql_rel = unl - vg
    qr_rel = unr - vg
    fl = (rl * ql_rel, *(rl * ul[m] * ql_rel + pl * n[m] for m in range(d)), El * ql_rel + pl * unl)
    fr = (rr * qr_rel, *(rr * ur[m] * qr_rel + pr * n[m] for m in range(d)), Er * qr_rel + pr * unr)

    sl, sr = jnp.sqrt(rl), jnp.sqrt(rr)
    wsum = sl + sr
    rho = sl * sr
    u = tuple((sl * ul[m] + sr * ur[m]) / wsum for m in range(d))
    H = (sl * Hl + sr * Hr) / wsum
    c2 = (g - 1.0) * (H - 0.5 * dot(u, u))
    c = jnp.sqrt(c2)
    un = dot(u, n)
    urel = un - vg

    dp = pr - pl
    dr = rr - rl
    du = tuple(ur[m] - ul[m] for m in range(d))
    dun = unr - unl
    delta = cond.entropy_fix * c
    l1 = _abs_entropy_fixed(urel - c, delta)
    l2 = _abs_entropy_fixed(urel, delta)
    l3 = _abs_entropy_fixed(urel + c, delta)
    a1 = l1 * (dp - rho * c * dun) / (2.0 * c2)
    a2 = l2 * (dr - dp / c2)
    a3 = l3 * (dp + rho * c * dun) / (2.0 * c2)
    a4 = l2 * rho
    d0 = a1 + a2 + a3
    dm = tuple(a1 * (u[m] - c * n[m]) + a2 * u[m] + a3 * (u[m] + c * n[m]) + a4 * (du[m] - dun * n[m])
               for m in range(d))
    dE = (
        a1 * (H - c * un)
        + a2 * 0.5 * dot(u, u)
        + a3 * (H + c * un)
        + a4 * (dot(u, du) - un * dun)
    )
    diss = (d0, *dm, dE)
    return jnp.stack([0.5 * (fl[m] + fr[m] - diss[m]) * length for m in range(d + 2)])


def face_fluxes(face_sets, cond: FlowConditions):
    """`roe_flux` of several sets of faces (WL, WR, normal, vgn), each of its own shape, as one call on their
    concatenation: one traced flux where one per set made the residual's graph, and every jitted function built
    on it (jvp, vjp, the coloured Jacobian), that much longer to compile. Returns the fluxes set by set."""
    lead = [vgn.shape for *_, vgn in face_sets]
    sizes = [math.prod(shape) for shape in lead]

    def cat(k):
        parts = [fs[k].reshape(*fs[k].shape[: fs[k].ndim - len(shape)], -1) for fs, shape in zip(face_sets, lead)]
        return jnp.concatenate(parts, axis=-1)

    flux = _roe_flux_stored_jacobians if _STORED_FLUX_JACOBIANS.get() else roe_flux
    F = flux(cat(0), cat(1), cat(2), cat(3), _RoeConstants(cond.gamma, cond.entropy_fix))
    edges = list(itertools.accumulate(sizes, initial=0))
    return tuple(F[:, a:b].reshape(F.shape[0], *shape) for a, b, shape in zip(edges[:-1], edges[1:], lead))


class _RoeConstants(NamedTuple):
    """What `roe_flux` reads of the conditions: static numbers, hashable for `jax.custom_vjp`."""

    gamma: float
    entropy_fix: float


_STORED_FLUX_JACOBIANS = contextvars.ContextVar("tsaero_stored_flux_jacobians", default=False)


@contextlib.contextmanager
def stored_flux_jacobians():
    """Residuals traced inside this context evaluate `face_fluxes` through a Roe flux whose reverse mode applies
    per-face Jacobians stored by its forward pass (`_roe_flux_stored_jacobians`); forward mode is not defined
    for it, so only a linearization meant for transposition (the adjoint's) is traced here.

    Why: XLA on CPU fused the Roe flux's whole backward pass into the consumer of each input component's
    cotangent and so evaluated it about ten times per product; a stored (jax.vjp once, its transpose per product)
    linearization of the plain flux kept that cost. Measured at the Isogai M = 0.83 medium coupled state (n = 3,
    one core; benchmarks/adjoint_cost.py, benchmarks/README.md "Session 43"): the recomputing vjp 117–150 ms, the
    stored plain one 100 ms, the stored one with the flux's Jacobians 26–57 ms, the jvp 27–33 ms."""
    token = _STORED_FLUX_JACOBIANS.set(True)
    try:
        yield
    finally:
        _STORED_FLUX_JACOBIANS.reset(token)


def _roe_flux_jacobians(WL, WR, normal, vgn, constants):
    """∂F/∂(each component of WL, WR, normal, and vgn) per face: one forward-mode pass with a tangent per input
    component (2(d + 2) + d + 1 of them), each (d + 2, faces…)."""
    args = (WL, WR, normal, vgn[None])
    sizes = [a.shape[0] for a in args]
    basis = jnp.eye(sum(sizes), dtype=WL.dtype)

    def tangent(e):
        parts = jnp.split(e, list(itertools.accumulate(sizes))[:-1])
        ts = tuple(p.reshape((-1,) + (1,) * (a.ndim - 1)) * jnp.ones_like(a) for p, a in zip(parts, args))
        return jax.jvp(lambda a, b, c, v: roe_flux(a, b, c, v[0], constants), args, ts)[1]

    return jax.vmap(tangent)(basis)  # (inputs, d + 2, faces…)


@partial(jax.custom_vjp, nondiff_argnums=(4,))
def _roe_flux_stored_jacobians(WL, WR, normal, vgn, constants):
    """`roe_flux` (eqs. 2.35–2.37) whose vjp applies the per-face Jacobians its forward pass stored
    (`stored_flux_jacobians`)."""
    return roe_flux(WL, WR, normal, vgn, constants)


def _roe_flux_stored_jacobians_fwd(WL, WR, normal, vgn, constants):
    return roe_flux(WL, WR, normal, vgn, constants), _roe_flux_jacobians(WL, WR, normal, vgn, constants)


def _roe_flux_stored_jacobians_bwd(constants, J, ct):
    nw = ct.shape[0]  # d + 2 state components each side, d normal components, then v_g·n
    nd = J.shape[0] - 2 * nw - 1
    # explicit products and sums over the d + 2 flux components: a reduction over that short axis ran as a slow
    # library kernel (25 ms of the product's 46 at the medium state)
    rows = []
    for j in range(J.shape[0]):
        acc = J[j, 0] * ct[0]
        for k in range(1, ct.shape[0]):
            acc = acc + J[j, k] * ct[k]
        rows.append(acc)
    return (jnp.stack(rows[:nw]), jnp.stack(rows[nw : 2 * nw]), jnp.stack(rows[2 * nw : 2 * nw + nd]),
            rows[2 * nw + nd])


_roe_flux_stored_jacobians.defvjp(_roe_flux_stored_jacobians_fwd, _roe_flux_stored_jacobians_bwd)


def point_vortex_freestream(xy, cl, cond: FlowConditions, centre=(0.25, 0.0)):
    """Free stream plus the compressible point vortex of circulation Γ = ½U∞c·Cl at `centre` (Usab & Murman).

    A 10-chord far field truncates the lifting flow's 1/r velocity; adding the vortex's far field lets a bounded
    domain see the circulation it carries. Pressure and density follow from constant total enthalpy and entropy.
    """
    g = cond.gamma
    M, a = cond.mach, cond.alpha_inf
    beta = (1.0 - M * M) ** 0.5
    dx, dy = xy[0] - centre[0], xy[1] - centre[1]
    r = jnp.sqrt(dx * dx + dy * dy)
    theta = jnp.arctan2(dy, dx)
    gamma_v = 0.5 * M * cl
    k = gamma_v * beta / (2.0 * jnp.pi * r * (1.0 - (M * jnp.sin(theta - a)) ** 2))
    u = M * jnp.cos(a) + k * jnp.sin(theta)
    v = M * jnp.sin(a) - k * jnp.cos(theta)
    c2 = 1.0 + 0.5 * (g - 1.0) * (M * M - u * u - v * v)
    rho = c2 ** (1.0 / (g - 1.0))
    return rho, u, v, rho * c2 / g


def farfield_state(W_in, normal, vgn, cond: FlowConditions, W_ref=None):
    """Boundary state from the Riemann invariants normal to the far-field face (outward normal), 2-D or 3-D.

    W_ref is the outside state (ρ, u_1 … u_d, p), the free stream unless given (e.g. with the point-vortex
    correction; the 3-D residual always gives it). Where the relative normal Mach number exceeds one, both
    invariants come from the upwind side (supersonic inflow: all outside; supersonic outflow: all inside). The
    entropy and tangential velocity come from inside where the flow leaves, from outside where it enters; with
    ``cond.farfield_blend`` > 0 (the wing's option) blended over |u_n| ≲ farfield_blend·c∞ instead of switched.
    """
    g = cond.gamma
    d = normal.shape[0]
    r, p, vel = W_in[0], W_in[d + 1], tuple(W_in[1 + m] for m in range(d))
    W_ref = freestream_primitive(cond.mach, cond.alpha_inf, g) if W_ref is None else W_ref
    rinf, pinf, vinf = W_ref[0], W_ref[d + 1], tuple(W_ref[1 + m] for m in range(d))
    n = tuple(normal[m] for m in range(d))
    length = jnp.sqrt(dot(n, n))
    n = tuple(c / length for c in n)
    vg = vgn / length
    c_in = jnp.sqrt(g * p / r)
    c_inf = jnp.sqrt(g * pinf / rinf)
    un_in = dot(vel, n) - vg
    un_inf = dot(vinf, n) - vg
    r_plus = un_in + 2.0 * c_in / (g - 1.0)
    r_minus = un_inf - 2.0 * c_inf / (g - 1.0)
    r_plus = jnp.where(un_inf < -c_inf, un_inf + 2.0 * c_inf / (g - 1.0), r_plus)
    r_minus = jnp.where(un_in > c_in, un_in - 2.0 * c_in / (g - 1.0), r_minus)
    un_b = 0.5 * (r_plus + r_minus)
    c_b = 0.25 * (g - 1.0) * (r_plus - r_minus)
    blend = getattr(cond, "farfield_blend", 0.0)
    if blend > 0.0:
        # the outflow weight rises smoothly over |u_n| ≲ blend·c∞: on a boundary the flow runs along (a wing's
        # spanwise far field) u_n hovers at 0, and the hard switch's jump in entropy and tangential velocity is a
        # residual the Jacobian does not see (the AGARD coarse 3-mode floor, benchmarks/README.md)
        w = 0.5 * (1.0 + jnp.tanh(un_b / (blend * c_inf)))

        def upwind(inside, outside):
            return w * inside + (1.0 - w) * outside
    else:
        outflow = un_b > 0.0

        def upwind(inside, outside):
            return jnp.where(outflow, inside, outside)

    s_b = upwind(p / r**g, pinf / rinf**g)
    ut = tuple(upwind(vel[m] - dot(vel, n) * n[m], vinf[m] - dot(vinf, n) * n[m]) for m in range(d))
    rho_b = (c_b * c_b / (g * s_b)) ** (1.0 / (g - 1.0))
    p_b = rho_b * c_b * c_b / g
    return (rho_b, *(ut[m] + (un_b + vg) * n[m] for m in range(d)), p_b)


def _slopes(W, axis, eps=LIMITER_EPS):
    """van Albada-limited slopes of each primitive along `axis` from padded arrays (one ghost each side); `eps`
    smooths the limiter where the one-sided differences are below about √eps."""
    dm = jnp.diff(W, axis=axis)
    n = W.shape[axis]
    # Static slices, not gathers: their transposes are pads, which keeps the vjp cheap to compile (3-D above all).
    left = jax.lax.slice_in_dim(dm, 0, n - 2, axis=axis)
    right = jax.lax.slice_in_dim(dm, 1, n - 1, axis=axis)
    return _van_albada(left, right, eps)


def wall_pressure(W, geom: FaceGeometry):
    """Pressure at the wall face, linear extrapolation from the first two cells along the grid line."""
    p0, p1 = W[3][:, 0], W[3][:, 1]
    length = jnp.sqrt(geom.nj_normal[0][:, 0] ** 2 + geom.nj_normal[1][:, 0] ** 2)
    h0 = geom.area[:, 0] / length
    h1 = geom.area[:, 1] / length
    return p0 - (p1 - p0) * h0 / (h0 + h1)


def spatial_residual(q, geom: FaceGeometry, cond: FlowConditions, nodes=None, freeze_circulation=False):
    """R(q): the sum of outward fluxes of every cell, (4, ni, nj), for one instance.

    With the point-vortex far field, the circulation comes from this state's own lift (so every cell depends on the
    wall pressure); `freeze_circulation` cuts that dependence out of the derivative, which keeps the Jacobian
    stencil-local for the coloured preconditioner assembly.
    """
    W = jnp.stack(primitive(q, cond.gamma))  # (4, ni, nj)

    # ---- i direction (periodic) ----
    if cond.order == 2:
        Wp = jnp.concatenate([W[:, -1:], W, W[:, :1]], axis=1)
        si = _slopes(Wp, axis=1)  # (4, ni, nj)
        WL = W + 0.5 * si  # left state of face k+1 from cell k
        WR = W - 0.5 * si  # right state of face k from cell k
        WLi = jnp.roll(WL, 1, axis=1)  # face k: left is cell k−1
        WRi = WR
    else:
        WLi = jnp.roll(W, 1, axis=1)
        WRi = W

    # ---- j direction: interior faces 1 … nj−1 ----
    n_far = geom.nj_normal[:, :, -1]
    W_ref = None
    if cond.vortex_correction:
        cl = surface_loads(q, geom, nodes, cond, jnp.array([0.25, 0.0]))[0]
        if freeze_circulation:
            cl = jax.lax.stop_gradient(cl)
        W_ref = point_vortex_freestream(geom.far_mid, cl, cond)
    Wb = jnp.stack(farfield_state(W[:, :, -1], n_far, geom.nj_vg[:, -1], cond, W_ref))  # (4, ni)
    if cond.order == 2:
        ghost_wall = 2.0 * W[:, :, :1] - W[:, :, 1:2]
        Wp = jnp.concatenate([ghost_wall, W, Wb[:, :, None]], axis=2)
        sj = _slopes(Wp, axis=2)
        WLj = (W + 0.5 * sj)[:, :, :-1]
        WRj = (W - 0.5 * sj)[:, :, 1:]
    else:
        WLj = W[:, :, :-1]
        WRj = W[:, :, 1:]
    # i faces (face k between cells k−1 and k), interior j faces and the far field through one traced flux
    Fi, Fj_int, Ff = face_fluxes(((WLi, WRi, geom.ni_normal, geom.ni_vg),
                                  (WLj, WRj, geom.nj_normal[:, :, 1:-1], geom.nj_vg[:, 1:-1]),
                                  (W[:, :, -1], Wb, n_far, geom.nj_vg[:, -1])), cond)

    # ---- wall (face 0): pressure only, moving with the wall ----
    pw = wall_pressure(W, geom)
    n_w = geom.nj_normal[:, :, 0]
    Fw = jnp.stack([jnp.zeros_like(pw), pw * n_w[0], pw * n_w[1], pw * geom.nj_vg[:, 0]])  # (4, ni)

    Fj = jnp.concatenate([Fw[:, :, None], Fj_int, Ff[:, :, None]], axis=2)  # (4, ni, nj+1)
    return (jnp.roll(Fi, -1, axis=1) - Fi) + (Fj[:, :, 1:] - Fj[:, :, :-1])


def spectral_radius_sum(q, geom: FaceGeometry, cond: FlowConditions):
    """Σ over the two grid directions of (|U_rel| + c)|S̄| per cell, for local pseudo-time steps."""
    r, u, v, p = primitive(q, cond.gamma)
    c = jnp.sqrt(cond.gamma * p / r)
    si = 0.5 * (geom.ni_normal + jnp.roll(geom.ni_normal, -1, axis=1))
    sj = 0.5 * (geom.nj_normal[:, :, 1:] + geom.nj_normal[:, :, :-1])
    vgi = 0.5 * (geom.ni_vg + jnp.roll(geom.ni_vg, -1, axis=0))
    vgj = 0.5 * (geom.nj_vg[:, 1:] + geom.nj_vg[:, :-1])
    lam_i = jnp.abs(u * si[0] + v * si[1] - vgi) + c * jnp.sqrt(si[0] ** 2 + si[1] ** 2)
    lam_j = jnp.abs(u * sj[0] + v * sj[1] - vgj) + c * jnp.sqrt(sj[0] ** 2 + sj[1] ** 2)
    return lam_i + lam_j


def surface_loads(q, geom: FaceGeometry, nodes, cond: FlowConditions, moment_ref):
    """(Cl, Cd, Cm) of one instance from the wall pressure; Cm about `moment_ref` (2,), nose-up positive.

    Coefficients use q∞ = ½ρ∞U∞² = ½M² and the chord (= 1); lift and drag are normal and parallel to the free
    stream.
    """
    W = jnp.stack(primitive(q, cond.gamma))
    pw = wall_pressure(W, geom) - 1.0 / cond.gamma
    n_w = geom.nj_normal[:, :, 0]  # points from the body into the fluid
    fx = -pw * n_w[0]
    fy = -pw * n_w[1]
    mid = 0.5 * (nodes[:, 0] + jnp.roll(nodes[:, 0], -1, axis=0))
    rx = mid[:, 0] - moment_ref[0]
    ry = mid[:, 1] - moment_ref[1]
    Fx, Fy = fx.sum(), fy.sum()
    Mz = (rx * fy - ry * fx).sum()
    qinf = 0.5 * cond.mach**2
    ca, sa = jnp.cos(cond.alpha_inf), jnp.sin(cond.alpha_inf)
    cl = (-Fx * sa + Fy * ca) / qinf
    cd = (Fx * ca + Fy * sa) / qinf
    cm = -Mz / qinf
    return jnp.stack([cl, cd, cm])


def pressure_coefficient(q, geom: FaceGeometry, cond: FlowConditions):
    W = jnp.stack(primitive(q, cond.gamma))
    return (wall_pressure(W, geom) - 1.0 / cond.gamma) / (0.5 * cond.mach**2)
