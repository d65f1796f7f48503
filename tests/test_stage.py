"""The stage's typed result and the facts with one home: rows, mesh levels, flow scales, the scene-to-solver bridge."""

from __future__ import annotations

import inspect
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.bridge import fluid_solver, fluid_tolerance, gel_solver
from cosim.choices import MESH_LEVELS, check_levels
from cosim.hydraulics import blocked_force, full_pipe_factor, jet_speed, pressure_drop, wedge_fraction
from cosim.participants import StatelessFlowDriver
from cosim.runner import run_scene
from cosim.scene import default_scene
from cosim.stage import RESULT_FIELDS, StageResult


def test_a_stage_result_becomes_a_row_with_every_field_and_plain_values():
    res = StageResult(stage=2, pH=4.55, radius_no_fsi_mm=np.float64(1.2), far=float("nan"), fluid_iterations=7)
    row = res.to_row()
    assert tuple(row) == RESULT_FIELDS and len(RESULT_FIELDS) == 41  # 37, and the gap and bore radius of every device
    assert type(row["radius_no_fsi_mm"]) is float and row["far"] is None  # never NaN in an output
    assert row["coupling_iterations"] == 0 and row["converged"] is True and row["radius_fsi_mm"] is None
    assert StageResult.from_row(row).to_row() == row
    assert StageResult.from_row({"stage": 1, "pH": 4.0}).coupling_iterations is None  # missing keys stay None


def test_every_side_has_the_one_list_of_mesh_levels():
    from cosim.foam.mesh import MESH_LEVELS as FLUID
    from solid.mesh import LEVELS as GEL

    assert MESH_LEVELS == ("coarse", "medium", "fine", "xfine")
    assert tuple(FLUID) == tuple(GEL) == MESH_LEVELS
    with pytest.raises(RuntimeError, match="differ"):
        check_levels("test", {"coarse": 1, "fine": 2})


def test_flow_scales():
    dp = pressure_drop(2000.0, 500.0)
    assert dp == 1500.0
    assert jet_speed(2000.0, 1000.0) == pytest.approx(2.0, rel=1e-15)
    assert jet_speed(-2000.0, 1000.0) == jet_speed(2000.0, 1000.0)
    assert full_pipe_factor(2.0) == 180.0 and wedge_fraction(2.0) * full_pipe_factor(2.0) == pytest.approx(1.0)
    assert blocked_force(dp, 1e-3) == pytest.approx(dp * math.pi * 1e-6, rel=1e-15)


def test_the_planner_does_not_import_the_openfoam_driver():
    code = "import sys, cosim.plan; sys.exit('cosim.foam' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_the_bridge_converts_units_and_carries_the_scene_s_fluid_settings(tmp_path):
    scene = default_scene().replace("fluid", timeout_s=123.0, processes=2)
    scene = scene.replace("coupling", tolerance=1e-3)
    fs = fluid_solver(scene, tmp_path / "fluid", model="laminar")
    geo = scene.geometry
    assert fs.pipe_radius == pytest.approx(geo.pipe_radius_mm * 1e-3, rel=1e-15)
    assert fs.upstream == pytest.approx(geo.upstream_mm * 1e-3)
    assert fs.downstream == pytest.approx(geo.downstream_mm * 1e-3)
    assert fs.timeout_s == 123.0 and fs.processes == 2 and fs.model == "laminar"
    assert fs.tolerance == fluid_tolerance(1e-3) == pytest.approx(1e-5, rel=1e-12)
    assert fluid_tolerance(1e-4) == pytest.approx(1e-6, rel=1e-12) and fluid_tolerance(1e-6) == 1e-6
    gel = gel_solver(scene, contact=False)
    assert gel.dofs > 0
    assert inspect.signature(run_scene).parameters["fluid_factory"].default is fluid_solver


class _CountingDriver(StatelessFlowDriver):
    """A flow driver that settles to what it is asked (its last tolerance sticks, like FluidSolver's)."""

    def __init__(self):
        self.tolerance, self.solves = 1e-6, 0

    def solve(self, profile, warm_start=True, *, tolerance=None):
        from types import SimpleNamespace

        self.solves += 1
        self.tolerance = self.tolerance if tolerance is None else tolerance
        return SimpleNamespace(surface={}, drag_n=1e-3, iterations=5, wall_time_s=0.0, tolerance=self.tolerance)


def test_the_fluid_adapter_passes_the_tolerance_and_reuses_only_a_tighter_load():
    from cosim.devices import CoatedSphere
    from cosim.participants import FoamFluid

    t = np.linspace(np.pi, 0.0, 17)
    profile = np.column_stack([1.2e-3 * np.cos(t), 1.2e-3 * np.sin(t)])
    driver = _CountingDriver()
    fluid = FoamFluid(driver, device=CoatedSphere(pipe_radius=1.7e-3, gel_radius=1.0e-3), inlet_pressure_pa=2000.0,
                      outlet_pressure_pa=0.0, pressure_reference="outlet")
    assert fluid.solve(profile, tolerance=1e-3).tolerance == 1e-3 and driver.solves == 1
    assert fluid.solve(profile, tolerance=1e-2).tolerance == 1e-3 and driver.solves == 1  # settled tighter: reused
    assert fluid.solve(profile, tolerance=1e-5).tolerance == 1e-5 and driver.solves == 2
    assert fluid.solve(profile).tolerance == 1e-5 and driver.solves == 2  # no request: any cached load will do
    closed = profile * 1.5  # 1.8 mm: through the wall
    load = fluid.solve(closed, tolerance=1e-3)
    assert load.closed and load.tolerance is None and driver.solves == 2
    assert load.force == pytest.approx(2000.0 * math.pi * 1.7e-3**2)
