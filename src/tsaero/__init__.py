"""tsaero: time-spectral aeroelastic analysis of airfoils and wings.

Importing the package switches JAX to float64 once; every residual in tsaero assumes it.
"""
import os
import sys

# One BLAS thread: the host-side Krylov work is many dot products on 10⁴–10⁵-long vectors, where OpenBLAS's
# threads only spin (measured on the 2-core target machine under load: 30 Gram–Schmidt steps on a 147k vector take
# 244 ms with the default threads, 21 ms with one). XLA keeps its own thread pool for the residuals.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
if "numpy" in sys.modules:  # too late for the environment variable: limit the loaded library instead
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=int(os.environ["OPENBLAS_NUM_THREADS"]), user_api="blas")
    except ImportError:
        pass

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def _enable_compilation_cache():
    """Keep XLA's compiled residuals on disk: the first solve on a grid compiles for ~10 s, later runs load it.

    Set TSAERO_JAX_CACHE to a folder to move the cache, or to 0 to switch it off.
    """
    import os

    where = os.environ.get("TSAERO_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "tsaero", "jax"))
    if where == "0":
        return
    try:
        jax.config.update("jax_compilation_cache_dir", where)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception:  # an older JAX without the persistent cache: compile every time
        pass


_enable_compilation_cache()

__version__ = "0.1.0"
