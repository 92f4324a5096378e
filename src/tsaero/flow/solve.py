"""Solve the time-spectral (or steady, n = 1) flow problem for a given motion, with grid sequencing.

`FlowSystem` adapts a `TimeSpectralFlow` and a `Motion` to the flat-vector protocol of the Newton–Krylov driver
(`tsaero.solvers.newton`, pseudo-transient mode): jitted residual and Jacobian-vector products, local pseudo time
steps, and the first-order preconditioner assembled by colouring.
"""
from __future__ import annotations

import dataclasses
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..mesh import MESH_LEVELS, check_level
from ..pytree import array_module
from ..solvers.jacobian import (
    StructuredJacobian,
    block_diagonal_solver,
    check_precision,
    circulant_kronecker_solver,
    corrected_circulant_solver,
    default_precision,
    ilu_factorization,
    lattice_colouring_available,
    lu_factorization,
    schwarz_factorization,
    time_spectral_lu_solver,
)
from ..solvers.newton import NewtonKrylov
from .gas import dot
from .problem import Motion, TimeSpectralFlow


class FlowSystem:
    """Flat-vector adapter of a `TimeSpectralFlow` at a given motion for the Newton–Krylov driver.

    The undeformed grid ``nodes0`` is an argument of every jitted function, not a constant folded into it.
    ``time_coupling``: "spectral" keeps the time-spectral coupling in the preconditioner (P = I ⊗ J̄ + D ⊗ diag(Ā),
    J̄ and Ā the instance means, solved over the DFT of the instances: for small motions close to the full
    Jacobian); "block_jacobi" drops D, which stalls GMRES once the pseudo time step is large (measured in
    benchmarks/flow_core.py); "full" keeps each instance's own Jacobian and D, one sparse LU of all instances
    together (`time_spectral_lu_solver`: robust at large amplitudes, 5× the factorization of "spectral").
    ``local_solver`` is what stands for (the frequency systems of) the first-order Jacobian: "lu", its global
    sparse LU in ``ordering`` (exact; the fill grows fastest with the grid); "schwarz", restricted additive
    Schwarz over slabs of spanwise cell layers, one LU per slab (``local_options``: width, overlap, sweeps, axis;
    `tsaero.solvers.jacobian.schwarz_factorization`); "ilu", a threshold incomplete LU (drop_tol, fill_factor).
    ``colouring`` of the Jacobian's seeds (`tsaero.solvers.jacobian.structured_colouring`); None: "lattice" on a
    3-D grid whose cells around divide by 8, else "product". ``precision`` applies to the "lu" and "schwarz" factors
    (None: `tsaero.solvers.jacobian.default_precision`).
    """

    def __init__(self, flow: TimeSpectralFlow, motion: Motion, ordering: str = "nested_dissection",
                 max_relative_change: float = 0.2, time_coupling: str = "spectral", seed_batch: int | None = None,
                 precision: str | None = None, local_solver: str = "lu", local_options: dict | None = None,
                 colouring: str | None = None):
        check_time_coupling(time_coupling)
        if local_solver not in LOCAL_SOLVERS:
            raise ValueError(f"local_solver must be one of {', '.join(LOCAL_SOLVERS)}, got {local_solver!r}")
        self.local_solver, self.local_options = local_solver, dict(local_options or {})
        self.time_coupling = time_coupling
        # of the preconditioner's LU factors; None: `default_precision` (single with PARDISO)
        self.precision = default_precision() if precision is None else check_precision(precision)
        self._flow, self._flow_ref = flow, None
        self.motion, self.nodes0 = motion, flow.nodes0
        self.shape = flow.shape
        self.ordering = ordering
        self.max_relative_change = float(max_relative_change)
        if colouring is None:  # the lattice where it applies: exact, fewer seeds (3-D 8 against 27, 2-D 5–8 against 9+)
            colouring = "lattice" if lattice_colouring_available(self.shape[2:]) else "product"
        self.jacobian = StructuredJacobian(_local_residual, self.shape, seed_batch, colouring)

    @property
    def flow(self) -> TimeSpectralFlow:
        flow = self._flow if self._flow_ref is None else self._flow_ref()
        if flow is None:
            raise RuntimeError("FlowSystem: its flow problem no longer exists")
        return flow

    def hold_weakly(self) -> FlowSystem:
        """Keep only a weak reference to the flow problem (the per-problem cache of `flow_system`: a strong one
        from the cached value would keep its weak key alive, one FlowSystem per sweep point for ever)."""
        self._flow_ref, self._flow = weakref.ref(self.flow), None
        return self

    def _host(self, u):
        return np.reshape(np.asarray(u), self.shape)

    def _q(self, u):
        # reshaped on the host: an eager jnp reshape compiles once per grid shape
        return jnp.asarray(self._host(u))

    def residual(self, u):
        # the primal output of the jvp program at v = 0 (see `_residual_jvp`)
        r, _ = _residual_jvp(self.flow, self._q(u), jnp.asarray(np.zeros(self.shape)), self.motion, self.nodes0)
        return np.asarray(r).reshape(-1)

    def linearize(self, u):
        q = self._q(u)
        return lambda v: np.asarray(_residual_jvp(self.flow, q, self._q(v), self.motion, self.nodes0)[1]).reshape(-1)

    def time_scale(self, u):
        s = np.asarray(_time_scale(self.flow, self._q(u), self.motion, self.nodes0))  # (n, ni, nj)
        return np.broadcast_to(s[:, None], self.shape).reshape(-1)

    def preconditioner(self, u, shift, reuse=None, precision: str | None = None, corrections: int = 0,
                       time_coupling: str | None = None):
        """The first-order preconditioner at u (``shift``: the pseudo-time diagonal). ``precision`` of its LU
        factors; ``corrections`` > 0: the spectral form's instance-mean Jacobian corrected by that many stationary
        steps with each instance's own Jacobian (`corrected_circulant_solver`; for large amplitudes);
        ``time_coupling`` overrides the system's (see the class)."""
        if reuse is not None:
            return reuse
        precision = self.precision if precision is None else check_precision(precision)
        coupling = self.time_coupling if time_coupling is None else check_time_coupling(time_coupling)
        n, nvar, *cells = self.shape
        diag = None if shift is None else shift.reshape(n, -1)
        mats = self.jacobian.matrices(self._q(u), self.flow, self.motion, self.nodes0, diag=diag)
        perm, timings = self.jacobian.permutation(self.ordering), self.jacobian.timings
        if n > 1 and coupling in ("full", "spectral"):
            _, geom, D = _geometry(self.flow, self.motion, self.nodes0)
            measure = np.asarray(self.flow.cell_measure(geom))  # (n, *cells): areas (2-D) or volumes (3-D)
        if n > 1 and coupling == "full":
            if self.local_solver != "lu":
                raise ValueError(f"time_coupling: 'full' needs local_solver 'lu', got {self.local_solver!r}")
            measure = np.broadcast_to(measure[:, None], (n, nvar, *cells)).reshape(n, -1)
            return time_spectral_lu_solver(mats, measure, np.asarray(D), nvar, perm, timings, precision)
        factor = self.factorization(perm, precision)
        if n > 1 and coupling == "spectral":
            area = np.broadcast_to(measure.mean(axis=0)[None], (nvar, *cells)).reshape(-1)
            if corrections > 0:
                return corrected_circulant_solver(mats, area, np.asarray(D), perm, timings, precision, corrections,
                                                  factor)
            return circulant_kronecker_solver(sum(mats) / n, area, np.asarray(D)[:, 0], perm, timings, precision,
                                              factor)
        return block_diagonal_solver(mats, perm, timings, precision, factor)

    def factorization(self, perm, precision: str = "double"):
        """The factorization (`tsaero.solvers.jacobian`) of ``local_solver`` for this problem's cells."""
        _, nvar, *cells = self.shape
        if self.local_solver == "schwarz":
            return schwarz_factorization(tuple(cells), nvar, precision=precision, **self.local_options)
        if self.local_solver == "ilu":
            return ilu_factorization(perm, **self.local_options)
        return lu_factorization(perm, precision)

    def step_limit(self, u, du):
        # on the host, as `admissible`: elementwise work that compiled one XLA program per grid level (0.5 s each)
        q, dq = self._host(u), self._host(du)
        return float(step_fraction_limit(mean_flow(self.flow, q), mean_flow(self.flow, dq), self.flow.cond.gamma,
                                         self.max_relative_change))

    def admissible(self, u):
        return bool(is_physical(mean_flow(self.flow, self._host(u)), self.flow.cond.gamma))


# The jitted pieces take the flow problem as an argument (a pytree: Mach, angle and nodes traced), so every
# FlowSystem of one grid level and instance count — each point of a sweep — shares one compilation.
_geometry = jax.jit(lambda flow, motion, x0: flow.geometry(motion, x0))
# One program gives the residual and the jvp: a plain jitted jvp (~2× a residual's run time here; it compiles in
# half the time `jax.linearize` does) computes the primal anyway, so the residual is its primal output at v = 0.
# A separate residual program cost 1.3–1.8 s of XLA compilation per grid level (CT6 TS1, JAX_LOG_COMPILES) for
# the few evaluations a Newton step makes.
_residual_jvp = jax.jit(lambda flow, q, v, motion, x0: jax.jvp(lambda x: flow.residual(x, motion, x0), (q,), (v,)))
_time_scale = jax.jit(lambda flow, q, motion, x0: flow.pseudo_time_scale(q, motion, x0))


def mean_flow(flow, q):
    """The conserved mean-flow variables of a state: all of it, or (ρ, ρu, ρv, ρE) of a RANS state, whose
    turbulence variable (SA-neg: of either sign) the admissibility checks must not read as the energy."""
    return flow.mean_flow(q) if hasattr(flow, "mean_flow") else q


def _local_residual(q, flow, motion, x0):
    return flow.local_residual(q, motion, x0)


LOCAL_SOLVERS = ("lu", "schwarz", "ilu")
TIME_COUPLINGS = ("spectral", "block_jacobi", "full")


def check_time_coupling(time_coupling: str, field: str = "time_coupling") -> str:
    return checks.one_of(time_coupling, TIME_COUPLINGS, field)


def is_physical(q, gamma):
    """ρ > 0, p > 0 and finite everywhere in q (n, nvar, ...), 2-D or 3-D; NumPy for a NumPy state (the coupled
    solve's admissibility check on the host: op by op in jnp it compiled four XLA programs per grid shape)."""
    xp = array_module(q)
    rho, nvar = q[:, 0], q.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):  # a non-finite or ρ = 0 state is reported, not warned
        p = (gamma - 1.0) * (q[:, nvar - 1] - 0.5 * dot(tuple(q[:, m] for m in range(1, nvar - 1)),
                                                         tuple(q[:, m] for m in range(1, nvar - 1))) / rho)
    return xp.all(rho > 0) & xp.all(p > 0) & xp.all(xp.isfinite(q))


def step_fraction_limit(q, dq, gamma, max_change):
    """Largest λ ≤ 1 keeping the linearized relative change of ρ and p in every cell within `max_change`; NumPy
    for a NumPy state (the flow solve's, on the host), jnp inside a jitted march (`tsaero.timeaccurate`)."""
    xp = array_module(q)
    rho, nvar = q[:, 0], q.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):  # a non-finite step is the caller's to reject, unwarned
        vel = tuple(q[:, m] / rho for m in range(1, nvar - 1))
        dmom = tuple(dq[:, m] for m in range(1, nvar - 1))
        kin = dot(vel, vel)
        p = (gamma - 1.0) * (q[:, nvar - 1] - 0.5 * rho * kin)
        dp = (gamma - 1.0) * (dq[:, nvar - 1] - dot(vel, dmom) + 0.5 * kin * dq[:, 0])
        worst = xp.maximum(xp.max(xp.abs(dq[:, 0]) / rho), xp.max(xp.abs(dp) / p))
        return xp.minimum(1.0, max_change / xp.maximum(worst, 1e-300))


_SYSTEMS = weakref.WeakKeyDictionary()
# The wing grids' stand-in for the first-order Jacobian's inverse: Schwarz over one-layer spanwise slabs (its fill
# stays a slab's; benchmarks/README.md), one symmetric multiplicative sweep (block Gauss–Seidel forward and back):
# on the coarse AGARD flow block (n = 3, M = 0.954) it took 61 / 69 GMRES iterations to 1e-6 at CFL 1e3 / 1e6 where
# three additive sweeps took 138 / 162, each application no dearer (benchmarks/README.md "AGARD 445.6 on the
# medium level"). The slab factors in single precision: on the medium AGARD grid (n = 3) one flow block held 8.2 GB
# in double, 5.8 GB of it the slab factors; on coarse (M = 0.954, 4 modes) the whole point took the same GMRES
# iterations at every step and gave the same V_f to 5 digits in double and single.
WING_LOCAL_SOLVER = ("schwarz", dict(width=1, overlap=0, sweeps=1, multiplicative=True))
WING_FLOW_PRECISION = "single"
# Up to this many cells (the tiny wing level) the global sparse LU is cheap and exact where the slabs are not:
# measured on the tiny AGARD grid, n = 3: 59 GMRES iterations per linear solve with the slabs
TINY_WING_CELLS = 4000


def flow_system(flow: TimeSpectralFlow) -> FlowSystem:
    """The one `FlowSystem` of a flow problem: the flow-only solves and the coupled solver's flow preconditioner
    share it, so its jitted functions (the coloured Jacobian above all) are traced once per problem."""
    if flow not in _SYSTEMS:
        if len(flow.shape) == 5 and np.prod(flow.shape[2:]) > TINY_WING_CELLS:
            name, options = WING_LOCAL_SOLVER
            _SYSTEMS[flow] = FlowSystem(flow, None, seed_batch=8, local_solver=name, local_options=options,
                                        precision=WING_FLOW_PRECISION).hold_weakly()
        else:
            _SYSTEMS[flow] = FlowSystem(flow, None).hold_weakly()
    return _SYSTEMS[flow]


def solve_flow(flow: TimeSpectralFlow, motion: Motion, q0=None, solver: NewtonKrylov | None = None,
               system: FlowSystem | None = None, nodes0=None):
    """Converge A_TS(ζ; motion) = 0 from q0 (free stream if None) on the undeformed grid ``nodes0`` (default: the
    problem's own). Returns a `Solution` whose value is (n,4,ni,nj)."""
    system = system or flow_system(flow)
    system.motion, system.nodes0 = motion, flow.nodes0 if nodes0 is None else nodes0
    solver = solver or NewtonKrylov()
    u0 = np.asarray(flow.freestream() if q0 is None else q0).reshape(-1)
    sol = solver.solve(system, u0)
    sol.value = sol.value.reshape(flow.shape)
    return sol


def prolong_cells(q):
    """Inject a coarse-grid state onto the next finer nested grid: each coarse cell fills its 2×2 children."""
    return jnp.repeat(jnp.repeat(jnp.asarray(q), 2, axis=-2), 2, axis=-1)


def restrict_cells(q):
    """Average each 2×2 block of cells onto the next coarser nested grid (the adjoint of `prolong_cells`)."""
    q = jnp.asarray(q)
    *lead, ni, nj = q.shape
    if ni % 2 or nj % 2:
        raise ValueError(f"restrict: a nested coarser grid needs even cell counts, got {ni}×{nj}")
    return q.reshape(*lead, ni // 2, 2, nj // 2, 2).mean(axis=(-3, -1))


def solve_flow_sequenced(make_flow, level: str, motion: Motion, solver: NewtonKrylov | None = None,
                         start_level: str = "coarse", coarse_rtol: float = 1e-8, progress=None,
                         refined_cfl_initial: float | None = None):
    """Grid sequencing: solve from free stream on `start_level`, then prolong and converge on each finer level.

    `make_flow(level)` builds the `TimeSpectralFlow` of a level. The coarse stages are converged to `coarse_rtol`
    (Newton is cheap there); the returned `Solution` is the target level's, with every stage's history in
    ``stats["stages"]``.
    """
    L = MESH_LEVELS
    chain = L[L.index(min(check_level(start_level), check_level(level), key=L.index)) : L.index(level) + 1]
    solver = solver or NewtonKrylov()
    q, stages, sol = None, [], None
    for k, lvl in enumerate(chain):
        flow = make_flow(lvl)
        stage_solver = solver if lvl == level else dataclasses.replace(solver, rtol=coarse_rtol)
        if k > 0 and refined_cfl_initial is not None:
            # A prolonged converged solution needs no slow start-up transient in pseudo time.
            stage_solver = dataclasses.replace(stage_solver, cfl_initial=refined_cfl_initial)
        if progress is not None:
            progress(f"level {lvl} ({flow.grid.ni}×{flow.grid.nj}, n={flow.n})")
        sol = solve_flow(flow, motion, q0=None if q is None else prolong_cells(q), solver=stage_solver)
        profile = {k: sol.stats[k] for k in ("factorizations", "matvecs", "t_precond", "t_krylov", "t_residual")}
        stages.append(dict(level=lvl, converged=sol.converged, steps=len(sol.history) - 1, message=sol.message,
                           wall_time=sol.stats["wall_time"], profile=profile, history=sol.history))
        if not sol.converged:
            break
        q = sol.value
    sol.stats["stages"] = stages
    sol.stats["wall_time_total"] = sum(s["wall_time"] for s in stages)
    return sol, flow
