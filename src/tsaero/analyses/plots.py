"""Every figure an analysis writes (matplotlib, Agg backend, imported only when a figure is drawn)."""
from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, title=None, size=9):
    if title:
        fig.suptitle(title, fontsize=size)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)


def _axes_grid(axes):
    for ax in np.atleast_1d(axes).ravel():
        ax.grid(True, which="both", alpha=0.3)


def surface_cp(path, x, cp, title, labels=None):
    """C_p over x/c, lower and upper surface, for one or several instances (cp (k, ni))."""
    plt = _plt()
    cp = np.atleast_2d(cp)
    ni = cp.shape[1]
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, c in enumerate(cp):
        lab = labels[k] if labels else None
        line, = ax.plot(x[: ni // 2 + 1], c[: ni // 2 + 1], ".-", ms=3, lw=0.8, label=lab or "lower")
        ax.plot(x[ni // 2 :], c[ni // 2 :], ".--" if labels else ".-", ms=3, lw=0.8, color=line.get_color(),
                label=None if labels else "upper")
    ax.invert_yaxis()
    ax.set_xlabel("x/c")
    ax.set_ylabel("Cp")
    ax.legend(fontsize=7)
    _axes_grid(ax)
    _save(fig, path, title, 8)


def load_loops(path, alpha_fine, loads_fine, alpha_inst, loads, label, title):
    """C_l–α and C_m–α loops: the periodic signal (interpolant or history) and the time instances."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, col, name in ((axes[0], 0, "Cl"), (axes[1], 2, "Cm")):
        ax.plot(alpha_fine, loads_fine[:, col], "k-", lw=1, label=label)
        if loads is not None:
            ax.plot(alpha_inst, loads[:, col], "ro", ms=6, label="time instances")
        ax.set_xlabel("α (deg)")
        ax.set_ylabel(name)
    axes[0].legend(fontsize=8)
    _axes_grid(axes)
    _save(fig, path, title)


def motion(path, tau, alpha_deg, plunge_b, tau_inst, alpha_inst, plunge_inst, title):
    """α and h/b over one period of the motion found (interpolant through the instances)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, y, yi, name in ((axes[0], alpha_deg, alpha_inst, "α (deg)"), (axes[1], plunge_b, plunge_inst, "h/b")):
        ax.plot(tau, y, "k-", lw=1)
        ax.plot(tau_inst, yi, "ro", ms=5)
        ax.set_ylabel(name)
    axes[-1].set_xlabel("ω_α t over one period")
    _axes_grid(axes)
    _save(fig, path, title)


def convergence(path, runs: dict, title, reference: dict | None = None):
    """‖R‖ per Newton step and per cumulative GMRES iteration; each history is divided by its first residual, or by
    ``reference[name]`` where given (to draw runs that start from different states on one scale)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name, hist in runs.items():
        r = np.array([h["residual"] for h in hist])
        r0 = (reference or {}).get(name, r[0])
        ax[0].semilogy(np.arange(len(r)), r / r0, "o-", ms=3, label=name)
        ax[1].semilogy(np.cumsum([h["gmres"] for h in hist]), r / r0, "o-", ms=3, label=name)
    ax[0].set_xlabel("Newton step")
    ax[1].set_xlabel("cumulative GMRES iterations")
    for a in ax:
        a.set_ylabel("‖R‖/‖R₀‖")
        a.legend()
    _axes_grid(ax)
    _save(fig, path, title, 12)


def curve_points(recs, key):
    """The (V_f, key) pairs of the converged points only: a non-converged point never joins a curve."""
    ok = [r for r in recs if r.get("converged")]
    return np.array([r["vf"] for r in ok]), np.array([r[key] for r in ok])


def _grid_of(source: str) -> str:
    for level in ("coarse", "medium", "fine"):
        if level in source:
            return f" ({level})"
    return ""


def flutter_boundary(path, recs, reference, title):
    plt = _plt()
    vf, mach = curve_points(recs, "mach")
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if vf.size:
        ax.plot(mach, vf, "o-", label="tsaero (converged points)")
    bad = [r for r in recs if not r["converged"]]
    for r in bad:
        ax.axvline(r["mach"], color="r", alpha=0.2)
    ref = (reference or {}).get("vf", {})
    if ref:  # the label says where the numbers are from (the Euler ones: medium; the RANS-SA ones: coarse)
        source = (reference or {}).get("source", "thesis")
        ax.plot([float(k) for k in ref], list(ref.values()), "ks", label=source.split(" (")[0] + _grid_of(source))
    ax.set_xlabel("Mach number")
    ax.set_ylabel("flutter speed index V_f")
    ax.legend()
    ax.set_title(title + (f" ({len(bad)} not converged: red lines)" if bad else ""), fontsize=9)
    _axes_grid(ax)
    _save(fig, path)


def flutter_boundaries(path, curves: dict, references: dict, title):
    """Several boundaries V_f(M) on one plot (the viscous beside the inviscid, Fig. 6.13): ``curves`` label →
    (Mach numbers, V_f) of converged points; ``references`` label → {"M": V_f} of the thesis's values."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for (label, (mach, vf)), style in zip(curves.items(), ("--", "-", ":", "-.")):
        ax.plot(mach, vf, style, marker="o", ms=4, label=label)
    for (label, ref), marker in zip(references.items(), ("s", "D", "^", "v")):
        ax.plot([float(k) for k in ref], list(ref.values()), marker, color="k", mfc="none", label=label)
    ax.set_xlabel("Mach number")
    ax.set_ylabel("flutter speed index V_f")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    _axes_grid(ax)
    _save(fig, path)


def lco_curves(path_alpha, path_omega, curves: dict, title, time_accurate=()):
    """|α₁| and ω/ω_α against V_f per harmonic count (Fig. 6.7); ``time_accurate``: points (dicts with vf,
    amplitude_deg, omega_ratio) of time-accurate runs, drawn as stars."""
    plt = _plt()
    for path, key, ylabel in ((path_alpha, "amplitude_deg", "|α₁| (deg)"), (path_omega, "omega_ratio", "ω/ω_α")):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for H, recs in curves.items():
            x, y = curve_points(recs, key)
            if x.size:
                ax.plot(x, y, "o-", ms=3, label=f"TS, {H} harmonic(s)")
        ta = [p for p in time_accurate if p.get(key) is not None]
        if ta:
            ax.plot([p["vf"] for p in ta], [p[key] for p in ta], "k*", ms=10, label="time-accurate")
        ax.set_xlabel("V_f")
        ax.set_ylabel(ylabel)
        ax.legend()
        ax.set_title(title, fontsize=9)
        _axes_grid(ax)
        _save(fig, path)


def histories(path, t, series, xlabel, title):
    """Stacked time histories: series is a list of (values, label)."""
    plt = _plt()
    fig, axes = plt.subplots(len(series), 1, figsize=(8, 2 * len(series) + 1), sharex=True)
    for ax, (y, name) in zip(axes, series):
        ax.plot(t, y, "k-", lw=0.8)
        ax.set_ylabel(name)
    axes[-1].set_xlabel(xlabel)
    _axes_grid(axes)
    _save(fig, path, title)


def envelope(path, peak_tau, peak_alpha_deg, growth_rate):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(peak_tau, peak_alpha_deg, "ko-", ms=3)
    ax.set_xlabel("ω_α t")
    ax.set_ylabel("pitch peak (deg)")
    ax.set_yscale("log")
    gr = "—" if growth_rate is None else f"{growth_rate:.2e}"
    ax.set_title(f"amplitude envelope: growth rate σ = {gr} per ω_α t", fontsize=9)
    _axes_grid(ax)
    _save(fig, path)


def adjoint_convergence(path, histories: dict, title):
    """Relative adjoint residual per GMRES iteration, one line per functional (the Fig. 7.1 analogue)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, hist in histories.items():
        r = np.array([h["residual"] for h in hist])
        ax.semilogy([h["iteration"] for h in hist], r / r[0], "-", label=name)
    ax.axhline(1e-8, color="k", ls=":", lw=0.8)
    ax.set_xlabel("GMRES iteration")
    ax.set_ylabel("‖ψ residual‖ / ‖∂I/∂q‖")
    ax.legend()
    _axes_grid(ax)
    _save(fig, path, title)


def optimization_history(path, records, cl_target, title, branch_deg=None):
    """V_f, the mean-C_l constraint violation and S/S₀ per analysis (the Fig. 7.4 analogue); with ``branch_deg``
    also V_f at that larger amplitude (the supercritical constraint's)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    k = [r["evaluation"] for r in records]
    ax[0].plot(k, [r["vf"] for r in records], "k.-", label="design amplitude")
    if branch_deg is not None:
        kb = [r["evaluation"] for r in records if r.get("vf_branch") is not None]
        ax[0].plot(kb, [r["vf_branch"] for r in records if r.get("vf_branch") is not None], "b.--",
                   label=f"{branch_deg}°")
        ax[0].legend()
    ax[0].set_ylabel("V_f")
    ax[1].semilogy(k, [max(abs(r["cl_mean"] - cl_target), 1e-16) for r in records], "k.-")
    ax[1].set_ylabel("|C̄_l − target|")
    ax[2].plot(k, [r["area_ratio"] for r in records], "k.-")
    ax[2].set_ylabel("S/S₀")
    ax[2].set_xlabel("analysis")
    _axes_grid(ax)
    _save(fig, path, title)


def geometry_comparison(path, wall_baseline, wall_optimized, title, lattice=None):
    """Baseline and optimized sections (Fig. 7.5), y stretched to show the change; with ``lattice`` (the FFD
    control points before and after, each (2·n_chord, 2) [lower row, upper row]) its two rows as well (Fig. 7.3)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for w, lab, st in ((wall_baseline, "baseline", "k-"), (wall_optimized, "optimized", "b-")):
        c = np.vstack([w, w[:1]])
        ax.plot(c[:, 0], c[:, 1], st, lw=1, label=lab)
    for pts, st, lab in zip(lattice or (), ("ko--", "bo--"), ("FFD control points", None)):
        n = len(pts) // 2
        ax.plot(pts[:n, 0], pts[:n, 1], st, lw=0.5, ms=3, label=lab)
        ax.plot(pts[n:, 0], pts[n:, 1], st, lw=0.5, ms=3)
    ax.set_xlabel("x/c")
    ax.set_ylabel("y/c")
    ax.legend()
    _axes_grid(ax)
    _save(fig, path, title)


def cp_comparison(path, x, cp_baseline, cp_optimized, title):
    """Surface C_p per time instance, baseline (black) and optimized (blue) (Fig. 7.7)."""
    plt = _plt()
    n = len(cp_baseline)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), sharey=True)
    for k, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(x, cp_baseline[k], "k.", ms=2, label="baseline")
        ax.plot(x, cp_optimized[k], "b.", ms=2, label="optimized")
        ax.set_title(f"instance {k}", fontsize=9)
        ax.set_xlabel("x/c")
    np.atleast_1d(axes)[0].set_ylabel("Cp")
    np.atleast_1d(axes)[0].invert_yaxis()
    np.atleast_1d(axes)[0].legend(fontsize=7)
    _axes_grid(axes)
    _save(fig, path, title)


def wing_cp_stations(path, rows, experiment: dict, stations, title):
    """C_p over x/c at the span stations η of a wing (rows (η, x/c, z/c, surface, C_p)), over the experiment's
    taps where given ({η: (x/c, C_p) array})."""
    plt = _plt()
    n = len(stations)
    ncol = 4 if n > 4 else n
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.8 * nrow), squeeze=False)
    rows = np.array([(r[0], r[1], r[4], r[3] == "upper") for r in rows], dtype=float)
    for a, eta in enumerate(stations):
        ax = axes.ravel()[a]
        sel = np.isclose(rows[:, 0], eta)
        for up, style in ((1.0, "-"), (0.0, "--")):
            m = sel & (rows[:, 3] == up)
            order = np.argsort(rows[m, 1])
            ax.plot(rows[m, 1][order], rows[m, 2][order], style, color="C0", lw=1.0,
                    label=("upper" if up else "lower") if a == 0 else None)
        key = round(float(eta), 2)
        if key in experiment:
            ax.plot(experiment[key][:, 0], experiment[key][:, 1], "o", ms=2.5, mfc="none", color="k",
                    label="experiment" if a == 0 else None)
        ax.set_title(f"η = {eta:.2f}", fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("x/c", fontsize=7)
        ax.set_ylabel("Cp", fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=6)
    _axes_grid(axes)
    _save(fig, path, title, 8)


def mode_fits(path, structure):
    """Fig. 6.17 analogue: each mode's table points (dots) over its 4th-order polynomial fit (surface)."""
    from ..structure.modal import MODE_SCALE, TABLE_ROOT_CHORD_IN, read_mode_table

    plt = _plt()
    pts_in, shapes = read_mode_table()
    pts = pts_in / TABLE_ROOT_CHORD_IN
    r = structure.r
    fig = plt.figure(figsize=(3.2 * r, 3.2))
    xs, ys = np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 1, 21))
    y = ys * pts[:, 1].max()
    le = np.interp(y, pts[::11, 1], pts[::11, 0])
    te = np.interp(y, pts[10::11, 1], pts[10::11, 0])
    x = le + xs * (te - le)
    fits = np.asarray(structure.shapes(x, y))
    for m in range(r):
        ax = fig.add_subplot(1, r, m + 1, projection="3d")
        ax.plot_surface(x, y, fits[m], color="0.7", alpha=0.6, lw=0)
        ax.scatter(pts[:, 0], pts[:, 1], MODE_SCALE * np.sqrt(structure.mass_kg) * shapes[m, :, 2], s=4, c="C0")
        ax.set_title(f"mode {m + 1}: {structure.frequencies_rad_s[m]:.2f} rad/s\nfit max err "
                     f"{100 * structure.fit_max[m]:.1f} %", fontsize=7)
        ax.tick_params(labelsize=5)
        ax.set_xlabel("x/c_r", fontsize=6)
        ax.set_ylabel("y/c_r", fontsize=6)
    _save(fig, path, f"{structure.name}: mode shapes Φ (eq. 6.5, dots) and their polynomial fits", 8)


def wing_boundary(path, points, experiment: dict, title):
    """V_f and ω/ω_α over M of a wing's flutter points beside the experiment ({M: dict(vf, omega_ratio)});
    ``points`` one list of points, or {label: points} for several series (grid levels, mode counts)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    series = points if isinstance(points, dict) else {"tsaero (Euler, time spectral)": points}
    em = sorted(experiment)
    for ax, key, label in ((axes[0], "vf", "V_f"), (axes[1], "omega_ratio", "ω/ω_α")):
        for name, pts in series.items():
            ok = sorted((p for p in pts if p.get("converged")), key=lambda p: p["mach"])
            ax.plot([p["mach"] for p in ok], [p[key] for p in ok], "o-", label=name)
        ax.plot(em, [experiment[m][key] for m in em], "ks", mfc="none", label="Yates (experiment)")
        ax.set_xlabel("M")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    _axes_grid(axes)
    _save(fig, path, title)


def wing_lco(path, points, title):
    """LCO amplitude |η̄₁| over V_f (Fig. 6.28 analogue)."""
    plt = _plt()
    ok = [p for p in points if p.get("converged")]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([p["vf"] for p in ok], [p["amplitude"] for p in ok], "o-")
    ax.set_xlabel("V_f")
    ax.set_ylabel("|η̄₁| (first-mode magnitude over b)")
    ax.xaxis.set_major_locator(plt.MaxNLocator(5))  # V_f spans a few 1e-3: the default ticks overlap
    _axes_grid(ax)
    _save(fig, path, title)
