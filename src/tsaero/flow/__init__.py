"""Cell-centred finite-volume Euler on moving O-grids: the time-spectral and time-accurate residuals, the flow solve."""
