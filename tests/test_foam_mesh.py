"""Unit tests of the fluid mesh generator and dictionary writer (no OpenFOAM needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import MeshError
from cosim.foam import MESH_LEVELS, block_layout, sphere_profile
from cosim.foam.foamdict import Words, format_value, write_foam_dict
from cosim.foam.mesh import normalise_profile, write_block_geometry
from cosim.hydraulics import choose_model

R, U, D = 1.7e-3, 6e-3, 15e-3


def _layout(profile, level="coarse"):
    return block_layout(profile, pipe_radius=R, upstream=U, downstream=D, level=MESH_LEVELS[level])


def test_sphere_profile_runs_pole_to_pole():
    p = sphere_profile(1e-3, n=31)
    assert p.shape == (31, 2)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 1e-3, rtol=1e-14)
    assert p[0, 0] < 0 and p[-1, 0] > 0
    assert np.all(np.diff(np.arctan2(p[:, 1], p[:, 0])) < 0)


@pytest.mark.parametrize("a", [1.1e-3, 1.65e-3, 0.98 * R])
def test_layout_geometry_on_a_sphere(a):
    lay = _layout(sphere_profile(a))
    v, ix = lay.vertices, lay.names
    np.testing.assert_allclose(v[ix["P1"]], [-a, 0], atol=1e-15)
    np.testing.assert_allclose(v[ix["P2"]], [a, 0], atol=1e-15)
    # shoulders on the sphere at 135 and 45 degrees
    for name, deg in (("S1", 135.0), ("S2", 45.0)):
        x, r = v[ix[name]]
        assert math.degrees(math.atan2(r, x)) == pytest.approx(deg, abs=1e-9)
        assert math.hypot(x, r) == pytest.approx(a, rel=2e-3)  # on the chord between profile points
    # block corners on the axis, the wall and the pipe ends
    assert v[ix["X0"]][0] == -U and v[ix["X3"]][0] == D
    for name in ("W1", "W2", "T0", "T3"):
        assert v[ix[name]][1] == R
    assert -U < v[ix["A1"]][0] < v[ix["P1"]][0] and v[ix["P2"]][0] < v[ix["A2"]][0] < D
    assert lay.gap_min == pytest.approx(R - a, rel=1e-12)
    # gel polyLines: interior points are the profile points, all on the sphere
    assert len(lay.edges) == 3
    for _, _, inner in lay.edges:
        np.testing.assert_allclose(np.hypot(inner[:, 0], inner[:, 1]), a, rtol=1e-12)


@pytest.mark.parametrize("level", list(MESH_LEVELS))
def test_cell_counts_and_gap_resolution(level):
    lv = MESH_LEVELS[level]
    lay = _layout(sphere_profile(1.1e-3), level)
    assert lay.cells() == lv.cells()
    assert _layout(None, level).cells() == lv.cells(empty=True)
    assert lv.n_gap >= 6  # cells across the gel-wall gap, whatever the gap
    # the count does not depend on the profile: fields can be copied between iterations
    assert _layout(sphere_profile(1.65e-3), level).cells() == lay.cells()


def test_coarse_is_a_few_thousand_cells():
    assert 1000 <= MESH_LEVELS["coarse"].cells() <= 5000
    counts = [MESH_LEVELS[n].cells() for n in ("coarse", "medium", "fine", "xfine")]
    assert counts == sorted(counts) and counts[-1] > 5 * counts[0]


def test_deformed_profile_is_meshed():
    t = np.linspace(math.pi, 0, 61)
    rho = 1.3e-3 * (1 + 0.15 * np.cos(2 * t) + 0.05 * np.cos(3 * t))
    lay = _layout(np.column_stack([rho * np.cos(t), rho * np.sin(t)]))
    assert lay.cells() == MESH_LEVELS["coarse"].cells()
    assert 0 < lay.gap_min < R


def test_bad_profiles_are_rejected():
    p = sphere_profile(1e-3)
    with pytest.raises(MeshError, match="upstream pole"):
        normalise_profile(p[::-1], R)
    with pytest.raises(MeshError, match="touches the pipe wall"):
        normalise_profile(sphere_profile(1.8e-3), R)
    q = p.copy()
    q[10], q[11] = p[11], p[10]
    with pytest.raises(MeshError, match="star-shaped"):
        normalise_profile(q, R)
    with pytest.raises(MeshError, match="shape"):
        normalise_profile(p[:, :1], R)
    with pytest.raises(MeshError, match="pipe too short"):
        block_layout(p, pipe_radius=R, upstream=1.2e-3, downstream=D, level=MESH_LEVELS["coarse"])


def test_block_geometry_file(tmp_path):
    lay = _layout(sphere_profile(1.1e-3))
    path = write_block_geometry(lay, tmp_path / "blockGeometry", thickness=1e-4)
    text = path.read_text()
    assert text.count("hex (") == 5
    assert text.count("polyLine") == 6  # three gel arcs on the front and the back of the slab
    for patch in ("inlet", "outlet", "pipe", "gel", "axis", "front", "back"):
        assert f"\n    {patch}\n" in text
    # numbers are written at full precision
    assert repr(float(lay.vertices[lay.names["S1"], 0])) in text


def test_foam_dict_serialiser(tmp_path):
    assert format_value(1e-6) == "1e-06"
    assert format_value([1, 2.5, "a"]) == "(1 2.5 a)"
    assert format_value(Words(["hex", [0, 1], [2, 1, 1]])) == "hex (0 1) (2 1 1)"
    assert format_value(True) == "true"
    path = write_foam_dict(tmp_path / "caseParameters", {"nu": 1e-6, "divU": "bounded Gauss upwind"})
    text = path.read_text()
    assert "FoamFile" in text and "nu              1e-06;" in text and "divU            bounded Gauss upwind;" in text
    with pytest.raises(TypeError):
        format_value(object())


def test_regime_choice():
    lam = choose_model("auto", gap_m=1e-5, pressure_drop_pa=1.0, density=1e3, viscosity=1e-3)
    assert lam[0] == "laminar" and "auto" in lam[1]
    turb = choose_model("auto", gap_m=0.6e-3, pressure_drop_pa=2000.0, density=1e3, viscosity=1e-3)
    assert turb[0] == "kOmegaSSTLM" and turb[2] == pytest.approx(2.0 * 1.2e-3 / 1e-6)
    resolved = choose_model("auto", gap_m=0.6e-3, pressure_drop_pa=2000.0, density=1e3, viscosity=1e-3,
                            regime="time-averaged")
    assert resolved[0] == "laminar" and "resolved in time" in resolved[1]
    forced = choose_model("laminar", gap_m=0.6e-3, pressure_drop_pa=2000.0, density=1e3, viscosity=1e-3)
    assert forced[0] == "laminar" and "requested" in forced[1]


def _cell_sizes(length: float, n: int, grading) -> np.ndarray:
    """The axial cell sizes blockMesh makes of an edge ``length`` long with ``n`` cells and ``grading`` (one
    expansion ratio, last/first cell, or multi-grading sections (length fraction, cell fraction, expansion))."""
    sections = grading if isinstance(grading, list) else [[1.0, 1.0, grading]]
    sizes = []
    for lf, cf, e in sections:
        m = int(round(cf * n))
        r = e ** (1.0 / (m - 1)) if m > 1 else 1.0
        h = np.ones(m) if r == 1.0 else r ** np.arange(m)
        sizes.append(lf * length * h / h.sum())
    return np.concatenate(sizes)


def test_the_axial_reference_lengths_are_the_scenes_default_pipe():
    from cosim.foam.mesh import AXIAL_REFERENCE
    from cosim.scene import Geometry

    g = Geometry()
    assert AXIAL_REFERENCE == (g.upstream_mm * 1e-3, g.downstream_mm * 1e-3)


@pytest.mark.parametrize("level", list(MESH_LEVELS))
@pytest.mark.parametrize("up, down", [(12e-3, 15e-3), (6e-3, 30e-3), (6e-3, 120e-3)])
def test_a_longer_pipe_keeps_the_cells_next_to_the_gel(level, up, down):
    """Beyond the reference lengths the inlet/outlet blocks keep the reference block's cells next to the gel
    exactly and add uniform cells no larger than its far-end cell: a longer pipe is not a coarser mesh near the
    gel (before, the level's counts were stretched over any length). The counts depend on the pipe alone."""
    lv = MESH_LEVELS[level]
    for a in (1.1e-3, 1.58e-3):
        ref = _layout(sphere_profile(a), level)
        long = block_layout(sphere_profile(a), pipe_radius=R, upstream=up, downstream=down, level=lv)
        for i, side in ((0, "inlet"), (-1, "outlet")):
            (corners, (n_ref, _), (g_ref, _)), (_, (n, _), (g, _)) = ref.blocks[i], long.blocks[i]
            x_ref = ref.vertices[list(corners[:2]), 0]
            x = long.vertices[list(long.blocks[i][0][:2]), 0]
            h_ref = _cell_sizes(abs(x_ref[1] - x_ref[0]), n_ref, g_ref)
            h = _cell_sizes(abs(x[1] - x[0]), n, g)
            assert h.sum() == pytest.approx(abs(x[1] - x[0]), rel=1e-12)
            extra = (up - U) if side == "inlet" else (down - D)
            if extra == 0:
                assert n == n_ref and g == g_ref
                continue
            near = h[-n_ref:] if side == "inlet" else h[:n_ref]  # the inlet block runs towards the gel
            np.testing.assert_allclose(near, h_ref, rtol=1e-12)
            rest = h[:-n_ref] if side == "inlet" else h[n_ref:]
            # uniform, no larger than the reference's far-end cell (a sphere's, whose block the extension is for)
            assert np.ptp(rest) <= 1e-12 * rest.max() and rest.max() <= h_ref.max() * (1 + 1e-9)
            assert rest.max() > 0.9 * h_ref.max()
        assert long.cells() == block_layout(sphere_profile(1.65e-3), pipe_radius=R, upstream=up, downstream=down,
                                            level=lv).cells()
    empty = block_layout(None, pipe_radius=R, upstream=up, downstream=down, level=lv)
    assert empty.blocks[0][1][0] == math.ceil(lv.n_pipe_x * (up + down) / (U + D) - 1e-9)  # its uniform cells
