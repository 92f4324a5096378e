"""Airfoil geometry: section definitions and their spline fits."""
from .airfoils import AIRFOILS, Airfoil, get_airfoil

__all__ = ["Airfoil", "get_airfoil", "AIRFOILS"]
