"""Validators of user input shared by the library API and the command line: each error names the field and the
allowed range (the CLI shows the field as its option, e.g. ``mach`` → ``--mach``)."""
from __future__ import annotations

import math


def number(value, field: str, low: float | None = None, high: float | None = None, open_low=True, open_high=True):
    """A finite number within (low, high) (closed ends where asked); returns it as float."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if open_low else value >= low
    if ok and high is not None:
        ok = value < high if open_high else value <= high
    if not ok:
        lo = "" if low is None else f"{'(' if open_low else '['}{low}"
        hi = "" if high is None else f"{high}{')' if open_high else ']'}"
        rng = f"in {lo or '(-∞'}, {hi or '∞)'}"
        raise ValueError(f"{field}: must be a finite number {rng}, got {value!r}")
    return float(value)


def positive(value, field: str) -> float:
    return number(value, field, 0.0)


def mach(value, field: str = "mach") -> float:
    return number(value, field, 0.0, 1.0)


def integer(value, field: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{field}: must be an integer ≥ {minimum}, got {value!r}")
    return value


def odd_instances(value, field: str = "instances") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 3 or value % 2 == 0:
        raise ValueError(f"{field}: must be odd and ≥ 3 (n = 2H+1 time instances), got {value!r}")
    return value


def one_of(value, allowed, field: str):
    if value not in allowed:
        raise ValueError(f"{field}: must be one of {', '.join(map(str, allowed))}, got {value!r}")
    return value
