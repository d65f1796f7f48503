"""Integration tests of the fluid solver against closed forms and invariants (real OpenFOAM, coarse meshes)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from stokes_reference import haberman_sayre_poiseuille

from cosim.errors import ConvergenceError, FoamNotFoundError, SolverError
from cosim.foam import FluidSolver, check_mesh, find_openfoam, run_app, sphere_profile
from cosim.foam import run as foam_run
from cosim.foam.results import read_patch_fluxes

R, U, D = 1.7e-3, 6e-3, 15e-3
MU, RHO = 1e-3, 1000.0


def _solver(tmp_path, **kw) -> FluidSolver:
    args = dict(pipe_radius=R, upstream=U, downstream=D, density=RHO, viscosity=MU, level="coarse")
    args.update(kw)
    return FluidSolver(tmp_path / "case", **args)


def test_missing_openfoam_names_the_install_command(monkeypatch, tmp_path):
    monkeypatch.setenv("WM_PROJECT_DIR", str(tmp_path / "nowhere"))
    foam_run.forget_openfoam()  # look again, with the environment above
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
    xfine 1.0037); the Taylor-Hood reference of tests/stokes_reference.py converges to 1.0046 K_P."""
    a = 0.5 * R
    fs = _solver(tmp_path, inlet_pressure_pa=0.01, model="laminar", inlet="static", level="medium")
    res = fs.solve(sphere_profile(a))
    u_max = 2 * res.flow_rate_m3s / (math.pi * R**2)
    k = res.drag_n / (6 * math.pi * MU * a * u_max)
    assert k == pytest.approx(haberman_sayre_poiseuille(0.5), rel=2e-2)


@pytest.mark.foam
def test_stage1_auto_regime_momentum_balance_and_warm_start(tmp_path):
    """2000 Pa total inlet, gel radius 1.1 mm: kOmegaSSTLM chosen, axial momentum balance closes to 1%."""
    fs = _solver(tmp_path)
    prof = sphere_profile(1.1e-3)
    res = fs.solve(prof)
    assert res.converged and res.model == "kOmegaSSTLM" and "auto" in res.model_reason
    assert res.max_velocity_ms < 2 * math.sqrt(2 * 2000 / RHO)
    assert 0.9e-5 < res.flow_rate_m3s < 1.3e-5  # ~1.09e-5 m^3/s time-averaged laminar (pimpleFoam, coarse)
    flux = read_patch_fluxes(res.case_dir, time=res.iterations, density=RHO, wedge_angle_deg=fs.wedge_angle_deg)
    forces_on_fluid = -(res.inlet_pressure_force_n + res.outlet_pressure_force_n) - res.drag_n - res.pipe_force_n
    momentum_out = flux["inlet"]["momentum_n"] + flux["outlet"]["momentum_n"]
    scale = abs(res.inlet_pressure_force_n)
    assert abs(forces_on_fluid - momentum_out) < 1e-2 * scale
    # the gel force of every iteration comes from the drag coefficient, its split from forcesGel at the final
    # iteration: the two agree there to rounding (a run not accepted in a limit cycle reports its last values)
    assert "cycle_mean" not in res.attempts[-1]
    assert res.drag_pressure_n + res.drag_viscous_n == pytest.approx(res.drag_n, rel=1e-12)
    assert res.execution_time_s > 0 and res.solver_wall_s >= 0.5 * res.execution_time_s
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
def test_a_longer_pipe_is_meshed_with_its_extension_cells(tmp_path):
    """A pipe longer than the reference lengths (cosim.foam.mesh.AXIAL_REFERENCE) at both ends: blockMesh takes
    the multi-graded inlet and outlet blocks, checkMesh passes, and the mesh has the layout's cell count."""
    from cosim.foam.mesh import MESH_LEVELS, block_layout

    fs = _solver(tmp_path, upstream=12e-3, downstream=30e-3)
    fs.prepare_case(sphere_profile(1.1e-3))  # runs checkMesh; raises MeshError on a failed check
    log = check_mesh(fs.case_dir).read_text()
    expected = block_layout(sphere_profile(1.1e-3), pipe_radius=R, upstream=12e-3, downstream=30e-3,
                            level=MESH_LEVELS["coarse"]).cells()
    assert expected > MESH_LEVELS["coarse"].cells()
    assert f"cells:            {expected}" in log and "Mesh OK." in log


@pytest.mark.foam
@pytest.mark.parametrize("level", ["coarse", "medium", "fine", "xfine"])
@pytest.mark.parametrize("a", [1.1e-3, 1.65e-3, 0.98 * R])
def test_check_mesh_passes(tmp_path, level, a):
    """checkMesh reports no failed check at every level, stage geometry and a 2% gap."""
    fs = _solver(tmp_path, level=level)
    fs.prepare_case(sphere_profile(a))  # runs checkMesh; raises MeshError on a failed check
    log = check_mesh(fs.case_dir)
    assert "Mesh OK." in log.read_text()


@pytest.mark.foam
def test_a_run_cut_into_parts_ends_where_the_uncut_run_does(tmp_path, monkeypatch):
    """A run judged at chunk boundaries (here every 60 SIMPLE iterations) restarts from its own fields
    and gives the uncut run's flow rate and drag to within the settling tolerance (10x 1e-5)."""
    from cosim.foam import case as foam_case
    from cosim.foam import solver as foam_solver

    # kOmegaSST at a 5% inlet: its cold start is past its start-up by iteration 60. The transition model's
    # peaks at |U| = 173 m/s near iteration 60 (the judge calls that diverged; uncut, the run recovers), and it
    # drifts so slowly at the end that two accepted ends differ by 1.6e-4 in drag (parts of 200 against the
    # uncut run); the fields it also carries are tested above.
    flow = dict(model="kOmegaSST", inlet_turbulence_intensity=0.05, tolerance=1e-5)
    prof = sphere_profile(1.1e-3)
    uncut = _solver(tmp_path / "uncut", **flow).solve(prof)
    assert uncut.iterations > 120  # long enough to be cut twice
    monkeypatch.setattr(foam_solver, "CHUNK_ITERATIONS", 60)  # where the parts are cut
    monkeypatch.setattr(foam_case, "CHUNK_ITERATIONS", 60)
    cut = _solver(tmp_path / "cut", **flow).solve(prof)
    assert cut.converged
    parts = [a["settings"] for a in cut.attempts]
    assert parts[0] == "default" and "default (part 2)" in parts and all(a.startswith("default") for a in parts)
    assert abs(cut.flow_rate_m3s - uncut.flow_rate_m3s) < 1e-4 * uncut.flow_rate_m3s
    assert abs(cut.drag_n - uncut.drag_n) < 1e-4 * abs(uncut.drag_n)


@pytest.mark.foam
def test_allrun_reruns_the_case_exactly_as_cosim_ran_it(tmp_path, monkeypatch):
    """The case's Allrun replays the recorded steps (a cold solve cut into parts, then a warm solve of a
    displaced gel): rerun by hand, simpleFoam ends at the same time with the same fields, byte for byte."""
    import os
    import subprocess

    from cosim.foam import case as foam_case
    from cosim.foam import solver as foam_solver

    monkeypatch.setattr(foam_solver, "CHUNK_ITERATIONS", 60)
    monkeypatch.setattr(foam_case, "CHUNK_ITERATIONS", 60)
    # the replay, not the flow model: the cheaper fully turbulent model (the default transition model doubles it)
    fs = _solver(tmp_path, tolerance=1e-5, model="kOmegaSST", inlet_turbulence_intensity=0.05)
    prof = sphere_profile(1.1e-3)
    fs.solve(prof)
    prof[:, 1] *= 1.01
    res = fs.solve(prof)  # a warm start: Allrun must begin from the same initial fields
    case = res.case_dir
    allrun = (case / "Allrun").read_text()
    assert "cp Allrun.d/warm/* 0/" in allrun and allrun.count("simpleFoam > log.simpleFoam") >= 1
    assert (case / "case.foam").is_file() and os.access(case / "Allrun", os.X_OK)
    final = str(res.attempts[-1]["iterations"])
    before = {f: (case / final / f).read_bytes() for f in ("U", "p")}
    env = find_openfoam().env()
    done = subprocess.run(["./Allrun"], cwd=case, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (case / final).is_dir()
    for f, data in before.items():
        assert (case / final / f).read_bytes() == data, f


def test_openfoam_runs_with_the_allocator_setting_unless_the_environment_has_one(monkeypatch):
    """FoamInstall.env: GLIBC_TUNABLES is cosim's MALLOC_TUNABLES by default, the caller's or the user's where set."""
    from cosim.foam.run import MALLOC_TUNABLES, FoamInstall

    inst = FoamInstall(project_dir=Path("/nowhere"), version="v1912", bin_dir=Path("/nowhere/bin"))
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    assert inst.env()["GLIBC_TUNABLES"] == MALLOC_TUNABLES
    assert inst.env({"GLIBC_TUNABLES": "glibc.malloc.perturb=0"})["GLIBC_TUNABLES"] == "glibc.malloc.perturb=0"
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.check=0")
    assert inst.env()["GLIBC_TUNABLES"] == "glibc.malloc.check=0"


@pytest.mark.foam
def test_the_allocator_setting_does_not_change_the_answer(tmp_path, exchange_library):
    """A coarse solve run with cosim's allocator setting, replayed by its Allrun with glibc's default
    allocation (a tunable that changes nothing): the written fields are the same byte for byte."""
    import subprocess

    from cosim.foam.run import MALLOC_TUNABLES

    res = _solver(tmp_path, tolerance=1e-5).solve(sphere_profile(1.1e-3))
    case, final = res.case_dir, str(res.iterations)
    assert f'GLIBC_TUNABLES:={MALLOC_TUNABLES}' in (case / "Allrun").read_text()
    before = {f: (case / final / f).read_bytes() for f in ("U", "p", "k", "omega")}
    env = find_openfoam().env({"GLIBC_TUNABLES": "glibc.malloc.perturb=0"})
    done = subprocess.run(["./Allrun"], cwd=case, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    for f, data in before.items():
        assert (case / final / f).read_bytes() == data, f


@pytest.mark.foam
def test_a_run_in_a_limit_cycle_is_ended_where_its_part_would_be_accepted(tmp_path, exchange_library):
    """A warm start on the same geometry asked for 1e-7 settles into a small limit cycle (spread about
    1.6e-6, never within simpleFoam's own test): held every HOLD_EVERY iterations by the exchange, it is told
    to end at the first hold where the judge would accept its part, instead of running to the part's end
    (1000), and gives the first solve's flow rate and drag within its spread. The answer is kept in the
    run's replies file; the Allrun replays it and the rerun ends there, byte for byte."""
    import subprocess

    from cosim.foam.live import HOLD_EVERY

    # the case known to cycle so: kOmegaSST at a 5% inlet (the transition model settles this warm start in 341
    # iterations, also below the part's end, with a different spread)
    fs = _solver(tmp_path, tolerance=1e-6, model="kOmegaSST", inlet_turbulence_intensity=0.05)
    prof = sphere_profile(1.1e-3)
    first = fs.solve(prof)
    res = fs.solve(prof, tolerance=1e-7)
    assert res.converged and res.iterations < 300, res.attempts
    case, final = res.case_dir, str(res.iterations)
    # ended at a hold: the iteration after a multiple of HOLD_EVERY, and the answer recorded for that hold
    assert (res.iterations - 1) % HOLD_EVERY == 0
    replies = sorted((case / "Allrun.d").glob("replies.*"))
    assert replies and replies[-1].read_text() == f"{res.iterations - 1} end\n"
    allrun = (case / "Allrun").read_text()
    assert f"cp Allrun.d/exchange.{len(replies)} system/liveExchange" in allrun
    assert not (case / "system" / "liveExchange").exists()  # simpleFoam run by hand does not wait for cosim
    assert abs(res.flow_rate_m3s / first.flow_rate_m3s - 1.0) < 1e-5
    assert abs(res.drag_n / first.drag_n - 1.0) < 1e-5
    before = {f: (case / final / f).read_bytes() for f in ("U", "p")}
    done = subprocess.run(["./Allrun"], cwd=case, env=find_openfoam().env(), capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(p.name for p in case.iterdir() if p.name.isdigit() and p.name != "0") == [final]
    for f, data in before.items():
        assert (case / final / f).read_bytes() == data, f


@pytest.mark.foam
def test_a_held_run_ends_at_the_same_iteration_whatever_the_timing(tmp_path, exchange_library, monkeypatch):
    """Where a held run ends is fixed by its monitors: the same solve with cosim answering each hold at once,
    and again with every answer delayed (a busy machine), ends at the same iteration with the same loads,
    bit for bit (it used to depend on when a watcher polling every 0.2 s read the log)."""
    import time

    from cosim.foam import live

    prof = sphere_profile(1.1e-3)
    fast = _solver(tmp_path / "fast", tolerance=1e-6).solve(prof)
    answer = live.LiveRun.answer

    def slow(self, text):
        time.sleep(0.05)
        answer(self, text)

    monkeypatch.setattr(live.LiveRun, "answer", slow)
    slowed = _solver(tmp_path / "slow", tolerance=1e-6).solve(prof)
    assert fast.iterations == slowed.iterations and [a["iterations"] for a in fast.attempts] == [
        a["iterations"] for a in slowed.attempts]
    assert fast.flow_rate_m3s == slowed.flow_rate_m3s and fast.drag_n == slowed.drag_n
    assert fast.max_velocity_ms == slowed.max_velocity_ms


@pytest.mark.foam
def test_no_application_is_ended_by_a_signal_from_a_watcher(tmp_path):
    """The progress watch of ``run_app`` is display only: whatever it returns, the application is not
    signalled (the template has no stopAtWriteNowSignal; nothing a run computes depends on timing)."""
    import sys

    from cosim.foam import run as run_mod

    script = tmp_path / "sleeper"
    script.write_text(f"#!{sys.executable}\nimport signal, sys, time\n"
                      "signal.signal(signal.SIGWINCH, lambda *a: sys.exit(7))\n"
                      "signal.signal(signal.SIGUSR1, lambda *a: sys.exit(8))\ntime.sleep(0.5)\n")
    script.chmod(0o755)
    calls = []
    log = run_mod.run_app(str(script), case=tmp_path, log_name="log.sleeper", timeout_s=30,
                          watch=lambda _: calls.append(1) or True, watch_every_s=0.01)
    assert calls and log.is_file()  # watched many times, asked "True" every time, and it still ended with 0
    assert not hasattr(run_mod, "WRITE_NOW_SIGNAL")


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


def _measure(q, fx, *, earlier=None, tolerance=1e-6):
    from cosim.foam.settling import measure

    return measure(_synthetic_monitors(q, fx), earlier=earlier, dp=2000.0, density=1000.0, pipe_radius=R,
                   wedge_angle_deg=2.0, tolerance=tolerance, residual_tolerance=1e-3, end_time=400)


def test_judge_accepts_a_settled_limit_cycle_and_not_a_drift():
    """The window test on synthetic monitors (no OpenFOAM): a period-2 wobble of 6e-6 relative (spread below
    10x the 1e-6 tolerance, window mean constant) is settled; a drift of 1e-6 per iteration is not, and its
    window mean moves by 20x the tolerance; a restart's short history is judged with the earlier part's."""
    from cosim.foam.settling import Progress, judge

    n = 400
    wobble = 1.0 + 3e-6 * (-1.0) ** np.arange(n)
    cases = {
        "cycle": (6.6e-8 * wobble, 6.9e-8 * wobble),
        "drift": (6.6e-8 * (1 + 1e-6 * np.arange(n)), 6.9e-8 * (1 + 1e-6 * np.arange(n))),
    }
    windows = {name: _measure(q, fx) for name, (q, fx) in cases.items()}
    assert windows["cycle"].settled and windows["cycle"].mean_change < 1e-9
    assert not windows["cycle"].stopped_early  # it ran to its part's end
    assert not windows["drift"].settled
    assert windows["drift"].mean_change == pytest.approx(20e-6, rel=0.01)
    # at a part boundary below the cap the settled cycle is accepted, the drift goes on in another part
    at_boundary = Progress(end_time=400, cap=3000)
    assert judge(windows["cycle"], at_boundary, tolerance=1e-6).outcome == "accept"
    assert judge(windows["drift"], at_boundary, tolerance=1e-6).outcome == "next_part"
    # a restart that stopped after 3 iterations: alone its window would be 2 iterations wide
    q, fx = cases["drift"]
    assert _measure(q[-3:], fx[-3:]).settled
    assert not _measure(q[-3:], fx[-3:], earlier=(q[:-3], fx[:-3])).settled


def test_the_radial_residual_is_judged_only_where_there_is_a_radial_flow():
    """A settled flow whose Ur residual is 0.02 (round-off over round-off: the radial velocity of the empty
    pipe vanishes) is settled without a gel (radial=False) and not with one, where that residual is real."""
    from cosim.foam.settling import measure

    n = 100
    q, fx = np.full(n, 6.6e-8), np.full(n, 6.9e-8)
    mon = _synthetic_monitors(q, fx)
    mon.residuals["Uy_initial"] = np.full(n, 0.02)
    kw = dict(earlier=None, dp=2000.0, density=1000.0, pipe_radius=R, wedge_angle_deg=2.0, tolerance=1e-6,
              residual_tolerance=1e-3, end_time=400)
    with_gel, empty = measure(mon, **kw), measure(mon, **kw, radial=False)
    assert not with_gel.settled and "Uy 0.02" in with_gel.why
    assert empty.settled and empty.why == "ok" and empty.residuals["Uy"] == 0.02


def test_a_wider_limit_cycle_is_accepted_by_its_settled_mean_and_a_drift_is_not():
    """A period-2 wobble of 1.6e-5 relative (16x the 1e-6 tolerance: over the window test's 10x) with a
    constant window mean is a settled limit cycle, which the solver accepts at a part's end; a drift whose
    spread is as small is not (its window mean moves by 20x the tolerance), nor a wobble of 2e-4 (200x)."""
    from cosim.foam.settling import Progress, judge

    k = np.arange(400)
    cases = {
        "cycle": 1.0 + 8e-6 * (-1.0) ** k,
        "drift": 1.0 + 1e-6 * k,
        "wide": 1.0 + 1e-4 * (-1.0) ** k,
    }
    windows = {name: _measure(6.6e-8 * shape, 6.9e-8 * shape) for name, shape in cases.items()}
    assert not windows["cycle"].settled and windows["cycle"].limit_cycle
    assert windows["cycle"].flow_rate_spread == pytest.approx(1.6e-5, rel=0.01)
    assert not windows["drift"].limit_cycle
    assert not windows["wide"].limit_cycle and windows["wide"].mean_change < 1e-9
    at_cap = Progress(end_time=400, cap=400)
    verdict = judge(windows["cycle"], at_cap, tolerance=1e-6)
    assert verdict.outcome == "accept" and verdict.cycle_mean
    assert judge(windows["wide"], at_cap, tolerance=1e-6).outcome == "escalate"


def test_a_run_accepted_in_a_limit_cycle_reports_its_window_means():
    """The flow rate and drag of a run accepted as a settled limit cycle are the means over the loads' window
    (what the gel is loaded with), not the last iteration's values; a settled run reports its last values."""
    from cosim.foam import flow_result
    from cosim.foam.settling import SETTLE_WINDOW

    k = np.arange(400)
    wobble = 1.0 + 8e-6 * (-1.0) ** k
    mon = _synthetic_monitors(6.6e-8 * wobble, 6.9e-8 * wobble)
    scale = 360.0 / 2.0
    for cycle, expected in ((True, 6.6e-8 * wobble[-SETTLE_WINDOW:].mean()), (False, 6.6e-8 * wobble[-1])):
        res = flow_result(mon, cycle_mean=cycle, wedge_angle_deg=2.0, density=1000.0)
        assert res["flow_rate_m3s"] == pytest.approx(expected * scale, rel=1e-12)
        assert res["drag_n"] == pytest.approx(expected / 6.6e-8 * 6.9e-8 * scale, rel=1e-12)


def test_the_ladder_after_each_outcome():
    """The settling policy as data: a part keeps the rung and counts the iterations done, a continuation
    counts itself, a signal reruns the same rung once, anything else takes the next rung."""
    from cosim.foam.settling import LADDER, Progress, crashed, judge, next_progress

    k = np.arange(400)
    drift = _measure(6.6e-8 * (1 + 1e-6 * k), 6.9e-8 * (1 + 1e-6 * k))
    p = Progress(end_time=400, cap=3000)
    v = judge(drift, p, tolerance=1e-6)
    assert v.outcome == "next_part" and next_progress(v, p).part == 2 and next_progress(v, p).done == 400
    rerun = crashed(9, "killed", p, {"iterations": 10})
    assert rerun.outcome == "rerun" and next_progress(rerun, p).interrupted
    assert crashed(9, "killed", next_progress(rerun, p), {}).outcome == "escalate"  # only once
    assert crashed(8, "SIGFPE", p, {}).outcome == "escalate"
    assert next_progress(crashed(8, "SIGFPE", p, {}), p).rung == 1
    assert [n.name for n in LADDER] == ["default", "relaxed", "upwind"]
    assert rerun.record()["iterations"] == 10 and not rerun.record()["converged"]


def test_a_hold_announced_again_at_the_same_iteration_is_a_new_hold(tmp_path):
    """The exchange's protocol against a stand-in process (no OpenFOAM): a run that simpleFoam's own test ends
    at a hold executes its function objects once more at that iteration, so it announces the same iteration
    again (a new hold file). That is a new hold, answered like any other; the run's exit is then seen
    (before, cosim took it for the hold it had answered and the run waited 120 s for a reply and failed)."""
    import subprocess
    import sys
    import time

    from cosim.foam.live import LiveRun

    case = tmp_path / "case"
    (case / "_held").mkdir(parents=True)
    stand_in = (
        "import os, sys, time\n"
        "d = sys.argv[1]\n"
        "for i in (10, 20, 20):\n"
        "    open(d + '/hold.tmp', 'w').write(str(i) + '\\n'); os.replace(d + '/hold.tmp', d + '/hold')\n"
        "    r = d + '/reply.' + str(i)\n"
        "    while not os.path.exists(r): time.sleep(0.001)\n"
        "    open(d + '/answers', 'a').write(str(i) + ' ' + open(r).read()); os.remove(r)\n")
    run = LiveRun(case, timeout_s=20, directory="_held", replies=case / "replies")
    run._proc = subprocess.Popen([sys.executable, "-c", stand_in, str(case / "_held")])
    deadline = time.monotonic() + 20
    seen = []
    while (i := run.next_hold(deadline)) is not None:
        seen.append(i)
        run.answer("end" if i == 20 and seen.count(20) == 1 else "go")
    assert seen == [10, 20, 20] and run.returncode == 0
    assert (case / "_held" / "answers").read_text() == "10 go\n20 end\n20 go\n"
    assert (case / "replies").read_text() == "20 end\n"
