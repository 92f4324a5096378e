"""The time-accurate analyses behind `tsaero forced --time-accurate` and `tsaero simulate`: march, post-process,
write a results folder (summary.json, CSV histories, PNG plots)."""
from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from ..cases import ForcedPitchCase
from ..flow.euler import FlowConditions
from ..flow.problem import TimeSpectralFlow, steady_motion
from ..flow.solve import solve_flow
from ..flow.timespectral import trigonometric_interpolation
from ..io import ResultsFolder
from ..mesh import make_ogrid
from ..solvers.ptc import PseudoTransientNewtonKrylov
from .bdf import DualTimeStepper, TimeAccurateFlow
from .coupled import AeroelasticMarcher, analyse_response
from .newmark import TypicalSection

MESH_LEVELS = ("tiny", "coarse", "medium", "fine")


def _check_level(mesh):
    if mesh not in MESH_LEVELS:
        raise ValueError(f"mesh: unknown level {mesh!r}; allowed: {', '.join(MESH_LEVELS)}")


def step_solver(rtol: float = 1e-6, max_steps: int = 30) -> PseudoTransientNewtonKrylov:
    if not (0 < rtol < 1):
        raise ValueError(f"rtol: per-step residual reduction must be in (0, 1), got {rtol}")
    return PseudoTransientNewtonKrylov(rtol=rtol, cfl_initial=1e3, max_steps=max_steps, refresh_every=10**6,
                                       cfl_matters=0.0)


def steady_start(grid, cond, alpha: float, pivot_x: float, rtol: float = 1e-10):
    """Steady flow around the section at rest at α (rad): the initial condition of a march."""
    sol = solve_flow(TimeSpectralFlow(grid, cond, n=1, pivot_x=pivot_x), steady_motion(alpha),
                     solver=PseudoTransientNewtonKrylov(rtol=rtol))
    return sol


class _Progress:
    def __init__(self, total, label, enabled=True):
        self.enabled = enabled
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.p = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                              TimeRemainingColumn(), TextColumn("{task.fields[info]}"), console=Console(stderr=True))
            self.p.start()
            self.task = self.p.add_task(label, total=total, info="")

    def update(self, info=""):
        if self.enabled:
            self.p.update(self.task, advance=1, info=info)

    def stop(self):
        if self.enabled:
            self.p.stop()


def run_forced_time_accurate(case: ForcedPitchCase, mesh: str, steps_per_period: int, periods: int, out=None,
                             gcl: bool = False, rtol: float = 1e-6, reuse_preconditioner: int = 8,
                             progress: bool = False, start: str = "steady", start_harmonics: int = 3) -> dict:
    """CT6-type forced pitching, time accurate: α = α_m + α₁ sin(ωt) by BDF2 from one of two starts.

    ``start="steady"``: the steady flow at α_m, released at t = 0 (first step BDF1) — the thesis's procedure,
    whose start-up transient takes several periods to leave. ``start="time-spectral"``: the periodic
    time-spectral solution with ``start_harmonics`` harmonics on the same mesh, its interpolant (eq. 2.38) at
    t = 0 and t = −Δt as the BDF2 history; the march then only has to remove the (small) difference between the
    two discretizations in time, which the per-period change of max Cl shows.
    """
    _check_level(mesh)
    if start not in ("steady", "time-spectral"):
        raise ValueError(f"start: must be 'steady' or 'time-spectral', got {start!r}")
    if not isinstance(steps_per_period, (int, np.integer)) or steps_per_period < 4:
        raise ValueError(f"steps_per_period must be an integer ≥ 4, got {steps_per_period!r}")
    if not isinstance(periods, (int, np.integer)) or periods < 1:
        raise ValueError(f"periods must be an integer ≥ 1, got {periods!r}")
    t_start = time.perf_counter()
    grid = make_ogrid(case.airfoil, mesh)
    cond = FlowConditions(case.mach, 0.0)
    am, a1 = np.radians(case.alpha_mean_deg), np.radians(case.alpha_amplitude_deg)
    flow = TimeAccurateFlow(grid, cond, pivot_x=case.pivot_x, moment_ref=(case.pivot_x, 0.0), gcl=gcl)
    T = 2 * np.pi / case.omega
    dt = T / steps_per_period
    stepper = DualTimeStepper(flow, dt, solver=step_solver(rtol), reuse_preconditioner=reuse_preconditioner)
    if start == "steady":
        st0 = steady_start(grid, cond, am, case.pivot_x)
        stepper.start(st0.value[0], am, 0.0)
    else:
        from ..flow.analysis import solve_forced

        st0, _, _ = solve_forced(case, mesh, start_harmonics, gcl=gcl)
        q_prev = trigonometric_interpolation(np.asarray(st0.value), case.omega, [-dt])[0]
        stepper.start(st0.value[0], am, 0.0, previous=(q_prev, am + a1 * np.sin(-case.omega * dt), 0.0))
    t_start_march = time.perf_counter()
    loads0 = stepper.loads(stepper.q, am, 0.0)
    n_steps = steps_per_period * periods
    bar = _Progress(n_steps, f"{case.name} {mesh} N={steps_per_period}", progress)
    interrupted = False
    try:
        for k in range(1, n_steps + 1):
            rec = stepper.step(am + a1 * np.sin(case.omega * k * dt))
            bar.update(f"Cl {rec.loads[0]:+.4f} Newton {rec.newton}")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.stop()
    wall = time.perf_counter() - t_start
    recs = stepper.records
    t = np.array([0.0] + [r.t for r in recs])
    alpha = np.degrees(np.array([am] + [r.alpha for r in recs]))
    L = np.vstack([loads0] + [r.loads for r in recs]) if recs else loads0[None]
    N = steps_per_period
    done_periods = len(recs) // N
    per_period = []
    for p in range(done_periods):
        sl = slice(p * N + 1, (p + 1) * N + 1)
        per_period.append(dict(period=p + 1, max_cl=float(L[sl, 0].max()), max_cm=float(L[sl, 2].max()),
                               min_cl=float(L[sl, 0].min())))
    last = slice(len(t) - N, len(t)) if done_periods else slice(0, len(t))
    ref = case.reference or {}
    change = (abs(per_period[-1]["max_cl"] - per_period[-2]["max_cl"]) / abs(per_period[-1]["max_cl"])
              if len(per_period) >= 2 else None)
    summary = dict(
        analysis="forced-time-accurate", case=case.name, airfoil=case.airfoil, mach=case.mach,
        alpha_amplitude_deg=case.alpha_amplitude_deg, reduced_frequency=case.reduced_frequency, mesh=mesh,
        grid=[grid.ni, grid.nj], scheme="BDF2 (BDF1 first step), dual time / Newton–Krylov", gcl=gcl,
        steps_per_period=N, periods=periods, periods_done=done_periods, dt=dt, step_rtol=rtol,
        reuse_preconditioner=reuse_preconditioner,
        max_cl=float(L[last, 0].max()), max_cm=float(L[last, 2].max()),
        last_period_max_cl_change=change,
        per_period=per_period,
        reference={k: ref[k].get(mesh) for k in ("max_cl", "max_cm", "wall_time_s") if k in ref},
        converged=bool(stepper.all_converged and not interrupted and done_periods == periods),
        steps_converged=int(sum(r.converged for r in recs)), steps=len(recs), interrupted=interrupted,
        newton_per_step=float(np.mean([r.newton for r in recs])) if recs else None,
        factorizations=stepper.stats["factorizations"], start=start,
        start_harmonics=start_harmonics if start == "time-spectral" else None, start_converged=st0.converged,
        start_wall_time_s=t_start_march - t_start, wall_time_s=wall, wall_time_per_period_s=stepper.stats["wall_time"] / max(len(recs) / N, 1e-300),
    )
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("history.csv", ["step", "t", "alpha_deg", "cl", "cd", "cm", "newton", "residual0", "residual",
                                   "converged"],
                   [(0, 0.0, alpha[0], *L[0], 0, 0.0, 0.0, True)]
                   + [(k + 1, r.t, alpha[k + 1], *r.loads, r.newton, r.residual0, r.residual, r.converged)
                      for k, r in enumerate(recs)])
            rf.csv("loop.csv", ["t", "alpha_deg", "cl", "cd", "cm"],
                   [(t[i], alpha[i], *L[i]) for i in range(len(t))[last]])
            _plot_forced(rf.path("loops.png"), rf.path("history.png"), t, alpha, L, last, summary)
    return summary


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_forced(loops_path, hist_path, t, alpha, L, last, s):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, col, name in ((axes[0], 0, "Cl"), (axes[1], 2, "Cm")):
        ax.plot(alpha[last], L[last, col], "k-", lw=1, label=f"TA N={s['steps_per_period']}, last period")
        ax.set_xlabel("α (deg)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{s['case']} M={s['mach']} k={s['reduced_frequency']} {s['mesh']} ({s['grid'][0]}×{s['grid'][1]}), "
                 f"time accurate: max Cl={s['max_cl']:.5f}, max Cm={s['max_cm']:.5f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(loops_path, dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    T = 2 * np.pi / (2 * s["reduced_frequency"] * s["mach"])
    for ax, y, name in ((axes[0], alpha, "α (deg)"), (axes[1], L[:, 0], "Cl"), (axes[2], L[:, 2], "Cm")):
        ax.plot(t / T, y, "k-", lw=1)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t / T")
    fig.tight_layout()
    fig.savefig(hist_path, dpi=120)
    plt.close(fig)


def run_simulate(section: TypicalSection, mach: float, vf: float, mesh: str, dtau: float, periods: float,
                 alpha0_deg: float = 0.5, out=None, rtol: float = 1e-6, coupling_tol: float = 1e-8,
                 reuse_preconditioner: int = 8, gcl: bool = False, progress: bool = False, start_state=None,
                 start_label: str | None = None) -> dict:
    """Free response of the typical section for `periods` pitch natural periods 2π/ω_α; Δτ = ω_α Δt.

    Start: from α(0) = α₀ at rest with the flow steady at α₀; or, with ``start_state`` (an
    `AeroelasticState` of the time-spectral system, e.g. an LCO point saved by `tsaero lco`), from that periodic
    motion: section position and velocity from its interpolant at τ = 0 (velocity = D(ω̄)·u, eq. 2.30), the flow
    at τ = 0 and τ = −Δτ as the BDF2 history. The march then shows whether, and how fast, the time-accurate
    motion leaves the time-spectral one.
    """
    _check_level(mesh)
    if not (0.0 < mach < 1.0):
        raise ValueError(f"mach must be in (0, 1), got {mach}")
    if not (vf > 0):
        raise ValueError(f"vf: speed index must be > 0, got {vf}")
    if not (np.isfinite(dtau) and dtau > 0):
        raise ValueError(f"dt: time step must be > 0, got {dtau}")
    if not (periods > 0):
        raise ValueError(f"periods must be > 0, got {periods}")
    if not np.isfinite(alpha0_deg):
        raise ValueError(f"alpha0 must be finite, got {alpha0_deg}")
    t_start = time.perf_counter()
    grid = make_ogrid("naca64a010", mesh)
    cond = FlowConditions(mach, 0.0)
    a0 = np.radians(alpha0_deg)
    flow = TimeAccurateFlow(grid, cond, pivot_x=section.pivot_x, moment_ref=(section.pivot_x, 0.0), gcl=gcl)
    m = AeroelasticMarcher(section, flow, mach, vf, dtau, coupling_tol=coupling_tol,
                           stepper_kwargs=dict(solver=step_solver(rtol), reuse_preconditioner=reuse_preconditioner))
    start_info = dict(method="rest", alpha0_deg=alpha0_deg)
    if start_state is None:
        st0 = steady_start(grid, cond, a0, section.pivot_x)
        m.start(st0.value[0], (0.0, a0))
    else:
        q0, u0, v0, prev, start_info = periodic_start(start_state, flow.shape, dtau)
        start_info["source"] = start_label
        m.start(q0, u0, v0, previous=prev)
    n_steps = int(np.ceil(periods * 2 * np.pi / dtau))
    bar = _Progress(n_steps, f"{section.name} M={mach} Vf={vf} {mesh}", progress)
    interrupted = False
    try:
        for k in range(n_steps):
            H = m.step()
            bar.update(f"α {np.degrees(H.alpha[-1]):+.3f}° sub {H.subiterations[-1]}")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.stop()
    wall = time.perf_counter() - t_start
    H = m.history.arrays()
    resp = analyse_response(H["tau"], H["alpha"])
    resp_h = analyse_response(H["tau"], H["h_b"])
    summary = dict(
        analysis="simulate", case=section.name, mach=mach, vf=vf, mesh=mesh, grid=[grid.ni, grid.nj],
        structure=dict(a=section.a, x_alpha=section.x_alpha, r_alpha2=section.r_alpha2,
                       omega_ratio=section.omega_ratio, mu=section.mu, omega_alpha_rad_s=section.omega_alpha),
        integrator="Newmark-β average acceleration (β=1/4, γ=1/2), strongly coupled sub-iterations; flow BDF2 dual time",
        dtau=dtau, dt_seconds=dtau / section.omega_alpha, dt_flow_nd=m.dt_flow, omega_alpha_nd=m.omega_alpha_nd,
        periods=periods, steps=len(H["tau"]) - 1, alpha0_deg=alpha0_deg if start_state is None else None,
        start=start_info,
        state=resp["state"], periodic=resp["periodic"], alpha1_deg=resp["alpha1_deg"],
        frequency_ratio=resp["frequency_ratio"], growth_rate=resp["growth_rate"], damping=resp["damping"],
        peak_spread=resp.get("peak_spread"), plunge=dict(state=resp_h["state"], h1_b=None if resp_h["alpha1_deg"] is None
                                                          else float(np.radians(resp_h["alpha1_deg"]))),
        peaks=dict(tau=resp["peak_tau"], alpha_deg=resp["peak_alpha_deg"]),
        reference=dict(source="thesis Fig. 6.9 (medium mesh, Euler, V_f = 0.716)", alpha1_deg=2.0) if
        section.name == "thomas-lco" else None,
        coupling_converged_steps=int(np.sum(H["coupling_converged"][1:])),
        flow_converged_steps=int(np.sum(H["flow_converged"][1:])),
        converged=bool(np.all(H["coupling_converged"]) and np.all(H["flow_converged"])),
        mean_subiterations=float(np.mean(H["subiterations"][1:])) if len(H["tau"]) > 1 else None,
        interrupted=interrupted, wall_time_s=wall,
    )
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("history.csv", ["tau", "t_s", "h_b", "alpha_deg", "cl", "cm", "subiterations", "coupling_converged",
                                   "flow_converged", "newton"],
                   [(H["tau"][i], H["tau"][i] / section.omega_alpha, H["h_b"][i], np.degrees(H["alpha"][i]), H["cl"][i],
                     H["cm"][i], H["subiterations"][i], H["coupling_converged"][i], H["flow_converged"][i],
                     H["newton"][i]) for i in range(len(H["tau"]))])
            _plot_simulate(rf.path("history.png"), rf.path("envelope.png"), H, resp, summary)
    return summary


def periodic_start(state, flow_shape, dtau: float):
    """Initial data of a march from a time-spectral aeroelastic state q = (V_f, ω̄, hⁿ, αⁿ, ζⁿ) (eq. 3.2).

    Returns (flow at τ = 0, u(0) = (h/b, α), du/dτ(0), (flow, u) at τ = −Δτ, info). The instances sit at
    τ_i = 2π i/(ω̄ n); values between them come from the trigonometric interpolant (eq. 2.38).
    """
    from ..flow.timespectral import spectral_derivative_matrix

    om = float(np.asarray(state.omega))
    zeta = np.asarray(state.flow)
    if zeta.ndim != 4 or tuple(zeta.shape[1:]) != tuple(flow_shape):
        raise ValueError(f"start_state: its flow has shape {zeta.shape[1:]}, the mesh needs {tuple(flow_shape)} "
                         "(was it solved on another mesh?)")
    u_inst = np.stack([np.asarray(state.h), np.asarray(state.alpha)], axis=1)  # (n, 2)
    D = np.asarray(spectral_derivative_matrix(len(u_inst), om))
    u0, v0 = u_inst[0], (D @ u_inst)[0]
    u_prev = trigonometric_interpolation(u_inst, om, [-dtau])[0]
    q_prev = trigonometric_interpolation(zeta, om, [-dtau])[0]
    from ..aeroelastic.motion import magnitude_phase

    mag, _ = magnitude_phase(jnp.asarray(state.alpha))
    info = dict(method="time-spectral", vf=float(np.asarray(state.vf)), omega_ratio=om, instances=len(u_inst),
                alpha1_deg=float(np.degrees(float(mag))))
    return jnp.asarray(zeta[0]), u0, v0, (jnp.asarray(q_prev), u_prev), info


def _plot_simulate(hist_path, env_path, H, resp, s):
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    for ax, y, name in ((axes[0], np.degrees(H["alpha"]), "α (deg)"), (axes[1], H["h_b"], "h/b"),
                        (axes[2], H["cl"], "Cl"), (axes[3], H["cm"], "Cm")):
        ax.plot(H["tau"], y, "k-", lw=0.8)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("ω_α t")
    a1 = "—" if s["alpha1_deg"] is None else f"{s['alpha1_deg']:.3f}°"
    fr = "—" if s["frequency_ratio"] is None else f"{s['frequency_ratio']:.4f}"
    fig.suptitle(f"{s['case']} M={s['mach']} V_f={s['vf']:.4f} {s['mesh']}: {s['state']}, |α₁|={a1}, ω/ω_α={fr}",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(hist_path, dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(resp["peak_tau"], resp["peak_alpha_deg"], "ko-", ms=3)
    ax.set_xlabel("ω_α t")
    ax.set_ylabel("pitch peak (deg)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    gr = "—" if s["growth_rate"] is None else f"{s['growth_rate']:.2e}"
    ax.set_title(f"amplitude envelope: growth rate σ = {gr} per ω_α t", fontsize=9)
    fig.tight_layout()
    fig.savefig(env_path, dpi=120)
    plt.close(fig)
