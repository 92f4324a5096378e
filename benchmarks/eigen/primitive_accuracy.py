"""jax_generalized_eigh on the 2000-DOF beam: jvp (direct, eq. (B.10)) vs vjp (adjoint, eq. (5.16)) along random
height directions, for K as nodal COO values (SparseMatrix) and as G^T diag(d) G (FactoredMatrix); and the
adjoint against an extended-precision central FD (tsaero.eigen.study.fd_directional, best step).

Run:  .venv/bin/python benchmarks/eigen/primitive_accuracy.py [--seeds 4]
Prints one line per seed and storage form.
"""
from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, jax_generalized_eigh
from tsaero.eigen.study import fd_directional

STEPS = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--n-elements", type=int, default=1000, dest="n_elements")
    args = ap.parse_args(argv)
    beam = CantileverBeam(n_elements=args.n_elements)
    r = 10
    x0 = beam.x0()
    for factored in (False, True):
        def f(x):
            M, K = beam.matrices_jax(x, sparse=True, factored=factored)
            return jax_generalized_eigh(M, K, r, "adjoint")

        jvp = jax.jit(lambda x, xd: jax.jvp(f, (x,), (xd,)))
        vjp = jax.jit(lambda x, lb, pb: jax.vjp(f, x)[1]((lb, pb))[0])
        for seed in range(args.seeds):
            rng = np.random.default_rng(seed)
            xdot = rng.standard_normal(beam.n_x) * x0
            (lam, Phi), (ld, Pd) = jvp(x0, jnp.asarray(xdot))
            lb = rng.standard_normal(r) / lam[0]
            Pb = rng.standard_normal(Phi.shape)
            g = vjp(x0, jnp.asarray(lb), jnp.asarray(Pb))
            fwd = float(lb @ ld + jnp.sum(Pb * Pd))
            rev = float(g @ xdot)
            fds = fd_directional(beam, r, lb, Pb, np.asarray(Phi), xdot, STEPS)
            fd_err = min(abs(fd - rev) / abs(fd) for fd in fds.values())
            print(f"n={beam.n_dof} K={'factored' if factored else 'COO':8s} seed={seed} "
                  f"jvp-vs-vjp={abs(fwd - rev) / abs(fwd):.2e} vjp-vs-FD(extended, best step)={fd_err:.2e}",
                  flush=True)


if __name__ == "__main__":
    main()
