"""The fluid side of the lined pipe (cosim.foam.lining): the block layout through a gel lining bonded to the wall,
its corners and surface angle (unit), and blockMesh, checkMesh and a laminar bore flow against Hagen-Poiseuille
(real OpenFOAM, coarse)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import MeshError, SolverError
from cosim.foam import FluidSolver, check_mesh, sphere_profile
from cosim.foam.lining import LINING_FACING, lining_corners, lining_layout
from cosim.foam.mesh import MESH_LEVELS, block_layout
from cosim.foam.meshers import MESHERS, fluid_layout, outline_objection
from cosim.foam.results import GelSurface
from solid.mesh import surface_angle

R, T, L = 1.7e-3, 0.3e-3, 6e-3  # pipe radius, lining thickness and length, m
U, D = 6e-3, 15e-3  # pipe before / after x = 0, m
MU, RHO = 1e-3, 1000.0
COARSE = MESH_LEVELS["coarse"]
PIPE = dict(pipe_radius=R, upstream=U, downstream=D)


def undeformed(n_face: int = 7, n_bore: int = 25) -> np.ndarray:
    """The undeformed lining's outline W1 -> C1 -> C2 -> W2 with points along every side (m)."""
    s = np.linspace(0.0, 1.0, n_face)
    up = np.column_stack([np.full(n_face, -L / 2), R - T * s])
    bore = np.column_stack([np.linspace(-L / 2, L / 2, n_bore), np.full(n_bore, R - T)])
    return np.vstack([up, bore[1:-1], up[::-1] * [-1.0, 1.0]])


def deformed(a: float = 0.15e-3, b: float = 0.1e-3, n_face: int = 15, n_bore: int = 61) -> np.ndarray:
    """A swollen lining's outline: end faces bulging ``b`` m outwards, the bore r = R - T - a cos(pi x / L)^2."""
    s = np.linspace(0.0, 1.0, n_face)
    up = np.column_stack([-L / 2 - b * np.sin(math.pi * s), R - T * s])
    x = np.linspace(-L / 2, L / 2, n_bore)
    bore = np.column_stack([x, R - T - a * np.cos(math.pi * x / L) ** 2])
    return np.vstack([up, bore[1:-1], up[::-1] * [-1.0, 1.0]])


# ------------------------------------------------------------------------------------------------ unit


@pytest.mark.parametrize("outline", [undeformed(2, 2), undeformed(), deformed()], ids=["4 points", "sides", "swollen"])
def test_corners_are_the_bore_ends(outline):
    i1, i2 = lining_corners(outline)
    assert outline[i1] == pytest.approx([-L / 2, R - T], abs=1e-12)
    assert outline[i2] == pytest.approx([L / 2, R - T], abs=1e-12)


def test_layout_has_the_sphere_patches_and_the_level_cells():
    lay = lining_layout(deformed(), **PIPE, level=COARSE)
    c = COARSE
    assert set(lay.patches) == {"inlet", "outlet", "pipe", "gel", "axis"}
    assert [len(lay.patches[k][1]) for k in ("inlet", "outlet", "pipe", "gel", "axis")] == [2, 2, 2, 3, 3]
    assert {k: t for k, (t, _) in lay.patches.items()} == {
        "inlet": "patch", "outlet": "patch", "pipe": "wall", "gel": "wall", "axis": "empty"}
    cells = [n for _, n, _ in lay.blocks]
    assert cells == [(c.n_inlet, c.n_cap), (c.n_inlet, c.n_gap), (c.n_arc, c.n_cap), (c.n_outlet, c.n_cap),
                     (c.n_outlet, c.n_gap)]
    assert lay.cells() == (c.n_inlet + c.n_outlet) * (c.n_cap + c.n_gap) + c.n_arc * c.n_cap
    assert lay.gap_min == pytest.approx(R - T - 0.15e-3, rel=1e-12)  # the narrowest bore radius
    assert lay.pole == (0.0, R) and lay.facing == LINING_FACING == -1.0
    assert lay.mesher == "lining" and lay.digest == f"lining:{lay.cells()}" and lay.has_gel
    # the bonded corners stay on the wall; the inlet is split at C1's radius
    v = lay.vertices
    assert v[lay.names["W1"]] == pytest.approx([-L / 2, R]) and v[lay.names["J0"]] == pytest.approx([-U, R - T])


def test_empty_pipe_is_the_block_layout_of_none():
    lining, blocks = (f(None, **PIPE, level=COARSE) for f in (lining_layout, block_layout))
    assert np.array_equal(lining.vertices, blocks.vertices)
    assert lining.blocks == blocks.blocks and lining.patches == blocks.patches and lining.edges == blocks.edges
    assert lining.digest == blocks.digest and lining.gap_min == blocks.gap_min == R


def test_sphere_layout_keeps_its_pole_and_digest():
    lay = fluid_layout("blocks", sphere_profile(1.1e-3), **PIPE, level=COARSE)
    assert lay.pole == (0.0, 0.0) and lay.facing == 1.0 and lay.digest == f"blocks:{COARSE.cells()}"


@pytest.mark.parametrize(("change", "match"), [
    (lambda p: p.__setitem__((0, 1), R - 1e-5), "start and end on the pipe wall"),
    (lambda p: p.__setitem__((-1, 1), R + 1e-5), "start and end on the pipe wall"),
    (lambda p: p.__setitem__((3, 1), R), "strictly inside the pipe"),
    (lambda p: p.__setitem__((10, 1), 0.0), "strictly inside the pipe"),
])
def test_malformed_outline_says_what_is_wrong(change, match):
    p = undeformed()
    change(p)
    with pytest.raises(MeshError, match=match):
        lining_corners(p, pipe_radius=R)
    assert match in outline_objection("lining", p, **PIPE, level=COARSE)


def test_a_sphere_outline_is_not_a_lining():
    with pytest.raises(MeshError, match="pipe wall"):
        lining_layout(sphere_profile(1.1e-3), **PIPE, level=COARSE)


@pytest.mark.parametrize("outline", [undeformed(), deformed()], ids=["undeformed", "swollen"])
def test_surface_angle_runs_strictly_from_pi_to_zero(outline):
    lay = lining_layout(outline, **PIPE, level=COARSE)
    theta = surface_angle(outline[:, 0], outline[:, 1], pole=lay.pole, facing=lay.facing)
    assert theta[0] == math.pi and theta[-1] == 0.0
    assert np.all(np.diff(theta) < 0)


def test_bore_tangent_points_downstream():
    """The shear's direction on a lining: +x on the bore (normal -r), -r down the upstream face (normal -x)."""
    normal = np.array([[0.0, -1.0], [-1.0, 0.0], [1.0, 0.0]])
    z = np.zeros(3)
    surf = GelSurface(z, z, z, z, np.ones(3), np.ones(3), normal, facing=LINING_FACING)
    assert surf.tangent == pytest.approx(np.array([[1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]))
    assert surf.axial_force() == pytest.approx((0.0, 1.0))  # unit shear on a unit bore face: +1 N along x


def test_registry_and_solver_take_the_lining(tmp_path):
    assert "lining" in MESHERS
    fs = FluidSolver(tmp_path / "case", **PIPE, fluid_mesher="lining")
    assert fs.admissible(deformed()) is None
    assert "pipe wall" in fs.admissible(sphere_profile(1.1e-3))
    with pytest.raises(SolverError, match="regenerate"):
        FluidSolver(tmp_path / "moved", **PIPE, fluid_mesher="lining", mesh_motion="moveMesh")


# ------------------------------------------------------------------------------------------- OpenFOAM


@pytest.mark.foam
@pytest.mark.parametrize("shape", [undeformed, deformed])
def test_lining_mesh_passes_check_mesh(tmp_path, shape):
    fs = FluidSolver(tmp_path / "case", **PIPE, fluid_mesher="lining", model="laminar")
    fs.prepare_case(shape())  # blockMesh, extrudeMesh and checkMesh; MeshError on a failed check
    log = check_mesh(fs.case_dir).read_text()
    expected = lining_layout(shape(), **PIPE, level=COARSE).cells()
    assert f"cells:            {expected}" in log and "Mesh OK." in log


def _cell_centres_and_p(case, wedge_angle_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, r (m, r corrected from the wedge chord) and p (kinematic) of every cell at the case's last time."""
    import pyvista as pv

    foam = case / "case.foam"
    foam.touch()
    reader = pv.OpenFOAMReader(str(foam))
    reader.set_active_time_value(reader.time_values[-1])
    mesh = reader.read()["internalMesh"]
    c = np.asarray(mesh.cell_centers().points, dtype=float)
    half = math.radians(wedge_angle_deg) / 2
    return c[:, 0], c[:, 1] / math.cos(half), np.asarray(mesh.cell_data["p"], dtype=float)


@pytest.mark.foam
def test_laminar_bore_flow_is_hagen_poiseuille(tmp_path):
    """0.05 Pa (static) over the pipe: a bore Reynolds number about 3. In the middle third of the bore the axial
    pressure gradient is Hagen-Poiseuille's, -8 mu Q / (pi r_b^4) with the solver's Q, within 1% (measured: 0.14%
    at coarse); the gel surface is sorted by its angle, its pressure falls along the bore, its shear drags the
    gel downstream."""
    fs = FluidSolver(tmp_path / "case", **PIPE, density=RHO, viscosity=MU, level="coarse", fluid_mesher="lining",
                     model="laminar", inlet="static", inlet_pressure_pa=0.05)
    res = fs.solve(undeformed())
    rb = R - T
    assert res.converged and res.model == "laminar" and res.mesher == "lining"
    assert 0.5 < res.reynolds < 10
    x, r, p = _cell_centres_and_p(res.case_dir, fs.wedge_angle_deg)
    middle = (np.abs(x) < L / 6) & (r < rb)
    slope = np.polyfit(x[middle], RHO * p[middle], 1)[0]
    hp = -8 * MU * res.flow_rate_m3s / (math.pi * rb**4)
    print(f"bore pressure gradient {slope:.6g} Pa/m, Hagen-Poiseuille {hp:.6g} Pa/m, "
          f"relative difference {slope / hp - 1:+.2e}, Re {res.reynolds:.3g}")
    assert slope == pytest.approx(hp, rel=1e-2)

    s = res.surface
    assert s.n_faces > 0 and np.all(np.diff(s.theta) > 0) and np.all((s.theta > 0) & (s.theta < math.pi))
    bore = np.abs(s.r - rb) < 1e-3 * rb
    assert bore.sum() == COARSE.n_arc
    order = np.argsort(s.x[bore])
    assert np.all(np.diff(s.pressure_pa[bore][order]) < 0)
    assert np.all(s.shear_pa[bore] > 0)
    assert np.allclose(s.normal[bore], [0.0, -1.0], rtol=0.0, atol=1e-9)  # out of the gel, towards the axis
    # the bore's shear is the wall shear of Poiseuille flow there, 4 mu Q / (pi r_b^3), in the middle third
    mid = bore & (np.abs(s.x) < L / 6)
    tau = 4 * MU * res.flow_rate_m3s / (math.pi * rb**3)
    print(f"bore wall shear {s.shear_pa[mid].min():.5g} .. {s.shear_pa[mid].max():.5g} Pa, Poiseuille {tau:.5g} Pa")
    assert s.shear_pa[mid] == pytest.approx(tau, rel=1e-2)  # measured: 0.2%
