"""tsaero: time-spectral aeroelastic analysis of airfoils and wings.

Importing the package switches JAX to float64 once; every residual in tsaero assumes it.
"""
import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
