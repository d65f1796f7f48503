"""Integration tests of the fluid solver against closed forms and invariants (real OpenFOAM, coarse meshes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import ConvergenceError, FoamNotFoundError, SolverError
from cosim.foam import FluidSolver, check_mesh, find_openfoam, run_app, sphere_profile
from cosim.foam import run as foam_run
from cosim.foam.solver import patch_fluxes
from cosim.stokes_reference import haberman_sayre_poiseuille

R, U, D = 1.7e-3, 6e-3, 15e-3
MU, RHO = 1e-3, 1000.0


def _solver(tmp_path, **kw) -> FluidSolver:
    args = dict(pipe_radius=R, upstream=U, downstream=D, density=RHO, viscosity=MU, level="coarse")
    args.update(kw)
    return FluidSolver(tmp_path / "case", **args)


def test_missing_openfoam_names_the_install_command(monkeypatch, tmp_path):
    monkeypatch.setenv("WM_PROJECT_DIR", str(tmp_path / "nowhere"))
    monkeypatch.setattr(foam_run, "_CACHE", {})
    with pytest.raises(FoamNotFoundError, match="apt-get install -y openfoam"):
        find_openfoam()


@pytest.mark.foam
def test_find_openfoam_reports_version():
    inst = find_openfoam()
    assert inst.version.startswith("v") and (inst.project_dir / "etc" / "controlDict").is_file()


@pytest.mark.foam
def test_run_app_error_carries_log_tail_and_timeout(tmp_path):
    with pytest.raises(SolverError) as err:
        run_app("blockMesh", case=tmp_path, timeout_s=60)
    assert err.value.log and "log.blockMesh" in err.value.log and "FOAM" in err.value.tail
    with pytest.raises(SolverError, match="timed out"):
        run_app("bash", case=tmp_path, args=("-c", "sleep 30"), timeout_s=0.5)


@pytest.mark.foam
def test_hagen_poiseuille_empty_pipe(tmp_path):
    """Laminar flow at 0.1 Pa over 21 mm: Q = pi R^4 dp / (8 mu L) within 0.5% (flat wedge factor applied)."""
    dp = 0.1
    fs = _solver(tmp_path, inlet_pressure_pa=dp, model="laminar", inlet="static")
    res = fs.solve(None)
    theta = math.radians(fs.wedge_angle_deg)
    q_exact = math.pi * R**4 * dp / (8 * MU * (U + D)) * math.sin(theta) / theta
    assert res.converged and res.model == "laminar"
    assert res.flow_rate_m3s == pytest.approx(q_exact, rel=5e-3)
    # the wall carries the whole pressure force in fully developed flow
    assert res.pipe_force_n == pytest.approx(-(res.inlet_pressure_force_n + res.outlet_pressure_force_n), rel=1e-2)


@pytest.mark.foam
def test_haberman_sayre_sphere_coarse(tmp_path):
    """Creeping flow past a sphere, a/R = 0.5: F = 6 pi mu a U_max K_P(0.5), K_P = 4.9725 (coarse: 5%)."""
    a = 0.5 * R
    fs = _solver(tmp_path, inlet_pressure_pa=0.01, model="laminar", inlet="static")
    res = fs.solve(sphere_profile(a))
    u_max = 2 * res.flow_rate_m3s / (math.pi * R**2)
    f_hs = 6 * math.pi * MU * a * u_max * 4.9725
    assert res.drag_n == pytest.approx(f_hs, rel=5e-2)
    # per-face loads integrate back to the force function object's pressure part
    fp, fs_ = res.surface.axial_force()
    assert fp == pytest.approx(res.drag_pressure_n, rel=1e-3)
    # the wallShearStress object takes the wall gradient from the cell values, the forces object from the
    # patch: with the full non-orthogonal correction the two viscous parts differ by 2.1% of the drag here
    assert fp + fs_ == pytest.approx(res.drag_n, rel=3e-2)
    s = res.surface
    assert np.all(np.diff(s.theta) > 0) and s.theta[0] >= 0 and s.theta[-1] <= math.pi
    np.testing.assert_allclose(np.hypot(s.x, s.r), a, rtol=3e-3)
    assert s.area_m2.sum() == pytest.approx(4 * math.pi * a**2, rel=3e-3)
    assert s.shear_pa[np.argmin(abs(s.theta - math.pi / 2))] > 0  # flow drags the equator downstream


@pytest.mark.foam
def test_haberman_sayre_sphere_medium_within_two_percent(tmp_path):
    """The issue's target: K_P within 2% on the medium mesh. Measured 0.9999 (coarse 0.9710, fine 1.0025,
    xfine 1.0037); the Taylor-Hood reference of cosim.stokes_reference converges to 1.0046 K_P."""
    a = 0.5 * R
    fs = _solver(tmp_path, inlet_pressure_pa=0.01, model="laminar", inlet="static", level="medium")
    res = fs.solve(sphere_profile(a))
    u_max = 2 * res.flow_rate_m3s / (math.pi * R**2)
    k = res.drag_n / (6 * math.pi * MU * a * u_max)
    assert k == pytest.approx(haberman_sayre_poiseuille(0.5), rel=2e-2)


@pytest.mark.foam
def test_stage1_auto_regime_momentum_balance_and_warm_start(tmp_path):
    """2000 Pa total inlet, gel radius 1.1 mm: kOmegaSST chosen, axial momentum balance closes to 1%."""
    fs = _solver(tmp_path)
    prof = sphere_profile(1.1e-3)
    res = fs.solve(prof)
    assert res.converged and res.model == "kOmegaSST" and "auto" in res.model_reason
    assert res.max_velocity_ms < 2 * math.sqrt(2 * 2000 / RHO)
    assert 0.9e-5 < res.flow_rate_m3s < 1.3e-5  # physics.md: ~1.09e-5 m^3/s (time-averaged laminar)
    flux = patch_fluxes(res, RHO, fs.wedge_angle_deg)
    forces_on_fluid = -(res.inlet_pressure_force_n + res.outlet_pressure_force_n) - res.drag_n - res.pipe_force_n
    momentum_out = flux["inlet"]["momentum_n"] + flux["outlet"]["momentum_n"]
    scale = abs(res.inlet_pressure_force_n)
    assert abs(forces_on_fluid - momentum_out) < 1e-2 * scale
    # warm start after a 1% displacement of the interface
    res2 = fs.solve(prof * 1.01)
    assert res2.warm_started and res2.converged and res2.iterations < res.iterations
    assert res2.flow_rate_m3s < res.flow_rate_m3s


@pytest.mark.foam
def test_divergence_is_reported_with_the_log(tmp_path):
    fs = _solver(tmp_path, model="laminar", max_iterations=150, max_attempts=1)
    with pytest.raises(ConvergenceError) as err:
        fs.solve(sphere_profile(1.1e-3))
    assert "log.simpleFoam" in str(err.value) and err.value.reached


@pytest.mark.foam
@pytest.mark.parametrize("level", ["coarse", "medium", "fine", "xfine"])
@pytest.mark.parametrize("a", [1.1e-3, 1.65e-3, 0.98 * R])
def test_check_mesh_passes(tmp_path, level, a):
    """checkMesh reports no failed check at every level, stage geometry and a 2% gap."""
    fs = _solver(tmp_path, level=level)
    from cosim.foam.mesh import MESH_LEVELS, block_layout

    layout = block_layout(sphere_profile(a), pipe_radius=R, upstream=U, downstream=D, level=MESH_LEVELS[level])
    fs._prepare(
        fs.case_dir if fs.case_dir.mkdir(parents=True) is None else fs.case_dir,
        fs._parameters("kOmegaSST", layout),
        layout,
    )
    fs._mesh(fs.case_dir)  # runs checkMesh; raises MeshError on a failed check
    log = check_mesh(fs.case_dir)
    assert "Mesh OK." in log.read_text()


@pytest.mark.foam
def test_a_run_cut_into_parts_ends_where_the_uncut_run_does(tmp_path, monkeypatch):
    """A run judged at chunk boundaries (here every 60 SIMPLE iterations) restarts from its own fields
    and gives the uncut run's flow rate and drag to within the settling tolerance (10x 1e-5)."""
    from cosim.foam import solver as foam_solver

    prof = sphere_profile(1.1e-3)
    uncut = _solver(tmp_path / "uncut", tolerance=1e-5).solve(prof)
    assert uncut.iterations > 120  # long enough to be cut twice
    monkeypatch.setattr(foam_solver, "CHUNK_ITERATIONS", 60)
    cut = _solver(tmp_path / "cut", tolerance=1e-5).solve(prof)
    assert cut.converged
    parts = [a["settings"] for a in cut.attempts]
    assert parts[0] == "default" and "default (part 2)" in parts and all(a.startswith("default") for a in parts)
    assert abs(cut.flow_rate_m3s - uncut.flow_rate_m3s) < 1e-4 * uncut.flow_rate_m3s
    assert abs(cut.drag_n - uncut.drag_n) < 1e-4 * abs(uncut.drag_n)


def _synthetic_monitors(q, fx):
    from cosim.foam.results import Monitors

    n = len(q)
    zeros3 = np.zeros((n, 3))
    force = zeros3.copy()
    force[:, 0] = fx
    small = np.full(n, 1e-5)
    return Monitors(iteration=np.arange(1, n + 1, dtype=float), flow_rate=np.asarray(q), flow_rate_in=-np.asarray(q),
                    gel_force=force, gel_pressure_force=force, gel_viscous_force=zeros3, pipe_force=zeros3,
                    inlet_p_area=np.ones(n), outlet_p_area=np.zeros(n), u_max=np.full(n, 2.0),
                    residuals={"p_initial": small, "Ux_initial": small, "Uy_initial": small})


def test_judge_accepts_a_settled_limit_cycle_and_not_a_drift(tmp_path, monkeypatch):
    """The window test on synthetic monitors (no OpenFOAM): a period-2 wobble of 6e-6 relative (spread below
    10x the 1e-6 tolerance, window mean constant) is settled; a drift of 1e-6 per iteration is not, and its
    window mean moves by 20x the tolerance; a restart's short history is judged with the earlier part's."""
    from cosim.foam import solver as foam_solver

    fs = _solver(tmp_path, tolerance=1e-6)
    fs._run_end_time = 400
    n = 400
    wobble = 1.0 + 3e-6 * (-1.0) ** np.arange(n)
    cases = {
        "cycle": (6.6e-8 * wobble, 6.9e-8 * wobble),
        "drift": (6.6e-8 * (1 + 1e-6 * np.arange(n)), 6.9e-8 * (1 + 1e-6 * np.arange(n))),
    }
    verdicts = {}
    for name, (q, fx) in cases.items():
        monkeypatch.setattr(foam_solver.Monitors, "read", classmethod(lambda cls, case, q=q, fx=fx:
                                                                      _synthetic_monitors(q, fx)))
        verdicts[name] = fs._judge(tmp_path, 2000.0)
    assert verdicts["cycle"]["converged"] and verdicts["cycle"]["mean_change"] < 1e-9
    assert not verdicts["cycle"]["stopped_early"]  # it ran to its part's end
    assert not verdicts["drift"]["converged"]
    assert verdicts["drift"]["mean_change"] == pytest.approx(20e-6, rel=0.01)
    # a restart that stopped after 3 iterations: alone its window would be 2 iterations wide
    q, fx = cases["drift"]
    monkeypatch.setattr(foam_solver.Monitors, "read", classmethod(lambda cls, case: _synthetic_monitors(q[-3:],
                                                                                                       fx[-3:])))
    assert fs._judge(tmp_path, 2000.0)["converged"]
    assert not fs._judge(tmp_path, 2000.0, earlier=(q[:-3], fx[:-3]))["converged"]


def test_a_wider_limit_cycle_is_accepted_by_its_settled_mean_and_a_drift_is_not(tmp_path, monkeypatch):
    """A period-2 wobble of 1.6e-5 relative (16x the 1e-6 tolerance: over the window test's 10x) with a
    constant window mean is a settled limit cycle, which the solver accepts at a part's end; a drift whose
    spread is as small is not (its window mean moves by 20x the tolerance), nor a wobble of 2e-4 (200x)."""
    from cosim.foam import solver as foam_solver

    fs = _solver(tmp_path, tolerance=1e-6)
    fs._run_end_time = 400
    k = np.arange(400)
    cases = {
        "cycle": 1.0 + 8e-6 * (-1.0) ** k,
        "drift": 1.0 + 1e-6 * k,
        "wide": 1.0 + 1e-4 * (-1.0) ** k,
    }
    verdicts = {}
    for name, shape in cases.items():
        monkeypatch.setattr(foam_solver.Monitors, "read", classmethod(
            lambda cls, case, s=shape: _synthetic_monitors(6.6e-8 * s, 6.9e-8 * s)))
        verdicts[name] = fs._judge(tmp_path, 2000.0)
    assert not verdicts["cycle"]["converged"] and verdicts["cycle"]["limit_cycle"]
    assert verdicts["cycle"]["flow_rate_spread"] == pytest.approx(1.6e-5, rel=0.01)
    assert not verdicts["drift"]["limit_cycle"]
    assert not verdicts["wide"]["limit_cycle"] and verdicts["wide"]["mean_change"] < 1e-9


def test_a_run_accepted_in_a_limit_cycle_reports_its_window_means(tmp_path):
    """The flow rate and drag of a run accepted as a settled limit cycle are the means over the loads' window
    (what the gel is loaded with), not the last iteration's values; a settled run reports its last values."""
    from types import SimpleNamespace

    from cosim.foam.solver import SETTLE_WINDOW

    fs = _solver(tmp_path, tolerance=1e-6)
    k = np.arange(400)
    wobble = 1.0 + 8e-6 * (-1.0) ** k
    mon = _synthetic_monitors(6.6e-8 * wobble, 6.9e-8 * wobble)
    layout = SimpleNamespace(gap_min=R, edges=[], cells=lambda: 100)
    scale = 360.0 / fs.wedge_angle_deg
    for cycle, expected in ((True, 6.6e-8 * wobble[-SETTLE_WINDOW:].mean()), (False, 6.6e-8 * wobble[-1])):
        verdict = {"monitors": mon, "iterations": 400, "settings": "default", "cycle_mean": cycle}
        res = fs._result(tmp_path, tmp_path / "log", verdict, "kOmegaSST", "test", layout, 0.0, False, [])
        assert res.flow_rate_m3s == pytest.approx(expected * scale, rel=1e-12)
        assert res.drag_n == pytest.approx(expected / 6.6e-8 * 6.9e-8 * scale, rel=1e-12)
