"""SLSQP with move limits: gradient-based constrained optimization whose every function value is an expensive,
possibly failing analysis (no physics here).

The engine is SciPy's SLSQP (maintained, sequential least-squares QP with a BFGS Hessian, equality and inequality
constraints and bounds, few function evaluations per iteration). Around it, a move-limit loop gives the step
control SLSQP lacks: each pass runs SLSQP from the accepted design x_k for at most `pass_iterations` iterations
inside the box |x − x_k| ≤ Δ (intersected with the bounds). After a pass:

* if an analysis failed (the evaluator raised `EvaluationFailed`), the failure is recorded, Δ is cut by 4 and the
  pass is retried from the best design it had evaluated successfully — a failure is never passed on as a value;
* else its final design is accepted; if SLSQP converged and no move limit is active, x is a KKT point of the whole
  problem and the loop stops; if a move limit is active, Δ doubles (up to `max_move`).

Each accepted design is handed to `on_accept` (the caller's checkpoint); `start=` resumes from a saved
(x, Δ, pass) with the same settings.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .. import checks


class EvaluationFailed(RuntimeError):
    """The analysis at a design failed; the optimizer backs off instead of using a value."""


@dataclass
class OptimizationResult:
    x: np.ndarray
    converged: bool
    message: str
    history: list = field(default_factory=list)  # one entry per successful evaluation
    passes: list = field(default_factory=list)  # one entry per move-limit pass
    failures: list = field(default_factory=list)
    evaluations: int = 0
    wall_time_s: float = 0.0


def _failure(pass_, move, exc, t0) -> dict:
    """A failure record: the pass, the move limit, the message, the failed design and its analysis time."""
    return dict(pass_=pass_, move=move, message=str(exc), time_s=time.perf_counter() - t0,
                x=getattr(exc, "x", None), analysis_time_s=getattr(exc, "time_s", None))


def _merit(ev, penalty):
    return ev["f"] + penalty * (np.sum(np.abs(ev["c_eq"])) + np.sum(np.maximum(0.0, -ev["c_ineq"])))


def move_limit_slsqp(evaluate, x0, lower, upper, move: float = 2e-3, max_move: float = 1e-2, min_move: float = 1e-6,
                     max_passes: int = 40, pass_iterations: int = 5, ftol: float = 1e-7, penalty: float = 10.0,
                     start: dict | None = None, on_accept=None, progress=None) -> OptimizationResult:
    """Minimize f(x) s.t. c_eq(x) = 0, c_ineq(x) ≥ 0, lower ≤ x ≤ upper.

    ``evaluate(x, gradients)`` returns dict(f, c_eq, c_ineq) and, with gradients=True, also df, dc_eq, dc_ineq
    (Jacobians, one row per constraint); it raises `EvaluationFailed` when the analysis fails. It is called at most
    once per design and kind (values are cached here). A KeyboardInterrupt inside a pass ends the run with the last
    accepted design (not converged). ``move`` is the initial move limit Δ (in the variables'
    units; scale the variables so one Δ suits all of them), ``penalty`` only ranks designs of a failed pass.
    """
    checks.positive(move, "move")
    checks.integer(max_passes, "max_passes", 1)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    x = np.round(np.clip(np.asarray(x0, float) if start is None else np.asarray(start["x"], float), lower, upper), 11)
    delta = move if start is None else float(start["move"])
    first_pass = 0 if start is None else int(start["pass"]) + 1
    t0 = time.perf_counter()
    cache: dict[bytes, dict] = {}
    res = OptimizationResult(x=x, converged=False, message="")

    def ev(y, grad=False):
        # SLSQP revisits a design up to round-off (line searches at a move limit): one analysis per design
        y = np.round(np.asarray(y, float), 11)
        key = y.tobytes()
        e = cache.get(key)
        if e is None or (grad and "df" not in e):
            t_eval = time.perf_counter()
            try:
                e = dict(evaluate(y.copy(), grad))
            except EvaluationFailed as exc:
                # the design and the time the failed analysis took, for the failure record (to rerun that design)
                exc.x, exc.time_s = y.tolist(), time.perf_counter() - t_eval
                raise
            e.update(c_eq=np.atleast_1d(np.asarray(e["c_eq"], float)), c_ineq=np.atleast_1d(np.asarray(e["c_ineq"], float)))
            if key not in cache:
                res.evaluations += 1
                res.history.append(dict(evaluation=res.evaluations, x=y.tolist(), f=float(e["f"]),
                                        c_eq=e["c_eq"].tolist(), c_ineq=e["c_ineq"].tolist(),
                                        time_s=time.perf_counter() - t0))
            cache[key] = e
        return e

    try:
        e_x = ev(x, True)
    except EvaluationFailed as exc:  # nothing to back off to: the start is the result, not converged
        res.failures.append(_failure(first_pass, delta, exc, t0))
        res.message, res.wall_time_s = f"stopped: the analysis of the starting design failed ({exc})", time.perf_counter() - t0
        return res
    for p in range(first_pass, first_pass + max_passes):
        lo, hi = np.maximum(lower, x - delta), np.minimum(upper, x + delta)
        visited = []

        def fun(y, visited=visited):
            e = ev(y)
            visited.append(np.round(np.asarray(y, float), 11))
            return e["f"]

        cons = [dict(type="eq", fun=lambda y: ev(y)["c_eq"], jac=lambda y: np.atleast_2d(ev(y, True)["dc_eq"])),
                dict(type="ineq", fun=lambda y: ev(y)["c_ineq"], jac=lambda y: np.atleast_2d(ev(y, True)["dc_ineq"]))]
        cons = [c for c, n in zip(cons, (e_x["c_eq"].size, e_x["c_ineq"].size)) if n]
        try:
            out = minimize(fun, x, jac=lambda y: ev(y, True)["df"], method="SLSQP", bounds=list(zip(lo, hi)),
                           constraints=cons, options=dict(maxiter=pass_iterations, ftol=ftol))
            x_new = np.round(np.clip(out.x, lo, hi), 11)
            e_new = ev(x_new, True)
        except EvaluationFailed as exc:
            res.failures.append(_failure(p, delta, exc, t0))
            delta /= 4.0
            ok = [v for v in visited if v.tobytes() in cache]
            best = min(ok, key=lambda v: _merit(cache[v.tobytes()], penalty), default=x)
            if progress:
                progress(f"pass {p}: analysis failed ({exc}); move limit → {delta:.2e}")
            if _merit(cache[best.tobytes()], penalty) < _merit(e_x, penalty):
                x, e_x = best, ev(best, True)
                if on_accept:
                    on_accept(dict(x=x, move=delta, pass_=p, evaluation=e_x))
            if delta < min_move:
                res.message = f"stopped: the move limit fell below {min_move:g} after analysis failures"
                break
            continue
        except KeyboardInterrupt:  # a person stopping a long run gets the last accepted design, not a traceback
            res.message = f"interrupted in pass {p}: the last accepted design is the result"
            if progress:
                progress(res.message)
            break
        on_edge = np.any((np.abs(x_new - lo) < 1e-9 * (1 + delta)) & (lo > lower)) or \
            np.any((np.abs(x_new - hi) < 1e-9 * (1 + delta)) & (hi < upper))
        step = float(np.max(np.abs(x_new - x)))
        x, e_x = x_new, e_new
        res.passes.append(dict(pass_=p, move=delta, slsqp_status=int(out.status), slsqp_message=str(out.message),
                               iterations=int(out.nit), f=float(e_x["f"]), step=step, move_limit_active=bool(on_edge),
                               max_eq_violation=float(np.max(np.abs(e_x["c_eq"]), initial=0.0)),
                               max_ineq_violation=float(np.max(-e_x["c_ineq"], initial=0.0)),
                               time_s=time.perf_counter() - t0))
        if on_accept:
            on_accept(dict(x=x, move=delta, pass_=p, evaluation=e_x))
        if progress:
            progress(f"pass {p}: f = {e_x['f']:.6g}, ‖c_eq‖∞ = {res.passes[-1]['max_eq_violation']:.1e}, "
                     f"step {step:.2e} (move limit {delta:.1e}{', active' if on_edge else ''}), SLSQP {out.message}")
        if out.status == 0 and not on_edge:
            res.converged, res.message = True, f"converged: SLSQP optimal with no move limit active (pass {p})"
            break
        if on_edge:
            delta = min(2.0 * delta, max_move)
    else:
        res.message = f"not converged: {max_passes} passes"
    res.x, res.wall_time_s = x, time.perf_counter() - t0
    return res
