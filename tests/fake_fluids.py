"""Analytic fake fluids for the stage pipeline without OpenFOAM (a FlowDriver's ``solve`` result)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from cosim.participants import StatelessFlowDriver


class UniformFluid(StatelessFlowDriver):
    """A converged fluid solve with a uniform gauge pressure ``p`` (Pa) on the gel and no shear; subclasses set
    ``p`` (and, if they like, ``drag_n``)."""

    p = 0.0
    drag_n = 1e-3

    def solve(self, profile, warm_start=True, *, tolerance=None):
        theta = np.linspace(0.0, np.pi, 50)
        surface = {"theta": theta, "pressure_pa": np.full(50, self.p), "shear_pa": np.zeros(50),
                   "area_m2": np.ones(50), "x": np.zeros(50), "r": np.zeros(50)}
        return SimpleNamespace(converged=True, flow_rate_m3s=1e-5, max_velocity_ms=2.0, drag_n=self.drag_n,
                               iterations=10, wall_time_s=0.0, surface=surface, log="fake", settings="default",
                               tolerance=None, mesh="fake", attempts=[])
