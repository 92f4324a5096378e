"""The wing's scalable preconditioner pieces, its problem definition, the 3-D .vts writer, and `tsaero steady
--wing` end to end on the tiny grid."""
import base64
import json
import re
import struct

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp

from tsaero.io import write_vts
from tsaero.problem import WingProblemDefinition
from tsaero.solvers.jacobian import schwarz_factorization, slab_partition, structured_colouring


def star_matrix(cells, nvar, seed=0, diag=8.0):
    pat = structured_colouring(nvar, *cells)
    rng = np.random.default_rng(seed)
    m = nvar * int(np.prod(cells))
    return sp.csc_matrix((rng.standard_normal(pat.rows.size), (pat.rows, pat.cols)), shape=(m, m)) + sp.diags(
        np.full(m, diag))


def test_slab_partition_owns_every_cell_once():
    cells = (6, 4, 7)
    parts = slab_partition(cells, 2, 3, 1)
    owned = np.concatenate([c[o] for c, o in parts])
    assert np.array_equal(np.sort(owned), np.arange(np.prod(cells)))
    assert [len(c) // 24 for c, _ in parts] == [4, 5, 2]  # layers 0–3, 2–6 … clipped at the ends
    with pytest.raises(ValueError, match="slab axis"):
        slab_partition(cells, 0, 2, 1)
    with pytest.raises(ValueError, match="slab width"):
        slab_partition(cells, 2, 0, 1)


def test_schwarz_is_exact_with_one_slab_and_its_transpose_is_exact():
    cells, nvar = (6, 4, 7), 3
    A = star_matrix(cells, nvar)
    rng = np.random.default_rng(1)
    v, u = rng.standard_normal(A.shape[0]), rng.standard_normal(A.shape[0])
    solve, _ = schwarz_factorization(cells, nvar, axis=2, width=7, overlap=0)(A)
    np.testing.assert_allclose(A @ solve(v), v, atol=1e-12)
    for width, overlap, sweeps in ((2, 1, 1), (3, 2, 3)):
        solve, _ = schwarz_factorization(cells, nvar, axis=2, width=width, overlap=overlap, sweeps=sweeps)(A)
        assert abs(u @ solve(v) - solve(u, "T") @ v) < 1e-12 * abs(u @ solve(v))
    # more sweeps: a better inverse of the coupled matrix
    err = [np.linalg.norm(A @ schwarz_factorization(cells, nvar, axis=2, width=2, overlap=1, sweeps=s)(A)[0](v) - v)
           for s in (1, 3)]
    assert err[1] < 0.1 * err[0]
    with pytest.raises(ValueError, match="schwarz sweeps"):
        schwarz_factorization(cells, nvar, sweeps=0)


def test_schwarz_of_a_complex_frequency_system_and_in_single_precision():
    """A frequency system J + iλ·diag is complex: its "T" and "H" solves differ, each the exact transpose of the
    forward one; single-precision slab factors give a preconditioner within float32 round-off of the double one."""
    cells, nvar = (6, 4, 7), 3
    A = (star_matrix(cells, nvar) + 1j * sp.diags(np.linspace(1.0, 3.0, 6 * 4 * 7 * nvar))).tocsc()
    rng = np.random.default_rng(2)
    v = rng.standard_normal(A.shape[0]) + 1j * rng.standard_normal(A.shape[0])
    u = rng.standard_normal(A.shape[0]) + 1j * rng.standard_normal(A.shape[0])
    solve, _ = schwarz_factorization(cells, nvar, axis=2, width=2, overlap=1, sweeps=3)(A)
    assert abs(u @ solve(v) - solve(u, "T") @ v) < 1e-12 * abs(u @ solve(v))
    assert abs(np.vdot(u, solve(v)) - np.vdot(solve(u, "H"), v)) < 1e-12 * abs(np.vdot(u, solve(v)))
    exact, _ = schwarz_factorization(cells, nvar, axis=2, width=7, overlap=0)(A)
    single, _ = schwarz_factorization(cells, nvar, axis=2, width=7, overlap=0, precision="single")(A)
    x = single(v)
    assert x.dtype == np.complex128
    assert 1e-12 < np.linalg.norm(x - exact(v)) / np.linalg.norm(exact(v)) < 1e-4  # float32 factors, not float64
    with pytest.raises(ValueError, match="precision"):
        schwarz_factorization(cells, nvar, precision="half")


def test_multiplicative_schwarz_is_exact_transposed_and_beats_more_additive_sweeps():
    """Symmetric multiplicative Schwarz: exact with one slab; its "T" (real) and "H" (complex) solves are the exact
    transposes; on an M-matrix one symmetric sweep (two slab solves per slab) leaves less error than three
    additive sweeps."""
    cells, nvar = (6, 4, 7), 3
    rng = np.random.default_rng(3)
    for A in (star_matrix(cells, nvar), (star_matrix(cells, nvar) + 1j * sp.diags(np.linspace(1.0, 3.0, 504))).tocsc()):
        v = rng.standard_normal(A.shape[0]) + (1j * rng.standard_normal(A.shape[0]) if np.iscomplexobj(A.data) else 0)
        u = rng.standard_normal(A.shape[0]) + (1j * rng.standard_normal(A.shape[0]) if np.iscomplexobj(A.data) else 0)
        one, _ = schwarz_factorization(cells, nvar, axis=2, width=7, overlap=0, multiplicative=True)(A)
        np.testing.assert_allclose(A @ one(v), v, atol=1e-12)
        for width, overlap, sweeps in ((1, 0, 1), (2, 1, 2)):
            solve, _ = schwarz_factorization(cells, nvar, axis=2, width=width, overlap=overlap, sweeps=sweeps,
                                             multiplicative=True)(A)
            assert abs(u @ solve(v) - solve(u, "T") @ v) < 1e-12 * abs(u @ solve(v))
            if np.iscomplexobj(A.data):
                assert abs(np.vdot(u, solve(v)) - np.vdot(solve(u, "H"), v)) < 1e-12 * abs(np.vdot(u, solve(v)))
    # on an M-matrix (a diffusion-like stencil, weakly diagonally dominant) Gauss–Seidel beats Jacobi
    # (Stein–Rosenberg), slab by slab as well
    pat = structured_colouring(nvar, *cells)
    off = sp.csr_matrix((-rng.uniform(0.5, 1.0, pat.rows.size), (pat.rows, pat.cols)), shape=(504, 504))
    off.setdiag(0.0)
    A = (off + sp.diags(1.05 * np.asarray(abs(off).sum(axis=1)).ravel())).tocsc()
    v = rng.standard_normal(504)
    err = [np.linalg.norm(A @ schwarz_factorization(cells, nvar, axis=2, width=1, overlap=0, sweeps=s,
                                                    multiplicative=m)(A)[0](v) - v) for s, m in ((3, False), (1, True))]
    assert err[1] < err[0]  # with two thirds of the slab solves


def test_wing_problem_definition_names_the_field():
    d = WingProblemDefinition("ONERA-M6", 0.8395, "tiny", 3.06)
    flow = d.time_spectral(1)
    assert flow.shape == (1, 5, 24, 16, 6) and flow.grid.wing.name == "onera-m6"
    assert np.isclose(flow.cond.alpha_inf, np.radians(3.06))
    for kw, field in ((dict(wing="b747"), "wing"), (dict(mesh="huge"), "mesh"), (dict(mach=-0.1), "mach"),
                      (dict(alpha_deg=45.0), "alpha_deg"), (dict(moment_ref=(0.0, 0.0)), "moment_ref")):
        args = dict(wing="onera-m6", mach=0.8, mesh="tiny", alpha_deg=0.0) | kw
        with pytest.raises(ValueError, match=field):
            WingProblemDefinition(**args)


def read_vts(path):
    """(extent, points (npts, 3), {name: cell array}) of a file written by `write_vts`."""
    text = open(path).read()
    ext = [int(x) for x in re.search(r'WholeExtent="([^"]+)"', text).group(1).split()]

    def decode(b):
        raw = base64.b64decode(b)
        (n,) = struct.unpack("<Q", raw[:8])
        return np.frombuffer(raw[8:8 + n], dtype="<f8")

    pts = decode(re.search(r"<Points><DataArray[^>]*>\s*(\S+)\s*</DataArray>", text).group(1)).reshape(-1, 3)
    cells = {m.group(1): (int(m.group(2)), decode(m.group(3))) for m in
             re.finditer(r'<DataArray type="Float64" Name="(\w+)" NumberOfComponents="(\d+)" format="binary">'
                         r'\s*(\S+)\s*</DataArray>', text)}
    return ext, pts, cells


def test_write_vts_3d_closes_the_seam_and_orders_i_fastest(tmp_path):
    ni, nj, nk = 4, 2, 3
    i, j, k = np.meshgrid(np.arange(ni), np.arange(nj + 1), np.arange(nk + 1), indexing="ij")
    nodes = np.stack([i, j, k], -1).astype(float)
    field = np.arange(ni * nj * nk, dtype=float).reshape(ni, nj, nk)
    write_vts(tmp_path / "g.vts", nodes, dict(f=field, vec=np.stack([field, -field, 0 * field], -1)))
    ext, pts, cells = read_vts(tmp_path / "g.vts")
    assert ext == [0, ni, 0, nj, 0, nk]
    pts = pts.reshape(nk + 1, nj + 1, ni + 1, 3)
    np.testing.assert_array_equal(pts[..., :ni, :], np.transpose(nodes, (2, 1, 0, 3)))
    np.testing.assert_array_equal(pts[..., ni, :], pts[..., 0, :])  # the seam closed
    np.testing.assert_array_equal(cells["f"][1].reshape(nk, nj, ni), np.transpose(field, (2, 1, 0)))
    assert cells["vec"][0] == 3
    with pytest.raises(ValueError, match="nodes"):
        write_vts(tmp_path / "bad.vts", np.zeros((4, 3, 3)), {})


@pytest.mark.slow
def test_cli_steady_wing_tiny_end_to_end(tmp_path):
    """`tsaero steady --wing onera-m6 --mesh tiny` converges ten orders, and what it writes agrees with itself:
    the summary's C_L is the loads of the state rebuilt from flow.vts and the integral of the sectional lift; the
    C_p file has the seven span stations of the experiment (about 1 min, mostly compiling)."""
    from tsaero import cli
    from tsaero.flow.wing import steady_wing_motion

    out = tmp_path / "m6"
    rc = cli.main(["steady", "--wing", "onera-m6", "--mach", "0.8395", "--alpha", "3.06", "--mesh", "tiny",
                   "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["converged"] and s["orders_of_reduction"] >= 10
    assert s["published"]["CL"] == 0.2865 and s["comparison"][0]["thesis"] == 0.2865
    # the state from the .vts (primitive fields) → conservative → loads
    flow = WingProblemDefinition("onera-m6", 0.8395, "tiny", 3.06).time_spectral(1)
    g = flow.grid
    ext, pts, cells = read_vts(out / "flow.vts")
    assert ext == [0, g.ni, 0, g.nj, 0, g.nk]
    shape = (g.nk, g.nj, g.ni)
    rho = cells["density"][1].reshape(shape)
    vel = cells["velocity"][1].reshape(*shape, 3)
    p = cells["pressure"][1].reshape(shape)
    E = p / (flow.cond.gamma - 1) + 0.5 * rho * (vel**2).sum(-1)
    q = np.stack([rho, *(rho * vel[..., m] for m in range(3)), E]).transpose(0, 3, 2, 1)[None]
    loads = np.asarray(flow.loads(jnp.asarray(q), steady_wing_motion(g)))[0]
    np.testing.assert_allclose(loads, [s["CL"], s["CD"], s["CM"]], rtol=1e-10)
    assert 0.2 < s["CL"] < 0.35
    sec = np.genfromtxt(out / "sectional_loads.csv", delimiter=",", names=True, dtype=None, encoding=None)
    pf = g.wing.planform
    assert np.isclose((sec["cl"] * sec["chord"] * sec["dy"]).sum() / pf.area, s["CL"], rtol=1e-10)
    cp = np.genfromtxt(out / "cp_stations.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert sorted(set(np.round(cp["station_eta"], 2))) == [0.2, 0.44, 0.65, 0.8, 0.9, 0.96, 0.99]
    # the loads monitored at each Newton step: the last is the converged state's
    hist = np.genfromtxt(out / "residual_history.csv", delimiter=",", names=True)
    assert np.isclose(hist["CL"][-1], s["CL"], rtol=1e-12) and np.isclose(s["CL_history"][-1], s["CL"], rtol=1e-12)
    assert len(cp) == 7 * g.ni and set(cp["surface"]) == {"upper", "lower"}
    inboard = cp["station_eta"] <= 0.9  # local chord fractions (at 0.96 and 0.99 the tiny grid's layers reach the cap)
    assert cp["x_over_c"][inboard].min() > -0.01 and cp["x_over_c"][inboard].max() < 1.01
    assert (out / "cp_stations.png").stat().st_size > 10_000 and (out / "wall_cp.csv").exists()


def test_lattice_colouring_is_exact_with_eight_colours():
    """The 8-colour (i + 2j + 3k) mod 8 colouring assembles the same Jacobian as a jvp, with 8·nvar seeds."""
    import jax

    from tsaero.solvers.jacobian import StructuredJacobian

    shape = (2, 3, 8, 4, 5)

    def f(q):
        lap = jnp.roll(q, 1, 2) + jnp.roll(q, -1, 2) - 2 * q
        pad_j = jnp.pad(q, ((0, 0), (0, 0), (0, 0), (1, 1), (0, 0)))
        pad_k = jnp.pad(q, ((0, 0), (0, 0), (0, 0), (0, 0), (1, 1)))
        lap = lap + pad_j[:, :, :, 2:] - pad_j[:, :, :, :-2] + 3.0 * pad_k[..., :-2] * pad_k[..., 2:]
        return jnp.sin(q[:, ::-1]) * q + lap * q[:, :1] ** 2

    q = jnp.asarray(np.random.default_rng(0).uniform(0.5, 1.5, shape))
    v = np.random.default_rng(1).standard_normal(shape)
    jac = StructuredJacobian(f, shape, seed_batch=7, colouring="lattice")
    assert jac.pattern.n_seeds == 8 * 3
    mats = jac.matrices(q)
    jv = np.asarray(jax.jvp(f, (q,), (jnp.asarray(v),))[1])
    Jv = np.stack([mats[k] @ v[k].reshape(-1) for k in range(shape[0])]).reshape(shape)
    np.testing.assert_allclose(Jv, jv, rtol=1e-13, atol=1e-13)
    with pytest.raises(ValueError, match="colouring"):
        StructuredJacobian(f, (1, 3, 6, 4, 5), colouring="lattice")


@pytest.mark.parametrize("ni, colours", [(10, 5), (12, 6), (14, 7), (16, 8)])
def test_2d_lattice_colouring_is_exact(ni, colours):
    """The 2-D (i + 2j) mod m colouring (m the smallest of 5 … 8 dividing ni) assembles the jvp's Jacobian of an
    i-periodic star-stencil residual exactly, with m·nvar seeds."""
    import jax

    from tsaero.solvers.jacobian import StructuredJacobian

    shape = (2, 3, ni, 5)

    def f(q):
        lap = jnp.roll(q, 1, 2) * jnp.roll(q, -1, 2) - 2 * q
        pad_j = jnp.pad(q, ((0, 0), (0, 0), (0, 0), (1, 1)))
        return jnp.sin(q[:, ::-1]) * q + lap * q[:, :1] ** 2 + pad_j[..., 2:] - 3.0 * pad_j[..., :-2] ** 2

    q = jnp.asarray(np.random.default_rng(0).uniform(0.5, 1.5, shape))
    v = np.random.default_rng(1).standard_normal(shape)
    jac = StructuredJacobian(f, shape, colouring="lattice")
    assert jac.pattern.n_seeds == colours * 3
    mats = jac.matrices(q)
    jv = np.asarray(jax.jvp(f, (q,), (jnp.asarray(v),))[1])
    Jv = np.stack([mats[k] @ v[k].reshape(-1) for k in range(shape[0])]).reshape(shape)
    np.testing.assert_allclose(Jv, jv, rtol=1e-13, atol=1e-13)
    with pytest.raises(ValueError, match="colouring"):
        StructuredJacobian(f, (1, 3, 11, 5), colouring="lattice")
