"""The flow-block solvers of tsaero.solvers.jacobian on small random systems: exactness of the circulant–Kronecker
solve, the per-instance corrections converging to the exact inverse, the whole-system LU, exact transposes, single
precision, and the threaded factorizations/solves giving the serial ones' answers."""
import os

import numpy as np
import pytest
import scipy.sparse as sp

from tsaero.solvers import jacobian
from tsaero.solvers.jacobian import (
    block_diagonal_solver,
    circulant_kronecker_solver,
    corrected_circulant_solver,
    sparse_lu,
    time_spectral_lu_solver,
)
from tsaero.timespectral import spectral_derivative_matrix

N, M = 5, 40


def _blocks(rng, spread):
    base = sp.random(M, M, 0.15, random_state=rng) + sp.eye(M) * 4.0
    return [(base + spread * sp.random(M, M, 0.1, random_state=rng)).tocsc() for _ in range(N)]


def _full(mats, mass, C):
    return (sp.block_diag(mats) + sp.kron(sp.csr_matrix(C), sp.diags(mass))).toarray()


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(0)
    C = np.asarray(spectral_derivative_matrix(N, 0.7))
    mass = rng.uniform(0.5, 1.5, M)
    return rng, C, mass


def test_circulant_kronecker_is_exact_for_equal_blocks(problem):
    rng, C, mass = problem
    mats = [_blocks(rng, 0.0)[0]] * N
    v = rng.standard_normal(N * M)
    x = circulant_kronecker_solver(mats[0], mass, C[:, 0])(v)
    assert np.linalg.norm(_full(mats, mass, C) @ x - v) < 1e-12 * np.linalg.norm(v)


def test_corrections_converge_to_the_per_instance_inverse(problem):
    rng, C, mass = problem
    mats = _blocks(rng, 0.5)  # instances that differ: the mean-Jacobian preconditioner is only approximate
    P = _full(mats, mass, C)
    v = rng.standard_normal(N * M)
    errs = [np.linalg.norm(P @ corrected_circulant_solver(mats, mass, C, corrections=c)(v) - v) / np.linalg.norm(v)
            for c in (0, 1, 2, 4, 8)]
    assert errs[0] > 1e-3  # the mean alone misses the instance differences ...
    assert all(b < 0.5 * a for a, b in zip(errs, errs[1:]))  # ... each correction cuts the error (contraction)
    assert errs[-1] < 1e-3 * errs[0]


@pytest.mark.parametrize("corrections", [0, 2])
def test_transposed_apply_is_the_exact_transpose(problem, corrections):
    rng, C, mass = problem
    mats = _blocks(rng, 0.5)
    solve = corrected_circulant_solver(mats, mass, C, corrections=corrections)
    v, w = rng.standard_normal(N * M), rng.standard_normal(N * M)
    lhs, rhs = w @ solve(v), solve(w, "T") @ v
    assert abs(lhs - rhs) < 1e-12 * abs(lhs)


def test_single_precision_factor_solves_to_float32_accuracy(problem):
    rng, _, _ = problem
    A = _blocks(rng, 0.0)[0] + 1j * sp.eye(M)
    v = rng.standard_normal(M) + 1j * rng.standard_normal(M)
    for precision, tol in (("double", 1e-13), ("single", 1e-5)):
        x = sparse_lu(A, precision=precision).solve(v)
        assert x.dtype == np.complex128
        assert np.linalg.norm(A @ x - v) / np.linalg.norm(v) < tol
    with pytest.raises(ValueError, match="precision"):
        sparse_lu(A, precision="half")


@pytest.mark.parametrize("kind", ["circulant", "block-diagonal"])
def test_threaded_solver_matches_the_serial_one(problem, monkeypatch, kind):
    """The frequencies (blocks) factorized and solved in two threads give the one-thread answer, both ways."""
    rng, C, mass = problem
    mats = _blocks(rng, 0.5)
    v = rng.standard_normal(N * M)
    monkeypatch.setattr(jacobian, "THREADED_MIN_UNKNOWNS", 1)  # these 40-unknown blocks would run serially
    out = {}
    for threads in ("1", "2"):
        monkeypatch.setenv("TSAERO_SOLVER_THREADS", threads)
        solve = (circulant_kronecker_solver(mats[0], mass, C[:, 0]) if kind == "circulant"
                 else block_diagonal_solver(mats))
        out[threads] = (solve(v), solve(v, "T"))
    for a, b in zip(out["1"], out["2"]):
        assert np.array_equal(a, b)
    x = out["2"][0]
    P = _full([mats[0]] * N, mass, C) if kind == "circulant" else sp.block_diag(mats).toarray()
    assert np.linalg.norm(P @ x - v) < 1e-12 * np.linalg.norm(v)
    monkeypatch.setenv("TSAERO_SOLVER_THREADS", "0")
    with pytest.raises(ValueError, match="TSAERO_SOLVER_THREADS"):
        block_diagonal_solver(mats)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def test_threaded_factorizations_are_released_in_their_thread(monkeypatch):
    """SciPy's SuperLU frees a factor's memory only in the thread that allocated it: factors made in the solver
    threads and dropped in the main thread leaked (75 MB per preconditioner build on the coarse Thomas grid). A
    factor made in a slot is released by that slot's thread, and 20 threaded builds of a 2-D Laplacian's LU
    (~16 MB of factors each) leave the resident memory where one build left it."""
    import gc
    import threading

    monkeypatch.setenv("TSAERO_SOLVER_THREADS", "2")
    monkeypatch.setattr(jacobian, "THREADED_MIN_UNKNOWNS", 1)
    made, released = {}, {}

    class Probe:
        def __init__(self, k):
            self.k = k
            made[k] = threading.current_thread().name

        def __del__(self):
            released[self.k] = threading.current_thread().name

    out = jacobian.map_independent(lambda k: jacobian.thread_owned(Probe(k)), range(4), 10)
    assert [o.k for o in out] == [0, 1, 2, 3]
    del out
    gc.collect()
    for slot in jacobian._slots(2):  # each slot's queue runs in order: the releases came before this no-op
        slot.submit(lambda: None).result()
    assert released == made and all(name.startswith("tsaero-lu") for name in made.values()), (made, released)
    assert jacobian.thread_owned("on the main thread") == "on the main thread"

    if not os.path.exists("/proc/self/statm"):  # the resident-memory half reads Linux's /proc
        pytest.skip("no /proc/self/statm: the release in the creating thread was checked, the RSS bound not")
    n = 120
    lap1 = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    A = (sp.kron(sp.eye(n), lap1) + sp.kron(lap1, sp.eye(n)) + 0.1 * sp.eye(n * n)).tocsc()

    def build():
        solve = block_diagonal_solver([A, A])
        solve(np.ones(2 * n * n))
        del solve
        gc.collect()
        for slot in jacobian._slots(2):
            slot.submit(lambda: None).result()

    build()
    factor_bytes = 12 * sparse_lu(A).fill_nnz  # 8-byte values and 4-byte indices
    base = _rss_bytes()
    for _ in range(20):
        build()
    assert _rss_bytes() - base < 5 * factor_bytes, (_rss_bytes() - base, factor_bytes)


@pytest.mark.parametrize("ordered", [False, True])
def test_time_spectral_lu_is_the_exact_inverse_of_the_whole_system(problem, ordered):
    """`time_spectral_lu_solver`: one LU of all instances solves P = blockdiag(A_k) + diag(V)(C ⊗ I) exactly with
    each instance's own block and measure (where the mean-block solvers are approximate), transposed too; a
    cell-major ordering (4 unknowns per cell, the cells shuffled) is extended over the instances, same answer."""
    rng, C, mass = problem
    mats = _blocks(rng, 0.5)
    measure = np.stack([mass * (1.0 + 0.1 * k) for k in range(N)])  # a deforming grid: V differs per instance
    P = (sp.block_diag(mats) + sp.diags(measure.reshape(-1)) @ sp.kron(sp.csr_matrix(C), sp.identity(M))).toarray()
    nvar, cells = 4, M // 4
    perm = (np.arange(nvar)[None, :] * cells + rng.permutation(cells)[:, None]).reshape(-1) if ordered else None
    solve = time_spectral_lu_solver(mats, measure, C, nvar, perm)
    v, w = rng.standard_normal(N * M), rng.standard_normal(N * M)
    assert np.linalg.norm(P @ solve(v) - v) < 1e-12 * np.linalg.norm(v)
    assert np.linalg.norm(P.T @ solve(v, "T") - v) < 1e-12 * np.linalg.norm(v)
    mean = corrected_circulant_solver(mats, measure.mean(axis=0), C, corrections=0)
    assert np.linalg.norm(P @ mean(v) - v) > 1e-3 * np.linalg.norm(v)
    single = time_spectral_lu_solver(mats, measure, C, nvar, perm, precision="single")
    err = np.linalg.norm(P @ single(w) - w) / np.linalg.norm(w)
    assert 1e-9 < err < 1e-4  # float32 factors: a few digits, not sixteen


@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("backend", ["pardiso", "superlu"])
def test_fill_reducing_lu_solves_with_a_and_its_transposes(backend, precision, monkeypatch):
    """`sparse_lu` with a fill-reducing ordering (PARDISO's own, or SuperLU of A[perm][:, perm]) solves with A, Aᵀ
    and Aᴴ, real and complex, for real and complex right-hand sides, in double precision to 1e-12 and in single to
    float32's digits (and not more: the factors are float32)."""
    if backend == "pardiso":
        pytest.importorskip("pymklpardiso")
    monkeypatch.setenv("TSAERO_SPARSE_LU", backend)
    rng = np.random.default_rng(3)
    perm = rng.permutation(M)
    real = _blocks(rng, 0.0)[0]
    low, high = (0.0, 1e-12) if precision == "double" else (1e-10, 1e-5)
    for A in (real, (real + 0.7j * sp.diags(rng.uniform(0.5, 1.5, M))).tocsc()):
        lu = sparse_lu(A, perm, precision)
        assert type(lu).__name__ == ("PardisoLU" if backend == "pardiso" else "_PermutedLU")
        assert lu.fill_nnz >= A.nnz
        for trans, op in (("N", A), ("T", A.T), ("H", A.conj().T)):
            for v in (rng.standard_normal(M), rng.standard_normal(M) + 1j * rng.standard_normal(M)):
                x = lu.solve(v, trans)
                assert x.dtype == (np.complex128 if np.iscomplexobj(A.data) or np.iscomplexobj(v) else np.float64)
                err = np.linalg.norm(op @ x - v) / np.linalg.norm(v)
                assert low <= err < high, (trans, A.dtype, v.dtype, err)
    with pytest.raises(ValueError, match="trans"):
        lu.solve(v, "X")


def test_pardiso_reuses_the_analysis_of_a_collected_factorization(monkeypatch):
    """A collected PARDISO factorization leaves its analysis in the pool; the next factorization of the same
    pattern (other values) takes it and solves its own matrix exactly; another pattern does not take it."""
    import gc

    pytest.importorskip("pymklpardiso")
    monkeypatch.setenv("TSAERO_SPARSE_LU", "pardiso")
    rng = np.random.default_rng(4)
    perm = np.arange(M)
    A = _blocks(rng, 0.0)[0].tocsr()
    jacobian._ANALYSES.clear()
    lu = sparse_lu(A, perm)
    del lu
    gc.collect()
    assert len(jacobian._ANALYSES) == 1
    other = _blocks(rng, 0.0)[0]  # another random pattern
    kept = sparse_lu(other, perm)
    assert len(jacobian._ANALYSES) == 1 and kept.fill_nnz >= other.nnz
    B = A.copy()
    B.data = B.data * rng.uniform(0.5, 2.0, B.data.size)
    lu = sparse_lu(B, perm)
    assert len(jacobian._ANALYSES) == 0
    v = rng.standard_normal(M)
    assert np.linalg.norm(B @ lu.solve(v) - v) < 1e-12 * np.linalg.norm(v)
    jacobian._ANALYSES.clear()


def test_sparse_lu_backend_names_the_variable(monkeypatch):
    monkeypatch.setenv("TSAERO_SPARSE_LU", "mumps")
    with pytest.raises(ValueError, match="TSAERO_SPARSE_LU"):
        jacobian.sparse_lu_backend()
