"""moveMesh for coupling increments: the gel-point displacement, the moved mesh, the fallback to blockMesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.foam import FluidSolver, sphere_profile
from cosim.foam.mesh import normalise_profile
from cosim.foam.motion import MeshQuality, mesh_quality, patch_points, profile_displacement, read_points

R, U, D = 1.7e-3, 6e-3, 15e-3


def _revolved(profile, phis):
    """Points of an (x, r) profile in the planes at angles phis about the x axis, (n * len(phis), 3)."""
    return np.concatenate([np.column_stack([profile[:, 0], profile[:, 1] * math.cos(p), profile[:, 1] * math.sin(p)])
                           for p in phis])


def test_displacement_scales_a_sphere_in_each_points_wedge_plane():
    old = sphere_profile(1.1e-3, n=31)
    new = old * 1.01
    phis = np.radians([-1.0, 1.0])
    # points on the polyline: vertices and mid-segment points, in both wedge planes
    mid = 0.5 * (old[:-1] + old[1:])
    pts = _revolved(np.vstack([old, mid]), phis)
    moved = pts + profile_displacement(pts, old, new)
    expect = _revolved(np.vstack([new, 0.5 * (new[:-1] + new[1:])]), phis)
    np.testing.assert_allclose(moved, expect, rtol=0, atol=1e-15)
    # the angle about the axis is kept exactly where r > 0
    r = np.hypot(pts[:, 1], pts[:, 2]) > 1e-12
    np.testing.assert_allclose(np.arctan2(moved[r, 2], moved[r, 1]), np.arctan2(pts[r, 2], pts[r, 1]), atol=1e-12)


def test_displacement_follows_a_non_uniform_shape_change():
    """A local bulge: a point keeps its segment and fraction, so it lands on the new polyline."""
    old = sphere_profile(1.1e-3, n=41)
    theta = np.arctan2(old[:, 1], old[:, 0])
    new = old * (1.0 + 0.05 * np.exp(-((theta - 1.2) / 0.3) ** 2))[:, None]
    f = 0.37
    on_old = old[:-1] + f * np.diff(old, axis=0)
    on_new = new[:-1] + f * np.diff(new, axis=0)
    pts = _revolved(on_old, [math.radians(1.0)])
    moved = pts + profile_displacement(pts, old, new)
    np.testing.assert_allclose(moved, _revolved(on_new, [math.radians(1.0)]), rtol=0, atol=1e-15)


def test_displacement_rejects_profiles_of_different_length():
    with pytest.raises(ValueError, match="profiles"):
        profile_displacement(np.zeros((3, 3)), sphere_profile(1e-3, n=11), sphere_profile(1e-3, n=12))


def test_quality_bounds_reject_a_bad_mesh(tmp_path):
    log = tmp_path / "log.checkMesh"
    log.write_text("    Mesh non-orthogonality Max: 71.5 average: 10\n    Max skewness = 0.9 OK.\n\nMesh OK.\n")
    q = mesh_quality(log)
    assert q == MeshQuality(True, 71.5, 0.9, ())
    ok, why = q.acceptable()
    assert not ok and "non-orthogonality 71.5" in why
    log.write_text(" ***Zero or negative cell volume detected.  Minimum negative volume: -1e-15\n")
    ok, why = mesh_quality(log).acceptable()
    assert not ok and "negative cell volume" in why


@pytest.mark.foam
def test_movemesh_puts_the_gel_on_the_new_profile_and_matches_a_regenerated_mesh(tmp_path):
    """Cold solve, then a 1% swelling step by moveMesh and by blockMesh: the same flow rate within 0.1% and drag
    within 0.3%. The two meshes have the same cells at slightly different places, so their answers differ by a
    discretisation difference; on the default transition model (more mesh-sensitive than kOmegaSST, which
    agreed to 0.1%) the drag differs by 0.16%, a tenth of the coarse level's drag mesh error (1.6%,
    docs/accuracy.md).

    The moved gel points must lie on the surface of revolution of the new profile (within the chord sagitta
    of its polyline, 2e-4 of the radius for 121 points) in their own wedge planes, and the moved mesh
    must be the patch-ordered displacement applied to the old points (checks the point order written).
    """
    prof = normalise_profile(sphere_profile(1.1e-3, n=121), R)
    results = {}
    for motion in ("moveMesh", "regenerate"):
        fs = FluidSolver(tmp_path / motion, pipe_radius=R, upstream=U, downstream=D, level="coarse",
                         tolerance=1e-5, mesh_motion=motion)
        fs.solve(prof)
        before = read_points(fs.case_dir)
        results[motion] = fs.solve(prof * 1.01)
        if motion == "moveMesh":
            labels = patch_points(fs.case_dir, "gel")
            after = read_points(fs.case_dir)
            np.testing.assert_allclose(after[labels] - before[labels],
                                       profile_displacement(before[labels], prof, prof * 1.01), rtol=0, atol=1e-12)
            p = after[labels]
            r = np.hypot(p[:, 1], p[:, 2])
            rad = np.hypot(p[:, 0], r)
            assert np.all(rad <= 1.1e-3 * 1.01 * (1 + 1e-12)) and np.all(rad >= 1.1e-3 * 1.01 * (1 - 2e-4))
            off_axis = r > 1e-9
            assert np.allclose(np.abs(np.degrees(np.arctan2(p[off_axis, 2], p[off_axis, 1]))), 1.0, atol=1e-9)
    moved, regen = results["moveMesh"], results["regenerate"]
    assert moved.mesh == "moveMesh" and regen.mesh == "blockMesh"
    assert moved.warm_started and regen.warm_started
    assert moved.drag_n == pytest.approx(regen.drag_n, rel=3e-3)
    assert moved.flow_rate_m3s == pytest.approx(regen.flow_rate_m3s, rel=1e-3)


@pytest.mark.foam
def test_a_move_that_ruins_the_mesh_falls_back_to_blockmesh(tmp_path):
    """From a 1.1 mm to a 1.65 mm gel in one step: the moved gap cells fail the checks; blockMesh takes over."""
    fs = FluidSolver(tmp_path / "case", pipe_radius=R, upstream=U, downstream=D, level="coarse",
                     tolerance=1e-3, mesh_motion="moveMesh")
    fs.solve(normalise_profile(sphere_profile(1.1e-3, n=121), R))
    res = fs.solve(normalise_profile(sphere_profile(1.65e-3, n=121), R))
    assert res.mesh.startswith("blockMesh (moved mesh rejected: "), res.mesh
    assert res.converged
