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

# XLA's CPU scheduler orders a program's operations for parallelism by default; on the residuals' jvps that keeps
# many grid-sized buffers alive at once and runs them at half speed (measured, session 42, one core of the 2-core
# machine: the Isogai M = 0.83 medium coupled jvp 44–46 → 24–26 ms, the flutter point's fine Newton 17.5 → 12.6 s,
# the same iterates). Set where XLA_FLAGS does not already name it; read when JAX first starts its CPU backend, so
# a process that ran JAX before importing tsaero keeps its own setting.
_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _SCHEDULER_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_SCHEDULER_FLAG}=false").strip()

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
