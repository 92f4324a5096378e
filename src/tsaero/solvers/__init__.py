"""Solvers generic over a residual: Krylov, sparse Jacobian assembly by colouring, pseudo-transient Newton–Krylov."""
from .krylov import fgmres, KrylovResult
from .solution import Solution, SolverError
from .jacobian import StructuredJacobian
from .ptc import PseudoTransientNewtonKrylov

__all__ = ["fgmres", "KrylovResult", "Solution", "SolverError", "StructuredJacobian", "PseudoTransientNewtonKrylov"]
