"""Navier–Stokes viscous fluxes on a structured 2-D cell-centred grid (second order), Sutherland's law.

Nondimensionalization (that of the Euler core, `tsaero.flow.gas`): ρ∞ = a∞ = 1 and the reference length L = 1
(the chord, or the unit length of a flat plate), so U∞ = M and the free-stream viscosity is μ∞ = M / Re with Re
the Reynolds number per reference length, Re = ρ∞U∞L/μ∞. The temperature is carried as T = a² = γp/ρ (T∞ = 1), so
c_p T = a²/(γ − 1) and the heat flux κ∇T becomes (μ/Pr + μ_t/Pr_t) ∇(a²)/(γ − 1).

Face gradients: the cell gradients by Green–Gauss (face values the mean of the two cells, or the boundary value),
averaged onto the face, and their component along the line between the two cell centres replaced by the
difference quotient of the two cells ("averaged gradient with face-normal correction", e.g. Blazek, *CFD
Principles and Applications*, §5.4; Weiss et al., AIAA J. 37 (1999)):

    ∇φ_f = ḡ + (Δφ − ḡ·d) d / |d|²,    ḡ = ½(∇φ_L + ∇φ_R),  d = x_R − x_L,  Δφ = φ_R − φ_L.

The correction couples neighbouring cells directly (no odd–even decoupling) and makes the flux exact for a
linear field on a rectangular grid, stretched or not. Dropping ḡ leaves the compact two-point form Δφ d/|d|²,
which sees only the face's two cells: that is what the first-order preconditioner Jacobian is assembled from
(its stencil is the 5-point star the colouring of `tsaero.solvers.jacobian` covers).

Layout: cell arrays (..., ni, nj); i-faces (..., nfi, nj) with nfi = ni (periodic, face k between cells k−1 and
k) or ni + 1 (bounded, faces 0 and ni on the boundary); j-faces (..., ni, nj+1), face 0 on the wall row.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

PRANDTL = 0.72
PRANDTL_TURBULENT = 0.9
SUTHERLAND_KELVIN = 110.4
REFERENCE_TEMPERATURE_KELVIN = 300.0  # the TMR flat plate's T∞ = 540 °R; the thesis's cases give none


def sutherland_viscosity_ratio(T, sutherland_over_tinf):
    """μ/μ∞ by Sutherland's law with T = T/T∞ and S/T∞ = ``sutherland_over_tinf`` (S = 110.4 K)."""
    return T * jnp.sqrt(T) * (1.0 + sutherland_over_tinf) / (T + sutherland_over_tinf)


class ViscousGeometry(NamedTuple):
    """Cell centres and, per face, the vector d from the 'left' point to the 'right' one (cell centres inside,
    the face midpoint on the boundary side of a boundary face), for one instance."""

    centre: jnp.ndarray  # (2, ni, nj)
    di: jnp.ndarray  # (2, nfi, nj)
    dj: jnp.ndarray  # (2, ni, nj+1)


def cell_centres(nodes, periodic: bool):
    """Mean of the four corners, (2, ni, nj); nodes (ni, nj+1, 2) if periodic, else (ni+1, nj+1, 2)."""
    x = jnp.moveaxis(nodes, -1, 0)
    xr = jnp.roll(x, -1, axis=1) if periodic else x[:, 1:]
    xl = x if periodic else x[:, :-1]
    return 0.25 * (xl[:, :, :-1] + xl[:, :, 1:] + xr[:, :, :-1] + xr[:, :, 1:])


def viscous_geometry(nodes, periodic: bool) -> ViscousGeometry:
    x = jnp.moveaxis(nodes, -1, 0)  # (2, ni(+1), nj+1)
    c = cell_centres(nodes, periodic)
    if periodic:
        di = c - jnp.roll(c, 1, axis=1)
        xr = jnp.roll(x, -1, axis=1)
        jmid = 0.5 * (x + xr)  # (2, ni, nj+1)
    else:
        imid = 0.5 * (x[:, :, 1:] + x[:, :, :-1])  # (2, ni+1, nj)
        di = jnp.concatenate([c[:, :1] - imid[:, :1], c[:, 1:] - c[:, :-1], imid[:, -1:] - c[:, -1:]], axis=1)
        jmid = 0.5 * (x[:, 1:] + x[:, :-1])
    dj = jnp.concatenate([c[:, :, :1] - jmid[:, :, :1], c[:, :, 1:] - c[:, :, :-1], jmid[:, :, -1:] - c[:, :, -1:]],
                         axis=2)
    return ViscousGeometry(c, di, dj)


def face_values(phi, lo, hi, axis: int, periodic: bool = False):
    """(face value, Δφ = right − left) on the faces along `axis` (−2: i, −1: j) of cell values phi (..., ni, nj).

    ``lo``/``hi`` are the boundary values on the first and last face (ignored when periodic)."""
    if periodic:
        left = jnp.roll(phi, 1, axis=axis)
        return 0.5 * (left + phi), phi - left
    axis = axis % phi.ndim
    lo, hi = jnp.expand_dims(lo, axis), jnp.expand_dims(hi, axis)
    n = phi.shape[axis]
    first, last = _slice(phi, 0, 1, axis), _slice(phi, n - 1, n, axis)
    a, b = _slice(phi, 0, n - 1, axis), _slice(phi, 1, n, axis)
    avg = jnp.concatenate([lo, 0.5 * (a + b), hi], axis=axis)
    delta = jnp.concatenate([first - lo, b - a, hi - last], axis=axis)
    return avg, delta


def _slice(x, start, stop, axis):
    # static slices, not gathers: their transposes are pads (a cheaper vjp), as in `tsaero.flow.euler._slopes`
    return jax.lax.slice_in_dim(x, start, stop, axis=axis % x.ndim)


def _face_diff(F, axis, periodic):
    """Σ over a cell's two faces along `axis` of (outward) F: F_{k+1} − F_k."""
    if periodic:
        return jnp.roll(F, -1, axis=axis) - F
    n = F.shape[axis]
    return _slice(F, 1, n, axis) - _slice(F, 0, n - 1, axis)


def green_gauss(phi_i, phi_j, ni_normal, nj_normal, area, periodic: bool):
    """Cell gradients (2, ..., ni, nj) from face values on the i- and j-faces (Green–Gauss)."""
    return jnp.stack([(_face_diff(phi_i * ni_normal[m], -2, periodic) + _face_diff(phi_j * nj_normal[m], -1, False))
                      / area for m in range(2)])


def average_to_faces(g, axis: int, periodic: bool):
    """Cell gradients (2, ..., ni, nj) onto the faces along `axis`: the mean of the two cells, the one cell on a
    boundary face."""
    if periodic:
        return 0.5 * (g + jnp.roll(g, 1, axis=axis))
    n = g.shape[axis]
    first, last = _slice(g, 0, 1, axis), _slice(g, n - 1, n, axis)
    mid = 0.5 * (_slice(g, 0, n - 1, axis) + _slice(g, 1, n, axis))
    return jnp.concatenate([first, mid, last], axis=axis)


def corrected_face_gradient(gbar, delta, d):
    """∇φ_f = ḡ + (Δφ − ḡ·d) d/|d|² with ḡ (2, ..., faces) (None: the compact two-point form), d (2, faces)."""
    d2 = d[0] ** 2 + d[1] ** 2
    if gbar is None:
        return jnp.stack([delta * d[0] / d2, delta * d[1] / d2])
    s = (delta - (gbar[0] * d[0] + gbar[1] * d[1])) / d2
    return jnp.stack([gbar[0] + s * d[0], gbar[1] + s * d[1]])


def stress_flux(grad_u, grad_v, grad_T, u, v, mu_eff, kappa_eff, normal):
    """Viscous flux (x-momentum, y-momentum, energy) through faces with length-weighted normal `normal`.

    τ = μ_eff[(∇u + ∇uᵀ) − ⅔(∇·u) I] (Stokes' hypothesis), energy flux (τ·u)·n + κ_eff ∇T·n with
    κ_eff = (μ/Pr + μ_t/Pr_t)/(γ − 1) in the a² temperature (module docstring).
    """
    ux, uy = grad_u[0], grad_u[1]
    vx, vy = grad_v[0], grad_v[1]
    div = ux + vy
    txx = mu_eff * (2.0 * ux - (2.0 / 3.0) * div)
    tyy = mu_eff * (2.0 * vy - (2.0 / 3.0) * div)
    txy = mu_eff * (uy + vx)
    fx = txx * normal[0] + txy * normal[1]
    fy = txy * normal[0] + tyy * normal[1]
    fe = u * fx + v * fy + kappa_eff * (grad_T[0] * normal[0] + grad_T[1] * normal[1])
    return fx, fy, fe
