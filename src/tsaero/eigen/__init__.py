"""Generalized eigenproblem M phi = K phi lambda and its derivatives (thesis ch. 5).

Public API
----------
generalized_eigh(M, K, r)            r dominant eigenpairs, eq. (5.1)
eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method, dense)
                                     reverse seeds of eq. (5.10): adjoint (5.16, 5.20),
                                     modal (5.25), improved modal (5.30, 5.31)
eigh_jvp(M, K, lam, Phi, M_dot, K_dot, method)
                                     forward: direct (B.10), modal (5.21), improved (5.29)
jax_generalized_eigh(M, K, r, method, form)
                                     differentiable in JAX (jit, vmap, jvp, vjp): one custom_jvp per
                                     method, reverse by transposition; dense, BCOO or SparseMatrix
SparseMatrix, FactoredMatrix         pattern + traced values, and G^T diag(d) G, for jax_generalized_eigh
LowRank, ElementSensitivity          low-rank seeds (§5.4.1) and dA/dx element contributions
FactorCache                          reused factorizations (§5.4.2)
CantileverBeam                       the beam FEM of Table 5.1
"""
from .beam import CantileverBeam
from .derivs import FORWARD_METHODS, REVERSE_METHODS, eigh_jvp, eigh_vjp, f_matrix, g_matrix
from .jax_wrap import FactoredMatrix, SparseMatrix, jax_generalized_eigh
from .lowrank import ElementSensitivity, LowRank, frobenius_inner, to_dense
from .solve import FactorCache, align_signs, fix_signs, generalized_eigh

__all__ = [
    "CantileverBeam",
    "ElementSensitivity",
    "FactorCache",
    "FactoredMatrix",
    "FORWARD_METHODS",
    "LowRank",
    "REVERSE_METHODS",
    "SparseMatrix",
    "align_signs",
    "eigh_jvp",
    "eigh_vjp",
    "f_matrix",
    "fix_signs",
    "frobenius_inner",
    "g_matrix",
    "generalized_eigh",
    "jax_generalized_eigh",
    "to_dense",
]
