"""Aeroelastic time marching: the typical section (eq. 2.8) by Newmark-β, coupled to the BDF2 dual-time flow.

Time: the structure runs in τ = ω_α t (eq. 2.8 is written in it); the flow in t_nd = t a∞/c. With U∞ = M a∞,
b = c/2 and V_f = U∞/(b ω_α √μ): ω_α c/a∞ = 2M/(V_f √μ), so Δt_nd = Δτ / (2M/(V_f √μ)).

Coupling: strong (implicit). Each physical step iterates flow ↔ structure to a fixed point: the section position
at t^{m+1} is predicted (Newmark with a^{m+1} = a^m), the flow step is converged on the grid placed there, its
loads give the Newmark update, and the loop repeats from the updated position until the position changes by less
than ``coupling_tol`` (rad for α, semichords for h/b) — so no lag between the loads and the motion is left beyond
that tolerance.

A step whose flow solve fails (or whose sub-iterations do not meet the tolerance within ``max_subiterations``) is
not accepted: it is done again as two steps of Δτ/2 (variable-step BDF2, Newmark at Δτ/2), each of them so again
down to Δτ/2^``max_halvings``, where a step that still fails is accepted and flagged. Measured on the medium Isogai
march of an optimized section at V_f 1.12: its hard steps (a shock moving through the fine cells) failed in
every sub-iteration at Δτ = 0.08 (19 steps, 203–212 s) and converged at once at Δτ = 0.04 (the same τ in 38 steps,
105 s). The history keeps one record per Δτ.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from .. import checks
from ..flow.bdf import TimeAccurateFlow
from ..structure import Newmark, NewmarkState, TypicalSection, plunge_chords
from .dualtime import DualTimeStepper


@dataclass
class CoupledHistory:
    tau: list = field(default_factory=list)  # ω_α t
    plunge_b: list = field(default_factory=list)
    alpha: list = field(default_factory=list)  # rad
    cl: list = field(default_factory=list)
    cm: list = field(default_factory=list)
    subiterations: list = field(default_factory=list)
    coupling_converged: list = field(default_factory=list)
    flow_converged: list = field(default_factory=list)
    newton: list = field(default_factory=list)

    def arrays(self):
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class AeroelasticMarcher:
    """March (h/b, α) and the flow together from a given state; `step()` advances one Δτ."""

    def __init__(self, section: TypicalSection, flow: TimeAccurateFlow, mach: float, vf: float, dtau: float,
                 stepper_kwargs=None, coupling_tol: float = 1e-8, max_subiterations: int = 8,
                 max_halvings: int = 2):
        checks.positive(dtau, "dt")
        checks.positive(vf, "vf")
        if abs(flow.pivot_x - section.pivot_x) > 1e-12:
            raise ValueError(f"pivot_x: the flow's pivot {flow.pivot_x} must be the elastic axis {section.pivot_x}")
        self.section, self.flow, self.mach, self.vf = section, flow, float(mach), float(vf)
        self.dtau = float(dtau)
        self.omega_alpha_flow = section.omega_alpha_flow(mach, vf)
        self.dt_flow = self.dtau / self.omega_alpha_flow
        self.stepper = DualTimeStepper(flow, self.dt_flow, **(stepper_kwargs or {}))
        self.newmark = Newmark(section.mass, section.stiffness, self.dtau)
        self._newmarks = {self.dtau: self.newmark}
        self.coupling_tol, self.max_sub = float(coupling_tol), int(max_subiterations)
        self.max_halvings = checks.integer(max_halvings, "max_halvings", 0)
        self.halved_steps = 0  # Δτ steps done as substeps
        self.history = CoupledHistory()

    @staticmethod
    def _flow_position(u):
        """(α rad, plunge in chords) of the flow grid from u = (h/b, α)."""
        return float(u[1]), float(plunge_chords(u[0]))

    def start(self, q0, u0, v0=(0.0, 0.0), previous=None):
        """State at τ = 0: flow q0, u0 = (h/b, α), v0 = du/dτ. ``previous = (q, u)`` at τ = −Δτ gives the flow a
        BDF2 history (a start from a periodic motion); without it the flow starts from rest (BDF1 first step)."""
        u0 = np.asarray(u0, float)
        a0, p0 = self._flow_position(u0)
        prev = None
        if previous is not None:
            prev = (previous[0], *self._flow_position(np.asarray(previous[1], float)))
        self.stepper.start(q0, a0, p0, previous=prev)
        cl, _, cm = self.stepper.loads(q0, a0, p0)
        self.state = self.newmark.initial(u0, np.asarray(v0, float), self.section.force(self.vf, cl, cm))
        self.tau = 0.0
        self._record(self.state.u, cl, cm, 0, True, True, 0)
        return self

    def _record(self, u, cl, cm, nsub, cconv, fconv, newton):
        row = (self.tau, float(u[0]), float(u[1]), float(cl), float(cm), nsub, bool(cconv), bool(fconv), newton)
        for name, value in zip(fields(CoupledHistory), row):
            getattr(self.history, name.name).append(value)

    def snapshot(self) -> dict:
        """The marcher's own state beside the flow stepper's (`save_march` keeps that): the structure's Newmark
        state, τ and the history so far, as plain lists (a checkpoint's ``extra``)."""
        s = self.state
        return dict(u=s.u.tolist(), v=s.v.tolist(), a=s.a.tolist(), tau=self.tau, halved_steps=self.halved_steps,
                    history={k: list(v) for k, v in self.history.__dict__.items()})

    def restore(self, snap: dict):
        """Put a `snapshot` back (after `load_march` put the flow history and the previous step size into the
        stepper)."""
        self.state = NewmarkState(*(np.asarray(snap[k], float) for k in ("u", "v", "a")))
        self.tau = float(snap["tau"])
        self.halved_steps = int(snap.get("halved_steps", 0))
        self.history = CoupledHistory(**{k: list(v) for k, v in snap["history"].items()})
        return self

    def step(self):
        """Advance the section and the flow by Δτ (as substeps where a step fails: see the module's note)."""
        u, cl, cm, nsub, cconv, fconv, newton = self._advance(self.dtau, self.max_halvings)
        self.tau += self.dtau
        self._record(u, cl, cm, nsub, cconv, fconv, newton)
        return self.history

    def _advance(self, dtau, halvings):
        """One step of `dtau`, or two of dtau/2 (each again so, `halvings` deep) if it fails; returns what the
        history records of it, the Newton steps of every attempt counted."""
        prev_dtau = self.stepper.dt_prev * self.omega_alpha_flow
        if dtau > 2.0 * prev_dtau * (1.0 + 1e-9):
            # after quarter steps a full one would be a BDF2 step 4× its predecessor (zero-stable only below
            # 1 + √2): it is taken as two halves
            out, newton = None, 0
        else:
            out, newton = self._attempt(dtau, accept_failure=halvings == 0)
        if out is not None:
            return (*out, newton)
        if dtau == self.dtau and newton:
            self.halved_steps += 1
        first = self._advance(0.5 * dtau, halvings - 1)
        second = self._advance(0.5 * dtau, halvings - 1)
        return (*second[:4], first[4] and second[4], first[5] and second[5], newton + first[6] + second[6])

    def _attempt(self, dtau, accept_failure: bool):
        """The coupled sub-iterations of one step of `dtau`; committed (returns its record, Newton steps) where
        the flow and the coupling converged or ``accept_failure``, else nothing is changed (None, Newton steps)."""
        if dtau not in self._newmarks:
            self._newmarks[dtau] = Newmark(self.section.mass, self.section.stiffness, dtau)
        newmark = self._newmarks[dtau]
        self.stepper.set_dt(dtau / self.omega_alpha_flow)
        u_pred = newmark.predict(self.state)
        q_guess, newton, cconv, atol = None, 0, False, None
        for k in range(1, self.max_sub + 1):  # noqa: B007 (k, the sub-iterations taken, is recorded below)
            a, p = self._flow_position(u_pred)
            # where the step can still be halved, halving it is cheaper than the fresh factorization's retry:
            # the medium march's step 18 spent 28 s on both before its halves converged
            sol = self.stepper.solve_step(a, p, q_guess=q_guess, atol=atol, retry=accept_failure)
            newton += len(sol.history) - 1
            if not sol.converged and not accept_failure:
                return None, newton
            if atol is None:  # later sub-iterations converge to the first one's absolute target
                atol = max(self.stepper.solver.rtol * sol.history[0]["residual"], self.stepper.solver.atol)
            cl, _, cm = self.stepper.step_loads(sol.value, a, p)
            new = newmark.step(self.state, self.section.force(self.vf, cl, cm))
            change = float(np.max(np.abs(new.u - u_pred)))
            q_guess = sol.value
            if change <= self.coupling_tol:
                cconv = True
                break
            u_pred = new.u
        if not cconv and not accept_failure:
            return None, newton
        self.stepper.commit(sol, a, p)
        self.state = new
        return (new.u, cl, cm, k, cconv, sol.converged), newton


def response_cycles(tau, y, band: float = 0.25):
    """The whole cycles of an oscillation about its (unknown) mean, one starting at every crossing of the mean
    level (up or down, so they overlap by half a period): (start τ, end τ, τ of the maximum, half the
    peak-to-trough height) of each. The mean is that of the last third of the record, and a crossing counts only
    once the signal has passed mean ∓ h and then reaches mean ± h (h = `band` × the last third's half range): so
    a waveform with strong higher harmonics — two humps a cycle, as a large-amplitude transonic LCO has — gives
    one cycle per period, not one per local maximum."""
    tau, y = np.asarray(tau, float), np.asarray(y, float)
    last = y[len(y) - max(len(y) // 3, 2):]
    mean, h = last.mean(), band * 0.5 * (last.max() - last.min())
    if h <= 0:
        return np.zeros((0, 4))
    crossings, side, cross = [], 0, None  # side: −1 below mean − h, +1 above mean + h
    for i in range(1, len(y)):
        if (y[i - 1] - mean) * (y[i] - mean) <= 0 and y[i] != y[i - 1]:
            cross = tau[i - 1] + (mean - y[i - 1]) / (y[i] - y[i - 1]) * (tau[i] - tau[i - 1])
        now = 1 if y[i] > mean + h else (-1 if y[i] < mean - h else 0)
        if now and now != side:
            if side and cross is not None:
                crossings.append(cross)
            side, cross = now, None
    rows = []
    for t0, t1 in zip(crossings[:-2], crossings[2:]):
        m = (tau >= t0) & (tau <= t1)
        if m.sum() >= 4:
            k = np.argmax(np.where(m, y, -np.inf))
            rows.append((t0, t1, tau[k], 0.5 * (y[m].max() - y[m].min())))
    return np.asarray(rows).reshape(-1, 4)


def analyse_response(tau, alpha, periodic_tol: float = 0.01, cycles: int = 4):
    """Growth/decay while transient, first harmonic once periodic (τ = ω_α t; α in rad).

    - Envelope: half the peak-to-trough height of each cycle (`response_cycles`: mean crossing to mean crossing,
      so higher harmonics do not split a cycle; one every half period); the growth rate σ (per unit τ) is the
      slope of log(height) over the last `cycles` periods, the frequency ω/ω_α their mean period's, and the
      damping estimate ζ = −σ/ω.
    - Periodic: the heights over the last `cycles` periods agree within `periodic_tol` (relative) — then the
      first harmonic over them gives |α₁|.
    - state: "periodic", "growing", "decaying", or "undetermined" (too few cycles).
    """
    tau, alpha = np.asarray(tau, float), np.asarray(alpha, float)
    res = dict(state="undetermined", periodic=False, growth_rate=None, damping=None, alpha1_deg=None,
               frequency_ratio=None, peak_tau=[], peak_alpha_deg=[])
    if len(tau) < 8:
        return res
    cyc = response_cycles(tau, alpha)
    res["peak_tau"], res["peak_alpha_deg"] = cyc[:, 2].tolist(), np.degrees(cyc[:, 3]).tolist()
    if len(cyc) < 3:  # two periods
        return res
    last = cyc[-min(2 * cycles - 1, len(cyc)):]  # `cycles` periods of half-period-spaced cycles
    yy = last[:, 3]
    omega_ratio = 2 * np.pi / np.mean(last[:, 1] - last[:, 0])  # τ = ω_α t
    sigma = float(np.polyfit(0.5 * (last[:, 0] + last[:, 1]), np.log(np.maximum(yy, 1e-300)), 1)[0])
    res.update(growth_rate=sigma, damping=-sigma / omega_ratio, frequency_ratio=float(omega_ratio))
    spread = (yy.max() - yy.min()) / max(yy.mean(), 1e-300)
    periodic = len(cyc) >= 2 * cycles - 1 and spread <= periodic_tol
    # first harmonic over the retained whole cycles: a least-squares fit of the mean and three harmonics, which
    # the samples' partial end intervals do not bias as a quadrature would
    m = (tau >= last[0, 0]) & (tau <= last[-1, 1])
    if m.sum() > 8:
        ts = tau[m] - tau[m][0]
        basis = [np.ones_like(ts)] + [f(k * omega_ratio * ts) for k in (1, 2, 3) for f in (np.cos, np.sin)]
        coef = np.linalg.lstsq(np.stack(basis, axis=1), alpha[m], rcond=None)[0]
        res["alpha1_deg"] = float(np.degrees(np.hypot(coef[1], coef[2])))
    res["periodic"] = bool(periodic)
    res["state"] = "periodic" if periodic else ("growing" if sigma > 0 else "decaying")
    res["peak_spread"] = float(spread)
    return res
