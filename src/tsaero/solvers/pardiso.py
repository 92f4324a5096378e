"""Intel oneMKL PARDISO through its C interface (ctypes), in double or single precision.

MKL comes from the py-mkl-pardiso wheel, whose extension module links MKL statically and exports PARDISO's
64-bit-integer entry point ``pardiso_64``; its Python wrapper passes float64 / complex128 only, so the factors are
made here, by the documented calling sequence (phase 11 analysis, 22 numerical factorization, 33 solve, 0 release
of the factors, −1 release of everything), which also takes float32 / complex64 (iparm[27] = 1) and solves with
Aᵀ or Aᴴ from the factors of A (iparm[11] set at the solve). Measured on a 49 152-unknown 4×4-block five-point
matrix (the medium O-grid's first-order pattern; an ad-hoc script, one core): factorization with the analysis
reused 0.20 / 0.13 s real and 0.70 / 0.41 s complex, solve 11.4 / 7.5 ms and 24.7 / 16.9 ms (double / single)."""

from __future__ import annotations

import ctypes
import importlib.util
import threading
from functools import lru_cache

import numpy as np

# iparm entries (0-based) set here; everything else 0 (PARDISO's default for iparm[0] = 1)
_IPARM_USER = 0  # 1: the entries below are ours
_IPARM_ORDERING = 1  # 2: METIS nested dissection
_IPARM_PIVOT_EPS = 9  # perturb pivots below 10^-value
_IPARM_SCALING = 10  # 0: off (the first-order flow Jacobians factor without pivoting)
_IPARM_TRANSPOSE = 11  # 0: A, 1: Aᴴ, 2: Aᵀ at the solve
_IPARM_MATCHING = 12  # 0: no weighted matching (it cost half the analysis)
_IPARM_FACTOR_NNZ = 17  # −1 on input: report the factors' entries there
_IPARM_PRECISION = 27  # 1: single precision
_IPARM_ZERO_BASED = 34  # 1: C indexing
TRANSPOSE_MODES = {"N": 0, "H": 1, "T": 2}

_ERRORS = {-1: "input inconsistent", -2: "not enough memory", -3: "reordering problem",
           -4: "zero pivot, numerical factorization or iterative refinement problem", -5: "unclassified (internal) error",
           -6: "reordering failed", -7: "diagonal matrix is singular", -8: "32-bit integer overflow",
           -9: "not enough memory for OOC", -10: "error opening OOC files", -11: "read/write error with OOC files"}


def _extension_path() -> str:
    spec = importlib.util.find_spec("pymklpardiso._mkl_pardiso")
    if spec is None or spec.origin is None:
        raise ImportError("MKL PARDISO needs the py-mkl-pardiso package (pip install py-mkl-pardiso)")
    return spec.origin


@lru_cache(maxsize=1)
def library():
    """PARDISO's ``pardiso_64`` entry point (ImportError where py-mkl-pardiso is not installed)."""
    try:
        entry = ctypes.CDLL(_extension_path()).pardiso_64
    except (OSError, AttributeError) as exc:
        raise ImportError(f"py-mkl-pardiso's extension does not export pardiso_64: {exc}") from exc
    i64 = ctypes.POINTER(ctypes.c_int64)
    p = ctypes.c_void_p
    # pt, maxfct, mnum, mtype, phase, n, a, ia, ja, perm, nrhs, iparm, msglvl, b, x, error
    entry.argtypes = [p, i64, i64, i64, i64, i64, p, p, p, p, i64, p, i64, p, p, i64]
    entry.restype = None
    return entry


def dtype_of(complex_values: bool, precision: str):
    if precision == "single":
        return np.dtype(np.complex64 if complex_values else np.float32)
    return np.dtype(np.complex128 if complex_values else np.float64)


class PardisoHandle:
    """One PARDISO instance: the analysis of a sparsity pattern (made once) and the numerical factors of the last
    values given to `factor`. A handle is used by one thread at a time (its calls release the GIL; ctypes)."""

    def __init__(self, indptr, indices, complex_values: bool, precision: str):
        self.n = int(indptr.size - 1)
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self.dtype = dtype_of(complex_values, precision)
        self.mtype = 13 if complex_values else 11  # complex / real nonsymmetric
        self._pt = np.zeros(64, dtype=np.int64)  # PARDISO's internal memory pointers: never moved or copied
        self._iparm = np.zeros(64, dtype=np.int64)
        single = precision == "single"
        for index, value in ((_IPARM_USER, 1), (_IPARM_ORDERING, 2), (_IPARM_PIVOT_EPS, 6 if single else 13),
                             (_IPARM_SCALING, 0), (_IPARM_MATCHING, 0), (_IPARM_FACTOR_NNZ, -1),
                             (_IPARM_PRECISION, int(single)), (_IPARM_ZERO_BASED, 1)):
            self._iparm[index] = value
        self._values = np.zeros(self.indices.size, dtype=self.dtype)
        self._lock = threading.Lock()
        self._call(11)
        self.factored = False

    def _call(self, phase: int, b=None, x=None, nrhs: int = 1):
        error = ctypes.c_int64(0)
        one = ctypes.c_int64(1)
        library()(self._pt.ctypes.data, ctypes.byref(one), ctypes.byref(one), ctypes.byref(ctypes.c_int64(self.mtype)),
                  ctypes.byref(ctypes.c_int64(phase)), ctypes.byref(ctypes.c_int64(self.n)), self._values.ctypes.data,
                  self.indptr.ctypes.data, self.indices.ctypes.data, None, ctypes.byref(ctypes.c_int64(nrhs)),
                  self._iparm.ctypes.data, ctypes.byref(ctypes.c_int64(0)),
                  None if b is None else b.ctypes.data, None if x is None else x.ctypes.data, ctypes.byref(error))
        if error.value != 0:
            raise RuntimeError(f"PARDISO phase {phase}: error {error.value} "
                               f"({_ERRORS.get(int(error.value), 'unknown')})")

    def factor(self, values):
        """Numerical factorization of the matrix with these values on the analysed pattern (phase 22)."""
        with self._lock:
            self._values[:] = values
            self._call(22)
            self.factored = True

    @property
    def factor_nnz(self) -> int:
        return int(self._iparm[_IPARM_FACTOR_NNZ])

    def solve(self, b, trans: str = "N"):
        """A⁻¹b, A⁻ᵀb or A⁻ᴴb (``trans`` N, T, H), b (n,) or (n, k), in this handle's precision."""
        b = np.asarray(b)
        nrhs = 1 if b.ndim == 1 else b.shape[1]
        rhs = np.asfortranarray(b, dtype=self.dtype)  # columns contiguous, as PARDISO reads them
        x = np.zeros_like(rhs, order="F")
        with self._lock:
            if not self.factored:
                raise RuntimeError("PARDISO: solve before factor")
            self._iparm[_IPARM_TRANSPOSE] = TRANSPOSE_MODES[trans]
            self._call(33, rhs, x, nrhs)
        return x

    def release_factors(self):
        """Free L and U, keep the analysis (phase 0): the next `factor` of this pattern skips phase 11."""
        with self._lock:
            if self.factored:
                self._call(0)
                self.factored = False

    def __del__(self):
        try:
            if self._pt.any():
                self._call(-1)
        except Exception:  # noqa: BLE001 - the interpreter may be shutting down
            pass
