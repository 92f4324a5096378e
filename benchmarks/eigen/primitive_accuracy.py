"""jax_generalized_eigh on the 2000-DOF beam: jvp (direct, eq. (B.10)) vs vjp (adjoint, eq. (5.16)) along random
height directions, for K as nodal COO values (SparseMatrix) and as G^T diag(d) G (FactoredMatrix); and the
adjoint of the factored form against central finite differences of the same problem ("x_factored":
tsaero.eigen.study.fd_directional, float64, host eigensolve converged well below the FD noise), best step of
plain central differences and of their Richardson extrapolation.

J = <lam_bar, lam> + <Phi_bar, Phi> with lam_bar ~ N(0, 1) / lam_1, Phi_bar ~ N(0, 1), xdot ~ N(0, 1) x0 per
element, all from default_rng(seed).

Run:  .venv/bin/python benchmarks/eigen/primitive_accuracy.py [--seeds 6] [--no-fd]
Prints one line per seed and storage form.
"""
from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import tsaero  # noqa: F401
from tsaero.eigen import CantileverBeam, jax_generalized_eigh
from tsaero.eigen.study import fd_directional, richardson

STEPS = tuple(sorted({c * 10.0 ** -k for k in range(2, 6) for c in (1.0, 3.0)}
                     | {0.5 * c * 10.0 ** -k for k in range(2, 6) for c in (1.0, 3.0)}, reverse=True))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--n-elements", type=int, default=1000, dest="n_elements")
    ap.add_argument("--no-fd", action="store_true", dest="no_fd")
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
            line = (f"n={beam.n_dof} K={'factored' if factored else 'COO':8s} seed={seed} "
                    f"jvp-vs-vjp={abs(fwd - rev) / abs(fwd):.2e}")
            if factored and not args.no_fd:
                fds = fd_directional(beam, r, np.asarray(lb), np.asarray(Pb), np.asarray(Phi), xdot, STEPS,
                                     kind="x_factored")
                err = {h: abs(v - rev) / abs(rev) for h, v in fds.items()}
                rich = {h: abs(v - rev) / abs(rev) for h, v in richardson(fds).items()}
                hc, hr = min(err, key=err.get), min(rich, key=rich.get)
                line += (f" vjp-vs-FD(central, best step {hc:.1e})={err[hc]:.2e}"
                         f" vjp-vs-FD(Richardson, best step {hr:.1e})={rich[hr]:.2e}")
            print(line, flush=True)


if __name__ == "__main__":
    main()
