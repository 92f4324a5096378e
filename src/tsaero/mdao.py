"""The LCO analysis as an OpenMDAO component (issue 10, item 6): inputs the FFD y-displacements and the change of
angle of attack, outputs V_f, mean C_l, mean C_d (eq. 7.1) and the section area, with `compute_partials` from the
coupled adjoint (ch. 4) and the geometry's exact Jacobian — so an MDO user can put a flutter/LCO point into their
own OpenMDAO problem and driver. A failed coupled solve raises OpenMDAO's `AnalysisError`, which its drivers treat
as a failed point rather than a value. Needs the optional dependency ``openmdao`` (``pip install tsaero[mdao]``).
"""
from __future__ import annotations

import numpy as np
import openmdao.api as om

from .aeroelastic.design import DesignFailure, LCODesign

OUTPUTS = ("vf", "cl_mean", "cd_mean")


class LCOComponent(om.ExplicitComponent):
    """One LCO point of a typical section as a function of its shape (`tsaero.aeroelastic.design.LCODesign`).

    Options: ``design`` (an `LCODesign`), ``start`` (a converged `AeroelasticState` of the baseline: each compute
    warm-starts from the latest converged state), ``adjoint_rtol``."""

    def initialize(self):
        self.options.declare("design", types=LCODesign)
        self.options.declare("start")
        self.options.declare("adjoint_rtol", default=1e-8)

    def setup(self):
        d = self.options["design"]
        self.add_input("shape", val=np.zeros(d.ffd.n_design), units="m", desc="FFD y-displacements (chords)")
        self.add_input("dalpha", val=0.0, units="deg", desc="change of the angle of attack")
        for name in OUTPUTS:
            self.add_output(name, val=0.0)
        self.add_output("area", val=0.0, units="m**2", desc="section area (chords²)")
        self.declare_partials("*", "*")
        self._state, self._solved = self.options["start"], {}
        self._state_x = np.zeros(d.n_vars)  # the design of _state (the start: the baseline)

    def _x(self, inputs):
        return np.r_[np.asarray(inputs["shape"], float), float(np.asarray(inputs["dalpha"]).ravel()[0])]

    def _solve(self, x):
        key = x.tobytes()
        if key not in self._solved:
            try:
                q, _ = self.options["design"].solve(x, self._state, start_x=self._state_x)
            except DesignFailure as exc:
                raise om.AnalysisError(str(exc)) from None
            self._state, self._state_x = q, x
            self._solved = {key: q}  # the latest design only: compute_partials follows its compute
        return self._solved[key]

    def compute(self, inputs, outputs):
        x = self._x(inputs)
        f = self.options["design"].functions(x, self._solve(x))
        for name in (*OUTPUTS, "area"):
            outputs[name] = f[name]

    def compute_partials(self, inputs, partials):
        d, x = self.options["design"], self._x(inputs)
        try:
            grads, _ = d.gradients(x, self._solve(x), OUTPUTS, rtol=self.options["adjoint_rtol"])
        except DesignFailure as exc:
            raise om.AnalysisError(str(exc)) from None
        for name in OUTPUTS:
            partials[name, "shape"] = grads[name][:-1]
            partials[name, "dalpha"] = grads[name][-1]
        ga = d.geometry_jacobian(x)["area"]
        partials["area", "shape"], partials["area", "dalpha"] = ga[:-1], ga[-1]
