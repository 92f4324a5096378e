"""Solvers generic over a residual: Krylov, sparse Jacobian assembly by colouring, the Newton–Krylov driver."""
from .jacobian import StructuredJacobian, block_diagonal_solver, circulant_kronecker_solver
from .krylov import KrylovResult, eisenstat_walker, fgmres
from .newton import NewtonKrylov
from .solution import Solution, SolverError

__all__ = ["fgmres", "eisenstat_walker", "KrylovResult", "Solution", "SolverError", "StructuredJacobian",
           "block_diagonal_solver", "circulant_kronecker_solver", "NewtonKrylov"]
