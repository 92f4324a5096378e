"""Cost of jax_generalized_eigh and of its gradient vs n (sparse beams to 10^5 DOF) and r; cotangent memory.

The end-to-end design example (tsaero.eigen.example.FrequencyShapeDesign: heights -> JAX assembly on the sparse
pattern -> r eigenpairs -> frequency + MAC objective) is timed jitted, forward (J) and value_and_grad, each call
on new heights (so no host factorization is reused from the call before; within one value_and_grad call the
derivative solves do reuse the eigensolve's factorization of K, §5.4.2).  Best of --repeat.

Memory: the cotangent of sparse M, K is one value per stored entry (O(nnz)); the host formulae hold M_bar, K_bar as
LowRank n x r factors (§5.4.1, O(n r)); dense M_bar, K_bar would need 2 n^2 doubles.

Run:  .venv/bin/python benchmarks/eigen/primitive_cost.py [--out DIR] [--quick]
Writes primitive_cost.csv, primitive_memory.csv and summary_primitive.json into DIR.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time

import jax

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam
from tsaero.eigen.example import FrequencyShapeDesign


def time_design(n_elements, r, method, repeat):
    beam = CantileverBeam(n_elements=n_elements)
    design = FrequencyShapeDesign(beam, r=r, method=method)
    targets = design.targets()
    f = jax.jit(lambda x: design(x, targets))
    vg = jax.jit(jax.value_and_grad(lambda x: design(x, targets)))
    x0 = beam.x0()
    jax.block_until_ready(f(x0))  # compile
    jax.block_until_ready(vg(x0))

    def best(fn):
        ts = []
        for i in range(repeat):
            x = x0 * (1.0 + 1e-3 * (i + 1))
            t = time.perf_counter()
            jax.block_until_ready(fn(x))
            ts.append(time.perf_counter() - t)
        return min(ts)

    t_f = best(f)
    t_g = best(vg)
    M, K = beam.matrices_jax(x0, sparse=True)
    n = beam.n_dof
    row = {"n": n, "r": r, "method": method, "t_forward_s": t_f, "t_value_and_grad_s": t_g,
           "grad_over_forward": t_g / t_f, "nnz_M": int(M.data.size),
           "cotangent_bytes_sparse": int(2 * M.data.size * 8), "lowrank_bytes": int(2 * 2 * n * r * 8),
           "dense_bytes": int(2 * n * n * 8)}
    print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    ap.add_argument("--quick", action="store_true", help="n <= 10^4 only")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    sizes = (500, 5000) if args.quick else (500, 5000, 50000)
    rows = []
    for ne in sizes:
        for method in ("adjoint", "improved_modal", "modal"):
            rows.append(time_design(ne, 10, method, args.repeat))
    for r in (2, 5, 20):
        rows.append(time_design(5000, r, "adjoint", args.repeat))
    with open(os.path.join(args.out, "primitive_cost.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    acc = next(row for row in rows if row["n"] == 10000 and row["r"] == 10 and row["method"] == "adjoint")
    summary = {"acceptance_grad_over_forward_n1e4_r10": acc["grad_over_forward"],
               "t_forward_s": acc["t_forward_s"], "t_value_and_grad_s": acc["t_value_and_grad_s"], "rows": rows}
    with open(os.path.join(args.out, "summary_primitive.json"), "w") as fh:
        json.dump(summary, fh, indent=2)


if __name__ == "__main__":
    main()
