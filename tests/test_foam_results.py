"""Reader tests on a committed real OpenFOAM output (no OpenFOAM needed).

tests/data/foam/stage1_coarse is a finished coarse case (gel radius 1.1 mm, 2000 Pa total inlet,
kOmegaSST, 2-degree wedge): mesh and final p, U (gzipped), the last 60 rows of the function-object
columns, raw gel-surface files and
the FlowResult summary the solver returned for it (``result.json``).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cosim.foam.results import Monitors, read_columns, read_gel_surface, read_patch_fluxes, read_solver_info

DATA = Path(__file__).parent / "data" / "foam" / "stage1_coarse"


@pytest.fixture()
def case(tmp_path) -> Path:
    dst = tmp_path / "case"
    shutil.copytree(DATA, dst)
    return dst


def _expected() -> dict:
    return json.loads((DATA / "result.json").read_text())


def test_monitors_reproduce_the_solver_result(case):
    exp = _expected()
    mon = Monitors.read(case)
    scale = 360.0 / 2.0
    assert mon.iteration[-1] == exp["final_time"]
    assert mon.flow_rate[-1] * scale == pytest.approx(exp["flow_rate_m3s"], rel=1e-12)
    assert mon.gel_force[-1, 0] * scale == pytest.approx(exp["drag_n"], rel=1e-12)
    assert mon.pipe_force[-1, 0] * scale == pytest.approx(exp["pipe_force_n"], rel=1e-12)
    assert mon.u_max[-1] == pytest.approx(exp["max_velocity_ms"], rel=1e-12)
    # pressure + viscous = total, column by column
    np.testing.assert_allclose(mon.gel_pressure_force + mon.gel_viscous_force, mon.gel_force, rtol=1e-9, atol=1e-18)
    # continuity: inflow = outflow at the end
    assert -mon.flow_rate_in[-1] == pytest.approx(mon.flow_rate[-1], rel=1e-6)


def test_solver_info_columns(case):
    info = read_solver_info(case / "postProcessing" / "residuals" / "0" / "solverInfo.dat")
    for key in ("Time", "p_initial", "Ux_initial", "Uy_initial"):
        assert key in info and len(info[key]) == len(info["Time"])
    assert np.all(np.isfinite(info["p_initial"])) and info["p_initial"][-1] < 1e-3


def test_read_columns_drops_vector_parentheses(tmp_path):
    f = tmp_path / "force.dat"
    f.write_text("# Time (x y z)\n1 (1 2 3) (4 5 6)\n2 (7 8 9) (1 2 3)\n")
    np.testing.assert_array_equal(read_columns(f), [[1, 1, 2, 3, 4, 5, 6], [2, 7, 8, 9, 1, 2, 3]])


def test_gel_surface_from_raw_output(case):
    exp = _expected()
    s = read_gel_surface(case, time=exp["final_time"], density=1000.0, wedge_angle_deg=2.0)
    a = 1.1e-3
    assert s.n_faces == exp["gel_faces"]
    assert np.all(np.diff(s.theta) > 0)
    np.testing.assert_allclose(np.hypot(s.x, s.r), a, rtol=3e-3)
    assert s.area_m2.sum() == pytest.approx(4 * math.pi * a**2, rel=3e-3)
    # full-precision values: static pressure in Pa is density times the raw kinematic values
    raw = np.loadtxt(next((case / "postProcessing" / "gelSurface" / "surface").glob("*/p_patch_gel.raw")))
    assert sorted(s.pressure_pa) == pytest.approx(sorted(1000.0 * raw[:, 3]), rel=1e-14)
    fp, fs = s.axial_force()
    assert fp == pytest.approx(exp["drag_pressure_n"], rel=1e-3)
    assert fp + fs == pytest.approx(exp["drag_n"], rel=2e-2)
    # front stagnation region is at high pressure, the wake at low pressure
    assert s.pressure_pa[-1] > 1000.0 > s.pressure_pa[0]


def test_patch_fluxes(case):
    exp = _expected()
    flux = read_patch_fluxes(case, time=exp["final_time"], density=1000.0, wedge_angle_deg=2.0)
    assert flux["inlet"]["pressure_n"] == pytest.approx(exp["inlet_pressure_force_n"], rel=1e-4)
    assert flux["inlet"]["momentum_n"] < 0 < flux["outlet"]["momentum_n"]
