"""Structured O-grids around airfoils and O-H grids around wings, their nested levels, and their rigid-body
deformation over time instances."""
from .motion import blending_weight, deform_grid
from .ogrid import MESH_LEVELS, MESH_SIZES, OGrid, cell_areas, check_grid, check_level, coarser_level, make_ogrid
from .wing import (
                   AGARD_445_6,
                   ONERA_M6,
                   WING_MESH_LEVELS,
                   WING_MESH_SIZES,
                   Planform,
                   Wing,
                   WingGrid,
                   cell_volumes,
                   check_grid3d,
                   face_area_vectors,
                   get_wing,
                   make_wing_grid,
)

__all__ = ["OGrid", "make_ogrid", "MESH_LEVELS", "MESH_SIZES", "cell_areas", "check_grid", "check_level",
           "coarser_level", "blending_weight", "deform_grid", "Planform", "Wing", "WingGrid", "AGARD_445_6", "ONERA_M6",
           "WING_MESH_LEVELS", "WING_MESH_SIZES", "get_wing", "make_wing_grid", "cell_volumes", "check_grid3d",
           "face_area_vectors"]
