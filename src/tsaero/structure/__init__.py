"""Structural models: the pitch–plunge typical section (time-spectral form) and Newmark-β time integration."""
from .newmark import Newmark, NewmarkState
from .typical_section import SEMICHORD, TypicalSection, plunge_chords, structural_residual

__all__ = ["Newmark", "NewmarkState", "SEMICHORD", "TypicalSection", "plunge_chords", "structural_residual"]
