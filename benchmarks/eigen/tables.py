"""Tables 5.2, 5.3 and Fig. 5.4 of thesis §5.5 on the beam of Table 5.1, ours beside the thesis's.

Run:  .venv/bin/python benchmarks/eigen/tables.py [--out DIR] [--draws 20]
Writes the CLI study (tables CSV, plots PNG, summary.json) into DIR plus
fig_5_4_seed_statistics.csv/.png: Fig. 5.4's eigenvector-seed errors over `draws` random
phi_bar_1 (median and max per r), since a single draw varies by ~x10.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, eigh_vjp, generalized_eigh
from tsaero.eigen.study import THESIS_TABLE_5_2, rel_err, run_beam_study


def seed_statistics(draws, r_max, rng):
    M, K = CantileverBeam().matrices()
    lam_all, Phi_all = generalized_eigh(M, K, r_max)
    n = M.shape[0]
    err = {m: np.zeros((draws, r_max)) for m in ("modal", "improved_modal")}
    for d in range(draws):
        pb = rng.standard_normal(n)
        for r in range(1, r_max + 1):
            Pb = np.zeros((n, r))
            Pb[:, 0] = pb
            lam, Phi = lam_all[:r], Phi_all[:, :r]
            Ma, Ka = eigh_vjp(M, K, lam, Phi, None, Pb, "adjoint", dense=True)
            for m in err:
                Mb, Kb = eigh_vjp(M, K, lam, Phi, None, Pb, m, dense=True)
                err[m][d, r - 1] = max(rel_err(Mb, Ma), rel_err(Kb, Ka))
    return err


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--modes", type=int, default=10)
    ap.add_argument("--seed", default="eigvec:1")
    a = ap.parse_args(argv)
    s = run_beam_study(a.out, modes=a.modes, seed=a.seed, r_max=20, with_jax=True)

    print("Table 5.2 dot-product test (full basis, random seeds): relative difference")
    for m, v in s["dot_product_test_rel_diff"].items():
        t = THESIS_TABLE_5_2[m]
        print(f"  {m:15s} ours {v:.2e}   thesis {abs(t[0] - t[1]) / abs(t[1]):.2e}")
    print("Table 5.3 error vs reference (ours: JAX reverse AD of Cholesky+eigh; thesis: reverse Lanczos)")
    for key, v in s["table_5_3"].items():
        print(f"  {key:24s} eps_M ours {v['eps_M']:.2e} thesis {v['thesis_eps_M']:.2e} | "
              f"eps_K ours {v['eps_K']:.2e} thesis {v['thesis_eps_K']:.2e}")
    f = s["fig_5_4"]
    print(f"Fig. 5.4 eigenvalue seed: max error modal {f['eigval_max_error_modal']:.2e}, improved "
          f"{f['eigval_max_error_improved']:.2e} (thesis ~1e-11, reference: reverse Lanczos)")

    err = seed_statistics(a.draws, 20, np.random.default_rng(123))
    rows = []
    for r in range(1, 21):
        rows.append({"r": r, **{f"{m}_{q}": float(fn(err[m][:, r - 1])) for m in err
                                for q, fn in (("median", np.median), ("max", np.max))}})
    with open(os.path.join(a.out, "fig_5_4_seed_statistics.csv"), "w") as fh:
        fh.write(",".join(rows[0]) + "\n")
        for row in rows:
            fh.write(",".join(repr(v) if isinstance(v, float) else str(v) for v in row.values()) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    rr = np.arange(1, 21)
    for m, c in (("modal", "C0"), ("improved_modal", "C1")):
        ax.semilogy(rr, [row[f"{m}_median"] for row in rows], "-o", color=c, label=f"{m} median")
        ax.semilogy(rr, [row[f"{m}_max"] for row in rows], "--", color=c, label=f"{m} max")
    ax.axhline(1e-2, color="grey", ls=":", lw=0.8)
    ax.axhline(1e-6, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("number of modes r")
    ax.set_ylabel(r"max($\epsilon_{\bar M}$, $\epsilon_{\bar K}$) vs adjoint")
    ax.set_title(f"eigenvector seed $\\bar\\phi_1$, {a.draws} random draws")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "fig_5_4_seed_statistics.png"), dpi=120)
    plt.close(fig)
    r10 = rows[9]
    below = [row["r"] for row in rows if row["improved_modal_max"] < 1e-6]
    below_med = [row["r"] for row in rows if row["improved_modal_median"] < 1e-6]
    stats = {"draws": a.draws, "modal_r10_median": r10["modal_median"], "modal_r10_max": r10["modal_max"],
             "improved_r10_median": r10["improved_modal_median"], "improved_r10_max": r10["improved_modal_max"],
             "improved_first_r_median_below_1e-6": below_med[0] if below_med else None,
             "improved_first_r_max_below_1e-6": below[0] if below else None}
    print("Fig. 5.4 eigenvector seed over", a.draws, "draws:", json.dumps(stats))
    print("  thesis: modal ~1e-2 at r ~ 10; improved modal < 1e-6 with r < 10")
    s["fig_5_4_seed_statistics"] = stats
    with open(os.path.join(a.out, "summary.json"), "w") as fh:
        json.dump(s, fh, indent=2)


if __name__ == "__main__":
    main()
