"""Typical-section cases: the built-in ones of the thesis (Tables 6.7, 6.8) and user cases from TOML files.

A TOML case file holds one table `[section]` with the fields of `TypicalSection` (name, a, x_alpha, r_alpha2,
omega_ratio, mu; optional alpha_mean_deg, airfoil, omega_alpha) and an optional `[defaults]` table (mach,
amplitude_deg) the commands use when the user gives none, e.g.

    [section]
    name = "my-section"
    a = -0.5
    x_alpha = 0.2
    r_alpha2 = 0.6
    omega_ratio = 0.4
    mu = 50.0
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..cases import FORCED_CASES
from .typical_section import TypicalSection


@dataclass(frozen=True)
class AeroelasticCase:
    section: TypicalSection
    defaults: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)


ISOGAI = AeroelasticCase(
    TypicalSection("isogai", a=-2.0, x_alpha=1.8, r_alpha2=3.48, omega_ratio=1.0, mu=60.0, omega_alpha=100.0),
    defaults=dict(mach=0.83, amplitude_deg=0.5, boundary_amplitude_deg=0.1),
    reference=dict(source="thesis §6.1.4 (Euler, medium mesh 192×64, 3 instances, 0.5°) and §6.1.3",
                   vf={"0.70": 1.32, "0.83": 0.56},
                   newton_steps={"direct": 15, "schur": 15, "sps": 30, "none": 200},
                   wall_time_s_4_cores={"direct": 95.18, "schur": 98.33, "sps": 300.21, "none": 3011.27},
                   boundary="transonic dip: V_f falls from ≈1.3 at M = 0.7 to its minimum near M ≈ 0.85 and rises "
                            "after; the thesis underpredicts the literature for M in [0.83, 0.9] and has "
                            "difficulty converging beyond M = 0.86"),
)

THOMAS_LCO = AeroelasticCase(
    TypicalSection("thomas-lco", a=-0.6, x_alpha=0.25, r_alpha2=0.75, omega_ratio=0.5, mu=75.0, omega_alpha=100.0),
    defaults=dict(mach=0.8, amplitude_deg=0.5, boundary_amplitude_deg=0.1),
    reference=dict(source="thesis §6.1.2, Table 6.7, Fig. 6.7 (inviscid): supercritical on the medium and fine "
                          "meshes, subcritical on the coarse mesh; the time-accurate LCO is run at V_f = 0.716"),
)

AEROELASTIC_CASES = {"isogai": ISOGAI, "thomas-lco": THOMAS_LCO}

_SECTION_FIELDS = {f.name for f in fields(TypicalSection)} - {"reference"}
_REQUIRED = ("a", "x_alpha", "r_alpha2", "omega_ratio", "mu")


def load_case_file(path) -> AeroelasticCase:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"case: file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"case: {path}: not valid TOML ({exc})") from None
    sec = data.get("section")
    if not isinstance(sec, dict):
        raise ValueError(f"case: {path}: needs a [section] table with {', '.join(_REQUIRED)}")
    unknown = set(sec) - _SECTION_FIELDS
    if unknown:
        raise ValueError(f"case: {path}: unknown field(s) in [section]: {', '.join(sorted(unknown))}")
    missing = [k for k in _REQUIRED if k not in sec]
    if missing:
        raise ValueError(f"case: {path}: [section] is missing {', '.join(missing)}")
    kw = dict(sec)
    kw.setdefault("name", path.stem)
    for k in _REQUIRED + ("alpha_mean_deg", "omega_alpha"):
        if k in kw and isinstance(kw[k], int) and not isinstance(kw[k], bool):
            kw[k] = float(kw[k])
    section = TypicalSection(**kw)
    defaults = data.get("defaults", {})
    unknown = set(defaults) - {"mach", "amplitude_deg", "boundary_amplitude_deg"}
    if unknown:
        raise ValueError(f"case: {path}: unknown field(s) in [defaults]: {', '.join(sorted(unknown))}")
    return AeroelasticCase(section, dict(defaults))


def get_case(name: str) -> AeroelasticCase:
    """A built-in case by name, or a TOML file (a path ending in .toml)."""
    if str(name).endswith(".toml"):
        return load_case_file(name)
    key = str(name).lower()
    if key in AEROELASTIC_CASES:
        return AEROELASTIC_CASES[key]
    if key in FORCED_CASES:
        raise ValueError(f"case: {name!r} is a forced-motion case without a structure; use `tsaero forced --case "
                         f"{key}` (aeroelastic cases: {', '.join(AEROELASTIC_CASES)} or a .toml file)")
    raise ValueError(f"case: unknown case {name!r}; allowed: {', '.join(AEROELASTIC_CASES)} or a .toml case file")
