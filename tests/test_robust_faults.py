"""OpenFOAM killed under a coupled stage: the run recovers (the fluid driver retries a crashed solve) or stops
with exit 3 and ``--resume`` finishes; either way the FSI radius matches an uninterrupted run.

One stage (pH 4.15), coarse mesh, about 30 s per run. Only processes whose working directory lies in this
test's temporary directory are ever signalled.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from processes import our_processes, still_alive

import cosim
from cosim.cli import main
from cosim.runner import run_scene
from cosim.scene import parse_scene, scene_to_toml

pytestmark = pytest.mark.foam

SCENE = {"name": "fault", "mesh": {"level": "coarse"}, "stages": {"pH": [4.15]}}
REL_TOL = 2e-4




def _kill_ours(name: str, root: Path) -> list[int]:
    """SIGKILL the processes ``our_processes`` finds; return only those the signal reached."""
    killed = []
    for pid in our_processes(name, root):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            continue  # ended between the listing and the kill: not a kill
        killed.append(pid)
    return killed






def _radius(out: Path) -> float:
    res = json.loads((out / "results.json").read_text())
    assert res["complete"], res
    (st,) = res["stages"]
    assert st["converged"] and not st["valve_closed"]
    return st["radius_fsi_mm"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> float:
    """The uninterrupted run's FSI radius, mm."""
    out = tmp_path_factory.mktemp("reference")
    outcome = run_scene(parse_scene(SCENE), out)
    assert outcome.error is None, outcome.error
    return _radius(out)


def test_simplefoam_killed_mid_solve_still_finishes(reference, tmp_path):
    killed: list[int] = []  # only pids that os.kill reached
    survived: list[int] = []
    stop = threading.Event()

    def watcher():
        while not stop.is_set() and not killed:
            if our_processes("simpleFoam", tmp_path):
                time.sleep(0.3)  # let it get into its iterations
                pids = _kill_ours("simpleFoam", tmp_path)
                survived.extend(still_alive(pids, 10))
                killed.extend(pids)
            time.sleep(0.05)

    thread = threading.Thread(target=watcher, daemon=True)
    thread.start()
    try:
        outcome = run_scene(parse_scene(SCENE), tmp_path / "out")
    finally:
        stop.set()
        thread.join(10)
    assert killed, "the watcher never killed a simpleFoam (none seen, or each ended before the kill)"
    assert not survived, f"simpleFoam {survived} still running 10 s after SIGKILL"
    if outcome.error is not None:  # allowed: a clear solver error, then --resume finishes
        scene = tmp_path / "s.toml"
        scene.write_text(scene_to_toml(parse_scene(SCENE)))
        assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--resume", "--quiet"]) == 0
    r = _radius(tmp_path / "out")
    assert r == pytest.approx(reference, rel=REL_TOL)


def test_whole_run_killed_in_coupled_stage_then_resume(reference, tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(scene_to_toml(parse_scene(SCENE)))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(scene), "--out", str(out)],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        for line in proc.stderr:  # progress lines: wait until the coupling loop is under way
            if "coupling 2" in line or time.monotonic() > deadline:
                break
        assert proc.poll() is None, "the run ended before the coupled stage"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
        proc.stderr.close()
        # OpenFOAM runs in its own session, out of the group killed above: it ends because cosim did
        left = still_alive([p for app in ("simpleFoam", "blockMesh", "extrudeMesh", "checkMesh")
                             for p in our_processes(app, tmp_path)], 10)
        _kill_ours("simpleFoam", tmp_path)
        _kill_ours("blockMesh", tmp_path)
    assert not left, f"OpenFOAM processes {left} outlived the SIGKILL of cosim"
    status = json.loads(next(out.glob("stage-01-*")).joinpath("status.json").read_text())
    assert status["status"] == "running"
    capsys.readouterr()
    assert main(["run", str(scene), "--out", str(out), "--resume", "--quiet"]) == 0
    assert _radius(out) == pytest.approx(reference, rel=REL_TOL)


def test_sigterm_stops_openfoam_too(tmp_path):
    """SIGTERM (a scheduler's time limit) unwinds the run: exit 143 and no simpleFoam left running."""
    scene = tmp_path / "s.toml"
    scene.write_text(scene_to_toml(parse_scene(SCENE)))
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(scene), "--out", str(tmp_path / "out"),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not our_processes("simpleFoam", tmp_path) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert our_processes("simpleFoam", tmp_path), "simpleFoam never started"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 143, err
        assert "Traceback" not in err and "interrupted" in err
        assert not our_processes("simpleFoam", tmp_path)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
        _kill_ours("simpleFoam", tmp_path)


def test_kill_9_of_cosim_flow_leaves_no_simplefoam(tmp_path):
    """SIGKILL of ``cosim flow`` during the solve: simpleFoam (in its own session, so not in cosim's process
    group) ends within seconds instead of running on as an orphan that a second run would share the case with."""
    case = tmp_path / "case"
    env = {**os.environ, "PYTHONPATH": str(Path(cosim.__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "flow", "--gel-radius-mm", "1.1", "--mesh", "coarse",
                             "--case", str(case)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=env)
    try:
        deadline = time.monotonic() + 120
        while not (pids := our_processes("simpleFoam", tmp_path)) and time.monotonic() < deadline:
            assert proc.poll() is None, f"cosim flow ended before simpleFoam started: {proc.stderr.read()}"
            time.sleep(0.05)
        assert pids, "simpleFoam never started"
        assert proc.poll() is None, "cosim flow ended while simpleFoam was starting"
        proc.kill()
        proc.wait(30)
        assert proc.returncode == -signal.SIGKILL
        left = still_alive(pids, 3)  # a coarse simpleFoam run alone takes longer than this
        assert not left, f"simpleFoam {left} is still running 3 s after cosim was killed"
        assert not our_processes("simpleFoam", tmp_path)
        # it was killed, it did not finish its run on its own meanwhile ("End" is its last word)
        last = (case / "log.simpleFoam").read_text(errors="replace").split()
        assert last[-1:] != ["End"], "simpleFoam ran to its end: the test proves nothing"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
        proc.stderr.close()
        _kill_ours("simpleFoam", tmp_path)
