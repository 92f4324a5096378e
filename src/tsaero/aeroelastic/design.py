"""A flutter/LCO point as a function of the shape: design variables → converged coupled state → functions and
their adjoint gradients (thesis ch. 4 and §7.1).

The design vector is x = (FFD y-displacements (chords)…, Δα (deg)): the FFD lattice moves the wall, IDW warps
the volume grid and Δα turns the whole grid about the pivot (`tsaero.mesh.warp.DesignGrid`), so the body meets the
free stream at α_m + Δα. Every analysis of a design is a coupled Newton solve of R(q; x₀(x)) = 0 warm-started
from the previous design's state, with the grid nodes an argument of the jitted residual: nothing retraces as the
design changes. The geometric functions — the section's area S (the wall polygon's, for the S ≥ S₀ constraints of
Table 7.3) and its thickness at chord stations — are pure jnp of x with jax.grad gradients.

`LCODesign` is the one object the adjoint check, the optimizer and the OpenMDAO component share. A design whose
grid folds, or whose coupled solve does not converge, raises `DesignFailure` (with the solver's message and
history) — a failed analysis is never returned as a value.
"""
from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import checks
from ..flow.solve import solve_flow
from ..geometry.ffd import FFDBox
from ..mesh import check_grid
from ..mesh.warp import DesignGrid
from ..solvers.newton import NewtonKrylov
from .adjoint import FUNCTIONALS, coupled_adjoint
from .newton import CoupledNewtonKrylov
from .system import AeroelasticState, AeroelasticSystem

THICKNESS_STATIONS = tuple(float(s) for s in np.linspace(0.05, 0.95, 10))  # x/c of the min-cd thickness constraints


class DesignFailure(RuntimeError):
    """The analysis of a design failed (folded grid, or a coupled solve that did not converge)."""

    def __init__(self, message: str, history=None):
        super().__init__(message)
        self.history = history or []


def polygon_area(surface):
    """Area enclosed by the closed wall polyline (shoelace; the wall runs clockwise, hence the sign)."""
    x, y = surface[:, 0], surface[:, 1]
    return -0.5 * jnp.sum(x * jnp.roll(y, -1) - jnp.roll(x, -1) * y)


def thickness_stations(wall: np.ndarray, stations) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the upper and lower wall nodes nearest each chord station x/c (the undeformed wall; x fixed by
    the FFD, which moves only y)."""
    wall = np.asarray(wall)
    upper, lower = np.flatnonzero(wall[:, 1] >= 0), np.flatnonzero(wall[:, 1] < 0)
    iu = upper[np.argmin(np.abs(wall[upper, 0][None] - np.asarray(stations)[:, None]), axis=1)]
    il = lower[np.argmin(np.abs(wall[lower, 0][None] - np.asarray(stations)[:, None]), axis=1)]
    return iu, il


def _extrapolate(q_prev: AeroelasticState, q: AeroelasticState) -> AeroelasticState:
    """The secant predictor 2q − q_prev of the next equal substep (every field, the flow included)."""
    return AeroelasticState(*(2 * b - a for a, b in zip(q_prev, q)))


class LCODesign:
    """The LCO point of `system` as a function of the design x = (FFD displacements, Δα in deg)."""

    def __init__(self, system: AeroelasticSystem, ffd: FFDBox, solver: CoupledNewtonKrylov | None = None,
                 rotations: bool = False, thickness_at=THICKNESS_STATIONS):
        self.system = system
        self.solver = solver or CoupledNewtonKrylov()
        self.problem = self.solver.problem(system)
        self.grid = DesignGrid(np.asarray(system.flow.grid.nodes), ffd, pivot_x=system.section.pivot_x,
                               rotations=rotations)
        self.ffd = ffd
        self.n_vars = ffd.n_design + 1
        # set once a design needed the pseudo-transient solve: the next designs (nearby, the same flow regime) start
        # with it instead of the line search that failed (`solve`)
        self.pseudo_transient_first = False
        self.alpha_mean_deg = system.definition.alpha_mean_deg
        nodes_of = lambda x: self.grid.nodes(x[:-1], x[-1])  # noqa: E731
        self._nodes = jax.jit(nodes_of)
        # dI/dx from dI/dx₀: the vjp of the shape chain (FFD → warp → rotation), jitted once
        self._nodes_vjp = jax.jit(lambda x, g: jax.vjp(nodes_of, x)[1](g)[0])
        self._last_grid = (None, None)  # (design bytes, its checked grid): solve, functions, gradients share it
        self._iu, self._il = thickness_stations(np.asarray(system.flow.grid.nodes)[:, 0], thickness_at)
        self.thickness_at = np.asarray(thickness_at)
        self._geo = jax.jit(lambda x: self._geometric(x))
        self._geo_jac = jax.jit(jax.jacrev(lambda x: jnp.concatenate([jnp.atleast_1d(a) for a in self._geometric(x)])))
        self.analyses = 0

    @property
    def names(self) -> list[str]:
        return [f"ffd_{k + 1}" for k in range(self.ffd.n_design)] + ["alpha_deg"]

    def check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_vars,) or not np.all(np.isfinite(x)):
            raise ValueError(f"design: need {self.n_vars} finite values (FFD y of {self.ffd.n_design} points, Δα), "
                             f"got shape {x.shape}")
        return x

    def nodes0(self, x):
        """The undeformed grid of design x (raises DesignFailure if the warped grid folds)."""
        x = self.check(x)
        key = x.tobytes()
        if self._last_grid[0] != key:
            nodes = self._nodes(jnp.asarray(x))
            try:
                check_grid(np.asarray(nodes), "design grid", max_neighbour_ratio=np.inf)
            except ValueError as exc:
                raise DesignFailure(str(exc)) from None
            self._last_grid = (key, nodes)
        return self._last_grid[1]

    def _geometric(self, x):
        surf = self.grid.surface(x[:-1])
        return polygon_area(surf), surf[self._iu, 1] - surf[self._il, 1]

    def geometry(self, x) -> dict:
        """{area, thickness (stations,)} of design x (rotation-invariant: Δα does not enter)."""
        area, thick = self._geo(jnp.asarray(self.check(x)))
        return dict(area=float(area), thickness=np.asarray(thick))

    def geometry_jacobian(self, x) -> dict:
        J = np.asarray(self._geo_jac(jnp.asarray(self.check(x))))
        return dict(area=J[0], thickness=J[1:])

    def solve(self, x, start: AeroelasticState, reuse_preconditioner: bool = True, direct_steps: int = 12,
              start_x=None, substeps=(2, 4), ptc_steps: int = 60, ptc_cfl: float = 10.0,
              max_newton_steps: int | None = None) -> tuple[AeroelasticState, dict]:
        """The converged coupled state of design x from `start` (the converged state of design `start_x`, the
        previous design), by the first of these that converges:

        1. the coupled Newton solve with line search (eq. 3.3), at most `direct_steps` steps;
        2. the same solve pseudo-transient — a diagonal A/Δt on the flow rows at a CFL number from `ptc_cfl`
           growing as the residual falls (`CoupledProblem.time_scale`), at most `ptc_steps` steps; once a design
           was solved this way, 2 is tried before 1 for every later design (`pseudo_transient_first`);
        3. with `start_x`: continuation in the design — the straight line from start_x to x in k equal substeps
           (k from `substeps` in turn), each a pseudo-transient solve from the previous substep's state
           extrapolated along the line (a secant predictor in the design), the intermediate ones converged
           loosely;
        4. the warm start of §3.2 on the new grid — a flow-only solve with the start's motion, then 1.

        With ``reuse_preconditioner`` the first Newton step uses the previous solve's flow block (a nearby
        design's). ``max_newton_steps`` caps the Newton steps of the whole chain (each stage gets what is left; a
        stage with none left is not started): an optimizer backs its step off after a failure anyway, and the
        full chain spent up to ≈ 470 steps (20 min at n = 5, coarse) on a design it then discarded.

        Why 2 and 3: at a transonic LCO point (Isogai, M = 0.85, α = 3.77°, 1°, coarse) a move of 0.001 c per FFD
        point and −0.1° left the line-search Newton at θ = 0.1 for step after step (‖R‖ 2.4e-3 → 8.7e-4 in 12
        steps), and 4 then stalled at ‖R‖ = 4.2e-4 even with a direction solved to 1e-4 (161 s); even an eighth of
        the move needed 12 damped steps. The pseudo-transient solve converged the whole move in 17 steps (22 s):
        the diagonal keeps the early steps inside the region where the linearization holds."""
        x = self.check(x)
        if reuse_preconditioner:
            self.problem.seed_flow_block = self.problem.last_flow_block
        t0 = time.perf_counter()
        # 1 and 2 in turn, 2 first once an earlier design needed it (`pseudo_transient_first`)
        order = [("pseudo-transient", ptc_steps, ptc_cfl), ("coupled", direct_steps, None)]
        if not self.pseudo_transient_first:
            order.reverse()
        if max_newton_steps is not None:
            checks.integer(max_newton_steps, "max_newton_steps", 1)
        budget = np.inf if max_newton_steps is None else int(max_newton_steps)
        sol, steps, methods = None, 0, []
        for name, max_steps, cfl in order:
            if sol is not None and steps >= budget:
                break
            sol = self._direct(x, start, int(min(max_steps, budget - steps)), ptc_cfl=cfl)
            steps += sol.stats["steps"]
            methods.append(name)
            if sol.converged:
                self.pseudo_transient_first = self.pseudo_transient_first or name == "pseudo-transient"
                break
        method = ", then ".join(methods)
        tried = []
        if not sol.converged and start_x is not None and np.any(self.check(start_x) != x):  # a line to walk
            x_prev = self.check(start_x)
            for k in substeps:
                if steps >= budget:
                    break
                ok, q, q_last, n_steps = True, start, None, 0
                for j in range(1, k + 1):
                    xj = x_prev + (j / k) * (x - x_prev)
                    q0 = q if q_last is None else _extrapolate(q_last, q)
                    if not self.problem.admissible(np.asarray(self.problem.fl.flatten(q0))):
                        q0 = q  # the predictor left the physical states (a negative pressure): plain warm start
                    left = budget - steps - n_steps
                    if left < 1:
                        ok = False
                        break
                    try:  # the intermediate designs only carry the state along: converged loosely
                        sj = self._direct(xj, q0, int(min(ptc_steps, left)), None if j == k else 1e-6,
                                          ptc_cfl=ptc_cfl)
                    except DesignFailure:  # a folded intermediate grid: x itself is checked below
                        ok = False
                        break
                    n_steps += sj.stats["steps"]
                    if not sj.converged:
                        ok = False
                        break
                    q_last, q = q, sj.value
                steps += n_steps
                tried.append(dict(substeps=k, converged=ok, newton_steps=n_steps))
                if ok:
                    sol, method = sj, method + f", then continuation in the design ({k} substeps)"
                    break
                method += f", then continuation in the design ({k} substeps, failed)"
        if not sol.converged and steps < budget:
            start = self.flow_start(x, start)
            sol = self._direct(x, start, int(min(self.solver.max_steps, budget - steps)))
            steps, method = steps + sol.stats["steps"], method + ", then flow-only + coupled"
        self.analyses += 1
        info = dict(converged=sol.converged, message=sol.message, newton_steps=steps, method=method,
                    gmres_total=sol.stats["gmres_total"], wall_time_s=time.perf_counter() - t0, substeps=tried,
                    history=[{k: h[k] for k in ("step", "residual", "gmres", "vf")} for h in sol.history])
        if not sol.converged:
            spent = f" (the budget of {max_newton_steps} Newton steps spent: {method})" if steps >= budget else ""
            raise DesignFailure(f"coupled solve of the design did not converge: {sol.message}{spent}", sol.history)
        return sol.value, info

    def flow_start(self, x, start: AeroelasticState) -> AeroelasticState:
        """`start` with its flow solved (to 1e-6) on the grid of design x at start's motion (§3.2's warm start):
        the start of a coupled solve from a state of another grid or design. The flow is kept where that solve
        ends non-finite. A coarser grid's optimum prolonged to the medium grid took 17 flow-only steps, then 10
        coupled Newton steps (`tsaero lco --design --start-from`); the coupled solve straight from the prolonged
        state stalled near ‖R‖ 3e-4 for 60 pseudo-transient steps (benchmarks/README.md)."""
        fs = solve_flow(self.system.flow, self.system.motion(start), q0=start.flow, solver=NewtonKrylov(rtol=1e-6),
                        nodes0=self.nodes0(self.check(x)))
        if np.isfinite(fs.history[-1]["residual"]):
            return start._replace(flow=jnp.asarray(fs.value))
        return start

    def _direct(self, x, start, max_steps, rtol=None, ptc_cfl=None):
        """At most `max_steps` coupled Newton steps on the grid of design x from `start` (the grid checked), to
        the solver's tolerance or `rtol`; pseudo-transient from CFL `ptc_cfl` if given, else with line search."""
        self.problem.nodes0 = self.nodes0(x)
        kw = dict(max_steps=max_steps, **({} if rtol is None else dict(rtol=rtol)))
        if ptc_cfl is not None:
            kw.update(globalization="pseudo-transient", cfl_initial=ptc_cfl)
        return dataclasses.replace(self.solver, **kw).solve(self.problem, start)

    def functions(self, x, q: AeroelasticState) -> dict:
        """V_f, mean C_l, mean C_d (eq. 7.1) of the converged state q of design x, and its geometry."""
        loads = np.asarray(self.problem._loads(jnp.asarray(self.problem.fl.flatten(q)), self.nodes0(x)))
        return dict(vf=float(q.vf), cl_mean=float(loads[:, 0].mean()), cd_mean=float(loads[:, 1].mean()),
                    **self.geometry(x))

    def gradients(self, x, q: AeroelasticState, names=("vf",), rtol: float = 1e-8) -> tuple[dict, dict]:
        """dI/dx for each functional by one coupled adjoint solve each (eqs. 4.3, 4.6) through the shape chain.
        Returns ({name: gradient (n_vars,)}, {name: adjoint solve record}); an unconverged adjoint raises.

        The transposed preconditioner starts from the primal's last flow block; a functional whose adjoint does
        not converge with it is solved again with a block factorized at q: a primal that converged in a couple of
        steps from a nearby state keeps a block of that state (the first supercritical-constrained coarse run's
        1.25° baseline adjoint stopped at 2.6e-7 after 601 iterations)."""
        for name in names:
            checks.one_of(name, FUNCTIONALS, "functions")
        x = self.check(x)
        self.problem.nodes0 = self.nodes0(x)
        flat = self.problem.fl.flatten(q)
        adj = coupled_adjoint(self.problem, flat, tuple(names), rtol=rtol)
        failed = tuple(n for n in names if not adj[n]["converged"])
        if failed and adj["preconditioner"]["reused_flow_block"]:
            adj.update(coupled_adjoint(self.problem, flat, failed, rtol=rtol, reuse_flow_block=False))
        grads, records = {}, {}
        for name in names:
            a = adj[name]
            records[name] = {k: a[k] for k in ("converged", "iterations", "residual", "wall_time_s", "history")}
            if not a["converged"]:
                raise DesignFailure(f"adjoint of {name} did not converge: relative residual {a['residual']:.1e} "
                                    f"after {a['iterations']} GMRES iterations", a["history"])
            grads[name] = np.asarray(self._nodes_vjp(jnp.asarray(x), a["d_nodes0"]))
        return grads, records
