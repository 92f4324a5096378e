"""The coupled adjoint of a converged flutter/LCO point (thesis ch. 4, eqs. 4.3, 4.6, 4.11, 4.14).

For a functional I(q, x) of the coupled state q (eq. 3.2) and the design x, with R(q, x) = 0 at the solution,

    (∂R/∂q)ᵀ ψ = (∂I/∂q)ᵀ                          (eq. 4.3)
    dI/dx = ∂I/∂x − ψᵀ ∂R/∂x                        (eq. 4.6)

The adjoint system is solved by restarted FGMRES whose matvecs are `jax.vjp` of the same coupled residual the
Newton solver uses (its forward pass stored once per solve: `CoupledProblem.transpose_linearize`),
right-preconditioned by the transpose of the primal block preconditioner (the transposed motion/CSD LU and the
transposed first-order flow factors). ψᵀ ∂R/∂x comes from one more vjp of the residual with
respect to the undeformed grid nodes, carried through the shape chain (`tsaero.mesh.warp.DesignGrid`) by its vjp
in `tsaero.aeroelastic.design.LCODesign`.
Functionals: "vf" (the LCO speed index), "cl_mean" and "cd_mean" (the mean of the instances' loads, eq. 7.1).
"""
from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..solvers.krylov import fgmres
from .newton import CoupledProblem, StructurePreconditioner
from .system import AeroelasticSystem, Flattener

FUNCTIONALS = ("vf", "cl_mean", "cd_mean")


def functional_value(name: str, system: AeroelasticSystem, x, x0):
    """I(x_flat, nodes0) of the functional `name` of a system (pure jnp)."""
    if name == "vf":
        return x[0]
    col = 0 if name == "cl_mean" else 1
    fl = Flattener(system.n, system.flow.shape)
    return jnp.mean(system.loads(fl.unflatten(x), x0)[:, col])


def _check_functional(name: str) -> str:
    if name not in FUNCTIONALS:
        raise ValueError(f"functions: must be among {', '.join(FUNCTIONALS)}, got {name!r}")
    return name


def functional(problem: CoupledProblem, name: str):
    """I(x_flat, nodes0) for a functional name (pure jnp)."""
    return partial(functional_value, _check_functional(name), problem.system)


def transposed_preconditioner(problem: CoupledProblem, x, flow_block=None):
    """v ↦ P⁻ᵀv for the primal block-Jacobi preconditioner at x: its motion/CSD block of the problem's kind
    (direct / schur / sps) transposed, and the flow block's first-order factors transposed — ``flow_block`` if
    given, e.g. the primal's last one, else built at x."""
    Ps = StructurePreconditioner(problem.structure_block(x), problem.precond, problem.correction)
    flow = problem.flow_preconditioner(x) if flow_block is None else flow_block

    def apply(v):
        vs, vf = problem.fl.split(v)
        return np.concatenate([Ps.transpose(vs), flow(vf, "T")])

    return apply


# (∂I/∂q, ∂I/∂x₀) of each functional, jitted once as functions of the system (one compilation per grid level)
_FUNCTIONAL_GRADIENTS = {name: jax.jit(jax.grad(partial(functional_value, name), argnums=(1, 2))) for name in FUNCTIONALS}


def _functional_gradient(problem: CoupledProblem, name: str):
    return partial(_FUNCTIONAL_GRADIENTS[_check_functional(name)], problem.system)


# FGMRES(30) restarts lost most of the adjoint's progress: at the medium max-vf baseline (Isogai M = 0.85, 1°,
# n = 3, 147 456 unknowns) V_f and mean C_l reached 1e-8 in ≈ 560 and ≈ 700 iterations (the C_l one failed
# the 600 cap at 1.8e-7), with FGMRES(150) in 195 and 215. The basis (two vectors per iteration) is capped
# at ADJOINT_KRYLOV_BYTES, so a fine grid restarts earlier rather than holding gigabytes.
ADJOINT_RESTART = 150
ADJOINT_KRYLOV_BYTES = 1.0e9


def adjoint_restart(size: int) -> int:
    """The adjoint FGMRES restart length for ``size`` unknowns: ADJOINT_RESTART within ADJOINT_KRYLOV_BYTES."""
    return int(max(30, min(ADJOINT_RESTART, ADJOINT_KRYLOV_BYTES // (16 * max(int(size), 1)))))


def coupled_adjoint(problem: CoupledProblem, x, functions=("vf",), rtol: float = 1e-8, restart: int | None = None,
                    maxiter: int = 600, reuse_flow_block: bool = True):
    """ψ for each functional at the converged flat state x, and ∂I/∂x₀ − ψᵀ∂R/∂x₀ (the total derivative with
    respect to the undeformed grid nodes). With ``reuse_flow_block`` the transposed flow block is the primal's
    last factorization (`problem.last_flow_block`, when the primal solve left one) rather than a new one at x.
    ``restart``: the FGMRES restart length, default `adjoint_restart` of the size.
    Returns {name: dict(psi, d_nodes0, converged, iterations, residual, history, wall_time_s)} and, under
    "preconditioner", the set-up time of the transposed preconditioner."""
    x = jnp.asarray(x)
    restart = adjoint_restart(x.size) if restart is None else int(restart)
    x0 = problem.nodes0
    tp = time.perf_counter()
    block = problem.last_flow_block if reuse_flow_block else None
    P = transposed_preconditioner(problem, np.asarray(x), block)
    matvec = problem.transpose_linearize(x)
    out = dict(preconditioner=dict(wall_time_s=time.perf_counter() - tp, reused_flow_block=block is not None))
    for name in functions:
        t0 = time.perf_counter()
        dI_dq, dI_dx0 = _functional_gradient(problem, name)(x, x0)
        history = [dict(iteration=0, residual=float(np.linalg.norm(dI_dq)))]
        kr = fgmres(matvec, np.asarray(dI_dq), P, rtol=rtol,
                    restart=restart, maxiter=maxiter,
                    callback=lambda it, r, h=history: h.append(dict(iteration=it, residual=r)))
        d_nodes0 = dI_dx0 - problem._vjp_nodes(x, jnp.asarray(kr.x), x0)
        out[name] = dict(psi=kr.x, d_nodes0=d_nodes0, converged=kr.converged, iterations=kr.iterations,
                         residual=kr.residual_norm / max(np.linalg.norm(dI_dq), 1e-300), history=history,
                         wall_time_s=time.perf_counter() - t0)
    return out

