"""Closed-form flow scales of the valve, the flow-model choice that rests on them, and the inlet turbulence.

Plain arithmetic, no OpenFOAM: the planner imports it to resolve ``model = "auto"`` without importing
``cosim.foam``, and the fluid driver uses the same functions, so plan and run agree.
"""

from __future__ import annotations

import math

from .choices import FlowModel, options
from .errors import SolverError

__all__ = [
    "CLOSURE_GAP_FRACTION",
    "LAMINAR_RE_MAX",
    "pressure_drop",
    "jet_speed",
    "blocked_force",
    "bulk_velocity",
    "wedge_fraction",
    "full_pipe_factor",
    "gap_reynolds",
    "choose_model",
    "TURBULENCE_CMU",
    "INLET_TURBULENCE_INTENSITY",
    "inlet_turbulent_energy",
    "omega_from_mixing_length",
    "omega_from_viscosity_ratio",
    "transition_onset_reynolds",
]

# A gap below this fraction of the pipe radius counts as a closed valve: no CFD, the blocked valve's load.
CLOSURE_GAP_FRACTION = 0.01

# Gap Reynolds number Re = sqrt(2 dp / rho) * 2 * gap / nu (jet speed, annular-gap hydraulic diameter) up to
# which model="auto" solves the steady laminar equations: creeping flow through the gap, where inertia is
# negligible, nothing separates and the steady laminar answer is the flow itself. Above it the gap's jet
# separates behind the gel and its wake turns unsteady within a few hundred (the free sphere's wake at Re ~ 270,
# Johnson & Patel, J. Fluid Mech. 378 (1999) 19; the 3D reference's wake unsteady at Re_gap 470 and 2400,
# docs/model_reference.md); the steady laminar equations have no settled answer there.
LAMINAR_RE_MAX = 10.0


def pressure_drop(inlet_pressure_pa: float, outlet_pressure_pa: float) -> float:
    """dp = p_in - p_out, Pa: what drives the flow through the valve."""
    return inlet_pressure_pa - outlet_pressure_pa


def jet_speed(dp: float, density: float) -> float:
    """Bernoulli jet speed sqrt(2 |dp| / rho), m/s: the velocity scale of the flow through the gap."""
    return math.sqrt(2.0 * abs(dp) / density)


def blocked_force(dp: float, pipe_radius: float) -> float:
    """Axial force on a gel that closes the pipe, N: the pressure drop on the pipe's cross-section."""
    return dp * (math.pi * pipe_radius**2)


def bulk_velocity(flow_rate_m3s: float, pipe_radius: float) -> float:
    """Bulk (mean) velocity Q / (pi R^2), m/s, of the full pipe's flow rate ``flow_rate_m3s`` (m^3/s) through
    the pipe of radius ``pipe_radius`` (m): the velocity of the flow far up- and downstream of the valve."""
    return flow_rate_m3s / (math.pi * pipe_radius**2)


def wedge_fraction(wedge_angle_deg: float) -> float:
    """The share of the full pipe that an axisymmetric wedge of ``wedge_angle_deg`` degrees holds."""
    return wedge_angle_deg / 360.0


def full_pipe_factor(wedge_angle_deg: float) -> float:
    """360 / angle: turns a wedge's flow rate or force into the full pipe's."""
    return 360.0 / wedge_angle_deg


def gap_reynolds(*, gap_m: float, pressure_drop_pa: float, density: float, viscosity: float) -> float:
    """Gap Reynolds number with the jet speed and the annular gap's hydraulic diameter 2 gap."""
    return jet_speed(pressure_drop_pa, density) * 2.0 * gap_m * density / viscosity


def choose_model(
    model: str, *, gap_m: float, pressure_drop_pa: float, density: float, viscosity: float, regime: str = "steady"
) -> tuple[str, str, float]:
    """Resolve ``model`` (cosim.choices.FlowModel: 'auto' or a model) to (model, reason, estimated gap Re) for
    the flow ``regime``. 'auto': laminar for creeping flow; above it, resolved in time (time-averaged), the
    laminar equations themselves (the 3D reference is laminar); steady, kOmegaSSTLM, the transition model: the
    flow enters from a quiet reservoir, so any turbulence it has is born in the gap's jet, and this is the
    cheapest steady choice the 3D reference keeps within its band at both of its pH values
    (docs/model_reference.md, "The default")."""
    u_jet = jet_speed(pressure_drop_pa, density)
    re = gap_reynolds(gap_m=gap_m, pressure_drop_pa=pressure_drop_pa, density=density, viscosity=viscosity)
    basis = (
        f"Re_gap = sqrt(2 dp/rho) * 2 gap / nu = {u_jet:.3g} m/s * {2e3 * gap_m:.3g} mm / "
        f"{viscosity / density:.3g} m^2/s = {re:.0f}"
    )
    if model not in options(FlowModel):
        allowed = ", ".join(f"'{m}'" for m in options(FlowModel))
        raise SolverError(f"unknown flow model {model!r}; use one of {allowed}")
    if model != "auto":
        return model, f"requested by the scene ({basis})", re
    if re <= LAMINAR_RE_MAX:
        return "laminar", f"auto: {basis} <= {LAMINAR_RE_MAX:g}: creeping flow, the steady laminar equations", re
    if regime == "time-averaged":
        return "laminar", (f"auto: {basis} > {LAMINAR_RE_MAX:g}, resolved in time: the laminar equations carry the "
                           "jet's unsteadiness themselves (as the 3D reference does)"), re
    return (
        "kOmegaSSTLM",
        f"auto: {basis} > {LAMINAR_RE_MAX:g}: a separated jet whose wake is unsteady above a few hundred, fed by a "
        "quiet inflow; steady kOmegaSSTLM (transition) is the cheapest steady model within the 3D reference's "
        "band at pH 4.15 and 5.6",
        re,
    )


#: The inlet's turbulence intensity of a RANS model unless a scene sets one (a fraction): the quiet inflow of a small
#: pipe fed from a reservoir, at the valve's pipe Reynolds numbers of 700-4300; below the 0.05 of fully developed
#: turbulent pipe flow (I = 0.16 Re^(-1/8)). The 3D reference agrees with it within the default's band, and the
#: answer moves 0.5% between 1% and 0.2% (docs/model_reference.md, "The inlet").
INLET_TURBULENCE_INTENSITY = 0.01

#: C_mu of the k-omega models (beta* = 0.09): omega = sqrt(k) / (C_mu^(1/4) l) for a mixing length l.
TURBULENCE_CMU = 0.09


def inlet_turbulent_energy(intensity: float, speed: float) -> float:
    """Turbulent kinetic energy k = 3/2 (I U)^2, m^2/s^2, of intensity ``intensity`` (a fraction) at ``speed`` m/s."""
    return 1.5 * (intensity * speed) ** 2


def omega_from_mixing_length(k: float, mixing_length: float) -> float:
    """Specific dissipation omega = sqrt(k) / (C_mu^(1/4) l), 1/s, of turbulence with energy ``k`` (m^2/s^2) and
    mixing length ``mixing_length`` (m): OpenFOAM's turbulentMixingLengthFrequencyInlet."""
    return math.sqrt(k) / (TURBULENCE_CMU**0.25 * mixing_length)


def omega_from_viscosity_ratio(k: float, viscosity_ratio: float, nu: float) -> float:
    """Specific dissipation omega = k / (r nu), 1/s, of turbulence with energy ``k`` (m^2/s^2) and eddy-viscosity
    ratio nu_t / nu = ``viscosity_ratio`` in a fluid of kinematic viscosity ``nu`` (m^2/s)."""
    return k / (viscosity_ratio * nu)


def transition_onset_reynolds(intensity: float) -> float:
    """The transition-onset momentum-thickness Reynolds number Re_theta_t of free-stream turbulence of intensity
    ``intensity`` (a fraction) without a pressure gradient: Langtry & Menter's correlation (AIAA J. 47(12),
    2894-2906, 2009; F(lambda) = 1), Tu = 100 ``intensity`` (percent):
    1173.51 - 589.428 Tu + 0.2196 / Tu^2 for Tu <= 1.3, 331.50 (Tu - 0.5658)^-0.671 above; at least 20.
    The kOmegaSSTLM inlet's ReThetat."""
    tu = 100.0 * intensity
    if tu <= 1.3:
        value = 1173.51 - 589.428 * tu + 0.2196 / tu**2
    else:
        value = 331.50 * (tu - 0.5658) ** -0.671
    return max(value, 20.0)
