"""Cantilever Euler-Bernoulli beam FEM of thesis §5.5.1 / Table 5.1.

Defaults: l = 1 m, w = h = 0.01 m, 40 elements, E = 200 GPa, rho = 8000 kg/m^3; two DOFs
(deflection w, rotation theta) per node; node 0 clamped, so n = 2 * n_elements (80).
Design variables x are element heights, optionally grouped: with ``n_design`` = n_x <
n_elements, element e takes the height x[(e * n_x) // n_elements].

M(x), K(x) come from the cubic Hermite element matrices
  K_e = E I / L^3 k_hat(L), I = w h^3 / 12;   M_e = rho A L / 420 m_hat(L), A = w h,
so dK_e/dh = (E w h^2 / 4) / L^3 k_hat and dM_e/dh = rho w L / 420 m_hat, delivered as
:class:`~tsaero.eigen.lowrank.ElementSensitivity` for the contraction of eq. (5.18).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .lowrank import ElementSensitivity


def _k_hat(L: float) -> np.ndarray:
    return np.array(
        [[12.0, 6 * L, -12.0, 6 * L],
         [6 * L, 4 * L**2, -6 * L, 2 * L**2],
         [-12.0, -6 * L, 12.0, -6 * L],
         [6 * L, 2 * L**2, -6 * L, 4 * L**2]]
    )


def _m_hat(L: float) -> np.ndarray:
    return np.array(
        [[156.0, 22 * L, 54.0, -13 * L],
         [22 * L, 4 * L**2, 13 * L, -3 * L**2],
         [54.0, 13 * L, 156.0, -22 * L],
         [-13 * L, -3 * L**2, -22 * L, 4 * L**2]]
    )


@dataclass(frozen=True)
class CantileverBeam:
    """Clamped-free Euler-Bernoulli beam (Table 5.1) with element heights as design variables."""

    length: float = 1.0
    width: float = 0.01
    height: float = 0.01
    n_elements: int = 40
    E: float = 200e9
    rho: float = 8000.0
    n_design: int | None = None

    def __post_init__(self):
        for name in ("length", "width", "height", "E", "rho"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number in (0, inf), got {v!r}")
        if not (isinstance(self.n_elements, (int, np.integer)) and self.n_elements >= 1):
            raise ValueError(f"n_elements must be an integer >= 1, got {self.n_elements!r}")
        if self.n_design is not None and not (
            isinstance(self.n_design, (int, np.integer)) and 1 <= self.n_design <= self.n_elements
        ):
            raise ValueError(
                f"n_design must be an integer in [1, n_elements={self.n_elements}], got {self.n_design!r}"
            )

    # -- sizes and maps ------------------------------------------------------------------
    @property
    def n_dof(self) -> int:
        return 2 * self.n_elements

    @property
    def n_x(self) -> int:
        return self.n_elements if self.n_design is None else int(self.n_design)

    @property
    def element_length(self) -> float:
        return self.length / self.n_elements

    def element_var(self) -> np.ndarray:
        """Design-variable index of each element."""
        e = np.arange(self.n_elements)
        return (e * self.n_x) // self.n_elements

    def element_dofs(self) -> np.ndarray:
        """(n_elements, 4) global DOFs [w_a, theta_a, w_b, theta_b]; -1 = clamped."""
        e = np.arange(self.n_elements)
        dofs = np.stack([2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1], axis=1)
        dofs[dofs < 0] = -1  # node 0 is clamped
        return dofs

    def x0(self) -> np.ndarray:
        return np.full(self.n_x, self.height)

    def _check_x(self, x) -> np.ndarray:
        x = self.x0() if x is None else np.asarray(x, dtype=float)
        if x.shape != (self.n_x,):
            raise ValueError(f"x (element heights) must have shape ({self.n_x},), got {x.shape}")
        if not np.all(np.isfinite(x) & (x > 0)):
            raise ValueError("x (element heights) must be finite and in (0, inf)")
        return x

    # -- assembly ------------------------------------------------------------------------
    def element_matrices(self, x=None) -> tuple[np.ndarray, np.ndarray]:
        x = self._check_x(x)
        h = x[self.element_var()]
        L = self.element_length
        ke = self.E * self.width * h**3 / 12.0 / L**3
        me = self.rho * self.width * h * L / 420.0
        return me[:, None, None] * _m_hat(L), ke[:, None, None] * _k_hat(L)

    def _assemble(self, Ae: np.ndarray, sparse: bool):
        dofs = self.element_dofs()
        rows = np.repeat(dofs, 4, axis=1).reshape(-1, 4, 4)
        cols = np.tile(dofs, (1, 4)).reshape(-1, 4, 4)
        keep = (rows >= 0) & (cols >= 0)
        n = self.n_dof
        A = sp.csr_matrix((Ae[keep], (rows[keep], cols[keep])), shape=(n, n))
        A = 0.5 * (A + A.T)  # exact symmetry against round-off in the sum
        return A if sparse else A.toarray()

    def matrices(self, x=None, sparse: bool = False):
        """(M, K) at heights x: dense arrays, or CSR matrices with ``sparse=True``."""
        Me, Ke = self.element_matrices(x)
        return self._assemble(Me, sparse), self._assemble(Ke, sparse)

    def sensitivities(self, x=None) -> tuple[ElementSensitivity, ElementSensitivity]:
        """(dM/dx, dK/dx) as element contributions."""
        x = self._check_x(x)
        var = self.element_var()
        h = x[var]
        L = self.element_length
        dme = self.rho * self.width * L / 420.0 * np.ones_like(h)
        dke = self.E * self.width * h**2 / 4.0 / L**3
        dofs = self.element_dofs()
        dM = ElementSensitivity(var, dofs, dme[:, None, None] * _m_hat(L), self.n_x, self.n_dof)
        dK = ElementSensitivity(var, dofs, dke[:, None, None] * _k_hat(L), self.n_x, self.n_dof)
        return dM, dK

    def pattern(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(keep, rows, cols) of the element entries that survive the clamp: ``Ae[keep]`` are the COO values of
        the assembled matrix at (rows, cols) (duplicates add)."""
        dofs = self.element_dofs()
        rows = np.repeat(dofs, 4, axis=1).reshape(-1, 4, 4)
        cols = np.tile(dofs, (1, 4)).reshape(-1, 4, 4)
        keep = (rows >= 0) & (cols >= 0)
        return keep, rows[keep], cols[keep]

    def strain_operator(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(g_rows, g_cols, g_data) with k_hat(L) = C^T C per element, so K = G^T diag(d) G, G stacking the C of
        every element on its DOFs (two rows per element, clamped DOFs dropped) and d = E I / L^3 of the element
        repeated twice.

        C in closed form: the curvature of the cubic Hermite element is linear along it, so its strain energy
        E I int kappa^2 = E I (L kappa_mean^2 + L (kappa_b - kappa_a)^2 / 12) gives the rows
        [0, -L, 0, L] (L kappa_mean) and sqrt(3) [2, L, -2, L] (the curvature gradient).  Both annihilate the
        two rigid motions exactly; an eigendecomposition of k_hat(L) instead mixes its rigid null space into
        the bending row by ~eps k_hat_11 / L^2, which moved lambda_1 of the 2000-DOF beam by 5e-7."""
        L = self.element_length
        r3 = np.sqrt(3.0)
        C = np.array([[0.0, -L, 0.0, L], [2.0 * r3, r3 * L, -2.0 * r3, r3 * L]])
        dofs = self.element_dofs()
        ne = self.n_elements
        rows = np.repeat(2 * np.arange(ne)[:, None] + np.arange(2)[None, :], 4, axis=1).reshape(ne, 2, 4)
        cols = np.broadcast_to(dofs[:, None, :], (ne, 2, 4))
        data = np.broadcast_to(C[None], (ne, 2, 4))
        keep = (cols >= 0) & (data != 0.0)
        return rows[keep], cols[keep], data[keep]

    def stiffness_factors(self, x=None):
        """(G, d) with K = G^T diag(d) G (:meth:`strain_operator` as CSR, d = E I / L^3 per element, twice), for
        ``FactorCache(M, K, K_factors=(G, d))``: the host solves of the factored K that a FactoredMatrix from
        ``matrices_jax(x, factored=True)`` gets."""
        x = self._check_x(x)
        g_rows, g_cols, g_data = self.strain_operator()
        G = sp.csr_matrix((g_data, (g_rows, g_cols)), shape=(2 * self.n_elements, self.n_dof))
        h = x[self.element_var()]
        return G, np.repeat(self.E * self.width * h**3 / 12.0 / self.element_length**3, 2)

    def matrices_jax(self, x, sparse: bool = False, factored: bool = False):
        """(M, K) as JAX values differentiable in x (for :func:`jax_generalized_eigh`): dense arrays, or with
        ``sparse=True`` two :class:`~tsaero.eigen.jax_wrap.SparseMatrix` on the element pattern (O(n) memory);
        ``factored=True`` (implies sparse) gives K as a :class:`~tsaero.eigen.jax_wrap.FactoredMatrix`
        G^T diag(E I / L^3) G (:meth:`strain_operator`), whose derivative contractions avoid the nodal-force
        cancellation of the long beams."""
        import jax.numpy as jnp

        x = jnp.asarray(x)
        h = x[self.element_var()]
        L = self.element_length
        ke = self.E * self.width * h**3 / 12.0 / L**3
        me = self.rho * self.width * h * L / 420.0
        Ke = ke[:, None, None] * jnp.asarray(_k_hat(L))
        Me = me[:, None, None] * jnp.asarray(_m_hat(L))
        n = self.n_dof
        if factored:
            from .jax_wrap import FactoredMatrix, SparseMatrix

            keep, rows, cols = self.pattern()
            M = SparseMatrix(Me[keep], jnp.asarray(rows, jnp.int32), jnp.asarray(cols, jnp.int32), n)
            g_rows, g_cols, g_data = self.strain_operator()
            d = jnp.repeat(ke, 2)
            return M, FactoredMatrix(d, jnp.asarray(g_data), jnp.asarray(g_rows, jnp.int32),
                                     jnp.asarray(g_cols, jnp.int32), 2 * self.n_elements, n)
        if sparse:
            from .jax_wrap import SparseMatrix

            keep, rows, cols = self.pattern()
            rows, cols = jnp.asarray(rows, jnp.int32), jnp.asarray(cols, jnp.int32)
            return SparseMatrix(Me[keep], rows, cols, n), SparseMatrix(Ke[keep], rows, cols, n)
        dofs = self.element_dofs()
        idx = np.where(dofs < 0, n, dofs)  # scatter clamped DOFs into a dropped row/col
        r = np.repeat(idx, 4, axis=1).reshape(-1, 4, 4)
        c = np.tile(idx, (1, 4)).reshape(-1, 4, 4)
        Mf = jnp.zeros((n + 1, n + 1)).at[r, c].add(Me)[:n, :n]
        Kf = jnp.zeros((n + 1, n + 1)).at[r, c].add(Ke)[:n, :n]
        return 0.5 * (Mf + Mf.T), 0.5 * (Kf + Kf.T)
