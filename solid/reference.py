"""Spherically symmetric reference: a gel shell bonded to a rigid core, solved with ``solve_bvp``.

Unknown: the current radius r(R) of the material sphere of reference (swollen at the reference pH)
radius R in [A, B]. With L_r = lambda0 r', L_t = lambda0 r / R, J = L_r L_t^2 (from the dry state),

    d sigma_r / dr + 2 (sigma_r - sigma_t) / r = 0,   r(A) = A,   sigma_r(B) = -p.

It is the reference the axisymmetric finite elements must converge to; ``lining_reference`` is the same for a
long lining of the pipe wall (cylindrical, far from its ends).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_bvp

from .material import GelMaterial, free_swelling_stretch

__all__ = ["RadialSolution", "CoreShellSolution", "LiningSolution", "core_shell_reference", "lining_reference"]


@dataclass(frozen=True)
class RadialSolution:
    """Radial profile of a bonded gel: R, r in m, stresses in Pa, stretches from the dry state."""

    R: NDArray
    r: NDArray
    sigma_r_pa: NDArray
    sigma_t_pa: NDArray
    stretch_r: NDArray
    stretch_t: NDArray
    pH: float
    pressure_pa: float


@dataclass(frozen=True)
class CoreShellSolution(RadialSolution):
    """The shell bonded to a core."""

    @property
    def outer_radius(self) -> float:
        """Current outer radius r(B) in m."""
        return float(self.r[-1])


@dataclass(frozen=True)
class LiningSolution(RadialSolution):
    """A long lining bonded to the pipe wall, far from its ends (its axial stretch held at lambda0)."""

    @property
    def bore_radius(self) -> float:
        """Current bore radius r(A) in m."""
        return float(self.r[0])


def _stresses(material: GelMaterial, lam0: float, pH: float, R, r, dr, axial: float | None = None):
    """sigma_r, sigma_t and the partial derivatives of sigma_r in L_r, L_t (units kT/v). The third stretch is the
    hoop one again for a sphere (``axial`` None: J = L_r L_t^2), the held ``axial`` one for a long cylinder
    (J = axial L_r L_t)."""
    nv = material.Nv
    Lr, Lt = lam0 * dr, lam0 * r / R
    Lz, dLz = (Lt, 1.0) if axial is None else (axial, 0.0)
    J = Lr * Lt * Lz
    h, dh, _ = material.osmotic(J, pH)
    s_r = nv * (Lr**2 - 1.0) / J + h
    s_t = nv * (Lt**2 - 1.0) / J + h
    ds_dJ = -nv * (Lr**2 - 1.0) / J**2 + dh
    ds_dLr = 2.0 * nv * Lr / J + ds_dJ * Lt * Lz
    ds_dLt = ds_dJ * Lr * (Lz + Lt * dLz)
    return s_r, s_t, ds_dLr, ds_dLt, Lr, Lt


def _equilibrium(material: GelMaterial, lam0: float, pH: float, axial: float | None):
    """The first-order system (r, r') of d sigma_r / dr + k (sigma_r - sigma_t) / r = 0 in the reference radius R,
    k = 2 for a sphere, 1 for a cylinder (``axial`` as in ``_stresses``)."""
    hoops = 2.0 if axial is None else 1.0

    def rhs(R, y):
        r, dr = y
        s_r, s_t, ds_dLr, ds_dLt, _, _ = _stresses(material, lam0, pH, R, r, dr, axial)
        d2r = (-hoops * (s_r - s_t) * dr / r - ds_dLt * lam0 * (dr / R - r / R**2)) / (ds_dLr * lam0)
        return np.vstack([dr, d2r])

    return rhs


def _solution(cls, material: GelMaterial, lam0: float, pH: float, sol, *, length: float, pressure_pa: float,
              axial: float | None = None):
    """The solve_bvp solution (dimensionless, in units of ``length``) as a RadialSolution subclass ``cls``."""
    Rn, (r, dr) = sol.x, sol.y
    s_r, s_t, _, _, Lr, Lt = _stresses(material, lam0, pH, Rn, r, dr, axial)
    kv = material.kT_over_v_pa
    return cls(R=Rn * length, r=r * length, sigma_r_pa=s_r * kv, sigma_t_pa=s_t * kv, stretch_r=Lr, stretch_t=Lt,
               pH=float(pH), pressure_pa=float(pressure_pa))


def core_shell_reference(
    material: GelMaterial,
    pH: float,
    *,
    core_radius: float = 0.25e-3,
    gel_radius: float = 1.0e-3,
    reference_pH: float = 2.0,
    pressure_pa: float = 0.0,
    tol: float = 1e-10,
) -> CoreShellSolution:
    """Solve the bonded shell at pH under a uniform outer pressure (Pa); lengths in m."""
    if not 0.0 < core_radius < gel_radius:
        raise ValueError(f"core_radius must lie in (0, gel_radius={gel_radius}), got {core_radius}")
    lam0 = float(free_swelling_stretch(material, reference_pH))
    a = core_radius / gel_radius
    p = pressure_pa / material.kT_over_v_pa

    def bc(ya, yb):
        s_r = _stresses(material, lam0, pH, np.array([1.0]), yb[:1], yb[1:])[0]
        return np.array([ya[0] - a, s_r[0] + p])

    k = float(free_swelling_stretch(material, pH)) / lam0
    R = a + (1.0 - a) * np.linspace(0.0, 1.0, 41) ** 1.5
    r0 = np.cbrt(a**3 + k**3 * (R**3 - a**3))
    guess = np.vstack([r0, np.gradient(r0, R)])
    sol = solve_bvp(_equilibrium(material, lam0, pH, None), bc, R, guess, tol=tol, bc_tol=tol, max_nodes=200000)
    if not sol.success:
        raise RuntimeError(f"core-shell reference at pH {pH}: solve_bvp failed ({sol.message})")
    return _solution(CoreShellSolution, material, lam0, pH, sol, length=gel_radius, pressure_pa=pressure_pa)


def lining_reference(
    material: GelMaterial,
    pH: float,
    *,
    pipe_radius: float = 1.7e-3,
    thickness: float = 0.3e-3,
    reference_pH: float = 2.0,
    pressure_pa: float = 0.0,
    tol: float = 1e-10,
) -> LiningSolution:
    """Solve the long bonded lining at pH under a uniform bore pressure (Pa); lengths in m.

    Far from its ends a lining bonded to the wall along its length is a generalised plane-strain problem:
    the bond holds its axial stretch at the reference state's lambda0 and the radial position of the wall,
    so r(R) on A = (pipe_radius - thickness) <= R <= B = pipe_radius obeys, with L_r = lambda0 r',
    L_t = lambda0 r / R, J = lambda0 L_r L_t,

        d sigma_r / dr + (sigma_r - sigma_t) / r = 0,   r(B) = B,   sigma_r(A) = -p.
    """
    if not 0.0 < thickness < pipe_radius:
        raise ValueError(f"thickness must lie in (0, pipe_radius={pipe_radius}), got {thickness}")
    lam0 = float(free_swelling_stretch(material, reference_pH))
    a = 1.0 - thickness / pipe_radius
    p = pressure_pa / material.kT_over_v_pa

    def bc(q):
        def residual(ya, yb):
            s_r = _stresses(material, lam0, q, np.array([a]), ya[:1], ya[1:], lam0)[0]
            return np.array([yb[0] - 1.0, s_r[0] + p])
        return residual

    # continued in pH from the stress-free reference state (r = R), each solution the next one's guess: the
    # lining's bore narrows fast with swelling, and no closed-form guess holds at high pH
    x = np.linspace(a, 1.0, 41)
    y = np.vstack([x, np.ones_like(x)])
    steps = max(1, int(np.ceil(abs(pH - reference_pH) / 0.1)))
    for q in np.linspace(reference_pH, pH, steps + 1)[1:]:
        sol = solve_bvp(_equilibrium(material, lam0, q, lam0), bc(q), x, y, tol=tol, bc_tol=tol, max_nodes=200000)
        if not sol.success:
            raise RuntimeError(f"lining reference at pH {q:.3f}: solve_bvp failed ({sol.message})")
        x, y = sol.x, sol.y
    return _solution(LiningSolution, material, lam0, pH, sol, length=pipe_radius, pressure_pa=pressure_pa,
                     axial=lam0)
