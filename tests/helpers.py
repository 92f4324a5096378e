"""Shared test helpers: small problems and a central finite-difference directional derivative."""
import numpy as np


def central_difference(f, x, v, eps=1e-6):
    return (np.asarray(f(x + eps * v)) - np.asarray(f(x - eps * v))) / (2 * eps)


def jvp_fd_and_transpose_errors(f, x, v, eps, seed=0):
    """(relative error of jax.jvp against central differences, relative dot-product gap ⟨w, Jv⟩ vs ⟨Jᵀw, v⟩) of f
    at x along v, w random: the two checks every derivative in the residual chain must pass."""
    import jax
    import jax.numpy as jnp

    jv = np.asarray(jax.jvp(f, (x,), (v,))[1])
    fd = central_difference(f, x, v, eps=eps)
    w = jax.random.normal(jax.random.PRNGKey(seed), jv.shape)
    (jtw,) = jax.vjp(f, x)[1](w)
    lhs, rhs = float(jnp.vdot(w, jv)), float(jnp.vdot(jtw, v))
    return np.linalg.norm(jv - fd) / np.linalg.norm(jv), abs(lhs - rhs) / abs(lhs)
