"""The shape-pressure surrogate of the coupling (cosim.surrogate) on analytic profiles and a linear fake gel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from cosim.surrogate import CarriedPressureModel, ShapePressureSurrogate, polar_radius, throat_x


def _sphere(a=1.1e-3, n=17, shift=0.0, stretch=1.0):
    t = np.linspace(np.pi, 0.0, n)
    return np.column_stack([shift + a * np.cos(t), stretch * a * np.sin(t)])


def _theta(m=60):
    return np.linspace(0.02, np.pi - 0.02, m)


def test_polar_radius_and_throat_of_a_sphere():
    prof = _sphere()
    th = _theta()
    np.testing.assert_allclose(polar_radius(prof, th), 1.1e-3 * np.sin(th), rtol=2e-3)
    assert abs(throat_x(prof)) < 1e-12
    assert throat_x(_sphere(shift=3e-5)) == pytest.approx(3e-5, abs=1e-9)


def test_the_reference_pressure_is_returned_on_the_reference_and_a_uniform_one_never_changes():
    th = _theta()
    prof = _sphere()
    p = 2000.0 * np.cos(th / 2) ** 2 - 900.0
    model = CarriedPressureModel(th, prof, p)
    np.testing.assert_allclose(model.pressure(prof), p, rtol=0, atol=1e-9)
    uniform = CarriedPressureModel(th, prof, np.full(th.size, 750.0))
    np.testing.assert_allclose(uniform.pressure(_sphere(shift=2e-5, stretch=1.02)), 750.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(uniform.jacobian(), 0.0, atol=1e-6)


def test_the_jacobian_is_the_derivative_of_the_model():
    """d p / d x against a larger-step difference along a smooth deformation (a shift and a swelling): 1%."""
    th = _theta()
    prof = _sphere()
    model = CarriedPressureModel(th, prof, 2000.0 * np.cos(th / 2) ** 2 - 900.0)
    d = (_sphere(shift=1e-6, stretch=1.001) - prof).ravel()
    fd = model.pressure(prof.ravel() + d) - model.pressure(prof.ravel())
    lin = model.jacobian() @ d
    assert np.linalg.norm(lin - fd) < 1e-2 * np.linalg.norm(fd)
    assert np.linalg.norm(fd) > 1.0  # Pa: the deformation does move the pressure at fixed angles


@dataclass
class _Load:
    theta: np.ndarray
    pressure_pa: np.ndarray
    shear_pa: np.ndarray | None = None
    drained: bool = True


@dataclass
class _Flow:
    flow_rate_m3s: float = 1e-5


@dataclass
class _FlowLoad:
    flow: _Flow
    closed: bool = False


class LinearGel:
    """x~ = x_ref + C p: a gel whose answer is linear in the surface pressure."""

    pressure_reference = "drained"

    def __init__(self, C, x_ref, p, theta):
        self.C, self.x_ref, self.p, self.theta = C, x_ref, p, theta
        self.x = x_ref + C @ p
        self.calls = 0

    def load_for(self, load, profile):
        return _Load(self.theta, self.p)

    def load_response(self, changes):
        self.calls += 1
        return np.stack([(self.C @ np.asarray(c.pressure_pa)).reshape(-1, 2) for c in changes])


class _Fluid:
    last_load = _FlowLoad(_Flow())


def test_surrogate_jacobian_is_the_gel_compliance_times_the_model():
    """With a linear gel, S'F' is C D (C the compliance, D the model's d p / d x) to rounding when every
    mode is kept, and the best rank-k part of it with k modes; one response call per Jacobian."""
    th = _theta(40)
    prof = _sphere()
    p = 2000.0 * np.cos(th / 2) ** 2 - 900.0
    rng = np.random.default_rng(0)
    C = 1e-9 * rng.normal(size=(prof.size, th.size))
    gel = LinearGel(C, prof.ravel(), p, th)
    D = CarriedPressureModel(th, prof, p).jacobian()
    exact = C @ D
    full = ShapePressureSurrogate(gel, _Fluid(), cutoff=0.0)
    J = full.jacobian(prof.ravel(), gel.x.copy())
    np.testing.assert_allclose(J, exact, rtol=0, atol=1e-9 * np.abs(exact).max())
    assert gel.calls == 1 and full.shapes == prof.size
    few = ShapePressureSurrogate(gel, _Fluid(), modes=3)
    U, s, Vt = np.linalg.svd(D, full_matrices=False)
    np.testing.assert_allclose(few.jacobian(prof.ravel(), gel.x.copy()), C @ (U[:, :3] * s[:3]) @ Vt[:3], rtol=0,
                               atol=1e-9 * np.abs(exact).max())
    assert few.shapes == 3


def test_a_closed_valve_gives_no_surrogate_information():
    class Closed:
        last_load = _FlowLoad(None, closed=True)

    gel = LinearGel(np.zeros((34, 2)), np.zeros(34), np.zeros(2), np.array([0.0, np.pi]))
    np.testing.assert_array_equal(ShapePressureSurrogate(gel, Closed()).jacobian(np.zeros(34), np.zeros(34)),
                                  np.zeros((34, 34)))
    assert gel.calls == 0
