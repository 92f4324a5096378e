"""Cost of the reverse formulae vs FAD / FD as n_x grows, and memory of the low-rank seeds.

Thesis claim (§5.2, §5.4.1): the RAD formulae cost O(r) solves/products independently of
n_x, whereas FAD (direct method, eq. (B.10)) and FD need O(r n_x) solves / n_x eigen-
solutions; and M_bar, K_bar in low-rank form need O(n r) memory instead of O(n^2).

Run:  .venv/bin/python benchmarks/eigen/cost_scaling.py [--out DIR] [--quick]
Writes cost_scaling.csv/.png, memory.csv/.png and summary_cost.json into DIR.
"""
from __future__ import annotations

import argparse
import json
import os
import time
import tracemalloc

import numpy as np

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, FactorCache, eigh_jvp, eigh_vjp, generalized_eigh


def best_of(fn, repeat=3):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def timing_study(n_elements, r, n_x_list, fd_max_nx, rng):
    rows = []
    for n_x in n_x_list:
        beam = CantileverBeam(n_elements=n_elements, n_design=n_x)
        x0 = beam.x0()
        M, K = beam.matrices(x0, sparse=True)
        t_eig = best_of(lambda: generalized_eigh(M, K, r), 2)
        cache = FactorCache(M, K)
        lam, Phi = generalized_eigh(M, K, r, cache=cache)
        n = beam.n_dof
        lb, Pb = rng.standard_normal(r) / lam[0], rng.standard_normal((n, r))
        dM, dK = beam.sensitivities(x0)
        row = {"n_x": n_x, "n": n, "r": r, "t_eigensolve_s": t_eig}
        for method in ("adjoint", "modal", "improved_modal"):
            def rad():
                c = FactorCache(M, K)  # fresh: the bordered LUs / K factor are part of the cost
                Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, method, cache=c)
                return Mb.contract(dM) + Kb.contract(dK)
            row[f"t_rad_{method}_s"] = best_of(rad)
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint")
        g_ref = Mb.contract(dM) + Kb.contract(dK)

        def fad():
            c = FactorCache(M, K)
            g = np.zeros(n_x)
            for k in range(n_x):
                ld, Pd = eigh_jvp(M, K, lam, Phi, dM.column(k), dK.column(k), "direct", cache=c)
                g[k] = lb @ ld + Pb.ravel() @ Pd.ravel()
            return g
        t = time.perf_counter()
        g_fad = fad()
        row["t_fad_direct_s"] = time.perf_counter() - t
        row["fad_vs_rad_rel"] = float(np.linalg.norm(g_fad - g_ref) / np.linalg.norm(g_ref))
        if n_x <= fd_max_nx:
            def J(x):
                Mx, Kx = beam.matrices(x, sparse=True)
                lx, Px = generalized_eigh(Mx, Kx, r)
                Px = Px * np.sign(np.sum(Px * Phi, axis=0))
                return lb @ lx + np.sum(Pb * Px)
            t = time.perf_counter()
            J0 = J(x0)
            g_fd = np.zeros(n_x)
            for k in range(n_x):  # forward differences: n_x + 1 eigen-solutions
                e = np.zeros(n_x)
                e[k] = 1e-6 * x0[k]
                g_fd[k] = (J(x0 + e) - J0) / e[k]
            row["t_fd_forward_s"] = time.perf_counter() - t
            row["fd_vs_rad_rel"] = float(np.linalg.norm(g_fd - g_ref) / np.linalg.norm(g_ref))
        else:
            row["t_fd_forward_s"] = float("nan")
            row["fd_vs_rad_rel"] = float("nan")
        print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
        rows.append(row)
    return rows


def memory_study(n_elements_list, r, rng, dense_max_n):
    rows = []
    for ne in n_elements_list:
        beam = CantileverBeam(n_elements=ne)
        M, K = beam.matrices(sparse=True)
        n = beam.n_dof
        lam, Phi = generalized_eigh(M, K, r)
        lb, Pb = rng.standard_normal(r), rng.standard_normal((n, r))
        row = {"n": n, "r": r, "nnz_M": int(M.nnz), "sparse_M_bytes": int(M.data.nbytes + M.indices.nbytes + M.indptr.nbytes)}
        for dense in (False, True):
            if dense and n > dense_max_n:
                row["dense_peak_bytes"] = float("nan")
                row["dense_bytes_formula"] = 2 * n * n * 8
                row["t_dense_s"] = float("nan")
                continue
            tracemalloc.start()
            t = time.perf_counter()
            Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "improved_modal", dense=dense)
            dt = time.perf_counter() - t
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            key = "dense" if dense else "lowrank"
            row[f"{key}_peak_bytes"] = peak
            row[f"t_{key}_s"] = dt
            if dense:
                row["dense_bytes_formula"] = 2 * n * n * 8
            else:
                row["lowrank_result_bytes"] = Mb.nbytes + Kb.nbytes
            del Mb, Kb
        print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
        rows.append(row)
    return rows


def write_csv(path, rows):
    keys = list(rows[0].keys())
    with open(path, "w") as fh:
        fh.write(",".join(keys) + "\n")
        for row in rows:
            fh.write(",".join(repr(row[k]) if isinstance(row[k], float) else str(row[k]) for k in keys) + "\n")


def plots(trows, mrows, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nx = np.array([r["n_x"] for r in trows])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for key, lab, st in (("t_rad_adjoint_s", "RAD adjoint (5.16, 5.20)", "-o"),
                         ("t_rad_modal_s", "RAD modal (5.25)", "-s"),
                         ("t_rad_improved_modal_s", "RAD improved modal (5.30)", "-^"),
                         ("t_fad_direct_s", "FAD direct (B.10), n_x passes", "-x"),
                         ("t_fd_forward_s", "FD, n_x + 1 eigen-solutions", "-+")):
        y = np.array([r[key] for r in trows])
        ax.loglog(nx, y, st, label=lab)
    ax.loglog(nx, [r["t_eigensolve_s"] for r in trows], "k:", label="one eigen-solution")
    ax.set_xlabel("number of design variables $n_x$")
    ax.set_ylabel("wall time [s]")
    ax.set_title(f"beam n = {trows[0]['n']} DOF, r = {trows[0]['r']} modes")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "cost_scaling.png"), dpi=120)
    plt.close(fig)

    n = np.array([r["n"] for r in mrows])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.loglog(n, [r["lowrank_result_bytes"] for r in mrows], "-o", label="low-rank M_bar + K_bar (factors)")
    ax.loglog(n, [r["lowrank_peak_bytes"] for r in mrows], "--o", label="low-rank, peak (tracemalloc)")
    ax.loglog(n, [r["dense_bytes_formula"] for r in mrows], "-s", label="dense M_bar + K_bar, 2 n^2 x 8 B")
    dn = [(r["n"], r["dense_peak_bytes"]) for r in mrows if np.isfinite(r["dense_peak_bytes"])]
    if dn:
        ax.loglog(*zip(*dn), "x", ms=9, label="dense, peak measured")
    ax.loglog(n, [r["sparse_M_bytes"] for r in mrows], ":", label="sparse M (CSR)")
    ax.set_xlabel("DOFs n")
    ax.set_ylabel("bytes")
    ax.set_title(f"memory of the reverse seeds, r = {mrows[0]['r']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "memory.png"), dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(0)
    if a.quick:
        trows = timing_study(100, 5, [1, 10, 100], 100, rng)
        mrows = memory_study([500, 1000], 5, rng, 2000)
    else:
        trows = timing_study(1000, 10, [1, 3, 10, 30, 100, 300, 1000], 1000, rng)
        mrows = memory_study([1000, 2500, 5000, 10000, 25000], 10, rng, 10000)
    write_csv(os.path.join(a.out, "cost_scaling.csv"), trows)
    write_csv(os.path.join(a.out, "memory.csv"), mrows)
    plots(trows, mrows, a.out)
    first, last = trows[0], trows[-1]
    ratio = {k: last[k] / first[k] for k in first if k.startswith("t_") and np.isfinite(last[k])}
    summary = {"timing": trows, "memory": mrows,
               "time_ratio_nx_last_over_first": ratio,
               "n_x_range": [first["n_x"], last["n_x"]],
               "thesis_claim": "RAD O(r) independent of n_x; FAD/FD O(r n_x); low-rank O(n r) memory"}
    with open(os.path.join(a.out, "summary_cost.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    print("time(n_x = %d) / time(n_x = %d):" % (last["n_x"], first["n_x"]),
          {k: round(v, 2) for k, v in ratio.items()})


if __name__ == "__main__":
    main()
