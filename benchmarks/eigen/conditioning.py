"""Conditioning and accuracy of the adjoint system (5.16): the bordered LU as written vs the deflated form.

For the beams of Table 5.1 with 40, 200, 1000 and 5000 elements (n = 80, 400, 2000, 10 000), r = 10 modes:

* condition numbers (1-norm estimates, scipy.sparse.linalg.onenormest on the LU of J) of the bordered matrix of
  eq. (5.16) in its equilibrated form (the present solver), of the same system premultiplied by K^{-1},
  [[K^{-1} M - lambda I, -phi], [2 phi^T M, 0]], and the exact condition number lambda_i / (lambda_i -
  lambda_{r+1}) of the deflated complement operator (SPD in the M inner product), for modes 1 and r;
* accuracy: adjoint vs direct disagreement <g_adj, xdot> vs <g_dir, xdot> for each form, and both against a
  central finite difference along a random direction xdot (relative heights), best step over 1e-2 .. 1e-6, for
  J = <lam_bar, lam> + <Phi_bar, Phi> with random seeds (and, separately, an eigenvalue-only J), the FD of three
  kinds (tsaero.eigen.study.fd_directional): heights in float64, heights in extended precision, and the float64
  matrices moved along (dM/dx xdot, dK/dx xdot) in extended precision -- float64 assembly round-off moves
  lambda_1 of the 2000-DOF beam by ~2e-7, which the first kind cannot see past;
* CG iterations of the deflated solve, and time of one adjoint (all r pairs) for each form.

Run:  .venv/bin/python benchmarks/eigen/conditioning.py [--out DIR] [--quick]
Writes conditioning.csv and conditioning.json into DIR.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, FactorCache, eigh_jvp, eigh_vjp, generalized_eigh
from tsaero.eigen.deflated import complement_solve
from tsaero.eigen.study import fd_directional

#: the finite differences of the assembled problem (the "x_factored" kind is primitive_accuracy.py's)
FD_KINDS = ("x_float64", "x_extended", "matrix_extended")

STEPS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)


def onenorm_cond(A, solve, solve_T):
    """||A||_1 ||A^{-1}||_1, the inverse's norm estimated from solves (Higham-Tisseur block estimator)."""
    n = A.shape[0]
    inv = spla.LinearOperator((n, n), matvec=solve, rmatvec=solve_T, matmat=solve,
                              rmatmat=solve_T, dtype=float)
    return float(spla.onenormest(A) * spla.onenormest(inv))


def _scale(v, d):
    """diag(d) v for a vector or a block of vectors."""
    return v * (d[:, None] if np.ndim(v) == 2 else d)


def conditions(cache, lam_all, Phi_all, i):
    """(cond_1 of the equilibrated bordered J' that the present solver factorizes, of the K^{-1}-premultiplied
    system P = diag(K^{-1}, 1) J, and the exact condition number of the deflated operator in the M inner product)
    for eigenpair i (0-based), r = len(lam_all) - 1 modes held."""
    lam_i, phi_i = lam_all[i], Phi_all[:, i]
    b = cache.bordered(lam_i, phi_i)
    Jp = sp.csc_matrix(b.matrix)  # J' = R^{-1} J C^{-1}, R = diag(1.., 2), C = diag(1.., 1/lambda)
    c_present = onenorm_cond(Jp, lambda v: b._solve(v, False), lambda v: b._solve(v, True))
    n = cache.n
    R = np.r_[np.ones(n), 2.0]
    C = np.r_[np.ones(n), 1.0 / lam_i]
    J = sp.csc_matrix(sp.diags(R) @ Jp @ sp.diags(C))  # the matrix of eq. (5.16) as written

    def d_inv(v):  # diag(K, 1) v
        return np.concatenate([cache.K @ v[:n], v[n:]], axis=0)

    def d_apply(v):  # diag(K^{-1}, 1) v
        return np.concatenate([cache.K_solve(v[:n]), v[n:]], axis=0)

    def mv(v):
        return d_apply(J @ np.asarray(v, dtype=float))

    def rmv(v):
        return J.T @ d_apply(np.asarray(v, dtype=float))

    def solve_P(v):  # P^{-1} = C^{-1} J'^{-1} R^{-1} diag(K, 1)
        return _scale(b._solve(_scale(d_inv(np.asarray(v, dtype=float)), 1 / R), False), 1 / C)

    def solve_PT(v):  # P^{-T} = diag(K, 1) R^{-1} J'^{-T} C^{-1}
        return d_inv(_scale(b._solve(_scale(np.asarray(v, dtype=float), 1 / C), True), 1 / R))

    P = spla.LinearOperator((n + 1, n + 1), matvec=mv, rmatvec=rmv, matmat=mv, rmatmat=rmv, dtype=float)
    inv = spla.LinearOperator((n + 1, n + 1), matvec=solve_P, rmatvec=solve_PT, matmat=solve_P,
                              rmatmat=solve_PT, dtype=float)
    c_pre = float(spla.onenormest(P) * spla.onenormest(inv))
    r = len(lam_all) - 1
    c_defl = float(lam_i / (lam_i - lam_all[r]))
    return c_present, c_pre, c_defl


def study(n_elements, r, rng):
    beam = CantileverBeam(n_elements=n_elements)
    x0 = beam.x0()
    n = beam.n_dof
    M, K = beam.matrices(x0, sparse=True)
    cache = FactorCache(M, K)
    lam_all, Phi_all = generalized_eigh(M, K, r + 1, cache=cache)
    lam, Phi = lam_all[:r], Phi_all[:, :r]
    row = {"n": n, "r": r}
    for i in (0, r - 1):
        cp, cpre, cd = conditions(cache, lam_all, Phi_all, i)
        row[f"cond_bordered_mode{i + 1}"] = cp
        row[f"cond_Kinv_bordered_mode{i + 1}"] = cpre
        row[f"cond_deflated_mode{i + 1}"] = cd
    lb = rng.standard_normal(r) / lam[0]
    Pb = rng.standard_normal((n, r))
    _, info = complement_solve(cache, lam, Phi, Pb)
    row["cg_iterations"] = info["iterations"]
    row["cg_residual"] = info["residual"]
    dM, dK = beam.sensitivities(x0)
    xdot = rng.standard_normal(beam.n_x) * x0
    Md, Kd = dM.apply(xdot), dK.apply(xdot)
    proj = {}
    for form in ("bordered", "deflated"):
        c = FactorCache(M, K)
        t = time.perf_counter()
        Mb, Kb = eigh_vjp(M, K, lam, Phi, lb, Pb, "adjoint", cache=c, form=form)
        row[f"t_adjoint_{form}_s"] = time.perf_counter() - t
        adj = Mb.inner(Md) + Kb.inner(Kd)
        ld, Pd = eigh_jvp(M, K, lam, Phi, Md, Kd, "direct", cache=c, form=form)
        direct = lb @ ld + np.sum(Pb * Pd)
        proj[form] = adj
        row[f"adjoint_vs_direct_{form}"] = abs(adj - direct) / abs(direct)
        # eigenvalue seeds only: the adjoint reduces to the closed form, FD is the better judge
        Mv, Kv = eigh_vjp(M, K, lam, Phi, lb, None, "adjoint", cache=c, form=form)
        proj[form + "_eigval"] = Mv.inner(Md) + Kv.inner(Kd)
    row["bordered_vs_deflated"] = abs(proj["bordered"] - proj["deflated"]) / abs(proj["deflated"])

    # FD along xdot, central, best step (tsaero.eigen.study.fd_directional for the three kinds)
    for kind, seeds in (("", (lb, Pb)), ("_eigval", (lb, np.zeros_like(Pb)))):
        for fd_kind in FD_KINDS:
            fds = fd_directional(beam, r, *seeds, Phi, xdot, STEPS, kind=fd_kind)
            for form in ("bordered", "deflated"):
                errs = {h: abs(fd - proj[form + kind]) / abs(fd) for h, fd in fds.items()}
                h_best = min(errs, key=errs.get)
                row[f"fd_{fd_kind}_best{kind}_{form}"] = errs[h_best]
                row[f"fd_{fd_kind}_best_step{kind}_{form}"] = h_best
    print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    ap.add_argument("--quick", action="store_true", help="n = 80 and 400 only")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(0)
    sizes = (40, 200) if args.quick else (40, 200, 1000, 5000)
    rows = [study(ne, 10, rng) for ne in sizes]
    import csv

    with open(os.path.join(args.out, "conditioning.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    with open(os.path.join(args.out, "conditioning.json"), "w") as fh:
        json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
