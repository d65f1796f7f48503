"""A gel lining bonded to the pipe wall (GelShellSolver.lining) against its 1D radial reference.

Far from its ends a lining at least 20 thicknesses long is a generalised plane-strain problem (the bond holds
the axial stretch at the reference state's and the radius at the wall; solid.reference.lining_reference
solves it with solve_bvp). The reference itself is checked against the flat layer bonded to a rigid substrate,
its thin limit, whose one unknown (the thickness stretch) follows from a scalar equation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from solid import GelMaterial, SurfaceLoad
from solid.fem import GelShellSolver
from solid.material import free_swelling_stretch
from solid.mesh import lining_mesh
from solid.reference import lining_reference

MAT = GelMaterial()
PIPE, THICK = 1.7e-3, 0.3e-3
#: the paper's pH stages span 4.15-5.6 (beyond about pH 5.9 the tangent's smallest eigenvalue nears zero: the
#: bore's compressed surface approaches a wrinkling bifurcation, where the 1D reference stops describing it)
PH = [3.0, 4.15, 5.0, 5.6]


@pytest.fixture(scope="module")
def path():
    """The coarse lining continued through PH: mid-length bore radius (m) at each."""
    s = GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=THICK, length=20 * THICK, level="coarse")
    out = {}
    for pH in PH:
        s.solve(pH)
        out[pH] = s.bore_radius()
    return out


def test_the_reference_is_stress_free_at_the_reference_pH():
    ref = lining_reference(MAT, 2.0, pipe_radius=PIPE, thickness=THICK)
    assert np.allclose(ref.r, ref.R, rtol=1e-10) and np.allclose(ref.sigma_r_pa, 0.0, atol=1e-6)


@pytest.mark.parametrize("pH", [4.15, 5.6])
def test_a_thin_lining_swells_as_a_flat_bonded_layer(pH):
    """Thickness t << R: the layer's thickness stretch L_r solves sigma_r = 0 with both in-plane stretches held at
    lambda0, Nv (L_r^2 - 1) / J + h(J) = 0, J = lambda0^2 L_r; curvature corrects it by O(t / R) (here 1e-3)."""
    lam0 = float(free_swelling_stretch(MAT, 2.0))

    def sigma_r(Lr):
        J = lam0**2 * Lr
        return MAT.Nv * (Lr**2 - 1.0) / J + MAT.osmotic(np.array([J]), pH)[0][0]

    Lr = brentq(sigma_r, lam0 * (1 + 1e-9), 50.0 * lam0)
    t = 1e-3 * PIPE
    ref = lining_reference(MAT, pH, pipe_radius=PIPE, thickness=t)
    swollen = PIPE - ref.bore_radius
    assert swollen / t == pytest.approx(Lr / lam0, rel=3e-3)


def test_the_mid_length_bore_equals_the_radial_reference(path):
    """The coarse lining's mid-length bore radius within 5e-4 of the 1D reference at each pH (measured: at most
    1.7e-5, at pH 5.6; benchmarks/lining_reference.csv has every level and pH)."""
    for pH, bore in path.items():
        ref = lining_reference(MAT, pH, pipe_radius=PIPE, thickness=THICK)
        assert bore == pytest.approx(ref.bore_radius, rel=5e-4), pH
    assert path[5.6] < path[4.15] < path[3.0] < PIPE - THICK  # the lining swells inward


def test_a_uniform_bore_pressure_compresses_as_the_reference_says():
    """A uniform 20 kPa traction on the wetted surface: the mid-length bore moves as the reference's
    sigma_r(A) = -p (the load reaches the lining through the surface angle about the wall), within 1e-3 of the
    reference's change."""
    s = GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=THICK, length=20 * THICK, level="coarse")
    s.solve(5.0)
    free = s.bore_radius()
    s.solve(5.0, SurfaceLoad.uniform(20e3))
    loaded = s.bore_radius()
    ref0 = lining_reference(MAT, 5.0, pipe_radius=PIPE, thickness=THICK)
    ref = lining_reference(MAT, 5.0, pipe_radius=PIPE, thickness=THICK, pressure_pa=20e3)
    assert loaded > free  # compressed: the bore opens
    assert loaded - free == pytest.approx(ref.bore_radius - ref0.bore_radius, rel=1e-3)  # measured 1.7e-6


def test_a_uniform_drained_pressure_leaves_the_lining_as_it_is():
    """A uniform solvent pressure changes a permeable gel's state not at all (the drained transfer)."""
    s = GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=THICK, length=20 * THICK, level="coarse")
    s.solve(5.0)
    free = s.surface_points()
    s.solve(5.0, SurfaceLoad.uniform(20e3, drained=True))
    assert np.max(np.abs(s.surface_points() - free)) < 1e-9 * PIPE


def test_the_wetted_outline_runs_from_upstream_to_downstream_by_the_surface_angle():
    """The lining's wetted surface (the two end faces and the bore) is ordered by its surface angle about the
    wall's mid-length point, pi at the upstream bond to 0 at the downstream one, strictly monotonic."""
    sm = lining_mesh(1.0 - THICK / PIPE, 10 * THICK / PIPE, "coarse")
    s = GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=THICK, length=20 * THICK, level="coarse")
    X = s.reference_surface_points() / PIPE
    theta = sm.surface_angle(X[:, 0], X[:, 1])[0]
    assert theta[0] == pytest.approx(np.pi) and theta[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(theta) < 0)
    assert X[0, 1] == pytest.approx(1.0) and X[-1, 1] == pytest.approx(1.0)  # both ends on the bond
    bonded = s.mesh.doflocs[:, np.unique(s.mesh.facets[:, sm.core])]
    assert np.allclose(bonded[1], 1.0) and np.ptp(bonded[0]) == pytest.approx(20 * THICK / PIPE)


def test_bad_lining_dimensions_name_the_argument():
    with pytest.raises(ValueError, match="thickness"):
        GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=PIPE, length=1e-3)
    with pytest.raises(ValueError, match="length"):
        GelShellSolver.lining(MAT, pipe_radius=PIPE, thickness=THICK, length=0.0)
