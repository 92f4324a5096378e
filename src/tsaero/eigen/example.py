"""End-to-end design example: element heights -> JAX assembly of M, K -> r eigenpairs -> objective -> jax.grad.

The objective is a frequency-and-mode-shape matching function of the kind a structural design problem uses,

    J(x) = sum_i ((omega_i - omega_i*) / omega_i*)^2 + w sum_i (1 - MAC(phi_i, t_i)),
    omega_i = lambda_i^{-1/2} (eq. (5.2)),  MAC(phi, t) = (phi^T t)^2 / ((phi^T phi)(t^T t)),

with targets (omega*, t) taken from a tapered beam.  MAC is blind to the sign of phi_i, so J is a smooth function
of x whatever sign convention the eigensolver picks.  Its gradient flows through :func:`jax_generalized_eigh`
(eqs. (5.16)-(5.31)); the element sensitivities dM/dx, dK/dx of eq. (5.18) are JAX's own derivative of the
assembly in :meth:`CantileverBeam.matrices_jax`.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .beam import CantileverBeam
from .jax_wrap import jax_generalized_eigh
from .solve import FactorCache, generalized_eigh


def objective_from_modes(lam, Phi, omega_target, shape_target, weight):
    """J of the module docstring from eigenpairs (lam, Phi); pure jnp."""
    omega = 1.0 / jnp.sqrt(lam)
    freq = jnp.sum(((omega - omega_target) / omega_target) ** 2)
    dot = jnp.sum(Phi * shape_target, axis=0)
    mac = dot**2 / (jnp.sum(Phi * Phi, axis=0) * jnp.sum(shape_target * shape_target, axis=0))
    return freq + weight * jnp.sum(1.0 - mac)


@dataclass(frozen=True)
class FrequencyShapeDesign:
    """J(x) for ``beam`` with r modes; targets from the beam with heights x0 * (1 + taper * (s - 1/2)),
    s in [0, 1] along the span, and frequencies scaled by ``omega_scale``.

    ``sparse`` assembles M, K on the element pattern; ``factored`` (with sparse) hands K over as
    G^T diag(E I / L^3) G (:class:`~tsaero.eigen.jax_wrap.FactoredMatrix`), whose eigenpairs and derivative
    contractions are well conditioned in the element rigidities: with nodal COO values the 2000-DOF beam's
    gradient is good to ~1e-7, factored to ~1e-10 (benchmarks/eigen/README.md)."""

    beam: CantileverBeam
    r: int = 10
    method: str = "adjoint"
    sparse: bool = True
    factored: bool = True
    weight: float = 1.0
    taper: float = 0.4
    omega_scale: float = 1.05

    def __post_init__(self):
        if not (isinstance(self.r, (int, np.integer)) and 1 <= self.r < self.beam.n_dof):
            raise ValueError(f"r must be an integer in [1, n-1={self.beam.n_dof - 1}], got {self.r!r}")
        for name in ("weight", "omega_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number in (0, inf), got {v!r}")
        if not (np.isfinite(self.taper) and abs(self.taper) < 2):
            raise ValueError(f"taper must be a finite number in (-2, 2), got {self.taper!r}")

    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """(omega* (r,), t (n, r)) from the tapered beam (host eigensolve)."""
        s = (np.arange(self.beam.n_x) + 0.5) / self.beam.n_x
        xt = self.beam.x0() * (1.0 + self.taper * (s - 0.5))
        M, K = self.beam.matrices(xt, sparse=True)
        cache = FactorCache(M, K, K_factors=self.beam.stiffness_factors(xt))
        lam, Phi = generalized_eigh(M, K, self.r, cache=cache)
        return self.omega_scale / np.sqrt(lam), Phi

    def __call__(self, x, targets=None):
        omega_t, shape_t = self.targets() if targets is None else targets
        M, K = self.beam.matrices_jax(x, sparse=self.sparse, factored=self.sparse and self.factored)
        lam, Phi = jax_generalized_eigh(M, K, self.r, self.method)
        return objective_from_modes(lam, Phi, omega_t, shape_t, self.weight)
