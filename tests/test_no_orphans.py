"""OpenFOAM applications end when cosim ends, SIGKILL included: no orphan keeps writing a case.

A driver process starts an application through ``run_app`` and is then killed with SIGKILL; the application
(in a session of its own, so out of reach of a group kill) must be gone within seconds. The unit test runs
``sleep`` under a stand-in OpenFOAM installation; the ``foam`` test runs ``mpirun -np 2 simpleFoam``.
Only processes whose working directory lies in the test's temporary directory are ever signalled.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import our_processes, still_alive

import cosim

REPO = Path(cosim.__file__).resolve().parents[1]








def _wait_for(name: str, root: Path, proc: subprocess.Popen, timeout_s: float, count: int = 1) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while len(pids := our_processes(name, root)) < count and time.monotonic() < deadline:
        assert proc.poll() is None, f"the driver ended before {name} started: {proc.stderr.read()}"
        time.sleep(0.05)
    assert len(pids) >= count, f"{name} never started"
    return pids


def _cleanup(proc: subprocess.Popen, root: Path, names: tuple[str, ...]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(30)
    proc.stderr.close()
    for name in names:
        for pid in our_processes(name, root):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _fake_openfoam(root: Path) -> dict[str, str]:
    """An installation ``find_openfoam`` accepts (etc/controlDict, the required apps on PATH) that runs nothing."""
    (root / "etc").mkdir(parents=True)
    (root / "etc" / "controlDict").write_text("// stand-in\n")
    (root / "etc" / "bashrc").write_text("export WM_PROJECT_VERSION=v0000\n")
    bin_dir = root / "bin"
    bin_dir.mkdir()
    for app in ("blockMesh", "extrudeMesh", "checkMesh", "simpleFoam"):
        (bin_dir / app).write_text("#!/bin/sh\nexit 0\n")
        (bin_dir / app).chmod(0o755)
    return {"WM_PROJECT_DIR": str(root), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}


DRIVER_SLEEP = """
import sys
from cosim.foam import run_app
run_app("sleep", case=sys.argv[1], args=["300"], timeout_s=600)
"""


def test_sigkill_of_the_caller_ends_the_application(tmp_path):
    case = tmp_path / "case"
    case.mkdir()
    env = {**os.environ, **_fake_openfoam(tmp_path / "foam"), "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER_SLEEP, str(case)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        (pid,) = _wait_for("sleep", tmp_path, proc, 60)
        # its own session, as run_app starts it: a kill of the driver's group would not reach it
        assert os.getsid(pid) == pid != os.getsid(proc.pid)
        proc.kill()
        proc.wait(30)
        assert not still_alive([pid], 5), "sleep outlived the SIGKILL of the process that started it"
    finally:
        _cleanup(proc, tmp_path, ("sleep",))


DRIVER_PARALLEL = """
import sys
from cosim.foam import FluidSolver, sphere_profile
fs = FluidSolver(sys.argv[1], pipe_radius=1.7e-3, upstream=6e-3, downstream=15e-3, level="coarse",
                 processes=2, check_mesh=False, tolerance=1e-12, residual_tolerance=1e-12)
fs.solve(sphere_profile(1.1e-3))
"""


@pytest.mark.foam
def test_sigkill_of_cosim_ends_mpirun_and_its_ranks(tmp_path):
    """mpirun gets SIGKILL with cosim; its ranks (children of mpirun, each in its own process group) then
    exit on their own when they lose mpirun, their local daemon (Open MPI 4.1: about a second)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER_PARALLEL, str(tmp_path / "case")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    try:
        ranks = _wait_for("simpleFoam", tmp_path, proc, 120, count=2)
        mpirun = our_processes("mpirun", tmp_path)
        assert len(mpirun) == 1, mpirun
        proc.kill()
        proc.wait(30)
        assert not still_alive(mpirun, 3), "mpirun outlived the SIGKILL of cosim"
        assert not still_alive(ranks, 15), "simpleFoam ranks outlived mpirun"
    finally:
        _cleanup(proc, tmp_path, ("mpirun", "simpleFoam"))


# A sweep of gel-only scenes (no OpenFOAM): the first is short, the other two long enough (many stages) to be
# stopped mid-way; their workers are python processes started with the test's directory as working directory.
LONG_PH = ", ".join(f"{3.0 + 0.1 * i:.1f}" for i in range(26))
SWEEP = f"""[sweep]
name = "long"
[grid]
"stages.pH" = [[4.15], [{LONG_PH}], [{LONG_PH}]]
[set]
"effects.flow" = false
"effects.fsi" = "none"
"mesh.level" = "coarse"
"""
PYTHON = Path(sys.executable).name


def _start_sweep(root: Path) -> subprocess.Popen:
    (root / "sweep.toml").write_text(SWEEP)
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "cosim", "sweep", "sweep.toml", "--out", "out", "--jobs", "2"],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _sweep_helpers(root: Path, proc: subprocess.Popen, timeout_s: float, running: str) -> list[int]:
    """The sweep's other processes (two workers, the resource tracker) once the two scenes ``running`` (a
    glob) have started their first stage."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the sweep ended early: {proc.stderr.read()}"
        helpers = [p for p in our_processes(PYTHON, root) if p != proc.pid]
        if len(helpers) >= 3 and len(list((root / "out").glob(f"{running}/stage-01-*"))) == 2:
            return helpers
        time.sleep(0.2)
    raise AssertionError(f"the sweep's workers never started: {our_processes(PYTHON, root)}")


def _wait_for_file(path: Path, proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, f"the sweep ended early: {proc.stderr.read()}"
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.2)


def test_sigkill_of_a_sweep_ends_its_workers_and_the_resource_tracker(tmp_path):
    """The workers and the pool's resource tracker kept running (PPID 1) until their scenes finished."""
    proc = _start_sweep(tmp_path)
    try:
        helpers = _sweep_helpers(tmp_path, proc, 240, "long-00[01]")
        proc.kill()
        proc.wait(30)
        assert not still_alive(helpers, 10), "the sweep's processes outlived its SIGKILL"
        assert not still_alive(our_processes(PYTHON, tmp_path), 5)
    finally:
        proc.stdout.close()
        _cleanup(proc, tmp_path, (PYTHON,))


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_or_sigint_stops_a_sweep_promptly_with_the_summary_of_what_finished(tmp_path, sig, code):
    """SIGTERM waited for the running scenes (tens of seconds) and wrote no summary of them."""
    import json

    proc = _start_sweep(tmp_path)
    try:
        _wait_for_file(tmp_path / "out" / "sweep_summary.json", proc, 300)  # the short scene finished
        helpers = _sweep_helpers(tmp_path, proc, 120, "long-00[12]")
        signalled = time.monotonic()
        proc.send_signal(sig)
        assert proc.wait(20) == code
        assert time.monotonic() - signalled < 15, "the sweep did not stop promptly"
        assert not still_alive(helpers, 10), "the sweep's processes outlived its end"
        assert not still_alive(our_processes(PYTHON, tmp_path), 5)
        rows = {r["scene"]: r for r in json.loads((tmp_path / "out" / "sweep_summary.json").read_text())}
        assert rows["long-000"]["error"] is None and rows["long-000"]["pH"] == 4.15
        for name in ("long-001", "long-002"):
            assert rows[name]["error"].startswith("interrupted"), rows[name]
        assert "sweep_summary.csv" in proc.stdout.read()
        assert "interrupted" in proc.stderr.read()
    finally:
        proc.stdout.close()
        _cleanup(proc, tmp_path, (PYTHON,))
