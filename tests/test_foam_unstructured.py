"""The unstructured fluid mesher (gmsh, cosim.foam.unstructured) and the mesher choice (cosim.foam.meshers):
outlines the blocks cannot take, the cells across the gap, checkMesh, and the verified flows on its mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import MeshError
from cosim.foam import FluidSolver, check_mesh, sphere_profile
from cosim.foam.mesh import MESH_LEVELS, block_layout, normalise_profile
from cosim.foam.meshers import MESHERS, fluid_layout
from cosim.foam.unstructured import check_outline, meridian_mesh, meridian_sizes

R, U, D = 1.7e-3, 6e-3, 15e-3
MU, RHO = 1e-3, 1000.0
GEOMETRY = dict(pipe_radius=R, upstream=U, downstream=D)


def cup_outline(a: float = 1.1e-3, lean: float = 1.2, n: int = 121) -> np.ndarray:
    """A gel whose equator is carried downstream past its shoulders: x = a cos t + lean a sin^6 t, r = a sin t
    (m). Its polar angle rises again between t = pi/2 and pi/3, about the core centre and about the midpoint
    of its poles: not star-shaped."""
    t = np.linspace(math.pi, 0.0, n)
    return np.column_stack([a * np.cos(t) + lean * a * np.sin(t) ** 6, a * np.sin(t)])


def necked_outline(n: int = 161) -> np.ndarray:
    """A gel necked downstream of its equator, r = 1.58 sin t (1 - 0.7 exp(-((t - 1.1) / 0.3)^2)) mm,
    x = 1.6 cos t mm, 0.15 mm from the wall: the neck hides part of the downstream lobe from the core centre."""
    t = np.linspace(math.pi, 0.0, n)
    r = 1.58e-3 * np.sin(t) * (1 - 0.7 * np.exp(-(((t - 1.1) / 0.3) ** 2)))
    return np.column_stack([1.6e-3 * np.cos(t), r])


def _solver(tmp_path, **kw) -> FluidSolver:
    args = dict(**GEOMETRY, density=RHO, viscosity=MU, level="coarse", fluid_mesher="unstructured")
    args.update(kw)
    return FluidSolver(tmp_path / "case", **args)


def test_the_cup_and_the_neck_are_outlines_the_blocks_cannot_take():
    for outline in (cup_outline(), necked_outline()):
        with pytest.raises(MeshError):
            block_layout(normalise_profile(outline, R), **GEOMETRY, level=MESH_LEVELS["coarse"])
        assert np.array_equal(check_outline(outline, **GEOMETRY)[1:-1], outline[1:-1])


def test_outlines_the_unstructured_mesher_refuses_say_why():
    with pytest.raises(MeshError, match="crosses itself"):
        loop = [(-1, 0), (-0.8, 0.6), (0.4, 0.6), (0.4, 1.0), (0, 1.0), (0, 0.3), (1, 0)]
        check_outline(1e-3 * np.array(loop, dtype=float), **GEOMETRY)
    with pytest.raises(MeshError, match="touches the pipe wall"):
        check_outline(sphere_profile(R), **GEOMETRY)
    with pytest.raises(MeshError, match="inlet or outlet"):
        check_outline(sphere_profile(1e-3) + np.array([14.8e-3, 0.0]), **GEOMETRY)
    with pytest.raises(MeshError, match="axis"):
        check_outline(sphere_profile(1e-3) + np.array([0.0, 1e-4]), **GEOMETRY)


@pytest.mark.parametrize(("level", "outline"), [("coarse", "cup"), ("coarse", "neck"), ("coarse", "gap2pc"),
                                               ("medium", "cup")])
def test_at_least_the_levels_cells_across_the_narrowest_gap(level, outline):
    """The cells the shortest gel-wall segment crosses (on the 2D mesh) are at least the level's n_gap."""
    prof = {"cup": cup_outline(), "neck": necked_outline(), "gap2pc": sphere_profile(0.98 * R)}[outline]
    sizes = meridian_sizes(MESH_LEVELS[level])
    mesh = meridian_mesh(prof, **GEOMETRY, sizes=sizes, thickness=1e-4)
    assert mesh.cells_across_gap >= MESH_LEVELS[level].n_gap
    assert mesh.gap_min == pytest.approx(R - prof[:, 1].max())


def test_the_same_outline_gives_the_same_mesh():
    a = fluid_layout("unstructured", cup_outline(), **GEOMETRY, level=MESH_LEVELS["coarse"])
    b = fluid_layout("unstructured", cup_outline(), **GEOMETRY, level=MESH_LEVELS["coarse"])
    assert a.mesh.msh == b.mesh.msh and a.digest == b.digest


def test_auto_keeps_the_blocks_for_stage_1_and_switches_on_an_outline_they_cannot_take():
    assert set(MESHERS) == {"auto", "blocks", "unstructured", "lining"}  # lining: the lined pipe, not in auto
    stage1 = fluid_layout("auto", sphere_profile(1.0906e-3), **GEOMETRY, level=MESH_LEVELS["coarse"])
    assert stage1.mesher == "blocks" and "auto" in stage1.reason
    cup = fluid_layout("auto", cup_outline(), **GEOMETRY, level=MESH_LEVELS["coarse"])
    assert cup.mesher == "unstructured" and "blocks would fold" in cup.reason and "star-shaped" in cup.reason


@pytest.mark.foam
@pytest.mark.parametrize("outline", ["cup", "neck"])
def test_unstructured_mesh_of_an_outline_the_blocks_cannot_take_passes_checkmesh(tmp_path, outline):
    prof = cup_outline() if outline == "cup" else necked_outline()
    fs = _solver(tmp_path)
    assert fs.admissible(prof) is None
    assert FluidSolver(tmp_path / "b", **GEOMETRY, fluid_mesher="blocks").admissible(prof) is not None
    fs.prepare_case(prof)  # runs checkMesh; MeshError on a failed check
    text = check_mesh(fs.case_dir).read_text()
    assert "Mesh OK." in text
    boundary = (fs.case_dir / "constant" / "polyMesh" / "boundary").read_text()
    for patch, kind in (("gel", "wall"), ("pipe", "wall"), ("front", "wedge"), ("back", "wedge")):
        assert f"{patch}\n    {{\n        type            {kind};" in boundary


@pytest.mark.foam
def test_hagen_poiseuille_on_the_unstructured_mesh(tmp_path):
    """The block mesh's reference (tests/test_foam_solver.py): Q = pi R^4 dp / (8 mu L) within 0.5%."""
    dp = 0.1
    fs = _solver(tmp_path, inlet_pressure_pa=dp, model="laminar", inlet="static")
    res = fs.solve(None)
    theta = math.radians(fs.wedge_angle_deg)
    q_exact = math.pi * R**4 * dp / (8 * MU * (U + D)) * math.sin(theta) / theta
    assert res.converged and res.mesher == "unstructured"
    assert res.flow_rate_m3s == pytest.approx(q_exact, rel=5e-3)
    assert res.pipe_force_n == pytest.approx(-(res.inlet_pressure_force_n + res.outlet_pressure_force_n), rel=1e-2)


@pytest.mark.foam
def test_haberman_sayre_sphere_on_the_unstructured_mesh(tmp_path):
    """Creeping flow past a sphere, a/R = 0.5: K_P = 4.9725 within the block mesh's coarse tolerance (5%)."""
    a = 0.5 * R
    fs = _solver(tmp_path, inlet_pressure_pa=0.01, model="laminar", inlet="static")
    res = fs.solve(sphere_profile(a))
    u_max = 2 * res.flow_rate_m3s / (math.pi * R**2)
    assert res.drag_n == pytest.approx(6 * math.pi * MU * a * u_max * 4.9725, rel=5e-2)
    fp, fs_ = res.surface.axial_force()
    assert fp == pytest.approx(res.drag_pressure_n, rel=1e-3)
    assert res.surface.area_m2.sum() == pytest.approx(4 * math.pi * a**2, rel=3e-3)


def test_the_scene_names_a_bad_mesher_and_the_plan_says_which_mesher_meshes_each_stage():
    from cosim.errors import SceneError
    from cosim.plan import make_plan
    from cosim.scene import default_scene, parse_scene

    with pytest.raises(SceneError, match="fluid_mesher"):
        parse_scene({"mesh": {"fluid_mesher": "gmsh"}})
    scene = default_scene()
    assert scene.mesh.fluid_mesher == "auto"
    for stage in make_plan(scene).stages:
        assert any(r.startswith("fluid mesher blocks: fluid_mesher auto -> blocks") for r in stage.reasons)
    forced = make_plan(scene.replace("mesh", fluid_mesher="unstructured")).stages[0]
    assert any(r.startswith("fluid mesher unstructured") for r in forced.reasons)


class _BlockMeshFailsItsCheck(FluidSolver):
    """A solver whose block meshes fail checkMesh (as a gel carried far downstream made them do)."""

    def mesh_case(self, case):
        if (case / "system" / "blockGeometry").is_file():
            raise MeshError("checkMesh failed: ***Error in face pyramids", log=str(case / "log.checkMesh"))
        super().mesh_case(case)


@pytest.mark.foam
def test_auto_meshes_unstructured_where_the_block_mesh_fails_its_check(tmp_path):
    args = dict(**GEOMETRY, density=RHO, viscosity=MU, level="coarse", inlet_pressure_pa=0.01, model="laminar",
                inlet="static")
    res = _BlockMeshFailsItsCheck(tmp_path / "auto", **args, fluid_mesher="auto").solve(sphere_profile(0.5 * R))
    assert res.converged and res.mesher == "unstructured" and "checkMesh" in res.mesher_reason
    with pytest.raises(MeshError, match="checkMesh failed"):
        _BlockMeshFailsItsCheck(tmp_path / "blocks", **args, fluid_mesher="blocks").solve(sphere_profile(0.5 * R))
