"""Structured O-grids around airfoils, their nested levels, and their rigid-body deformation over time instances."""
from .motion import blending_weight, deform_grid
from .ogrid import MESH_LEVELS, MESH_SIZES, OGrid, cell_areas, check_grid, check_level, coarser_level, make_ogrid

__all__ = ["OGrid", "make_ogrid", "MESH_LEVELS", "MESH_SIZES", "cell_areas", "check_grid", "check_level",
           "coarser_level", "blending_weight", "deform_grid"]
