"""Cell-centred finite-volume Euler on moving O-grids (2-D) and O-H wing grids (3-D): the time-spectral and
time-accurate residuals, the flow solve."""
