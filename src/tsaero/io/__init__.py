"""Result folders: summary.json, CSV tables, PNG plots, VTK flow fields."""
from .results import ResultsFolder, write_vts

__all__ = ["ResultsFolder", "write_vts"]
