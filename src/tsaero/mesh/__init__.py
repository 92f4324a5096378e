"""Structured O-grids around airfoils and their rigid-body deformation over time instances."""
from .ogrid import OGrid, make_ogrid, MESH_SIZES, check_grid
from .motion import RigidMotion, deform_grid

__all__ = ["OGrid", "make_ogrid", "MESH_SIZES", "check_grid", "RigidMotion", "deform_grid"]
