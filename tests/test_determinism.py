"""The same answer every time: a serial run's results do not depend on timing (real OpenFOAM, coarse mesh).

Where a simpleFoam run ends is decided at iterations fixed by the input (the exchange function object holds
the run every HOLD_EVERY iterations and cosim's judge answers there), never by when a watcher reads the log.
So two runs of a scene give the same results.json, byte for byte once the timing fields are removed, and so
does a run killed with SIGKILL and resumed with --resume; the same for a ``[transient]`` programme with the
flow, whose checkpoint carries the gel march's history and the flow's warm start.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import our_processes, still_alive

pytestmark = pytest.mark.foam

#: timing fields (seconds of wall or CPU time), and where a resumed run says it resumed: the only entries of
#: results.json that may differ between runs of the same scene
_TIMING = re.compile(r"(wall|fluid|solid|solver|execution|mesh)_time|^resumed_from_s$")

#: The pipeline's determinism does not depend on the flow model, so these scenes run the cheaper fully
#: turbulent model (the default transition model doubles each coarse flow solve; the default is run end to
#: end by tests/test_e2e_paper.py)
PIPELINE_FLOW = """[fluid]
model = "kOmegaSST"
inlet_turbulence_intensity = 0.05
"""

STAGES = """name = "det-stages"
[mesh]
level = "coarse"
[stages]
pH = [4.8, 5.3]
""" + PIPELINE_FLOW

TRANSIENT = """name = "det-transient"
[mesh]
level = "coarse"
[transient]
initial_pH = 4.15
step_pH = [5.6]
step_times_s = [0.0]
until_s = 300.0
outputs = 3
resolve_um = 5.0
""" + PIPELINE_FLOW


def _strip(value):
    """``value`` (parsed JSON) without its timing fields."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if not _TIMING.search(k)}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _results(out: Path) -> bytes:
    """results.json of ``out`` without timing fields, as canonical JSON bytes."""
    data = json.loads((out / "results.json").read_text())
    return json.dumps(_strip(data), indent=1, sort_keys=True).encode()


def _cosim(*args: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", *args]


def _run(scene: Path, out: Path, *extra: str) -> None:
    done = subprocess.run(_cosim("run", str(scene), "--out", str(out), "--quiet", *extra), capture_output=True,
                          text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


def _kill_when(scene: Path, out: Path, ready, timeout_s: float = 1200) -> None:
    """Start ``cosim run``, SIGKILL it as soon as ``ready()`` holds (it must still be running then), and check
    that no simpleFoam of it outlives it."""
    proc = subprocess.Popen(_cosim("run", str(scene), "--out", str(out), "--quiet"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout_s
    try:
        while not ready():
            assert proc.poll() is None, "the run ended before the point it was to be killed at"
            assert time.monotonic() < deadline, "the run did not reach the point it was to be killed at"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not still_alive(our_processes("simpleFoam", out), 10)


def _stage2_flow_running(out: Path) -> bool:
    """Stage 2's simpleFoam is running, past its 50th iteration."""
    for log in out.glob("stage-02-*/fluid/log.simpleFoam"):
        try:
            if "\nTime = 50\n" in log.read_text(errors="replace"):
                return True
        except OSError:
            pass
    return False


@pytest.fixture(scope="module")
def stage_runs(tmp_path_factory, exchange_library):
    root = tmp_path_factory.mktemp("det")
    scene = root / "stages.toml"
    scene.write_text(STAGES)
    _run(scene, root / "a")
    _run(scene, root / "b")
    killed = root / "killed"
    _kill_when(scene, killed, lambda: _stage2_flow_running(killed))
    assert not (killed / "results.json").exists() or not json.loads((killed / "results.json").read_text())["complete"]
    _run(scene, killed, "--resume")
    return root


def test_two_runs_of_a_coupled_scene_give_the_same_results(stage_runs):
    """[stages] pH = [4.8, 5.3], coarse, two-way FSI, run twice: results.json is the same byte for byte
    once its timing fields are removed (fluid iterations 589 against 597 and flow rates 4.4e-7 apart
    before, when a watcher polling the log every 0.2 s ended the simpleFoam runs)."""
    a, b = _results(stage_runs / "a"), _results(stage_runs / "b")
    assert a == b
    data = json.loads(a)
    assert [s["outcome"] for s in data["stages"]] == ["open", "open"]
    assert all(s["coupling_iterations"] >= 2 for s in data["stages"])


def test_a_run_killed_in_stage_2_and_resumed_equals_the_uninterrupted_one(stage_runs):
    """SIGKILL in stage 2's coupling loop, then --resume: stage 1 is reused, stage 2 computed again from the
    same start, and results.json equals the uninterrupted run's, timing fields aside."""
    assert _results(stage_runs / "killed") == _results(stage_runs / "a")


def test_a_killed_and_resumed_programme_with_the_flow_equals_the_uninterrupted_one(tmp_path, exchange_library):
    """A [transient] programme with the flow (coarse, 300 s of the 4.15 -> 5.6 step, a flow solve every 5 um),
    SIGKILLed two flow solves after its first checkpoint (the coupled start, itself a few flow solves, comes
    before it) and resumed: results.json equals the uninterrupted run's, timing fields and resumed_from_s
    aside, the counters included (rejected_steps and newton_iterations were counted per pH segment and lost
    the first part of the segment a resume fell in)."""
    scene = tmp_path / "transient.toml"
    scene.write_text(TRANSIENT)
    _run(scene, tmp_path / "whole")
    whole = json.loads((tmp_path / "whole" / "results.json").read_text())["transient"]
    killed = tmp_path / "killed"
    at_checkpoint: list[int] = []

    def two_solves_past_the_checkpoint() -> bool:
        solves = len(list((killed / "transient").glob("fluid_*.vtu")))
        if not at_checkpoint:
            if (killed / "transient" / "checkpoint.npz").is_file():
                at_checkpoint.append(solves)
            return False
        return solves >= at_checkpoint[0] + 2

    _kill_when(scene, killed, two_solves_past_the_checkpoint)
    _run(scene, killed, "--resume")
    again = json.loads((killed / "results.json").read_text())["transient"]
    assert again["resumed_from_s"] > 0 and whole["resumed_from_s"] is None
    assert again["flow_solves"] == whole["flow_solves"] > at_checkpoint[0] + 2
    assert _results(killed) == _results(tmp_path / "whole")


def test_timing_fields_are_the_only_ones_removed():
    """The comparison above ignores only timing: the keys the filter removes."""
    kept = ["time_s", "flow_t50_s", "fluid_iterations", "wall_shear", "radius_fsi_mm", "flow_solves"]
    gone = ["wall_time_s", "fluid_time_s", "fluid_time_no_fsi_s", "solid_time_s", "resumed_from_s"]
    assert all(not _TIMING.search(k) for k in kept) and all(_TIMING.search(k) for k in gone)
