"""The result object every tsaero solve returns: the value, whether it converged, why not, and its history."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Solution:
    value: Any
    converged: bool
    message: str
    history: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)


class SolverError(RuntimeError):
    """A solve that did not converge; carries its residual history."""

    def __init__(self, message: str, history: list):
        super().__init__(message)
        self.history = history
