"""The coupled time-spectral aeroelastic system of ch. 3: residual, Newton–Krylov, starts, warm starts and sweeps."""
