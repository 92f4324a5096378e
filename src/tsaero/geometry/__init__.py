"""Airfoil geometry: section definitions and their spline fits."""
from .airfoils import Airfoil, get_airfoil, AIRFOILS

__all__ = ["Airfoil", "get_airfoil", "AIRFOILS"]
