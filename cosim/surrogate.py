"""A cheap surrogate of the coupling operator: the flow's surface pressure carried with the gel's shape,
composed with the gel's own response.

The coupling operator is H(x) = S(F(x)): the gel's answer S to the flow load F of an interface profile
x. Its Jacobian S'F' is what a quasi-Newton method learns from the loop's iterates, one direction per
flow solve. ``ShapePressureSurrogate`` estimates it before the loop's first flow solve
(``coupling.IQNSurrogate`` corrects the estimate with the secant data as the loop goes):

- F' from ``CarriedPressureModel``: the real flow's surface pressure of the current iterate, carried with
  the shape. At this Reynolds number (about 1e3 in the gap) the pressure distribution is tied to the
  shape's features: the stagnation pressure sits at the upstream pole, the suction peak at the throat
  (the widest point), the wake behind it. A point keeps the pressure of the point at the same relative
  position between the throat and the pole of its side; the load is tabulated against the polar angle
  about the core centre, so a deformation that moves the throat or flattens a side changes the pressure
  at a fixed angle. On the six coarse paper stages this predicts the pressure change from the no-FSI to
  the FSI flow to 27-54% (root mean square over the surface); adding the level changes of a quasi-1D
  gap flow (Bernoulli upstream, a Borda-Carnot base pressure behind, the flow rate from the throat area)
  made it worse (47-69%), so they are not part of the model (docs/coupling.md).
- S' from the gel solver itself: its linear response at the current equilibrium to each pressure shape
  F' can produce (the left singular vectors of F'), from one factorisation of its tangent.

The gel's state is not changed. No OpenFOAM file is read: the flow enters through the
fluid participant's last load (its surface arrays).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["CarriedPressureModel", "ShapePressureSurrogate", "polar_radius", "throat_x"]


def polar_radius(profile: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The gel surface's radial coordinate r (m) at the polar angles ``theta`` (rad, about the core centre).

    The surface's distance from the centre is interpolated linearly in the polar angle, as the gel solver
    interpolates a load (solid.SurfaceLoad); r = rho sin(theta).
    """
    p = np.asarray(profile, dtype=float).reshape(-1, 2)
    ang = np.arctan2(p[:, 1], p[:, 0])
    dist = np.hypot(p[:, 0], p[:, 1])
    order = np.argsort(ang)
    return np.interp(theta, ang[order], dist[order]) * np.sin(theta)


def throat_x(profile: np.ndarray) -> float:
    """Axial position (m) of the gel's widest point: the vertex of the parabola through the highest point
    and its neighbours (smooth in the profile, so that a derivative sees the throat move)."""
    p = np.asarray(profile, dtype=float).reshape(-1, 2)
    k = int(np.argmax(p[:, 1]))
    if k == 0 or k == len(p) - 1:
        return float(p[k, 0])
    x, r = p[k - 1:k + 2, 0], p[k - 1:k + 2, 1]
    c2, c1, _ = np.polyfit(x - x[1], r, 2)
    return float(x[1] - c1 / (2.0 * c2)) if c2 < 0 else float(p[k, 0])


def _relative_position(profile: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Where the surface points at ``theta`` lie between the throat (0) and the upstream (1) or the
    downstream (-1) pole, by axial coordinate."""
    pts = np.asarray(profile, dtype=float).reshape(-1, 2)
    x = polar_radius(pts, theta) / np.maximum(np.sin(theta), 1e-12) * np.cos(theta)
    x_t, x_up, x_dn = throat_x(pts), float(pts[:, 0].min()), float(pts[:, 0].max())
    return np.where(x <= x_t, (x_t - x) / max(x_t - x_up, 1e-12), (x_t - x) / max(x_dn - x_t, 1e-12))


@dataclass(frozen=True)
class CarriedPressureModel:
    """The surface pressure (Pa) of a reference profile (m), carried with the shape to another profile.

    ``theta`` are the load's polar angles (rad), ``reference_pa`` the real pressures there on the
    ``reference`` profile. On another profile, the pressure at an angle is the reference pressure of the
    point at the same relative position between the throat and the pole of its side.
    """

    theta: np.ndarray
    reference: np.ndarray
    reference_pa: np.ndarray

    def pressure(self, profile: np.ndarray) -> np.ndarray:
        """Gauge surface pressure (Pa) at the model's angles on the gel surface ``profile`` (m)."""
        xi0 = _relative_position(self.reference, self.theta)
        order = np.argsort(xi0)
        return np.interp(_relative_position(profile, self.theta), xi0[order], self.reference_pa[order])

    def jacobian(self, step: float = 1e-8) -> np.ndarray:
        """d pressure / d profile (Pa/m) at the reference, (len(theta), profile.size), central differences
        of ``step`` m."""
        x = np.asarray(self.reference, dtype=float).ravel()
        cols = []
        for j in range(x.size):
            e = np.zeros_like(x)
            e[j] = step
            cols.append((self.pressure(x + e) - self.pressure(x - e)) / (2.0 * step))
        return np.column_stack(cols)


class _Gel(Protocol):
    """What the surrogate needs of the gel participant (cosim.participants.GelSolid)."""

    pressure_reference: str

    def load_for(self, load: Any, profile: np.ndarray) -> Any: ...
    def load_response(self, changes: list[Any]) -> np.ndarray: ...


class _Flow(Protocol):
    """What the surrogate needs of the fluid participant (cosim.participants.FoamFluid): its last load."""

    @property
    def last_load(self) -> Any: ...


class ShapePressureSurrogate:
    """The coupling Jacobian S'F' from the carried-pressure model's F' and the gel's own S' (``coupling.Surrogate``).

    S' is the gel's linear response at its current equilibrium (``GelSolid.load_response``: one
    factorisation of its tangent for all pressure shapes), on the left singular vectors of F' whose
    singular value is at least ``cutoff`` times the largest, at most ``modes`` of them. ``wall_time_s``
    and ``shapes`` count what the surrogate cost.
    """

    def __init__(self, solid: _Gel, fluid: _Flow, *, modes: int = 64, cutoff: float = 1e-6):
        self.solid = solid
        self.fluid = fluid
        self.modes = modes
        self.cutoff = cutoff
        self.wall_time_s = 0.0
        self.shapes = 0

    def jacobian(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray:
        """dH/dx (n, n) at the iterate x, whose gel answer x~ the gel holds now; zeros for a closed valve."""
        t0 = time.perf_counter()
        n = x.size
        load = self.fluid.last_load
        if load is None or load.closed or load.flow is None:
            return np.zeros((n, n))
        profile = np.asarray(x, dtype=float).reshape(-1, 2)
        base = self.solid.load_for(load, profile)
        theta = np.asarray(base.theta, dtype=float)
        D = CarriedPressureModel(theta, profile.copy(), np.asarray(base.pressure_pa, dtype=float)).jacobian()
        if self.solid.pressure_reference == "mean":  # the gel sees the pressure relative to its surface mean
            w = np.sin(theta) + 1e-12
            D = D - (w @ D) / w.sum()
        U, s, Vt = np.linalg.svd(D, full_matrices=False)
        keep = [k for k in range(min(self.modes, s.size)) if s[k] > self.cutoff * s[0]] if s.size and s[0] > 0 else []
        J = np.zeros((n, n))
        if keep:
            shapes = [type(base)(theta=theta, pressure_pa=U[:, k], shear_pa=None, drained=base.drained) for k in keep]
            response = np.asarray(self.solid.load_response(shapes), dtype=float).reshape(len(keep), n)
            J = response.T @ (s[keep, None] * Vt[keep])
            self.shapes += len(keep)
        self.wall_time_s += time.perf_counter() - t0
        return J
