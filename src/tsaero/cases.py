"""Built-in benchmark cases of the thesis (§6.1): forced-motion flows and typical sections."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForcedPitchCase:
    """Sinusoidal pitch α(t) = α_m + α₁ sin(ωt) about `pivot_x`, with k = ωc/(2U∞)."""

    name: str
    airfoil: str
    mach: float
    alpha_mean_deg: float
    alpha_amplitude_deg: float
    reduced_frequency: float
    pivot_x: float = 0.25
    reference: dict | None = None

    def __post_init__(self):
        if not (0.0 < self.mach < 1.0):
            raise ValueError(f"{self.name}: mach must be in (0, 1), got {self.mach}")
        if self.alpha_amplitude_deg <= 0.0:
            raise ValueError(f"{self.name}: alpha_amplitude_deg (α₁) must be > 0 for a forced case, got {self.alpha_amplitude_deg}")
        if self.reduced_frequency <= 0.0:
            raise ValueError(f"{self.name}: reduced_frequency must be > 0, got {self.reduced_frequency}")

    @property
    def omega(self) -> float:
        """ω in units of a∞/c (chord 1, a∞ = 1, U∞ = M): ω = 2kU∞/c."""
        return 2.0 * self.reduced_frequency * self.mach


# Davis's CT6 (thesis Table 6.1); the reference is the thesis's inviscid time-accurate result, Table 6.3.
CT6 = ForcedPitchCase(
    name="ct6",
    airfoil="naca64a010",
    mach=0.796,
    alpha_mean_deg=0.0,
    alpha_amplitude_deg=1.01,
    reduced_frequency=0.202,
    pivot_x=0.25,
    reference={
        "source": "thesis Table 6.3 (Euler, time-accurate N=256 and time-spectral)",
        "max_cl": {"coarse": {"TA": 0.109715, "TS1": 0.109495, "TS2": 0.109812, "TS3": 0.109700},
                   "medium": {"TA": 0.105380, "TS1": 0.105313, "TS2": 0.105400, "TS3": 0.105178},
                   "fine": {"TA": 0.106712, "TS1": 0.106686, "TS2": 0.106773, "TS3": 0.106581}},
        "max_cm": {"coarse": {"TA": 0.0118323, "TS1": 0.0122157, "TS2": 0.0121171, "TS3": 0.0121752},
                   "medium": {"TA": 0.0128413, "TS1": 0.0130259, "TS2": 0.0128974, "TS3": 0.0128871},
                   "fine": {"TA": 0.0130321, "TS1": 0.0132904, "TS2": 0.0131580, "TS3": 0.0131364}},
        "wall_time_s": {"coarse": {"TA": 351.620, "TS1": 4.916, "TS2": 11.662, "TS3": 22.876},
                        "medium": {"TA": 498.816, "TS1": 22.313, "TS2": 38.828, "TS3": 58.434},
                        "fine": {"TA": 1001.420, "TS1": 20.319, "TS2": 49.683, "TS3": 88.728}},
    },
)

FORCED_CASES = {"ct6": CT6}


def get_forced_case(name: str) -> ForcedPitchCase:
    try:
        return FORCED_CASES[name.lower()]
    except KeyError:
        raise ValueError(f"case: unknown forced-motion case {name!r}; allowed: {', '.join(sorted(FORCED_CASES))}") from None


def alpha_rad(deg: float) -> float:
    return float(np.radians(deg))
