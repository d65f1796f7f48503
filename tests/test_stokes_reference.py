"""The Taylor-Hood creeping-flow reference against Haberman & Sayre and the momentum balance (no OpenFOAM)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from stokes_reference import haberman_sayre_poiseuille, sphere_in_pipe_mesh, stokes_sphere_drag

R = 1.7e-3


def test_mesh_is_valid_and_follows_the_sphere():
    a = 0.5 * R
    mesh, facets = sphere_in_pipe_mesh(a, R, 6e-3, 15e-3, 16)
    x, y = mesh.p[:, mesh.t]
    area = 0.5 * np.abs((x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]))
    assert np.all(area > 0)  # no collapsed triangles
    # no overlaps or holes: the triangles tile the half plane minus the half disk (polygonal, 16 chords)
    chords = 16 * 0.5 * a**2 * math.sin(math.pi / 16)
    assert area.sum() == pytest.approx(R * (6e-3 + 15e-3 + 2 * a) - chords, rel=1e-12)
    sphere_nodes = np.unique(mesh.facets[:, facets["sphere"]])
    np.testing.assert_allclose(np.hypot(*mesh.p[:, sphere_nodes]), a, rtol=1e-12)
    assert len(facets["sphere"]) == 16
    assert sum(len(f) for f in facets.values()) == len(mesh.boundary_facets())


def test_drag_converges_to_haberman_sayre_within_one_percent():
    """K = F / (6 pi mu a U_max) at a/R = 0.5 on three meshes: converging (second order) to within 1% of
    K_P = 4.9725 (measured 4.9487, 4.9824, 4.9920; n = 128 gives 4.9945)."""
    ks = [stokes_sphere_drag(0.5 * R, R, upstream=6e-3, downstream=15e-3, n=n).k for n in (16, 32, 64)]
    d1, d2 = ks[1] - ks[0], ks[2] - ks[1]
    assert 0 < d2 < 0.5 * d1  # monotone, at least first order
    extrapolated = ks[2] + d2 ** 2 / (d1 - d2)
    assert extrapolated == pytest.approx(haberman_sayre_poiseuille(0.5), rel=1e-2)
    assert haberman_sayre_poiseuille(0.5) == pytest.approx(4.9725, abs=1e-4)


def test_axial_momentum_balance_closes():
    """Pressure drop on the section = force on sphere + force on wall (creeping flow, equal end profiles)."""
    d = stokes_sphere_drag(0.5 * R, R, upstream=6e-3, downstream=15e-3, n=64)
    balance = (d.force_n + d.wall_force_n) / (d.pressure_drop_pa * math.pi * R**2)
    assert balance == pytest.approx(1.0, abs=2.5e-2)  # 0.981 at n = 64; corner DOFs converge at first order
