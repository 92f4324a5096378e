"""Coupled Newton–Krylov for R(q) = 0 (thesis §3.2–3.3, eqs. 3.3–3.14).

Each Newton step solves J Δq = −R(q) (eq. 3.3) by restarted FGMRES (restart 100) with the exact Jacobian-vector
product J v = jax.jvp of the same coupled residual, to the Eisenstat–Walker forcing tolerance; the step length θ
comes from a backtracking line search with quadratic/cubic interpolation on ½‖R‖² (Armijo condition) — the
core's driver, `tsaero.solvers.newton.NewtonKrylov`, in its line-search mode.

The right preconditioner is block Jacobi (eqs. 3.7–3.8): the motion/CSD block acts on (V_f, ω̄, uⁿ) and the flow
block on ζⁿ; the blocks that couple the two are left to the Krylov solver. The motion/CSD block is the Jacobian of
(R_m, R_p, S_TS) with respect to (V_f, ω̄, uⁿ) at frozen loads,

    P_s = [0  B₂ᵀ; B₁  A],  A = MⁿD_Q + Kⁿ,  B₁ = [−(2V_f/π) f̄ⁿ, Mⁿ (dD_Q/dω̄) uⁿ],  B₂ᵀ = ∂(|α₁|, θ₁)/∂uⁿ
    (eqs. 3.9–3.11),

taken by forward-mode AD of the structural residual, and is applied as
  "direct": a dense LU of P_s (eq. 3.9);
  "schur":  block elimination through the Schur complement S_A = −B₂ᵀA⁻¹B₁ (eqs. 3.10–3.12);
  "sps":    diag(S_A, A)⁻¹, the off-diagonal terms dropped (eq. 3.13);
  "none":   the identity.
`diagonal_correction` = ε_corr adds ε_corr to the two motion rows' diagonal (eq. 3.14). The flow block is the core's
first-order time-spectral preconditioner (`FlowSystem.preconditioner`), optionally with a pseudo-time diagonal
A/Δt at `flow_cfl` (None: the plain Jacobian), kept over several Newton steps (the lagged flow block).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sla

from .. import checks
from ..flow.euler import stored_flux_jacobians
from ..flow.solve import check_time_coupling, flow_system, is_physical, mean_flow
from ..solvers.jacobian import check_precision
from ..solvers.newton import NewtonKrylov
from ..solvers.solution import Solution
from .system import AeroelasticState, AeroelasticSystem

PRECONDITIONERS = ("direct", "schur", "sps", "none")


class StructurePreconditioner:
    """v ↦ P_s⁻¹ v for the motion/CSD block (2 + 2n unknowns), built from the dense block Jacobian."""

    def __init__(self, Ps: np.ndarray, kind: str, correction: float = 0.0):
        checks.one_of(kind, PRECONDITIONERS, "precond")
        Ps = np.array(Ps, dtype=float)
        Ps[0, 0] += correction  # eq. (3.14)
        Ps[1, 1] += correction
        self.kind, self.matrix = kind, Ps
        if kind == "direct":
            self._lu = sla.lu_factor(Ps)
        elif kind in ("schur", "sps"):
            C, B2t, B1, A = Ps[:2, :2], Ps[:2, 2:], Ps[2:, :2], Ps[2:, 2:]
            self._A = sla.lu_factor(A)
            AinvB1 = sla.lu_solve(self._A, B1)
            # With the correction the (1,1) block is ε I, so S_A = ε I − B₂ᵀ A⁻¹ B₁ (eq. 3.12 with C = 0 otherwise).
            self._S = sla.lu_factor(C - B2t @ AinvB1)
            self._B2t, self._AinvB1 = B2t, AinvB1

    def __call__(self, y):
        if self.kind == "none":
            return np.array(y)
        if self.kind == "direct":
            return sla.lu_solve(self._lu, y)
        y1, y2 = y[:2], y[2:]
        Ainv_y2 = sla.lu_solve(self._A, y2)
        if self.kind == "sps":  # eq. (3.13)
            return np.concatenate([sla.lu_solve(self._S, y1), Ainv_y2])
        x1 = sla.lu_solve(self._S, y1 - self._B2t @ Ainv_y2)  # eq. (3.12), first row
        x2 = Ainv_y2 - self._AinvB1 @ x1  # second row
        return np.concatenate([x1, x2])

    def transpose(self, y):
        """The transpose of the applied operator, y ↦ (P_s⁻¹)ᵀ y (the adjoint's block), from the same factors:
        "direct" P_s⁻ᵀ; "schur" the block elimination of P_sᵀ through S_Aᵀ; "sps" diag(S_A⁻ᵀ, A⁻ᵀ)."""
        if self.kind == "none":
            return np.array(y)
        if self.kind == "direct":
            return sla.lu_solve(self._lu, y, trans=1)
        y1, y2 = y[:2], y[2:]
        if self.kind == "sps":
            return np.concatenate([sla.lu_solve(self._S, y1, trans=1), sla.lu_solve(self._A, y2, trans=1)])
        # (P⁻¹)ᵀ with P⁻¹ = [I 0; −A⁻¹B₁ I] diag(S⁻¹, A⁻¹) [I −B₂ᵀA⁻¹; 0 I]: apply the factors' transposes in reverse
        w2 = sla.lu_solve(self._A, y2, trans=1)
        x1 = sla.lu_solve(self._S, y1 - self._AinvB1.T @ y2, trans=1)
        x2 = w2 - sla.lu_solve(self._A, self._B2t.T @ x1, trans=1)
        return np.concatenate([x1, x2])


def admissible_state(system: AeroelasticSystem, s: AeroelasticState) -> bool:
    """Whether the coupled solve may evaluate R at s: every unknown finite, V_f > 0, ω̄ > 0, and ρ > 0, p > 0 in
    every cell."""
    if not (all(np.isfinite(np.asarray(v)).all() for v in s) and s.vf > 0 and s.omega_ratio > 0):
        return False
    # the mean flow (ρ, ρu, ρv, ρE) only: a RANS state's ρν̃ (SA-neg: of either sign) is no energy
    return bool(is_physical(mean_flow(system.flow, np.asarray(s.flow)), system.flow.cond.gamma))


class CoupledProblem:
    """Flat-vector adapter of an `AeroelasticSystem` for the Newton–Krylov driver: jitted residual, jvp, loads and
    the block preconditioner of eq. (3.8) (settings: `precond`, `correction` of eq. 3.14, `flow_cfl`)."""

    def __init__(self, system: AeroelasticSystem, precond: str = "direct", correction: float = 0.0,
                 flow_cfl: float | None = None, flow_precision: str | None = None, flow_corrections: int = 0,
                 flow_time_coupling: str = "spectral"):
        checks.one_of(precond, PRECONDITIONERS, "precond")
        self.system, self.precond, self.correction, self.flow_cfl = system, precond, float(correction), flow_cfl
        self.flow_precision = None if flow_precision is None else check_precision(flow_precision, "flow_precision")
        self.flow_corrections = checks.integer(flow_corrections, "flow_corrections", 0)
        self.flow_time_coupling = check_time_coupling(flow_time_coupling, "flow_time_coupling")
        self.fl = system.flattener()
        self.nodes0 = system.flow.nodes0
        self.last_flow_block = None  # the flow block of the latest preconditioner (the adjoint may reuse it)
        self.seed_flow_block = None  # a block to use at the next rebuild: a nearby design's (`LCODesign`), the last LCO point's
        # the jitted pieces are module-level functions of the system (a pytree: Mach, amplitude, nodes traced), so
        # every problem of one grid level and instance count — each point of a sweep — shares their compilation
        self._residual_jvp = partial(_coupled_residual_jvp, system)
        self._vjp = partial(_coupled_vjp, system)
        self._vjp_nodes = partial(_coupled_vjp_nodes, system)
        self._motion = partial(_coupled_motion, system)
        self._loads = partial(_coupled_loads, system)
        self._struct_jac = partial(_structure_jacobian, system)

    def residual(self, x):
        return np.array(coupled_residual(self.system, x, self.nodes0))

    def transpose_linearize(self, x):
        """w ↦ (∂R/∂q)ᵀw at x (numpy in and out), its forward pass stored once: the adjoint's matvec."""
        vjp_fun = _coupled_vjp_linearization(self.system, jnp.asarray(x), self.nodes0)
        return lambda w: np.array(_apply_vjp(vjp_fun, jnp.asarray(w)))

    def linearize(self, x):
        # One jvp through everything per matvec. The tangent through the moving grid's metrics costs about as
        # much as the flow's: at the Isogai M = 0.83 medium state 38–46 ms against 17–18 ms for the jvp in the
        # flow unknowns alone (the primal 5.5 ms). Splitting J v = J_ζ v_ζ + J_s v_s with the 2n + 2 motion columns
        # J_s formed per Newton step (one jacfwd, 242–271 ms ≈ 6 jvps; from the second step on where the step
        # before needed more than 2n + 2 products) was tried in session 42: the flutter point's fine Newton (11
        # steps, 159 products) 16.7, 17.1 → 15.1, 16.6 s on a quiet machine, for 4 + 8 s of compilation of its two
        # programs per grid level — not kept. jax.linearize (18 ms per matvec) retraces every Newton step (240 ms).
        xj = jnp.asarray(x)
        return lambda v: np.array(self._residual_jvp(xj, jnp.asarray(v), self.nodes0)[1])

    def admissible(self, x):
        return admissible_state(self.system, self.fl.unflatten(np.asarray(x)))

    def monitor(self, x, r):
        rs, rf = self.fl.split(r)
        return dict(vf=float(x[0]), omega_ratio=float(x[1]), structure_residual=float(np.linalg.norm(rs)),
                    flow_residual=float(np.linalg.norm(rf)))

    def structure_block(self, x):
        """The dense Jacobian of (R_m, R_p, S_TS) with respect to (V_f, ω̄, uⁿ) at frozen loads (eq. 3.9)."""
        x = jnp.asarray(x)
        return np.asarray(self._struct_jac(self.fl.split(x)[0], self._loads(x, self.nodes0)))

    def preconditioner(self, x, shift=None, reuse=None):
        """The block-Jacobi P⁻¹ of eq. (3.8): the structure block is rebuilt every call, the flow block only when
        ``reuse`` (the previous preconditioner) is None — the lagged flow block. ``shift``: the pseudo-time
        diagonal of a pseudo-transient solve (`time_scale`/CFL), which the flow block then includes."""
        Ps = StructurePreconditioner(self.structure_block(x), self.precond, self.correction)
        flow_shift = None if shift is None or not self.preconditioner_shifted else self.fl.split(shift)[1]
        seeded = False
        if reuse is not None:
            Pf, seeded = reuse.flow_block, reuse.seeded
        elif self.seed_flow_block is not None and flow_shift is None:
            Pf, self.seed_flow_block, seeded = self.seed_flow_block, None, True
        else:
            self.last_flow_block = None  # not alive beside its successor while that is built (memory)
            Pf = self.flow_preconditioner(x, flow_shift)

        def apply(v):
            vs, vf = self.fl.split(v)
            return np.concatenate([Ps(vs), Pf(vf)])

        apply.flow_block = self.last_flow_block = Pf
        apply.seeded = seeded  # another point's block: the driver does not take its first rate as a fresh block's
        return apply

    @property
    def preconditioner_shifted(self) -> bool:
        """Whether the flow block takes the pseudo-time diagonal of a pseudo-transient solve. The "full" block does
        not: it is costly to build and is kept over a whole point (and passed on to the next, `lco_curve`), which
        a CFL-dependent diagonal would make stale as the CFL grows; measured (Thomas, medium, 3.10° → 3.25°, from
        CFL 100) the block without the diagonal costs no GMRES iterations in the first steps."""
        return self.flow_time_coupling != "full"

    def _flow_system(self, x):
        fs = flow_system(self.system.flow)
        fs.motion, fs.nodes0 = self._motion(jnp.asarray(x)), self.nodes0
        return fs

    def flow_preconditioner(self, x, shift=None):
        fs = self._flow_system(x)
        u = np.asarray(self.fl.split(x)[1])
        if shift is None:
            shift = np.zeros_like(u) if self.flow_cfl is None else fs.time_scale(u) / self.flow_cfl
        return fs.preconditioner(u, shift, precision=self.flow_precision, corrections=self.flow_corrections,
                                 time_coupling=self.flow_time_coupling)

    def time_scale(self, x):
        """A/Δt at CFL 1 for the pseudo-transient form of the coupled solve: the flow's (its spectral radii at
        the state's motion) on the flow unknowns, 0 on (V_f, ω̄, uⁿ) — the structure and the prescribed-motion
        rows stay algebraic, solved to the Newton step's accuracy at every pseudo time step."""
        u = np.asarray(self.fl.split(x)[1])
        return np.concatenate([np.zeros(self.fl.n_struct), self._flow_system(x).time_scale(u)])

    def step_limit(self, x, dx):
        """The flow's limit on a pseudo-transient step (relative change of ρ and p per cell)."""
        return self._flow_system(x).step_limit(np.asarray(self.fl.split(x)[1]), np.asarray(self.fl.split(dx)[1]))


def _flat_residual(system: AeroelasticSystem, x, x0):
    fl = system.flattener()
    return fl.flatten(system.residual(fl.unflatten(x), x0))


# the residual and the jvp from one program: the jvp computes the primal anyway, and a separate residual program
# cost its own compilation per grid level (as `tsaero.flow.solve._residual_jvp`)
_coupled_residual_jvp = jax.jit(lambda system, x, v, x0: jax.jvp(lambda y: _flat_residual(system, y, x0), (x,), (v,)))


def coupled_residual(system, x, x0):
    """The flat coupled residual R(x), eq. (3.1): the primal output of the jvp program at v = 0."""
    x = jnp.asarray(x)
    return _coupled_residual_jvp(system, x, jnp.zeros_like(x), x0)[0]
# the adjoint's products (∂R/∂q)ᵀw at one state: the forward pass stored once per adjoint solve with the Roe
# flux's per-face Jacobians (`stored_flux_jacobians`), its transpose applied per product — 26–57 against 117–150 ms
# for a vjp that recomputes its forward pass, at the Isogai M = 0.83 medium state (benchmarks/adjoint_cost.py).
# The stored function is a pytree of arrays and one traced function per system: a new state or design reuses the
# compiled product.
@jax.jit
def _coupled_vjp_linearization(system, x, x0):
    with stored_flux_jacobians():
        return jax.vjp(lambda y: _flat_residual(system, y, x0), x)[1]


_apply_vjp = jax.jit(lambda vjp_fun, w: vjp_fun(w)[0])
# (∂R/∂q)ᵀw recomputing its forward pass (one product; the reference of the stored one), and (∂R/∂x₀)ᵀw
_coupled_vjp = jax.jit(lambda system, x, w, x0: jax.vjp(lambda y: _flat_residual(system, y, x0), x)[1](w)[0])
_coupled_vjp_nodes = jax.jit(lambda system, x, w, x0: jax.vjp(lambda n: _flat_residual(system, x, n), x0)[1](w)[0])
_coupled_motion = jax.jit(lambda system, x: system.motion(system.flattener().unflatten(x)))
# the loads the structure rows take: (C_l, C_d, C_m) per instance for the airfoil, the generalized forces for a wing
_coupled_loads = jax.jit(lambda system, x, x0: system.coupling_loads(system.flattener().unflatten(x), x0))
_structure_jacobian = jax.jit(lambda system, xs, loads: jax.jacfwd(system.structure_rows)(xs, loads))


@dataclass(frozen=True)
class CoupledNewtonKrylov(NewtonKrylov):
    """The Newton–Krylov driver set up for the coupled system (line search, the coupled tolerances and refresh
    rule) plus the block preconditioner's settings; `solve` takes an `AeroelasticSystem` and a state pytree."""

    atol: float = 1e-13  # the round-off floor of ‖R‖ (≈5e-14 measured on the tiny grid): a small-amplitude point's
    # ‖R₀‖ can be so small that rtol·‖R₀‖ lies below it
    max_steps: int = 40
    globalization: str = "line-search"
    # The flow block's LU dominates a step's cost (benchmarks/flutter_point.py profile); it is kept for
    # `refresh_every` steps and rebuilt early when a linear solve needed more than `refresh_krylov_iterations`
    # iterations. The Jacobian-vector products stay exact, so a lagged block costs GMRES iterations, not accuracy.
    refresh_every: int = 10
    # A shifted flow block built at CFL ≥ 1e3 is kept as the CFL number grows (the driver's 10×-growth rebuild
    # stops there): its A/Δt is ≤ 1e-3 of the CFL-1 diagonal. Isogai M = 0.83 medium, the flutter point's fine
    # stage from the two-level start (pseudo-transient from CFL 100, one core): 3 → 2 factorizations, 159 → 161
    # GMRES, the same 11 steps and V_f (benchmarks/README.md "Session 44").
    cfl_matters: float = 1e3
    # FGMRES(100), at most 300 iterations. With restart 30 a large-amplitude LCO (Thomas, coarse, H = 3, 2.75°) hit
    # the cap on 5 of its first 11 Newton steps and stalled at ‖R‖ ≈ 1e-11; with 100 no step of the 2.75° and 3.0°
    # points reached it (at most 189; benchmarks/lco_large_amplitude.py). Solves under 30 iterations are unchanged.
    krylov: tuple = (100, 300)
    krylov_bytes: float | None = None  # not capped: the wing's LCO points were measured with FGMRES(100)
    forcing_max: float = 0.5
    forcing_min: float = 1e-8
    forcing_ceiling: float | None = None
    # After a damped step the next forcing term is at most 0.1, and a failed line search is retried with the
    # direction solved to 1e-4 (the driver's forcing_retry): at a transonic point (Thomas, medium, M = 0.825;
    # Isogai, coarse, M = 0.85 after a design move) Eisenstat–Walker had held η at forcing_max = 0.5 while the
    # steps shrank (θ 0.1 … 0.003), each loose direction shortening the next step, until the search failed.
    forcing_damped: float | None = 0.1
    precond: str = "direct"
    diagonal_correction: float = 0.0
    flow_cfl: float | None = None
    # of the flow block's factors: "single" halves the bytes its solves move; None: the flow system's own
    # (`FlowSystem`'s `default_precision()`: single with PARDISO, double with SuperLU; WING_FLOW_PRECISION on a
    # wing grid)
    flow_precision: str | None = None
    # > 0: the flow block's instance-mean Jacobian corrected by that many stationary steps with each instance's own
    # Jacobian (large amplitudes, where the mean is a weak approximation; `corrected_circulant_solver`)
    flow_corrections: int = 0
    # "full": the flow block keeps each instance's own Jacobian, one sparse LU of all instances together
    # (`FlowSystem`'s time_coupling; the LCO curves at large amplitude)
    flow_time_coupling: str = "spectral"

    def __post_init__(self):
        super().__post_init__()
        checks.one_of(self.precond, PRECONDITIONERS, "precond")
        if self.flow_precision is not None:
            check_precision(self.flow_precision, "flow_precision")
        checks.integer(self.flow_corrections, "flow_corrections", 0)
        check_time_coupling(self.flow_time_coupling, "flow_time_coupling")
        checks.number(self.diagonal_correction, "diagonal_correction", 0.0, open_low=False)
        if self.flow_cfl is not None:
            checks.positive(self.flow_cfl, "flow_cfl")

    def problem(self, system: AeroelasticSystem) -> CoupledProblem:
        return CoupledProblem(system, self.precond, self.diagonal_correction, self.flow_cfl, self.flow_precision,
                              self.flow_corrections, self.flow_time_coupling)

    def solve(self, problem: CoupledProblem | AeroelasticSystem, q0: AeroelasticState) -> Solution:
        if not isinstance(problem, CoupledProblem):  # an airfoil's AeroelasticSystem or a WingAeroelasticSystem
            problem = self.problem(problem)
        problem.precond, problem.correction, problem.flow_cfl = self.precond, self.diagonal_correction, self.flow_cfl
        problem.flow_precision, problem.flow_corrections = self.flow_precision, self.flow_corrections
        problem.flow_time_coupling = self.flow_time_coupling
        sol = super().solve(problem, np.asarray(problem.fl.flatten(q0), dtype=float))
        sol.value = problem.fl.unflatten(jnp.asarray(sol.value))
        return sol
