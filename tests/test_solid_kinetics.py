"""Swelling kinetics after a step in the bath pH (solid/kinetics.py, docs/kinetics.md).

Each check states its tolerance; the measured values are in docs/kinetics.md. Coarse gel meshes.
"""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import spherical_jn

from solid import GelMaterial, GelShellSolver, SurfaceLoad, free_swelling_stretch
from solid.kinetics import (
    DEFAULT_DIFFUSIVITY,
    MEASURED_COOPERATIVE_DIFFUSIVITY,
    KineticState,
    cooperative_diffusivity,
    diffusivity_for_cooperative,
    drained_moduli,
    swelling_transient,
)

MAT = GelMaterial()
KV = MAT.kT_over_v_pa
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def valve_swelling():
    """The valve gel (bonded, coarse) swelling from pH 4.15 to 5.6, to 6e4 s, BDF2, rtol 1e-3."""
    return swelling_transient(MAT, 4.15, 5.6, 6.0e4, level="coarse", rtol=1e-3)


def test_default_diffusivity_gives_the_measured_cooperative_diffusivity_at_pH_2():
    """D_c = D (1 - 1/J)(K + 4G/3) v/kT of the neutral gel equals Tanaka & Fillmore's 3e-11 m^2/s (1e-3)."""
    dc = cooperative_diffusivity(MAT, 2.0, DEFAULT_DIFFUSIVITY)
    assert dc == pytest.approx(MEASURED_COOPERATIVE_DIFFUSIVITY, rel=1e-3)
    assert diffusivity_for_cooperative(MAT, MEASURED_COOPERATIVE_DIFFUSIVITY) == pytest.approx(
        DEFAULT_DIFFUSIVITY, rel=1e-3)


@pytest.mark.parametrize("pH", [2.0, 5.0, 5.6])
def test_drained_moduli_match_finite_differences_of_the_cauchy_stress(pH):
    """K from an isotropic stretch, G from a simple shear of the free-swollen state (central differences,
    1e-6 relative)."""
    K, G, M = drained_moduli(MAT, pH)
    lam = float(free_swelling_stretch(MAT, pH))
    e = 1e-6
    sig = [MAT.cauchy_stress(lam * (1.0 + s * e) * np.eye(3), pH)[0, 0] for s in (1.0, -1.0)]
    K_fd = (sig[0] - sig[1]) / (2.0 * 3.0 * e) * KV
    shear = lam * (np.eye(3) + e * np.outer([1.0, 0, 0], [0, 1.0, 0]))
    G_fd = MAT.cauchy_stress(shear, pH)[0, 1] / e * KV
    assert K == pytest.approx(K_fd, rel=1e-6)
    assert G == pytest.approx(G_fd, rel=1e-6)
    assert M == pytest.approx(K + 4.0 * G / 3.0, rel=1e-12)


def test_long_time_limit_is_the_equilibrium_at_the_final_pH():
    """After 3e6 s (about 70 of the slowest time constant) the radius equals the equilibrium solver's at
    pH 5.6 to 1e-4 relative (measured 1.2e-8), the solvent to 1e-4 (3.5e-8), and mu/v has decayed below
    1e-2 Pa (7e-4 Pa)."""
    tr = swelling_transient(MAT, 4.15, 5.6, 3.0e6, level="coarse", rtol=1e-3)
    eq = GelShellSolver(MAT, level="coarse")
    eq.solve(5.6)
    assert tr.outer_radius_m[-1] == pytest.approx(eq.effective_radius(), rel=1e-4)
    assert tr.solvent_volume_m3[-1] == pytest.approx(tr.solvent_to_m3, rel=1e-4)
    assert np.max(np.abs(tr.state.m)) * KV < 1e-2


def _linear_time_constant(pH: float, radius: float, diffusivity: float) -> float:
    """Slowest time constant a^2 / (D_c x1^2) of linear poroelasticity for a free sphere (docs/kinetics.md):
    x1 the first positive root of x^2 sin x = (4G/M)(sin x - x cos x)."""
    _, G, M = drained_moduli(MAT, pH)
    g = 4.0 * G / M

    def f(x):
        return x**2 * np.sin(x) - g * (np.sin(x) - x * np.cos(x))

    x1 = brentq(f, 1e-2, np.pi)  # between the double root at 0 and pi
    return radius**2 / (cooperative_diffusivity(MAT, pH, diffusivity) * x1**2)


def _linear_radius_fraction(pH: float, radius: float, diffusivity: float, n_modes: int = 80):
    """Linear theory's fraction of the radius change of a free sphere after a small pH step, a function
    of t (s): 1 - sum w_n exp(-x_n^2 D_c t / a^2), w_n = A_n j1(x_n) with A_n the L2(r^2 dr) projection
    of the initial u0 = r onto the modes j1(x_n r) (self-adjoint problem, docs/kinetics.md); the weights
    are normalised to sum 1 (the truncated series)."""
    _, G, M = drained_moduli(MAT, pH)
    g = 4.0 * G / M

    def f(x):
        return x**2 * np.sin(x) - g * (np.sin(x) - x * np.cos(x))

    roots = [brentq(f, 1e-2, np.pi)] + [brentq(f, k * np.pi, (k + 1) * np.pi) for k in range(1, n_modes)]
    x = np.array(roots)
    r = np.linspace(0.0, 1.0, 4001)
    phi = spherical_jn(1, np.outer(x, r))
    A = np.trapezoid(r**3 * phi, r, axis=1) / np.trapezoid(r**2 * phi**2, r, axis=1)
    w = A * spherical_jn(1, x)
    w /= w.sum()
    rate = x**2 * cooperative_diffusivity(MAT, pH, diffusivity) / radius**2
    return lambda t: 1.0 - np.exp(-np.outer(np.atleast_1d(t), rate)) @ w


def test_small_step_follows_the_linear_poroelastic_solution():
    """Free sphere, pH 5.0 -> 5.002 (coarse). The late decay rate of r_to - r(t), fitted over 2 to 4 time
    constants, gives linear theory's slowest time constant to 3% (measured -1.4%); t50 and t90 match its
    modal solution to 3% (measured -1.7%, -1.5%); the whole curve to 0.1 of the change (measured 0.067: at
    the first steps one layer of elements drains at once). Medium and fine values in docs/kinetics.md."""
    lam0 = float(free_swelling_stretch(MAT, 2.0))
    a = 1e-3 * float(free_swelling_stretch(MAT, 5.002)) / lam0
    frac = _linear_radius_fraction(5.002, a, DEFAULT_DIFFUSIVITY)
    t50 = brentq(lambda t: frac(t)[0] - 0.5, 1.0, 1e6)
    t90 = brentq(lambda t: frac(t)[0] - 0.9, 1.0, 1e6)
    tau1 = _linear_time_constant(5.002, a, DEFAULT_DIFFUSIVITY)
    tr = swelling_transient(MAT, 5.0, 5.002, 4.2 * tau1, core="none", level="coarse", rtol=1e-4,
                            max_step_s=tau1 / 20.0)
    t = tr.times_s
    sel = (t > 2.0 * tau1) & (t < 4.0 * tau1)
    assert sel.sum() > 20
    slope = np.polyfit(t[sel], np.log(np.abs(tr.radius_to_m - tr.outer_radius_m[sel])), 1)[0]
    assert -1.0 / slope == pytest.approx(tau1, rel=0.03)
    assert tr.t50_s == pytest.approx(t50, rel=0.03)
    assert tr.t90_s == pytest.approx(t90, rel=0.03)
    fe = (tr.outer_radius_m - tr.radius_from_m) / (tr.radius_to_m - tr.radius_from_m)
    assert np.max(np.abs(fe - frac(t))) < 0.1


def test_linear_spectrum_limits():
    """The eigenvalue equation's limits: G -> 0 gives x1 = pi (the series of Tanaka & Fillmore's
    e(a) = 0 surface), and its root for the gel at pH 5.02 lies below pi (shear stiffens the surface)."""
    def root(g):
        return brentq(lambda x: x**2 * np.sin(x) - g * (np.sin(x) - x * np.cos(x)), 1e-2,
                      np.pi)
    assert root(1e-12) == pytest.approx(np.pi, rel=1e-9)
    _, G, M = drained_moduli(MAT, 5.02)
    assert 2.0 < root(4.0 * G / M) < np.pi


def test_doubling_the_diffusivity_halves_every_time(valve_swelling):
    """t50 and t90 scale as 1/D exactly (1e-6 relative; the scheme marches in t D / L^2)."""
    fast = swelling_transient(MAT, 4.15, 5.6, 3.0e4, level="coarse", rtol=1e-3, diffusivity=2 * DEFAULT_DIFFUSIVITY)
    assert fast.t50_s == pytest.approx(valve_swelling.t50_s / 2.0, rel=1e-6)
    assert fast.t90_s == pytest.approx(valve_swelling.t90_s / 2.0, rel=1e-6)


def test_doubling_the_geometry_quadruples_every_time(valve_swelling):
    """Core and gel radii doubled: t50 and t90 times 4 (1e-6 relative), radii times 2 (1e-12)."""
    big = swelling_transient(MAT, 4.15, 5.6, 2.4e5, level="coarse", rtol=1e-3, core_radius=0.5e-3,
                             gel_radius=2.0e-3)
    assert big.t50_s == pytest.approx(4.0 * valve_swelling.t50_s, rel=1e-6)
    assert big.t90_s == pytest.approx(4.0 * valve_swelling.t90_s, rel=1e-6)
    assert big.radius_to_m == pytest.approx(2.0 * valve_swelling.radius_to_m, rel=1e-12)


def test_solvent_change_per_step_equals_the_surface_inflow_backward_euler():
    """Backward Euler: the change of the solvent content over each step equals the step's consistent
    surface flux times the step, to 1e-8 of the change (measured below 1e-10)."""
    tr = swelling_transient(MAT, 4.15, 5.6, 2.0e4, level="coarse", rtol=1e-3, scheme="euler")
    dS = np.diff(tr.solvent_volume_m3)
    assert tr.steps > 10
    assert np.max(np.abs(dS - tr.inflow_m3[1:]) / np.abs(dS)) < 1e-8


def test_solvent_balance_of_bdf2(valve_swelling):
    """BDF2: a (S_n+1 - S_n) - c (S_n - S_n-1) equals the step's inflow (1e-8 of the first term), with the
    step weights a = (1 + 2w)/(1 + w), c = w^2/(1 + w), w = h_n / h_n-1 (backward Euler on the first step)."""
    tr = valve_swelling
    t, S = tr.times_s, tr.solvent_volume_m3
    h = np.diff(t)
    dS = np.diff(S)
    w = h[1:] / h[:-1]
    a, c = (1 + 2 * w) / (1 + w), w**2 / (1 + w)
    lhs = a * dS[1:] - c * dS[:-1]
    assert abs(dS[0] - tr.inflow_m3[1]) < 1e-8 * abs(dS[0])
    assert np.max(np.abs(lhs - tr.inflow_m3[2:]) / np.abs(a * dS[1:])) < 1e-8


def test_uniform_surface_pressure_changes_nothing(valve_swelling):
    """A uniform 5000 Pa from t = 0+ (traction and mu = v p) shifts mu by a constant: the radius history is
    unchanged (1e-8 relative; measured 1e-14)."""
    tr = swelling_transient(MAT, 4.15, 5.6, 6.0e4, level="coarse", rtol=1e-3,
                            load=lambda t: SurfaceLoad.uniform(5000.0))
    ref = valve_swelling
    assert tr.times_s.shape == ref.times_s.shape
    np.testing.assert_allclose(tr.outer_radius_m, ref.outer_radius_m, rtol=1e-8)
    assert np.max(np.abs(tr.state.m * KV - 5000.0 - ref.state.m * KV)) < 1e-6 * 5000.0


def test_state_round_trip_and_resume(valve_swelling):
    """The state survives to_arrays/from_arrays exactly; resuming at 2e4 s to 6e4 s agrees with the
    uninterrupted run to 1e-3 of the radius change (the step sequences differ)."""
    part = swelling_transient(MAT, 4.15, 5.6, 2.0e4, level="coarse", rtol=1e-3)
    arrays = part.state.to_arrays()
    back = KineticState.from_arrays(arrays)
    for name, value in back.to_arrays().items():
        np.testing.assert_array_equal(value, arrays[name])
    rest = swelling_transient(MAT, 4.15, 5.6, 6.0e4, level="coarse", rtol=1e-3, resume=back)
    assert rest.times_s[0] == pytest.approx(2.0e4, rel=1e-12)
    ref = valve_swelling
    swing = ref.radius_to_m - ref.radius_from_m
    r_ref = np.interp(rest.times_s, ref.times_s, ref.outer_radius_m)
    assert np.max(np.abs(rest.outer_radius_m - r_ref)) < 1e-3 * swing
    with pytest.raises(ValueError, match="kind"):
        KineticState.from_arrays({**arrays, "kind": np.asarray("gel-state")})


def test_invalid_arguments_are_rejected():
    with pytest.raises(ValueError, match="diffusivity"):
        swelling_transient(MAT, 4.15, 5.6, 10.0, diffusivity=-1.0)
    with pytest.raises(ValueError, match="scheme"):
        swelling_transient(MAT, 4.15, 5.6, 10.0, scheme="rk4")
    with pytest.raises(ValueError, match="until_s"):
        swelling_transient(MAT, 4.15, 5.6, 0.0)


def test_committed_convergence_table_reproduces_its_coarse_row():
    """scripts/kinetics_convergence.py's coarse swelling row at rtol 1e-3, rerun: the same t50, t90 and
    radii to 1e-8 relative."""
    spec = importlib.util.spec_from_file_location("kinetics_convergence", ROOT / "scripts" / "kinetics_convergence.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with open(mod.CSV_PATH) as fh:
        rows = [r for r in csv.DictReader(fh)]
    row = next(r for r in rows if r["direction"] == "swelling" and r["level"] == "coarse"
               and float(r["rtol"]) == 1e-3)
    new = mod.run_case("swelling", "coarse", 1e-3)
    for q in ("t50_s", "t90_s", "r_2h_mm", "r_12h_mm"):
        assert new[q] == pytest.approx(float(row[q]), rel=1e-8)


def test_cli_swell_transient_prints_one_json_object(capsys):
    """``cosim swell --ph A --to-ph B --until T --json``: one object with times, radii, t50 and t90."""
    import json

    from cosim.cli import main

    assert main(["swell", "--ph", "4.15", "--to-ph", "5.6", "--until", "8000", "--mesh", "coarse", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["time_s"]) == len(out["outer_radius_mm"]) > 10
    assert out["time_s"][-1] == pytest.approx(8000.0)
    assert out["t50_s"] == pytest.approx(6.89e3, rel=0.01) and out["t90_s"] is None
    assert main(["swell", "--ph", "4.15", "5", "--to-ph", "5.6", "--until", "10"]) == 2


def test_first_step_has_no_pressure_oscillation():
    """Taylor-Hood at t = 0+ (bonded, coarse, 4.15 -> 5.6, one 1 ms step). A swelling step can only suck
    solvent in: mu/v <= 0 everywhere (1e-9 of the undrained jump h(J; 5.6) - h(J; 4.15) = -17.6 kPa), and
    its magnitude stays within 3 times that jump (measured 2.35 coarse, 1.96 medium: the outer element
    layer drains at once and pulls on the undrained interior). Equal-order P2/P2 gives +3.2e5 Pa here."""
    from solid.kinetics import SwellingKinetics

    kin = SwellingKinetics(MAT, level="coarse")
    start = kin.initial_state(4.15, 5.6)
    start.next_step_s = 1e-3
    tr = kin.run(start, 1e-3, pH_from=4.15)
    assert tr.steps == 1
    J = kin.det_f(start.u) * kin.solver.lambda0**3
    jump = (MAT.osmotic(J, 5.6)[0] - MAT.osmotic(J, 4.15)[0]) * KV
    m = tr.state.m * KV
    assert jump.max() < 0.0
    assert m.max() <= 1e-9 * abs(jump.min())
    assert m.min() >= 3.0 * jump.min()


def test_steady_flow_load_ends_at_the_drained_state():
    """A constant flow-like load from t = 0+ (1000 (1 - cos theta) Pa, shear 60 sin theta Pa) with the pH
    step 4.15 -> 5.0 (bonded, coarse): after 3e6 s the surface points equal the drained steady solver's
    (fem.py, quadratic mu) to 1% of the load's displacement (measured 0.38 um of 160 um, 0.24%; medium
    0.07%: the linear against the quadratic mu)."""
    from solid import SolidState
    from solid.kinetics import SwellingKinetics

    theta = np.linspace(0.0, np.pi, 181)
    load = SurfaceLoad(theta, 1000.0 * (1.0 - np.cos(theta)), 60.0 * np.sin(theta), drained=True)
    tr = swelling_transient(MAT, 4.15, 5.0, 3.0e6, level="coarse", rtol=1e-3, load=lambda t: load)
    kin = SwellingKinetics(MAT, level="coarse")
    kin.solver.set_state(SolidState(u=tr.state.u, pH=5.0))
    end = kin.solver.surface_points()
    steady = GelShellSolver(MAT, level="coarse")
    steady.solve(5.0)
    free = steady.surface_points()
    steady.solve(5.0, load)
    drained = steady.surface_points()
    shift = np.abs(drained - free).max()
    assert shift > 1e-4  # the load moves the gel (160 um)
    assert np.abs(end - drained).max() < 0.01 * shift


def test_the_scene_default_diffusivity_is_the_kinetics_default():
    """The scene's [gel] diffusivity default is solid.kinetics' constant, and the paper scene file says the same."""
    from cosim.scene import Scene, default_scene, parse_scene
    from solid.kinetics import DEFAULT_DIFFUSIVITY

    assert Scene().gel.diffusivity == default_scene().gel.diffusivity == DEFAULT_DIFFUSIVITY
    with pytest.raises(Exception, match="gel.diffusivity"):
        parse_scene({"gel": {"diffusivity": 0.0}})


def test_a_march_resumed_from_a_state_it_wrote_takes_the_same_steps():
    """A state handed to ``on_state`` in the middle of a march (through to_arrays / from_arrays, as a
    checkpoint) carries the march's own history: resumed from it, the march takes the very steps of the
    uninterrupted one, to the last bit, and the work ``on_work`` reports (rejected steps, Newton
    iterations) adds up to the uninterrupted march's, so counters kept through a checkpoint survive."""
    from solid.kinetics import SwellingKinetics

    kin = SwellingKinetics(MAT, level="coarse", rtol=1e-3)
    start = kin.initial_state(4.15, 5.6)
    states, work = [], []
    whole = kin.run(start, 3.0e4, pH_from=4.15, on_state=states.append, on_work=lambda r, n: work.append((r, n)))
    assert len(states) == whole.steps == len(work) > 20 and whole.rejected > 0
    assert sum(r for r, _ in work) == whole.rejected and sum(n for _, n in work) == whole.newton_iterations
    k = len(states) // 2
    middle = KineticState.from_arrays(states[k].to_arrays())
    rest_work = []
    rest = kin.run(middle, 3.0e4, pH_from=4.15, on_work=lambda r, n: rest_work.append((r, n)))
    np.testing.assert_array_equal(rest.times_s[1:], whole.times_s[k + 2:])
    np.testing.assert_array_equal(rest.outer_radius_m[1:], whole.outer_radius_m[k + 2:])
    for name, value in rest.state.to_arrays().items():
        np.testing.assert_array_equal(value, whole.state.to_arrays()[name], err_msg=name)
    assert rest_work == work[k + 1:]
