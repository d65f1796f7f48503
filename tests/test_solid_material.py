"""Gel material: Donnan equilibrium, osmotic term, stress, free swelling (unit tier, no OpenFOAM)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from solid import GelMaterial, free_swelling_stretch
from solid.material import MOLAR

MAT = GelMaterial()


def donnan_residual(mat: GelMaterial, J, pH, eta):
    """The electroneutrality equation exactly as written in docs/theory.md §2."""
    n_h0 = MOLAR * 10.0 ** (-pH)
    n_p0 = mat.salt_vc
    n_m0 = n_p0 + n_h0
    nka = MOLAR * 10.0 ** (-mat.pKa)
    return eta * (n_h0 + n_p0) - n_m0 / eta - (mat.f / J) * nka / (nka + eta * n_h0)


@settings(max_examples=200, deadline=None)
@given(pH=st.floats(0.0, 14.0), J=st.floats(1.0 + 1e-6, 1e4))
def test_donnan_solution_satisfies_electroneutrality(pH, J):
    eta = np.exp(MAT.donnan_log_ratio(J, pH))
    scale = MAT.f / J + MAT.salt_vc + MOLAR * 10.0 ** (-pH)
    assert eta >= 1.0
    assert abs(donnan_residual(MAT, J, pH, eta)) <= 1e-13 * scale


def test_free_swelling_solves_the_scalar_equation_to_1e_10():
    pH = np.linspace(0.0, 14.0, 2001)
    lam = free_swelling_stretch(MAT, pH)
    assert lam.shape == pH.shape
    assert np.all(np.abs(MAT.free_swelling_residual(lam, pH)) < 1e-14)  # units kT/v, Nv = 1e-3
    assert np.all(np.diff(lam) >= -1e-12)  # the swelling curve rises with pH
    for p in (0.0, 2.0, 4.3, 5.0, 6.0, 7.0, 14.0):
        root = brentq(lambda x, p=p: MAT.free_swelling_residual(x, p), 1.01, 20.0, xtol=1e-15, rtol=1e-15)
        assert free_swelling_stretch(MAT, p) == pytest.approx(root, rel=1e-10)


def test_free_swelling_limits():
    assert free_swelling_stretch(MAT, 0.0) == pytest.approx(3.390, abs=5e-4)
    assert free_swelling_stretch(MAT, 2.0) == pytest.approx(3.390, abs=5e-4)
    assert free_swelling_stretch(MAT, 14.0) == pytest.approx(5.859, abs=5e-4)
    assert isinstance(free_swelling_stretch(MAT, 7.0), float)
    assert free_swelling_stretch(MAT, np.array([[4.0, 5.0], [6.0, 7.0]])).shape == (2, 2)


def test_table1_without_fsi_radii_from_free_swelling():
    """Paper Table 1 'without FSI': lambda(pH)/lambda0 * 1 mm within 1.5 %."""
    pH = np.array([4.15, 4.55, 4.80, 5.05, 5.30, 5.60])
    paper = np.array([1.1, 1.2, 1.3, 1.4, 1.5, 1.6])
    radius = free_swelling_stretch(MAT, pH) / free_swelling_stretch(MAT, 2.0)
    assert np.all(np.abs(radius / paper - 1.0) < 0.015)
    assert radius[0] == pytest.approx(1.0935, abs=1e-4)
    assert radius[-1] == pytest.approx(1.6001, abs=1e-4)


@pytest.mark.parametrize("pH", [0.0, 3.0, 4.3, 5.5, 7.0, 14.0])
def test_osmotic_tangent_against_finite_differences(pH):
    J = np.array([1.05, 2.0, 39.0, 120.0, 250.0, 3000.0])
    h, dh, _ = MAT.osmotic(J, pH)
    e = 1e-6 * J
    hp, _, _ = MAT.osmotic(J + e, pH)
    hm, _, _ = MAT.osmotic(J - e, pH)
    np.testing.assert_allclose((hp - hm) / (2 * e), dh, rtol=1e-6)
    # the mobile-ion part alone (d dn / dJ by implicit differentiation)
    dn = lambda JJ: MAT.chemistry(JJ, pH)["dn"]  # noqa: E731
    h_mix = np.log1p(-1 / J) + 1 / J + MAT.chi / J**2
    np.testing.assert_allclose(h, h_mix - dn(J), rtol=1e-12, atol=1e-18)


def test_cauchy_stress_vanishes_at_free_swelling_and_matches_formula():
    for pH in (2.0, 5.0, 7.0):
        lam = free_swelling_stretch(MAT, pH)
        sigma = MAT.cauchy_stress(lam * np.eye(3), pH)
        assert np.abs(sigma).max() < 1e-13
    F = np.array([[4.0, 0.3, 0.0], [0.1, 3.5, 0.0], [0.0, 0.0, 4.2]])
    J = np.linalg.det(F)
    h, _, _ = MAT.osmotic(J, 5.0)
    expected = MAT.Nv / J * (F @ F.T - np.eye(3)) + h * np.eye(3)
    np.testing.assert_allclose(MAT.cauchy_stress(F, 5.0), expected, rtol=1e-14)


def test_chemistry_fields_are_consistent():
    J = np.array([40.0, 100.0, 200.0])
    c = MAT.chemistry(J, 5.0)
    assert np.all((c["alpha"] > 0) & (c["alpha"] < 1))
    np.testing.assert_allclose(c["internal_pH"], 5.0 - np.log10(c["eta"]), rtol=1e-14)
    # degree of dissociation from the internal proton concentration
    nka, n_h = MOLAR * 10 ** (-MAT.pKa), MOLAR * 10 ** (-c["internal_pH"])
    np.testing.assert_allclose(c["alpha"], nka / (nka + n_h), rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"Nv": -1e-3}, ["Nv", "-0.001"]),
        ({"Nv": 0.0}, ["Nv", "0.0"]),
        ({"salt_vc": 0.0}, ["salt_vc"]),
        ({"kT_over_v_pa": -4e7}, ["kT_over_v_pa"]),
        ({"f": 1.5}, ["f", "1.5"]),
        ({"f": -0.1}, ["f", "-0.1"]),
        ({"chi": 0.7}, ["chi", "0.7"]),
        ({"pKa": float("nan")}, ["pKa", "nan"]),
    ],
)
def test_bad_material_parameters_name_the_field(kwargs, words):
    with pytest.raises(ValueError) as err:
        GelMaterial(**kwargs)
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize("pH", [-0.5, 14.5, float("nan")])
def test_bad_pH_is_rejected(pH):
    with pytest.raises(ValueError, match="pH"):
        free_swelling_stretch(MAT, pH)
    with pytest.raises(ValueError, match="pH"):
        free_swelling_stretch(MAT, np.array([5.0, pH]))


def test_material_is_frozen():
    with pytest.raises(AttributeError):
        MAT.Nv = 2e-3  # type: ignore[misc]
