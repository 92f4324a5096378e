"""Rigid pitch/plunge motion of the airfoil carried into the volume grid (thesis §2.3.1, eqs. 2.32–2.33).

The thesis deforms its volume mesh with inverse-distance weighting (IDWarp). For a rigid section motion the same
effect — the wall moves rigidly, the far field stays put, cells in between deform smoothly — is obtained here by
rotating and translating each node by a fraction s(d) of the section motion, with s a smooth function of the
node's distance d from the wall: s = 1 near the body, 0 at the far field. Keeping the far field fixed means the
far-field boundary sees the undisturbed stream, as in the thesis.

Sign conventions follow the typical section, eq. (2.8): α is nose-up positive (a clockwise rotation with x aft),
h is the plunge, positive downward, in chords.
"""
from __future__ import annotations

import jax.numpy as jnp


def blending_weight(nodes, inner: float = 1.0, outer: float = 7.0):
    """s(d) ∈ [0, 1] per node: 1 within `inner` chords of the wall, 0 beyond `outer`, C¹ in between.

    A jnp function of the undeformed nodes, so shape derivatives see how the blending moves with the grid.
    """
    r = nodes - nodes[:, :1]
    d = jnp.sqrt(jnp.maximum(jnp.sum(r * r, axis=-1), 1e-30))  # floored: the wall nodes' d = 0 has no derivative
    z = jnp.clip((d - inner) / (outer - inner), 0.0, 1.0)
    return 1.0 - z * z * (3.0 - 2.0 * z)


def deform_grid(nodes0, alpha, plunge_c, pivot_x: float = 0.25):
    """Node coordinates at every instance, (n, ni, nj+1, 2), for pitch αⁿ (rad) and plunge hⁿ (chords, down).

    Each node turns by s·α about the pivot and drops by s·h, so the wall moves rigidly and the far field not at all.
    Pure jnp in the undeformed nodes as well as in the motion.
    """
    nodes0 = jnp.asarray(nodes0)
    weight = blending_weight(nodes0)
    a = jnp.asarray(alpha)[:, None, None] * weight[None]
    h = jnp.asarray(plunge_c)[:, None, None] * weight[None]
    dx = nodes0[None, ..., 0] - pivot_x
    dy = nodes0[None, ..., 1]
    ca, sa = jnp.cos(a), jnp.sin(a)
    x = pivot_x + ca * dx + sa * dy
    y = -sa * dx + ca * dy - h
    return jnp.stack([x, y], axis=-1)
