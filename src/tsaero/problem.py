"""The one problem definition: a case, a Mach number and a mesh level become the flow problem every analysis solves.

`ProblemDefinition` holds what fixes the flow problem — airfoil, Mach number, mean angle (the free-stream angle;
the section pitches and plunges about it), pivot, moment reference, mesh level and the discretization options —
and builds from it the time-spectral problem (`time_spectral(n)`: steady, forced, coupled) and the time-accurate
one (`time_accurate()`: the BDF2 reference), so that the verification marches the problem the time-spectral
solver solved. `at(...)` gives the same problem at another Mach number or mesh level (sweeps, grid sequencing).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import checks
from .cases import Case
from .flow.bdf import TimeAccurateFlow
from .flow.euler import FlowConditions
from .flow.euler3d import WingFlowConditions
from .flow.problem import TimeSpectralFlow
from .flow.rans import MODELS, TimeAccurateRansFlow, TimeSpectralRansFlow, flow_conditions
from .flow.wing import TimeSpectralWingFlow
from .geometry import get_airfoil
from .geometry.ffd import FFDBox
from .mesh import OGrid, check_grid, check_level, make_ogrid
from .mesh.ogrid import make_rans_ogrid
from .mesh.warp import DesignGrid
from .mesh.wing import WingGrid, check_wing_level, get_wing, make_wing_grid


@dataclass(frozen=True)
class ShapeDesign:
    """A design of the shape variables (`tsaero.aeroelastic.design.LCODesign`): the FFD lattice (control points,
    tied edge pairs), its y-displacements (chords) and the change of angle of attack Δα (deg), by which the grid
    is turned about the pivot. Hashable, so a problem definition that carries one stays a value."""

    ffd_points: int
    tie_edges: bool
    displacements: tuple
    dalpha_deg: float = 0.0
    ffd_lattice: str = "box"

    def __post_init__(self):
        box = self.box()
        if len(self.displacements) != box.n_design:
            raise ValueError(f"design: {self.ffd_points} FFD points{' (edges tied)' if self.tie_edges else ''} take "
                             f"{box.n_design} displacements, got {len(self.displacements)}")
        checks.number(self.dalpha_deg, "dalpha_deg")

    def box(self) -> FFDBox:
        return FFDBox(n_chord=self.ffd_points // 2, tie_edges=self.tie_edges, lattice=self.ffd_lattice)

    def nodes(self, nodes0, pivot_x: float) -> np.ndarray:
        grid = DesignGrid(np.asarray(nodes0), self.box(), pivot_x=pivot_x)
        return np.asarray(grid.nodes(np.asarray(self.displacements, float), float(self.dalpha_deg)))


@dataclass(frozen=True)
class ProblemDefinition:
    """The flow problem of an analysis; validated on construction (the error names the field)."""

    airfoil: str
    mach: float
    mesh: str = "coarse"
    alpha_mean_deg: float = 0.0
    pivot_x: float = 0.25
    moment_ref: tuple | None = None  # body frame, moving with the section; None: (pivot_x, 0)
    gcl: bool = False
    order: int = 2
    vortex_correction: bool = False
    shape: ShapeDesign | None = None  # a design's grid (FFD + Δα) instead of the level's baseline grid
    model: str = "euler"  # "euler" | "rans" (SA-neg) | "laminar"; viscous models run on the RANS O-grids
    reynolds: float | None = None  # per chord, ρ∞U∞c/μ∞: required by the viscous models

    def __post_init__(self):
        get_airfoil(self.airfoil)
        check_level(self.mesh)
        checks.mach(self.mach)
        checks.number(self.alpha_mean_deg, "alpha_mean_deg")
        checks.one_of(self.model, MODELS, "model")
        if self.viscous:
            if self.reynolds is None:
                raise ValueError(f"reynolds: the {self.model} model needs a Reynolds number per chord, got None")
            checks.positive(self.reynolds, "reynolds")
            if self.vortex_correction:
                raise ValueError("farfield: the viscous models use the characteristic far field (no point vortex)")
            if self.shape is not None:
                raise ValueError("shape: design grids are Euler grids; not available with the viscous models")

    @property
    def viscous(self) -> bool:
        return self.model != "euler"

    @classmethod
    def from_case(cls, case: Case, mach: float | None = None, mesh: str = "coarse", **options) -> ProblemDefinition:
        """The case's flow problem at Mach `mach` (default: the case's) on mesh level `mesh`."""
        mach = case.mach if mach is None else mach
        if mach is None:
            raise ValueError(f"mach: the case {case.name!r} gives no default Mach number; pass one")
        if options.get("model", "euler") != "euler" and options.get("reynolds") is None:
            options["reynolds"] = case.reynolds  # the case's own (CT6: Davis's 12.56e6); None fails validation
        return cls(case.airfoil, float(mach), mesh, case.alpha_mean_deg, case.pivot, **options)

    def at(self, **changes) -> ProblemDefinition:
        return dataclasses.replace(self, **changes)

    @property
    def grid(self) -> OGrid:
        if self.viscous:  # Table 6.2's RANS family: blunt trailing edge, first cell 1e-6 c on the fine level
            return make_rans_ogrid(self.airfoil, self.mesh)
        base = make_ogrid(self.airfoil, self.mesh)
        if self.shape is None:
            return base
        nodes = self.shape.nodes(base.nodes, self.pivot_x)
        check_grid(nodes, "design grid", max_neighbour_ratio=np.inf)
        return OGrid(nodes, base.airfoil, base.level)

    @property
    def conditions(self) -> FlowConditions:
        if self.viscous:
            return flow_conditions(self.model, self.mach, float(np.radians(self.alpha_mean_deg)), self.reynolds,
                                   order=self.order)
        return FlowConditions(self.mach, float(np.radians(self.alpha_mean_deg)), order=self.order,
                              vortex_correction=self.vortex_correction)

    def _shared(self) -> dict:
        ref = (self.pivot_x, 0.0) if self.moment_ref is None else tuple(self.moment_ref)
        return dict(grid=self.grid, cond=self.conditions, pivot_x=self.pivot_x, moment_ref=ref, gcl=self.gcl)

    def time_spectral(self, n: int = 1) -> TimeSpectralFlow:
        """The time-spectral problem with n instances (n = 1: steady)."""
        if self.viscous:
            return TimeSpectralRansFlow(n=n, **self._shared())
        return TimeSpectralFlow(n=n, **self._shared())

    def time_accurate(self) -> TimeAccurateFlow:
        """The physical-time step problem of the BDF2 reference on the same grid, conditions and motion."""
        if self.viscous:
            return TimeAccurateRansFlow(**self._shared())
        return TimeAccurateFlow(**self._shared())


@dataclass(frozen=True)
class WingProblemDefinition:
    """The flow problem of a wing analysis (the 3-D counterpart of `ProblemDefinition`): wing (AGARD 445.6,
    ONERA M6), free-stream Mach number and angle of attack, mesh level of the O-H grid, moment reference (root
    chords) and the discretization options; validated on construction (the error names the field)."""

    wing: str
    mach: float
    mesh: str = "coarse"
    alpha_deg: float = 0.0
    moment_ref: tuple = (0.25, 0.0, 0.0)
    gcl: bool = False
    order: int = 2
    farfield_blend: float = 0.0  # see `WingFlowConditions.farfield_blend`

    def __post_init__(self):
        get_wing(self.wing)
        check_wing_level(self.mesh)
        checks.number(self.mach, "mach", 0.0, 5.0)
        checks.number(self.farfield_blend, "farfield_blend", 0.0, 0.5, open_low=False)
        checks.number(self.alpha_deg, "alpha_deg", -20.0, 20.0, open_low=False, open_high=False)
        if len(self.moment_ref) != 3:
            raise ValueError(f"moment_ref: must be a point (x, y, z) in root chords, got {self.moment_ref!r}")

    def at(self, **changes) -> WingProblemDefinition:
        return dataclasses.replace(self, **changes)

    @property
    def grid(self) -> WingGrid:
        return make_wing_grid(get_wing(self.wing).name, self.mesh)

    @property
    def conditions(self) -> WingFlowConditions:
        return WingFlowConditions(self.mach, float(np.radians(self.alpha_deg)), order=self.order,
                                  farfield_blend=self.farfield_blend)

    def time_spectral(self, n: int = 1) -> TimeSpectralWingFlow:
        """The time-spectral wing problem with n instances (n = 1: steady)."""
        return TimeSpectralWingFlow(self.grid, self.conditions, n=n, gcl=self.gcl, moment_ref=tuple(self.moment_ref))
