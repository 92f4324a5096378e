"""tsaero: time-spectral aeroelastic analysis of airfoils and wings.

The analyses are functions of this package (`tsaero.steady`, `forced`, `forced_time_accurate`, `simulate`,
`flutter`, `flutter_boundary`, `lco`), each returning a `Result`; `tsaero.cases` holds the benchmark cases and
`tsaero.problem.ProblemDefinition` the one problem definition they are built from. Importing the package switches
JAX to float64 once; every residual in tsaero assumes it.
"""
import os
import sys

# One BLAS thread: the host-side Krylov work is many dot products on 10⁴–10⁵-long vectors, where OpenBLAS's
# threads only spin (measured on the 2-core target machine under load: 30 Gram–Schmidt steps on a 147k vector take
# 244 ms with the default threads, 21 ms with one). XLA keeps its own thread pool for the residuals.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
if "numpy" in sys.modules:  # too late for the environment variable: limit the loaded library instead
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=int(os.environ["OPENBLAS_NUM_THREADS"]), user_api="blas")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

# Keep XLA's compiled residuals on disk: the first solve on a grid compiles for ~10 s, later runs load it.
# TSAERO_JAX_CACHE names the folder, or 0 switches the cache off.
_CACHE = os.environ.get("TSAERO_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "tsaero", "jax"))
if _CACHE != "0":
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

__version__ = "0.1.0"
_API = ("steady", "steady_wing", "forced", "forced_wing", "forced_time_accurate", "simulate", "flutter",
        "flutter_boundary", "lco", "adjoint", "optimize", "wing_flutter", "wing_flutter_boundary", "wing_lco",
        "Result")
__all__ = list(_API)


def __getattr__(name):
    # The analyses load on first use, so `import tsaero` stays light for the solver-level modules.
    if name in _API:
        from . import analyses

        return getattr(analyses, name)
    raise AttributeError(f"module 'tsaero' has no attribute {name!r}")
