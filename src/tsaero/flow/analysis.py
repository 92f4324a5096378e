"""The flow analyses behind `tsaero steady` and `tsaero forced`: set up, solve, post-process, write the results."""
from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from ..cases import ForcedPitchCase
from ..geometry import get_airfoil
from ..io import ResultsFolder, write_vts
from ..mesh import make_ogrid
from ..solvers.ptc import PseudoTransientNewtonKrylov
from .euler import FlowConditions
from .gas import primitive
from .problem import Motion, TimeSpectralFlow, sinusoidal_pitch, steady_motion
from .solve import solve_flow_sequenced
from .timespectral import instance_times, trigonometric_interpolation

MESH_LEVELS = ("tiny", "coarse", "medium", "fine")
# Initial CFL on a grid started from the prolonged solution of the coarser one (measured on CT6 TS1 medium:
# 58 s → 48 s warm against restarting at CFL 5; 500 gave no further gain).
REFINED_CFL = 50.0


def _check_level(mesh: str):
    if mesh not in MESH_LEVELS:
        raise ValueError(f"mesh: unknown level {mesh!r}; allowed: {', '.join(MESH_LEVELS)}")


def _flow_fields(flow: TimeSpectralFlow, q, motion: Motion):
    nodes = np.asarray(flow.nodes(motion))
    out = []
    for k in range(flow.n):
        rho, u, v, p = (np.asarray(a) for a in primitive(np.asarray(q[k]), flow.cond.gamma))
        c = np.sqrt(flow.cond.gamma * p / rho)
        out.append((nodes[k], dict(density=rho, velocity=np.stack([u, v, 0 * u], -1), pressure=p,
                                   mach=np.sqrt(u * u + v * v) / c,
                                   cp=(p - 1 / flow.cond.gamma) / (0.5 * flow.cond.mach**2))))
    return out


def _solver(progress, rtol):
    cb = None
    if progress is not None:
        cb = lambda h: progress(f"  step {h['step']:3d}  residual {h['residual']:.3e}  CFL {h['cfl']:.1e}  "  # noqa: E731
                                f"GMRES {h['krylov']}")
    return PseudoTransientNewtonKrylov(rtol=rtol, callback=cb)


def run_steady(airfoil: str, mach: float, alpha_deg: float, mesh: str, out=None, farfield: str = "vortex",
               rtol: float = 1e-10, progress=None) -> dict:
    """Steady Euler solution (n = 1) with grid sequencing from the tiny (48×16) grid; writes `out` if given.

    Starting on the tiny grid cuts the coarse grid's pseudo-time steps from 39 to 15 for this case (the flow
    develops where steps are cheap).
    """
    get_airfoil(airfoil)
    _check_level(mesh)
    if farfield not in ("vortex", "characteristic"):
        raise ValueError(f"farfield must be 'vortex' or 'characteristic', got {farfield!r}")
    cond = FlowConditions(mach, float(np.radians(alpha_deg)), vortex_correction=farfield == "vortex")
    motion = steady_motion()
    t0 = time.perf_counter()
    sol, flow = solve_flow_sequenced(lambda lvl: TimeSpectralFlow(make_ogrid(airfoil, lvl), cond, n=1), mesh, motion,
                                     solver=_solver(progress, rtol), start_level="tiny", refined_cfl_initial=REFINED_CFL,
                                     progress=progress)
    wall = time.perf_counter() - t0
    q = jnp.asarray(sol.value)
    cl, cd, cm = (float(v) for v in np.asarray(flow.loads(q, motion))[0])
    summary = dict(
        analysis="steady", airfoil=airfoil, mach=mach, alpha_deg=alpha_deg, mesh=mesh,
        grid=[flow.grid.ni, flow.grid.nj], farfield=farfield, cl=cl, cd=cd, cm=cm, moment_reference=[0.25, 0.0],
        converged=sol.converged, message=sol.message, residual_history=[h["residual"] for h in sol.history],
        orders_of_reduction=float(np.log10(sol.history[0]["residual"] / sol.history[-1]["residual"])),
        stages=[{k: v for k, v in s.items() if k != "history"} for s in sol.stats["stages"]],
        wall_time_s=wall,
    )
    if out is not None:
        x_wall = 0.5 * (flow.nodes0[:, 0, 0] + np.roll(flow.nodes0[:, 0, 0], -1))
        cp = np.asarray(flow.wall_cp(q, motion))[0]
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("surface_cp.csv", ["x", "y", "cp"],
                   zip(x_wall, 0.5 * (flow.nodes0[:, 0, 1] + np.roll(flow.nodes0[:, 0, 1], -1)), cp))
            rf.csv("residual_history.csv", ["step", "residual", "cfl", "gmres_iterations"],
                   [(h["step"], h["residual"], h["cfl"], h["krylov"]) for h in sol.history])
            nodes, fields = _flow_fields(flow, q, motion)[0]
            write_vts(rf.path("flow.vts"), nodes, fields)
            _plot_cp(rf.path("cp.png"), flow, x_wall, cp, summary)
    return summary


def solve_forced(case: ForcedPitchCase, mesh: str, harmonics: int, gcl: bool = False, rtol: float = 1e-10,
                 progress=None):
    """The time-spectral solution of forced pitching (n = 2h + 1 instances, eq. 2.29) with grid sequencing.

    Returns (solution, flow problem, motion); the solution's value is the flow at the instances (n, 4, ni, nj).
    """
    _check_level(mesh)
    if not isinstance(harmonics, (int, np.integer)) or harmonics < 1:
        raise ValueError(f"harmonics must be an integer ≥ 1 (n = 2h+1 instances), got {harmonics!r}")
    n = 2 * harmonics + 1
    cond = FlowConditions(case.mach, 0.0)
    motion = sinusoidal_pitch(n, case.omega, np.radians(case.alpha_amplitude_deg), np.radians(case.alpha_mean_deg))
    make = lambda lvl: TimeSpectralFlow(make_ogrid(case.airfoil, lvl), cond, n=n, pivot_x=case.pivot_x,  # noqa: E731
                                        moment_ref=(case.pivot_x, 0.0), gcl=gcl)
    sol, flow = solve_flow_sequenced(make, mesh, motion, solver=_solver(progress, rtol),
                                     start_level="tiny", refined_cfl_initial=REFINED_CFL, progress=progress)
    return sol, flow, motion


def run_forced(case: ForcedPitchCase, mesh: str, harmonics: int, out=None, gcl: bool = False,
               rtol: float = 1e-10, progress=None) -> dict:
    """Time-spectral forced pitching (n = 2h + 1 instances) with grid sequencing; writes `out` if given."""
    t0 = time.perf_counter()
    sol, flow, motion = solve_forced(case, mesh, harmonics, gcl=gcl, rtol=rtol, progress=progress)
    n = flow.n
    wall = time.perf_counter() - t0
    q = jnp.asarray(sol.value)
    loads = np.asarray(flow.loads(q, motion))
    t_inst = instance_times(n, case.omega)
    t_fine = np.linspace(0, 2 * np.pi / case.omega, 361)
    loads_fine = trigonometric_interpolation(loads, case.omega, t_fine)
    alpha_fine = case.alpha_mean_deg + case.alpha_amplitude_deg * np.sin(case.omega * t_fine)
    ref = case.reference or {}
    summary = dict(
        analysis="forced", case=case.name, airfoil=case.airfoil, mach=case.mach,
        alpha_amplitude_deg=case.alpha_amplitude_deg, reduced_frequency=case.reduced_frequency, mesh=mesh,
        grid=[flow.grid.ni, flow.grid.nj], harmonics=harmonics, instances=n, gcl=gcl,
        alpha_deg=np.degrees(np.asarray(motion.alpha)).tolist(),
        cl=loads[:, 0].tolist(), cd=loads[:, 1].tolist(), cm=loads[:, 2].tolist(),
        # The maxima are those of the periodic signal the instances represent (their trigonometric interpolant),
        # which is what a time-accurate history is compared against; the instance maxima are kept beside them.
        max_cl=float(loads_fine[:, 0].max()), max_cm=float(loads_fine[:, 2].max()),
        max_cl_instances=float(loads[:, 0].max()), max_cm_instances=float(loads[:, 2].max()),
        reference={k: ref[k].get(mesh) for k in ("max_cl", "max_cm", "wall_time_s") if k in ref},
        converged=sol.converged, message=sol.message, residual_history=[h["residual"] for h in sol.history],
        orders_of_reduction=float(np.log10(sol.history[0]["residual"] / sol.history[-1]["residual"])),
        stages=[{k: v for k, v in s.items() if k != "history"} for s in sol.stats["stages"]],
        wall_time_s=wall,
    )
    if out is not None:
        with ResultsFolder(out) as rf:
            rf.json("summary.json", summary)
            rf.csv("instances.csv", ["instance", "t", "alpha_deg", "cl", "cd", "cm"],
                   [(k, t_inst[k], summary["alpha_deg"][k], *loads[k]) for k in range(n)])
            rf.csv("loop.csv", ["t", "alpha_deg", "cl", "cd", "cm"],
                   [(t_fine[k], alpha_fine[k], *loads_fine[k]) for k in range(len(t_fine))])
            rf.csv("residual_history.csv", ["step", "residual", "cfl", "gmres_iterations"],
                   [(h["step"], h["residual"], h["cfl"], h["krylov"]) for h in sol.history])
            for k, (nodes, fields) in enumerate(_flow_fields(flow, q, motion)):
                write_vts(rf.path(f"flow_instance{k}.vts"), nodes, fields)
            _plot_loops(rf.path("loops.png"), alpha_fine, loads_fine, summary["alpha_deg"], loads, summary)
    return summary


def _plot_cp(path, flow, x, cp, s):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ni = len(x)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x[: ni // 2 + 1], cp[: ni // 2 + 1], "b.-", ms=3, label="lower")
    ax.plot(x[ni // 2 :], cp[ni // 2 :], "r.-", ms=3, label="upper")
    ax.invert_yaxis()
    ax.set_xlabel("x/c")
    ax.set_ylabel("Cp")
    ax.set_title(f"{s['airfoil']} M={s['mach']} α={s['alpha_deg']}° {s['mesh']} ({s['grid'][0]}×{s['grid'][1]}): "
                 f"Cl={s['cl']:.4f} Cd={s['cd']:.5f}", fontsize=8)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_loops(path, alpha_fine, loads_fine, alpha_inst, loads, s):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, col, name in ((axes[0], 0, "Cl"), (axes[1], 2, "Cm")):
        ax.plot(alpha_fine, loads_fine[:, col], "k-", lw=1, label=f"TS{s['harmonics']} interpolant")
        ax.plot(alpha_inst, loads[:, col], "ro", ms=6, label="time instances")
        ax.set_xlabel("α (deg)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{s['case']} M={s['mach']} k={s['reduced_frequency']} {s['mesh']} "
                 f"({s['grid'][0]}×{s['grid'][1]}), n={s['instances']}: max Cl={s['max_cl']:.5f}, "
                 f"max Cm={s['max_cm']:.5f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
