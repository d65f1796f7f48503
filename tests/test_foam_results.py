"""Reader tests on a committed real OpenFOAM output (no OpenFOAM needed).

tests/data/foam/stage1_coarse is a finished coarse case (gel radius 1.1 mm, 2000 Pa total inlet,
kOmegaSST, 2-degree wedge): mesh and final p, U (gzipped), the last 60 rows of the function-object
columns, raw gel-surface files and
the FlowResult summary the solver returned for it (``result.json``).
"""

from __future__ import annotations

import gzip
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import SolverError
from cosim.foam.polymesh import face_centres_and_areas, mesh_instance, patch_geometry, read_points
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


def _pyvista_patch(case: Path, patch: str, time: float):
    """The float32 geometry the results reader used before (pyvista's OpenFOAM reader), as a reference."""
    import pyvista as pv

    (case / "case.foam").touch()
    reader = pv.OpenFOAMReader(str(case / "case.foam"))
    reader.cell_to_point_creation = False
    reader.set_active_time_value(min(reader.time_values, key=lambda t: abs(t - time)))
    reader.disable_all_patch_arrays()
    reader.enable_patch_array(f"patch/{patch}")
    poly = reader.read()["boundary"][patch]
    area = poly.compute_cell_sizes(length=False, area=True, volume=False).cell_data["Area"]
    normals = poly.compute_normals(cell_normals=True, point_normals=False, auto_orient_normals=False)
    return np.asarray(area, dtype=float), np.asarray(normals.cell_data["Normals"], dtype=float)


def _write_moved_points(case: Path, time: str, scale: tuple[float, float, float]) -> Path:
    """The constant mesh's points scaled per axis, written as ``<time>/polyMesh/points`` (ascii)."""
    constant = case / "constant" / "polyMesh" / "points.gz"
    pts = read_points(constant) * np.asarray(scale)
    head = gzip.decompress(constant.read_bytes()).decode().partition(f"\n{len(pts)}\n(")[0]
    moved = case / time / "polyMesh" / "points"
    moved.parent.mkdir(parents=True, exist_ok=True)
    body = "\n".join("({!r} {!r} {!r})".format(*map(float, p)) for p in pts)
    moved.write_text(f"{head}\n{len(pts)}\n(\n{body}\n)\n")
    return moved


def test_float64_gel_geometry_matches_the_float32_reader(case):
    """Face by face, in the same order: areas to 1e-6 relative, unit normals to 2e-6 (float32 round-off)."""
    geo = patch_geometry(case, "gel", 204.0)
    assert geo.centre.dtype == np.float64 and geo.area_vector.dtype == np.float64
    area, normal = _pyvista_patch(case, "gel", 204.0)
    assert len(area) == len(geo.area) == _expected()["gel_faces"]
    np.testing.assert_allclose(geo.area, area, rtol=1e-6)
    np.testing.assert_allclose(geo.normal, normal, rtol=0, atol=2e-6)
    # the centres are OpenFOAM's own Cf: those the raw surface output was written at
    raw = np.loadtxt(case / "postProcessing" / "gelSurface" / "surface" / "204" / "p_patch_gel.raw")
    np.testing.assert_allclose(geo.centre, raw[:, :3], rtol=0, atol=1e-15)


@pytest.mark.parametrize("patch", ["inlet", "outlet", "pipe"])
def test_float64_geometry_of_other_patches(case, patch):
    geo = patch_geometry(case, patch, 204.0)
    area, normal = _pyvista_patch(case, patch, 204.0)
    np.testing.assert_allclose(geo.area, area, rtol=3e-6)
    np.testing.assert_allclose(geo.normal, normal, rtol=0, atol=2e-6)


def test_face_geometry_of_a_planar_polygon_is_exact():
    """A unit square split oddly and a right triangle: centres and area vectors in closed form."""
    pts = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    geo = face_centres_and_areas(pts, [[0, 1, 2, 3], [0, 1, 4]])
    np.testing.assert_allclose(geo.centre, [[1, 0.5, 0], [2 / 3, 0, 1 / 3]], atol=1e-15)
    np.testing.assert_allclose(geo.area_vector, [[0, 0, 2], [0, -1, 0]], atol=1e-15)


def test_geometry_follows_the_polymesh_of_the_reported_time(case):
    """A mesh moved into a time directory is the one the fields of that time (and later) belong to."""
    constant = case / "constant" / "polyMesh" / "points.gz"
    moved = _write_moved_points(case, "150", (1.0, 1.1, 1.1))
    assert mesh_instance(case, "points", 100.0) == constant
    assert mesh_instance(case, "points", 204.0) == moved
    assert mesh_instance(case, "faces", 204.0).parent == constant.parent
    before = patch_geometry(case, "gel", 100.0)
    after = patch_geometry(case, "gel", 204.0)
    # y and z scaled by 1.1: the radial coordinate of the centres by 1.1, the areas by 1.1 to 1.21
    np.testing.assert_allclose(after.centre[:, 1], 1.1 * before.centre[:, 1], rtol=1e-12)
    ratio = after.area / before.area
    assert np.all(ratio > 1.1 - 1e-9) and np.all(ratio < 1.21 + 1e-9)
    area, _ = _pyvista_patch(case, "gel", 204.0)  # the reader too takes the moved points (float32 round-off)
    np.testing.assert_allclose(after.area, area, rtol=2e-6)


def test_gel_surface_rejects_raw_output_of_another_mesh(case):
    _write_moved_points(case, "204", (1.2, 1.0, 1.0))
    with pytest.raises(SolverError, match="does not match the polyMesh"):
        read_gel_surface(case, time=204.0, density=1000.0, wedge_angle_deg=2.0)


def test_monitor_files_read_again_give_the_rows_of_a_whole_parse(tmp_path):
    """read_columns and read_solver_info reuse the lines parsed by an earlier read only while the file still
    begins with them: a file that grew (a partial last line, later completed), one rewritten with other
    values of the same length, and one cut shorter all read as a parse of the whole file would."""
    from cosim.foam.results import read_columns, read_solver_info

    dat = tmp_path / "surfaceFieldValue.dat"
    dat.write_text("# Time sum(phi)\n1 (1.5 2.5)\n2 (3.5 4.5)\n3 (5.5")
    np.testing.assert_array_equal(read_columns(dat), [[1, 1.5], [2, 3.5], [3, 5.5]])  # the partial line sets the width
    with open(dat, "a") as fh:
        fh.write(" 6.5)\n4 (7.5 8.5)\n")
    np.testing.assert_array_equal(read_columns(dat), [[1, 1.5, 2.5], [2, 3.5, 4.5], [3, 5.5, 6.5], [4, 7.5, 8.5]])
    dat.write_text("# Time sum(phi)\n1 (9.5 2.5)\n2 (3.5 4.5)\n3 (5.5 6.5)\n4 (7.5 8.5)\n")  # same size
    assert read_columns(dat)[0, 1] == 9.5
    dat.write_text("# Time sum(phi)\n1 (1.5 2.5)\n")
    np.testing.assert_array_equal(read_columns(dat), [[1, 1.5, 2.5]])
    info = tmp_path / "solverInfo.dat"
    info.write_text("# Solver information\n# Time U_solver Ux_initial converged\n1 smoothSolver 0.5 false\n")
    assert set(read_solver_info(info)) == {"Time", "Ux_initial"}
    with open(info, "a") as fh:
        fh.write("2 smoothSolver 0.25 true\n")
    out = read_solver_info(info)
    np.testing.assert_array_equal(out["Ux_initial"], [0.5, 0.25])
    np.testing.assert_array_equal(out["Time"], [1, 2])
