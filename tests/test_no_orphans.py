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
