"""Inverse-distance-weighted warping of the volume grid from a displaced surface (IDWarp's method; thesis §7.1.3).

Each surface node i of the undeformed grid gets the weight

    W_i(r) = A_i [(L/d)^a + α^b (L/d)^b],   a = 3, b = 5, α = 0.25,

with A_i its share of the surface length, d = |r − X0_i| and L the largest distance from the surface centroid to
a surface node; a volume node r moves by Σ W_i (M_i r + b_i − r) / Σ W_i with b_i = X_i − M_i X0_i, where M_i
is the rotation of surface node i's normal (the identity with ``rotations=False``: then every surface node
contributes its translation). The warp is always applied from the undeformed grid, and the wall nodes take the
surface displacement exactly. Far from the wall the weights become alike and a node moves by the area-weighted
mean of the wall's motion (measured on the tiny grid for a 0.01 c bump: 38 % of the bump's largest wall
displacement at the far field without rotations, 77 % with them, whose θ·d term grows with the distance d — hence
rotations are off by default with our 10-chord far field). Pure jnp: the chain design → surface → volume grid →
residual has an exact vjp.

`DesignGrid` is that chain for the FFD variables and the angle of attack (a rotation of the whole grid about
the pivot: the free stream keeps its direction, so the body meets it at α_m + Δα).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..geometry.ffd import FFDBox

IDW_EXPONENTS = (3.0, 5.0)
IDW_ALPHA = 0.25


def _unit_normals(x):
    t = jnp.roll(x, -1, axis=0) - jnp.roll(x, 1, axis=0)
    t = t / jnp.linalg.norm(t, axis=-1, keepdims=True)
    return jnp.stack([-t[:, 1], t[:, 0]], axis=-1)


def idw_warp(nodes0, surface, rotations: bool = False, exponents=IDW_EXPONENTS, alpha: float = IDW_ALPHA):
    """Grid nodes (ni, nj+1, 2) for the wall j = 0 moved from nodes0[:, 0] to `surface` (ni, 2)."""
    x0 = nodes0[:, 0]
    seg = jnp.linalg.norm(jnp.roll(x0, -1, axis=0) - x0, axis=-1)
    area = 0.5 * (seg + jnp.roll(seg, 1))  # each node's share of the (closed) surface length
    L = jnp.max(jnp.linalg.norm(x0 - x0.mean(axis=0), axis=-1))
    r = nodes0[:, 1:].reshape(-1, 2)  # the wall itself moves with the surface exactly
    diff = r[:, None, :] - x0[None, :, :]  # (N, ni, 2)
    ratio = L / jnp.sqrt(jnp.sum(diff * diff, axis=-1))
    a, b = exponents
    W = area[None] * (ratio**a + alpha**b * ratio**b)  # (N, ni)
    if rotations:
        n0, n1 = _unit_normals(x0), _unit_normals(surface)
        cos = jnp.sum(n0 * n1, axis=-1)
        sin = n0[:, 0] * n1[:, 1] - n0[:, 1] * n1[:, 0]
        # M_i (r − X0_i) + X_i − r: the surface node's rigid motion (rotation of its normal, then translation)
        rot = jnp.stack([cos * diff[..., 0] - sin * diff[..., 1], sin * diff[..., 0] + cos * diff[..., 1]], axis=-1)
        move = rot - diff + (surface - x0)[None]
    else:
        move = jnp.broadcast_to((surface - x0)[None], diff.shape)
    dr = jnp.einsum("ni,nic->nc", W, move) / jnp.sum(W, axis=1)[:, None]
    interior = (r + dr).reshape(nodes0.shape[0], nodes0.shape[1] - 1, 2)
    return jnp.concatenate([surface[:, None], interior], axis=1)


def rotate_about(nodes, angle, pivot_x: float):
    """Nodes turned nose-up by `angle` (rad) about (pivot_x, 0), the sign convention of the section's pitch."""
    dx, dy = nodes[..., 0] - pivot_x, nodes[..., 1]
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([pivot_x + c * dx + s * dy, -s * dx + c * dy], axis=-1)


@dataclass(frozen=True, eq=False)
class DesignGrid:
    """The undeformed grid of a design: FFD y-displacements (ffd.n_design,) move the wall, IDW warps the volume,
    and a change of angle of attack Δα (deg) turns the whole grid about the pivot. `nodes` is pure jnp in the
    design variables (the FFD basis at the wall is evaluated once, here)."""

    nodes0: np.ndarray
    ffd: FFDBox
    pivot_x: float = 0.25
    rotations: bool = False

    def __post_init__(self):
        wall = np.asarray(self.nodes0)[:, 0]
        object.__setattr__(self, "ffd", self.ffd.fitted(wall))  # a body-fitted lattice's rows on this wall
        object.__setattr__(self, "_wall_dy", jnp.asarray(self.ffd.basis(wall) @ self.ffd.expansion()))

    def surface(self, design):
        x0 = jnp.asarray(self.nodes0)[:, 0]
        return x0 + jnp.stack([jnp.zeros(x0.shape[0]), self._wall_dy @ design], axis=-1)

    def nodes(self, design, alpha_deg=0.0):
        warped = idw_warp(jnp.asarray(self.nodes0), self.surface(design), self.rotations)
        return rotate_about(warped, jnp.radians(alpha_deg), self.pivot_x)
