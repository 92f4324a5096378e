"""Verification study of thesis §5.5 on the beam of Table 5.1 (used by the CLI and benchmarks).

* :func:`dot_product_table`  -- Table 5.2: eq. (5.22)/(B.8) for the three method pairs
  (adjoint/direct, modal/modal, improved/improved), full basis.
* :func:`reference_table`    -- Table 5.3: error (eq. (5.33)) of the three methods (full
  basis) against an independent reference, reverse-mode JAX AD through a Cholesky
  reduction and ``jnp.linalg.eigh`` (our stand-in for the thesis's reverse Lanczos).
* :func:`modes_sweep`        -- Fig. 5.4: error of modal / improved modal vs r for the
  seeds lambda_bar_1 = 1 and a random phi_bar_1, against the adjoint method with the same
  r (exact, no truncation); the adjoint's own error against the JAX reference is listed.
* :func:`design_derivatives` -- dJ/dx for the element heights, J = <lam_bar, lam> +
  <Phi_bar, Phi>, from the three reverse formulae, the direct forward method (FAD,
  eq. (B.10)) and central finite differences.

Finite differences live here because this module *is* the verification study.
"""
from __future__ import annotations

import numpy as np

from .beam import CantileverBeam
from .derivs import REVERSE_METHODS, eigh_jvp, eigh_vjp
from .lowrank import frobenius_inner, to_dense
from .solve import FactorCache, align_signs, generalized_eigh

PAIRS = (("adjoint", "direct"), ("modal", "modal"), ("improved_modal", "improved_modal"))

THESIS_TABLE_5_2 = {
    "adjoint": (-224164.05170795295, -224164.05170788695),
    "modal": (-224164.05170814358, -224164.05170814352),
    "improved_modal": (-224164.05170807874, -224164.05170806960),
}
THESIS_TABLE_5_3 = {  # (eps_M, eps_K) vs reverse Lanczos
    ("eigvec", "adjoint"): (9.585173902423778e-7, 5.960441261582237e-8),
    ("eigvec", "modal"): (9.585170660956007e-7, 5.959330021020872e-8),
    ("eigvec", "improved_modal"): (9.585174968559026e-7, 5.960289226431842e-8),
    ("eigval", "adjoint"): (1.7853147735487777e-10, 5.479618561347628e-12),
    ("eigval", "modal"): (1.3251425390595622e-11, 2.408203987921325e-11),
    ("eigval", "improved_modal"): (1.3251425390595622e-11, 2.408203987921325e-11),
}
#: read off Fig. 5.4 / §5.5.3 text: modal ~1e-2 at r ~ 10, improved < 1e-6 with r < 10
THESIS_FIG_5_4 = {"eigval_error": 1e-11, "modal_eigvec_r10": 1e-2, "improved_eigvec_below": 1e-6}


# ----------------------------------------------------------------------------- seeds
def parse_seed(spec: str) -> tuple[str, int | None]:
    """'random' | 'eigval:i' | 'eigvec:i' (i is 1-based) -> (kind, index or None)."""
    if not isinstance(spec, str):
        raise ValueError(f"seed must be a string 'random', 'eigval:i' or 'eigvec:i', got {spec!r}")
    if spec == "random":
        return "random", None
    kind, sep, idx = spec.partition(":")
    if kind not in ("eigval", "eigvec") or not sep or not idx.isdigit() or int(idx) < 1:
        raise ValueError(
            f"seed must be 'random', 'eigval:i' or 'eigvec:i' with integer i >= 1, got {spec!r}"
        )
    return kind, int(idx)


def make_seeds(spec: str, n: int, r: int, rng: np.random.Generator):
    """Reverse seeds (lam_bar (r,), Phi_bar (n, r)) for a seed spec."""
    kind, i = parse_seed(spec)
    lam_bar = np.zeros(r)
    Phi_bar = np.zeros((n, r))
    if kind == "random":
        lam_bar = rng.standard_normal(r)
        Phi_bar = rng.standard_normal((n, r))
        return lam_bar, Phi_bar
    if i > r:
        raise ValueError(f"seed index i in {spec!r} must lie in [1, r={r}]")
    if kind == "eigval":
        lam_bar[i - 1] = 1.0
    else:
        Phi_bar[:, i - 1] = rng.standard_normal(n)
    return lam_bar, Phi_bar


def random_symmetric(n: int, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    A = rng.standard_normal((n, n))
    return scale * 0.5 * (A + A.T)


def rel_err(A, A_ref) -> float:
    """eq. (5.33): ||A - A_ref||_F / ||A_ref||_F."""
    A = to_dense(A)
    A_ref = to_dense(A_ref)
    return float(np.linalg.norm(A - A_ref) / np.linalg.norm(A_ref))


def sym(A) -> np.ndarray:
    A = to_dense(A)
    return 0.5 * (A + A.T)


# ----------------------------------------------------------------------------- Table 5.2
def dot_product_table(M, K, rng: np.random.Generator, r: int | None = None):
    """Rows (method, <M_bar, M_dot> + <K_bar, K_dot>, <lam_bar, lam_dot> + <Phi_bar, Phi_dot>,
    relative difference) for random seeds; full basis by default (r = n)."""
    n = M.shape[0]
    r = n if r is None else r
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, r, cache=cache)
    lam_bar = rng.standard_normal(r)
    Phi_bar = rng.standard_normal((n, r))
    M_dot = random_symmetric(n, rng, np.abs(M).max())
    K_dot = random_symmetric(n, rng, np.abs(K).max())
    rows = []
    for rev, fwd in PAIRS:
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, rev, cache=cache)
        ld, Pd = eigh_jvp(M, K, lam, Phi, M_dot, K_dot, fwd, cache=cache)
        lhs = frobenius_inner(Mb, M_dot) + frobenius_inner(Kb, K_dot)
        rhs = float(lam_bar @ ld + np.sum(Phi_bar * Pd))
        rows.append({"method": rev, "forward": fwd, "reverse_side": lhs, "forward_side": rhs,
                     "rel_diff": abs(lhs - rhs) / abs(rhs)})
    return rows


# ----------------------------------------------------------------------------- reference
def jax_dense_eigh(M, K, r: int):
    """The independent dense reference of Table 5.3, pure jnp: Cholesky K = L L^T, the standard ``eigh`` of
    L^{-1} M L^{-T}, back-substitution; JAX differentiates it op by op (its own eigh rule)."""
    import jax.numpy as jnp
    from jax.scipy.linalg import solve_triangular

    L = jnp.linalg.cholesky(K)
    X = solve_triangular(L, M, lower=True)
    A = solve_triangular(L, X.T, lower=True)
    A = 0.5 * (A + A.T)
    w, U = jnp.linalg.eigh(A)
    lam = w[::-1][:r]
    U = U[:, ::-1][:, :r]
    Phi = solve_triangular(L.T, U, lower=False) / jnp.sqrt(lam)[None, :]
    return lam, Phi


def jax_reference_vjp(M, K, r: int, lam_bar, Phi_bar, Phi_ours):
    """Reverse-mode JAX AD of an independent dense solver (Cholesky of K, standard
    ``eigh``), returning symmetric (M_bar, K_bar).  Signs are matched to Phi_ours."""
    import jax
    import jax.numpy as jnp

    def solver(Mj, Kj):
        return jax_dense_eigh(Mj, Kj, r)

    lam_j, Phi_j = solver(jnp.asarray(M), jnp.asarray(K))
    s = np.sign(np.sum(np.asarray(Phi_j) * Phi_ours, axis=0))
    _, vjp = jax.vjp(solver, jnp.asarray(M), jnp.asarray(K))
    Mb, Kb = vjp((jnp.asarray(lam_bar), jnp.asarray(Phi_bar * s[None, :])))
    return sym(np.asarray(Mb)), sym(np.asarray(Kb))


def reference_table(M, K, rng: np.random.Generator):
    """Table 5.3: eps_M, eps_K (eq. (5.33)) of the symmetric parts of M_bar, K_bar for the
    three methods with the full basis, against :func:`jax_reference_vjp`; plus the
    spread among our own methods (max error against the adjoint)."""
    n = M.shape[0]
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, n, cache=cache)
    rows = []
    for seed in ("eigvec", "eigval"):
        if seed == "eigvec":
            lam_bar, Phi_bar = np.zeros(n), rng.standard_normal((n, n))
        else:
            lam_bar, Phi_bar = rng.standard_normal(n), np.zeros((n, n))
        Mr, Kr = jax_reference_vjp(M, K, n, lam_bar, Phi_bar, Phi)
        Ma, Ka = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, "adjoint", dense=True, cache=cache)
        for method in REVERSE_METHODS:
            Mb, Kb = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method, dense=True, cache=cache)
            t = THESIS_TABLE_5_3[(seed, method)]
            rows.append({
                "seed": seed, "method": method,
                "eps_M": rel_err(sym(Mb), Mr), "eps_K": rel_err(sym(Kb), Kr),
                "eps_M_vs_adjoint": rel_err(Mb, Ma), "eps_K_vs_adjoint": rel_err(Kb, Ka),
                "thesis_eps_M": t[0], "thesis_eps_K": t[1],
            })
    return rows


# ----------------------------------------------------------------------------- Fig. 5.4
def modes_sweep(M, K, rng: np.random.Generator, r_max: int = 20, with_jax: bool = True):
    """Fig. 5.4 data: for r = 1..r_max and seeds 'eigval:1' (lam_bar_1 = 1) and 'eigvec:1'
    (one random phi_bar_1, the same for every r), eq. (5.33) errors of the modal and
    improved modal methods against the adjoint method at the same r."""
    n = M.shape[0]
    cache = FactorCache(M, K)
    lam_all, Phi_all = generalized_eigh(M, K, r_max, cache=cache)
    phi_bar_1 = rng.standard_normal(n)
    # The exact seeds of a mode-1 objective do not depend on r, so the JAX reference is
    # computed once per seed kind (r = 1).
    jax_ref = {}
    if with_jax:
        jax_ref["eigval"] = jax_reference_vjp(M, K, 1, np.ones(1), np.zeros((n, 1)), Phi_all[:, :1])
        jax_ref["eigvec"] = jax_reference_vjp(M, K, 1, np.zeros(1), phi_bar_1[:, None], Phi_all[:, :1])
    rows = []
    for r in range(1, r_max + 1):
        lam, Phi = lam_all[:r], Phi_all[:, :r]
        for seed in ("eigval", "eigvec"):
            lam_bar = np.zeros(r)
            Phi_bar = np.zeros((n, r))
            if seed == "eigval":
                lam_bar[0] = 1.0
            else:
                Phi_bar[:, 0] = phi_bar_1
            Ma, Ka = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, "adjoint", dense=True, cache=cache)
            row = {"r": r, "seed": seed}
            for method in ("modal", "improved_modal"):
                Mb, Kb = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method, dense=True, cache=cache)
                row[f"{method}_eps_M"] = rel_err(Mb, Ma)
                row[f"{method}_eps_K"] = rel_err(Kb, Ka)
            if with_jax:
                Mr, Kr = jax_ref[seed]
                row["adjoint_vs_jax_eps_M"] = rel_err(sym(Ma), Mr)
                row["adjoint_vs_jax_eps_K"] = rel_err(sym(Ka), Kr)
            rows.append(row)
    return rows


# ----------------------------------------------------------------------------- dJ/dx
def objective(beam: CantileverBeam, x, r, lam_bar, Phi_bar, Phi_ref, sparse=False) -> float:
    M, K = beam.matrices(x, sparse=sparse)
    lam, Phi = generalized_eigh(M, K, r)
    Phi = align_signs(Phi, Phi_ref)
    return float(lam_bar @ lam + np.sum(Phi_bar * Phi))


def design_derivatives(beam: CantileverBeam, r: int, seed: str, rng: np.random.Generator,
                       fd_rel_step: float = 1e-4, sparse: bool = False):
    """dJ/dx_k for the three reverse formulae (low-rank contraction with the element
    sensitivities), the direct forward method per design variable, and central FD."""
    x0 = beam.x0()
    M, K = beam.matrices(x0, sparse=sparse)
    cache = FactorCache(M, K)
    lam, Phi = generalized_eigh(M, K, r, cache=cache)
    lam_bar, Phi_bar = make_seeds(seed, beam.n_dof, r, rng)
    if np.any(lam_bar):  # scale lam_bar so both seed kinds give O(1) objectives
        lam_bar = lam_bar / lam[0]
    dM, dK = beam.sensitivities(x0)
    out = {"x": x0}
    for method in REVERSE_METHODS:
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method, cache=cache)
        out[method] = Mb.contract(dM) + Kb.contract(dK)
    fad = np.zeros(beam.n_x)
    for k in range(beam.n_x):
        ld, Pd = eigh_jvp(M, K, lam, Phi, dM.column(k), dK.column(k), "direct", cache=cache)
        fad[k] = lam_bar @ ld + np.sum(Phi_bar * Pd)
    out["fad_direct"] = fad
    fd = np.zeros(beam.n_x)
    for k in range(beam.n_x):
        h = fd_rel_step * x0[k]
        e = np.zeros(beam.n_x)
        e[k] = h
        fp = objective(beam, x0 + e, r, lam_bar, Phi_bar, Phi, sparse)
        fm = objective(beam, x0 - e, r, lam_bar, Phi_bar, Phi, sparse)
        fd[k] = (fp - fm) / (2 * h)
    out["fd_central"] = fd
    return out


def directional_check(beam: CantileverBeam, r: int, seed: str, rng: np.random.Generator,
                      fd_rel_step: float = 1e-4, sparse: bool = True):
    """dJ/dx . xdot (adjoint, low-rank contraction) vs a central FD along a random xdot
    (relative perturbation of all heights), the better-conditioned FD test."""
    x0 = beam.x0()
    M, K = beam.matrices(x0, sparse=sparse)
    lam, Phi = generalized_eigh(M, K, r)
    lam_bar, Phi_bar = make_seeds(seed, beam.n_dof, r, rng)
    if np.any(lam_bar):
        lam_bar = lam_bar / lam[0]
    dM, dK = beam.sensitivities(x0)
    xdot = rng.standard_normal(beam.n_x) * x0
    out = {}
    fp = objective(beam, x0 + fd_rel_step * xdot, r, lam_bar, Phi_bar, Phi, sparse)
    fm = objective(beam, x0 - fd_rel_step * xdot, r, lam_bar, Phi_bar, Phi, sparse)
    fd = (fp - fm) / (2 * fd_rel_step)
    for method in REVERSE_METHODS:
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lam_bar, Phi_bar, method)
        g = Mb.contract(dM) + Kb.contract(dK)
        out[method] = float(g @ xdot)
    out["fd_central"] = float(fd)
    return out


# ----------------------------------------------------------------------------- extended precision
def matrices_extended(beam: CantileverBeam, x):
    """(M, K) of ``beam`` assembled in extended precision (np.longdouble CSR).

    Float64 assembly perturbs each entry of K by ~1e-16 relative, and the low eigenvalues of the long beams feel
    that ~1e8 times more (lambda_1 of the 2000-DOF beam moves by ~2e-7 between the two assemblies), a noise that
    central differences in x divide by the step.  The finite-difference reference is therefore taken in
    extended precision."""
    ld = np.longdouble
    x = np.asarray(x, dtype=ld)
    h = x[beam.element_var()]
    L = ld(beam.length) / beam.n_elements
    ke = ld(beam.E) * ld(beam.width) * h**3 / 12 / L**3
    me = ld(beam.rho) * ld(beam.width) * h * L / 420
    powers = np.array([[1, L, 1, L], [L, L * L, L, L * L], [1, L, 1, L], [L, L * L, L, L * L]], dtype=ld)
    from .beam import _k_hat, _m_hat

    Ke = ke[:, None, None] * (np.array(_k_hat(1.0), dtype=ld) * powers)
    Me = me[:, None, None] * (np.array(_m_hat(1.0), dtype=ld) * powers)
    keep, rows, cols = beam.pattern()
    n = beam.n_dof
    import scipy.sparse as sp

    M = sp.coo_matrix((Me[keep], (rows, cols)), shape=(n, n)).tocsr()
    K = sp.coo_matrix((Ke[keep], (rows, cols)), shape=(n, n)).tocsr()
    return M, K


def eigh_extended_matrices(ML, KL, r: int, Phi_ref, iterations: int = 3):
    """r eigenpairs of extended-precision (M, K) (np.longdouble CSR): the float64 solution refined by block
    inverse iteration whose K solves (float64 factorization) are corrected with extended-precision residuals;
    Rayleigh-Ritz, normalization and the eigenvalue quotient in extended precision.  Signs aligned to Phi_ref.
    Verification only."""
    import scipy.linalg as sla

    ld = np.longdouble
    M64, K64 = ML.astype(float), KL.astype(float)
    cache = FactorCache(M64, K64)
    _, V = generalized_eigh(M64, K64, r + 1, cache=cache)
    V = V.astype(ld)

    def K_solve(B):
        X = cache.K_solve(B.astype(float)).astype(ld)
        for _ in range(3):
            X = X + cache.K_solve((B - KL @ X).astype(float)).astype(ld)
        return X

    for _ in range(iterations):
        MV = ML @ V
        X = K_solve(MV)
        A = (X.T @ (ML @ X)).astype(float)
        B = (X.T @ MV).astype(float)
        _, C = sla.eigh(0.5 * (A + A.T), 0.5 * (B + B.T))
        V = X @ C[:, ::-1].astype(ld)
    V = V[:, :r]
    V = V / np.sqrt(np.sum(V * (ML @ V), axis=0))
    MV = ML @ V
    lam = np.sum(MV * K_solve(MV), axis=0)
    s = np.sign(np.sum(V.astype(float) * Phi_ref, axis=0))
    s[s == 0] = 1.0
    return lam, V * s.astype(ld)


#: finite-difference variants of :func:`fd_directional`
FD_KINDS = ("x_float64", "x_extended", "matrix_extended", "x_factored")

#: host eigensolve settings of the "x_factored" finite differences: converged well below the FD noise
FD_REFINE_ITERATIONS = 8
FD_GUARD_VECTORS = 6


def fd_directional(beam: CantileverBeam, r: int, lam_bar, Phi_bar, Phi_ref, xdot, steps, kind="matrix_extended"):
    """Central differences of J = <lam_bar, lam> + <Phi_bar, Phi> along a direction, {h: dJ/dt estimate}.

    kind : "x_float64"  -- heights x0 + h xdot, float64 assembly and solve (what a user would do);
           "x_extended" -- the same in extended precision (:func:`matrices_extended`);
           "matrix_extended" -- (M, K) + h (M_dot, K_dot) with M_dot, K_dot = dM/dx xdot, dK/dx xdot, starting
           from the float64 matrices, solved in extended precision: the derivative of exactly the matrices the
           adjoint sees, free of the assembly round-off of the other two;
           "x_factored" -- heights x0 + h xdot, float64 M and K = G^T diag(d(x)) G kept factored
           (:meth:`CantileverBeam.stiffness_factors`, solves refined against the factors), the problem that
           ``matrices_jax(x, factored=True)`` hands to :func:`jax_generalized_eigh`; its eigenpairs are well
           conditioned in (M, d), so float64 suffices once the eigensolve is converged
           (FD_REFINE_ITERATIONS block inverse iterations with FD_GUARD_VECTORS guard vectors).
    Combine with :func:`richardson` to cancel the O(h^2) term.
    """
    if kind not in FD_KINDS:
        raise ValueError(f"kind must be one of {FD_KINDS}, got {kind!r}")
    ld = np.longdouble
    x0 = beam.x0()
    lb = np.asarray(lam_bar, dtype=ld)
    Pb = np.asarray(Phi_bar, dtype=ld)
    if kind == "x_float64":
        def J(h):
            lam, Phi = generalized_eigh(*beam.matrices(x0 + h * xdot, sparse=True), r)
            return lb @ lam + np.sum(Pb * align_signs(Phi, Phi_ref))
    elif kind == "x_extended":
        def J(h):
            lam, Phi = eigh_extended_matrices(*matrices_extended(beam, x0 + ld(h) * np.asarray(xdot, dtype=ld)),
                                              r, Phi_ref)
            return lb @ lam + np.sum(Pb * Phi)
    elif kind == "x_factored":
        lb, Pb = np.asarray(lam_bar, dtype=float), np.asarray(Phi_bar, dtype=float)

        def J(h):
            x = x0 + h * np.asarray(xdot, dtype=float)
            M, K = beam.matrices(x, sparse=True)
            cache = FactorCache(M, K, K_factors=beam.stiffness_factors(x))
            lam, Phi = generalized_eigh(M, K, r, cache=cache, refine_iterations=FD_REFINE_ITERATIONS,
                                        guard_vectors=FD_GUARD_VECTORS)
            return lb @ lam + np.sum(Pb * align_signs(Phi, Phi_ref))

        return {h: float((J(h) - J(-h)) / (2 * h)) for h in steps}
    else:
        M, K = (A.astype(ld) for A in beam.matrices(x0, sparse=True))
        dM, dK = beam.sensitivities(x0)
        Md, Kd = dM.apply(xdot).astype(ld), dK.apply(xdot).astype(ld)

        def J(h):
            lam, Phi = eigh_extended_matrices(M + ld(h) * Md, K + ld(h) * Kd, r, Phi_ref)
            return lb @ lam + np.sum(Pb * Phi)
    return {h: float((J(h) - J(-h)) / (2 * ld(h))) for h in steps}


def richardson(central: dict) -> dict:
    """{h: (4 C(h/2) - C(h)) / 3} for the steps h of ``central`` ({h: central difference}) whose half h/2 is
    there too: the O(h^2) truncation term cancels, leaving O(h^4) (Richardson extrapolation)."""
    out = {}
    for h, c in central.items():
        half = [k for k in central if abs(k - 0.5 * h) <= 1e-12 * h]
        if half:
            out[h] = (4.0 * central[half[0]] - c) / 3.0
    return out


# ----------------------------------------------------------------------------- runner
def _write_csv(path, rows):
    import csv

    if not rows:
        return
    keys = list(rows[0].keys())
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


def plot_modes_sweep(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(6.4, 7.2), sharex=True)
    for ax, seed, title in zip(axes, ("eigval", "eigvec"),
                               ("eigenvalue seed $\\bar\\lambda_1$", "eigenvector seed $\\bar\\phi_1$")):
        rs = [row["r"] for row in rows if row["seed"] == seed]
        for method, ls in (("modal", "-o"), ("improved_modal", "-s")):
            for mat, mk in (("M", ""), ("K", "--")):
                ys = [max(row[f"{method}_eps_{mat}"], 1e-17) for row in rows if row["seed"] == seed]
                ax.semilogy(rs, ys, ls if not mk else mk + ls[-1], ms=4,
                            label=f"{method.replace('_', ' ')} $\\epsilon_{{\\bar {mat}}}$")
        if seed == "eigvec":
            ax.axhline(1e-6, color="grey", lw=0.8, ls=":")
            ax.axhline(1e-2, color="grey", lw=0.8, ls=":")
        ax.set_title(f"{title} (reference: adjoint method)")
        ax.set_ylabel("relative error, eq. (5.33)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("number of modes r")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_design_derivatives(d, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    k = np.arange(1, len(d["fd_central"]) + 1)
    ax.plot(k, d["fd_central"], "k-", lw=3, alpha=0.4, label="central FD")
    for method, st in (("adjoint", "o"), ("modal", "x"), ("improved_modal", "+"), ("fad_direct", ".")):
        ax.plot(k, d[method], st, ms=5, label=method.replace("_", " "))
    ax.set_xlabel("element (design variable = element height)")
    ax.set_ylabel("dJ/dh")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_beam_study(out_dir, modes: int = 10, seed: str = "eigvec:1", rng_seed: int = 0,
                   r_max: int = 20, with_jax: bool = True, beam: CantileverBeam | None = None):
    """Run the §5.5 study on the beam and write CSV tables, PNG plots and summary.json
    into out_dir.  Returns the summary dict."""
    import json
    import os
    import time

    parse_seed(seed)
    beam = CantileverBeam() if beam is None else beam
    n = beam.n_dof
    if not (isinstance(modes, (int, np.integer)) and 1 <= modes <= n):
        raise ValueError(f"modes must be an integer in [1, n={n}], got {modes!r}")
    if not (isinstance(r_max, (int, np.integer)) and 1 <= r_max <= n - 1):
        raise ValueError(f"r_max must be an integer in [1, n-1={n - 1}], got {r_max!r}")
    kind, idx = parse_seed(seed)
    if idx is not None and idx > modes:
        raise ValueError(f"seed index i in {seed!r} must lie in [1, modes={modes}]")
    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(rng_seed)
    M, K = beam.matrices()
    t0 = time.perf_counter()
    files = {}

    t52 = dot_product_table(M, K, rng)
    files["table_5_2"] = "table_5_2_dot_product.csv"
    _write_csv(os.path.join(out_dir, files["table_5_2"]),
               [dict(row, thesis_reverse_side=THESIS_TABLE_5_2[row["method"]][0],
                     thesis_forward_side=THESIS_TABLE_5_2[row["method"]][1]) for row in t52])

    t53 = reference_table(M, K, rng) if with_jax else []
    if t53:
        files["table_5_3"] = "table_5_3_reference_error.csv"
        _write_csv(os.path.join(out_dir, files["table_5_3"]), t53)

    sweep = modes_sweep(M, K, rng, r_max=r_max, with_jax=with_jax)
    files["fig_5_4_csv"] = "fig_5_4_error_vs_modes.csv"
    files["fig_5_4_png"] = "fig_5_4_error_vs_modes.png"
    _write_csv(os.path.join(out_dir, files["fig_5_4_csv"]), sweep)
    plot_modes_sweep(sweep, os.path.join(out_dir, files["fig_5_4_png"]))

    dd = design_derivatives(beam, modes, seed, rng)
    files["design_csv"] = "design_derivatives.csv"
    files["design_png"] = "design_derivatives.png"
    _write_csv(os.path.join(out_dir, files["design_csv"]),
               [{"element": k + 1, **{m: float(dd[m][k]) for m in dd if m != "x"}}
                for k in range(beam.n_x)])
    plot_design_derivatives(dd, os.path.join(out_dir, files["design_png"]),
                            f"beam, r = {modes}, seed {seed}")
    fd = dd["fd_central"]
    fad = dd["fad_direct"]
    dirc = directional_check(beam, modes, seed, rng)

    def pick(seedkind, key, r):
        return next(row[key] for row in sweep if row["seed"] == seedkind and row["r"] == r)

    r10 = min(10, r_max)
    improved_r = [row["r"] for row in sweep if row["seed"] == "eigvec"
                  and max(row["improved_modal_eps_M"], row["improved_modal_eps_K"]) < 1e-6]
    lam, _ = generalized_eigh(M, K, modes)
    summary = {
        "problem": {"beam": {"length": beam.length, "width": beam.width, "height": beam.height,
                             "n_elements": beam.n_elements, "E": beam.E, "rho": beam.rho,
                             "n_dof": n, "n_x": beam.n_x},
                    "modes": modes, "seed": seed, "rng_seed": rng_seed, "r_max": r_max},
        "natural_frequencies_rad_s": [float(v) for v in 1.0 / np.sqrt(lam)],
        "dot_product_test_rel_diff": {row["method"]: row["rel_diff"] for row in t52},
        "table_5_3": ({f"{row['seed']}/{row['method']}": {"eps_M": row["eps_M"], "eps_K": row["eps_K"],
                                                           "thesis_eps_M": row["thesis_eps_M"],
                                                           "thesis_eps_K": row["thesis_eps_K"]}
                       for row in t53} if t53 else None),
        "table_5_3_reference": "reverse-mode JAX AD of Cholesky(K) + jnp.linalg.eigh, full basis, "
                               "symmetric parts compared" if t53 else None,
        "fig_5_4": {
            "reference": "adjoint method (exact) at the same r",
            "eigval_max_error_modal": max(max(row["modal_eps_M"], row["modal_eps_K"])
                                          for row in sweep if row["seed"] == "eigval"),
            "eigval_max_error_improved": max(max(row["improved_modal_eps_M"], row["improved_modal_eps_K"])
                                             for row in sweep if row["seed"] == "eigval"),
            f"eigvec_modal_eps_M_r{r10}": pick("eigvec", "modal_eps_M", r10),
            f"eigvec_modal_eps_K_r{r10}": pick("eigvec", "modal_eps_K", r10),
            "eigvec_improved_first_r_below_1e-6": improved_r[0] if improved_r else None,
            "thesis": THESIS_FIG_5_4,
        },
        "design_derivatives": {
            "objective": "J = <lam_bar, lam> + <Phi_bar, Phi> (lam_bar scaled by 1/lam_1)",
            **{f"{m}_vs_fd_rel": float(np.linalg.norm(dd[m] - fd) / np.linalg.norm(fd))
               for m in ("adjoint", "modal", "improved_modal", "fad_direct")},
            "adjoint_vs_fad_rel": float(np.linalg.norm(dd["adjoint"] - fad) / np.linalg.norm(fad)),
            "directional": {**dirc, **{f"{m}_vs_fd_rel": abs(dirc[m] - dirc["fd_central"]) / abs(dirc["fd_central"])
                                       for m in REVERSE_METHODS}},
        },
        "files": files,
        "wall_time_s": time.perf_counter() - t0,
    }
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    return summary
