"""Live runs (fluid.mesh_motion = "live", cosim.foam.live): one simpleFoam for a loop's flow solves, its mesh
moved in place, against the same solves regenerated and run one process each (real OpenFOAM, coarse mesh)."""

from __future__ import annotations

import os
import re
import subprocess

import numpy as np
import pytest

from cosim.errors import SolverError
from cosim.foam import FluidSolver, sphere_profile
from cosim.foam import native as foam_native
from cosim.foam.motion import read_points
from cosim.foam.results import Monitors

pytestmark = pytest.mark.foam

R, U, D = 1.5e-3, 6e-3, 15e-3
#: a rigid solve, the first live solve (a new simpleFoam on the new mesh), then two in-place moves
RADII_MM = (1.0, 1.03, 1.035, 1.036)


@pytest.fixture(scope="module")
def library():
    lib = foam_native.find_library()
    if lib is None:
        if os.environ.get("COSIM_REQUIRE_OPENFOAM") == "1":
            pytest.fail("cosim's function object is not built (scripts/install.sh builds it)")
        pytest.skip("cosim's function object is not built")
    return lib


def _solves(tmp_path, name: str, motion: str) -> tuple[FluidSolver, list]:
    """The RADII shapes solved in turn, warm-started. The live motion, not the flow model, is under test: the
    cheaper fully turbulent model these tolerances were measured on (the default transition model doubles it)."""
    fs = FluidSolver(tmp_path / name, pipe_radius=R, upstream=U, downstream=D, level="coarse",
                     mesh_motion=motion, inlet_pressure_pa=2000.0, model="kOmegaSST", inlet_turbulence_intensity=0.05)
    out = [fs.solve(sphere_profile(r * 1e-3), warm_start=True) for r in RADII_MM]
    return fs, out


@pytest.fixture(scope="module")
def runs(library, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("live")
    regenerated = _solves(tmp, "regenerate", "regenerate")[1]
    fs, live = _solves(tmp, "live", "live")
    assert fs._live is not None and fs._live.running  # the moves ran in one process
    pid = fs._live._proc.pid
    fs.finish()
    again = _solves(tmp, "again", "live")
    again[0].finish()
    return {"regenerated": regenerated, "live": live, "again": again[1], "case": tmp / "live", "pid": pid}


def test_live_solves_equal_regenerated_ones_within_the_settling_tolerance(runs):
    """Each flow solve settles to 1e-6 (its window spreads below 1e-5): the live solves of the same shapes
    agree with one process per solve to 2e-5 in flow rate, drag and peak speed, and the meshes are the same."""
    for reg, live in zip(runs["regenerated"][1:], runs["live"][1:], strict=True):
        assert live.mesh.startswith("blockMesh (live")
        for key in ("flow_rate_m3s", "drag_n", "max_velocity_ms"):
            assert getattr(live, key) == pytest.approx(getattr(reg, key), rel=2e-5), key
        assert 0 < live.iterations < 1000
    # the rigid (first) solve is not live: identical to the digit
    assert runs["live"][0].flow_rate_m3s == runs["regenerated"][0].flow_rate_m3s


def test_the_mesh_is_moved_to_the_regenerated_mesh_points(runs):
    """The last written time of the live case holds the mesh of the last shape: blockMesh's points of the
    scratch case it was moved to, to the last bit; the case's gel surface output is on that mesh."""
    case = runs["case"]
    last = max((p for p in case.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))
    moved = read_points(case, last.name)
    target = read_points(case / "_live" / "mesh")
    np.testing.assert_array_equal(moved, target)
    surface = runs["live"][-1].surface
    assert surface.n_faces > 0 and np.all(surface.area_m2 > 0)


def test_a_live_run_is_repeatable_whatever_the_timing(runs):
    """The judge acts only at the holds, on the monitors up to them: two live runs of the same solves end
    every solve at the same iteration with the same loads, bit for bit."""
    for a, b in zip(runs["live"], runs["again"], strict=True):
        assert a.iterations == b.iterations
        assert a.flow_rate_m3s == b.flow_rate_m3s and a.drag_n == b.drag_n


def test_finish_ends_the_live_simplefoam(runs):
    with pytest.raises(ProcessLookupError):
        os.kill(runs["pid"], 0)
    log = (runs["case"] / "log.simpleFoam").read_text()
    assert log.rstrip().endswith("End")
    mon = Monitors.read(runs["case"], density=1000.0)
    assert len(mon.since(int(mon.iteration[-1]) - 5).iteration) == 5


def test_the_allrun_replays_the_live_run_bit_for_bit(runs, tmp_path):
    """A live case's Allrun reruns the rigid solve, then the live run with the exchange answering each hold
    from the replies cosim gave (Allrun.d/live): without cosim, every time the run wrote has the same fields
    and the same mesh, byte for byte."""
    import shutil

    from cosim.foam.run import find_openfoam

    copy = tmp_path / "replay"
    shutil.copytree(runs["case"], copy, symlinks=True)
    replies = (copy / "Allrun.d" / "live" / "replies").read_text().splitlines()
    assert sum(r.split()[1] == "move" for r in replies) == len(RADII_MM) - 2 and replies[-1].endswith(" end")

    def written(case):
        return sorted((p for p in case.iterdir() if p.name.isdigit() and p.name != "0"), key=lambda p: int(p.name))

    before = {t.name: {f: (t / f).read_bytes() for f in ("U", "p", "polyMesh/points") if (t / f).exists()}
              for t in written(copy)}
    assert len(before) == len(RADII_MM)  # a write per live solve and the end's (the restart removed the rigid's)
    done = subprocess.run(["./Allrun"], cwd=copy, env=find_openfoam().env(), capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert [t.name for t in written(copy)] == list(before)
    for name, files in before.items():
        for f, data in files.items():
            assert (copy / name / f).read_bytes() == data, (name, f)


def test_a_live_run_that_gets_no_answer_ends_with_an_error(library, tmp_path):
    """The function object waits a bounded time for cosim: a run left holding ends with a fatal error that
    names the iteration (a cosim that died or hung cannot leave simpleFoam waiting forever)."""
    fs = FluidSolver(tmp_path / "case", pipe_radius=R, upstream=U, downstream=D, level="coarse", mesh_motion="live")
    fs.solve(sphere_profile(1.0e-3))
    fs.solve(sphere_profile(1.02e-3))
    live = fs._live
    entry = fs.case_dir / "system" / "liveExchange"
    entry.write_text(re.sub(r"timeout\s+[0-9.]+;", "timeout 0.5;", entry.read_text()))
    fs._live = None
    live.kill()
    log = fs.case_dir / "log.simpleFoam"
    from cosim.foam.run import find_openfoam

    done = subprocess.run(["simpleFoam"], cwd=fs.case_dir, env=find_openfoam().env(), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode != 0 and "no reply from cosim to iteration" in done.stdout + done.stderr
    assert log.exists()


def test_live_without_the_function_object_says_how_to_build_it(monkeypatch, tmp_path):
    monkeypatch.setattr("cosim.foam.solver.find_library", lambda: None)
    fs = FluidSolver(tmp_path / "case", pipe_radius=R, upstream=U, downstream=D, level="coarse", mesh_motion="live")
    fs.solve(sphere_profile(1.0e-3))  # the first solve is not live: it runs
    with pytest.raises(SolverError, match="scripts/install.sh builds it"):
        fs.solve(sphere_profile(1.02e-3))


def test_the_scratch_folders_never_follow_a_link_into_a_delete(tmp_path):
    """A link put where a live run's scratch folder goes is unlinked: what it points to is left as it was."""
    from cosim.ownership import fresh_dir

    user = tmp_path / "user"
    (user / "mesh").mkdir(parents=True)
    (user / "mesh" / "precious.txt").write_text("mine")
    case = tmp_path / "case"
    case.mkdir()
    (case / "_live").symlink_to(user, target_is_directory=True)
    scratch = fresh_dir(fresh_dir(case / "_live", keep=True) / "mesh")
    assert (user / "mesh" / "precious.txt").read_text() == "mine"
    assert not (case / "_live").is_symlink() and scratch.is_dir() and not any(scratch.iterdir())
