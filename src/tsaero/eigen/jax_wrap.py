"""JAX ``custom_vjp`` wrapper around the host-side eigensolver and reverse formulae.

``jax_generalized_eigh(M, K, r, method)`` returns (lam, Phi) like
:func:`tsaero.eigen.generalized_eigh`; its VJP is :func:`tsaero.eigen.eigh_vjp` (eq. (5.10)
by eqs. (5.20), (5.25) or (5.30)) evaluated on the host through ``jax.pure_callback``, so
``jax.grad`` of any function of (lam, Phi) reaches M and K and, through JAX, any M(x), K(x)
built by the caller.  Only reverse mode is defined (no jvp); M and K are dense.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _checks as chk
from .derivs import REVERSE_METHODS, eigh_vjp
from .solve import generalized_eigh


def _host_eigh(M, K, r):
    lam, Phi = generalized_eigh(np.asarray(M, dtype=float), np.asarray(K, dtype=float), r)
    return lam, Phi


def _host_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method):
    Mb, Kb = eigh_vjp(np.asarray(M), np.asarray(K), np.asarray(lam), np.asarray(Phi),
                      np.asarray(lam_bar), np.asarray(Phi_bar), method=method, dense=True)
    return Mb, Kb


@partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _eigh(M, K, r, method):
    return _eigh_fwd(M, K, r, method)[0]


def _eigh_fwd(M, K, r, method):
    n = M.shape[0]
    out = (jax.ShapeDtypeStruct((r,), M.dtype), jax.ShapeDtypeStruct((n, r), M.dtype))
    lam, Phi = jax.pure_callback(partial(_host_eigh, r=r), out, M, K, vmap_method="sequential")
    return (lam, Phi), (M, K, lam, Phi)


def _eigh_bwd(r, method, res, g):
    M, K, lam, Phi = res
    lam_bar, Phi_bar = g
    out = (jax.ShapeDtypeStruct(M.shape, M.dtype), jax.ShapeDtypeStruct(K.shape, K.dtype))
    Mb, Kb = jax.pure_callback(partial(_host_vjp, method=method), out, M, K, lam, Phi,
                               lam_bar, Phi_bar, vmap_method="sequential")
    return Mb, Kb


_eigh.defvjp(_eigh_fwd, _eigh_bwd)


def jax_generalized_eigh(M, K, r: int, method: str = "adjoint"):
    """Differentiable (reverse mode) r dominant eigenpairs of M phi = K phi lambda.

    Parameters
    ----------
    M, K : (n, n) JAX/NumPy float arrays (symmetric positive definite; checked on the host).
    r : number of eigenpairs, static Python int in [1, n].
    method : reverse formula used by the VJP, one of "adjoint", "modal", "improved_modal".

    Returns (lam (r,), Phi (n, r)) as JAX arrays; the cotangents returned for M and K are
    the (unsymmetric) seeds of eqs. (5.20)/(5.25)/(5.30).
    """
    chk.check_method(method, REVERSE_METHODS)
    M = jnp.asarray(M)
    K = jnp.asarray(K)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or K.shape != M.shape:
        raise ValueError(f"M and K must be square arrays of equal shape, got {M.shape}, {K.shape}")
    r = chk.check_r(r, M.shape[0])
    if not jnp.issubdtype(M.dtype, jnp.floating):
        M = M.astype(float)
    K = K.astype(M.dtype)
    return _eigh(M, K, r, method)
