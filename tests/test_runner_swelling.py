"""End-to-end without OpenFOAM: a swelling-only scene through the runner and the CLI, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from cosim.cli import main
from cosim.runner import run_scene
from cosim.scene import parse_scene
from solid import GelMaterial, free_swelling_stretch

SWELL = {"name": "swell", "effects": {"flow": False, "fsi": "none"}, "mesh": {"level": "coarse"}}


def test_swelling_only_never_starts_openfoam(tmp_path, monkeypatch):
    """No OpenFOAM case, no subprocess at all: any attempt to start a process fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError(f"a process was started: {args!r}")

    monkeypatch.setattr(subprocess, "Popen", forbidden)
    monkeypatch.setattr(subprocess, "run", forbidden)
    scene = parse_scene(SWELL)
    outcome = run_scene(scene, tmp_path / "out")
    assert outcome.error is None
    assert not list((tmp_path / "out").rglob("system/controlDict"))
    assert not list((tmp_path / "out").rglob("fluid"))
    st = outcome.results["stages"]
    assert [s["pH"] for s in st] == list(scene.stages.pH)
    assert all(s["flow_rate_no_fsi_m3s"] is None and s["radius_fsi_mm"] is None for s in st)
    # the bonded shell swells a little less than free swelling (up to ~1.8% below the paper's radii, docs/theory.md §9)
    lam = free_swelling_stretch(GelMaterial(), [2.0, *scene.stages.pH])
    for s, free in zip(st, lam[1:] / lam[0], strict=True):
        assert 0.97 * free < s["radius_no_fsi_mm"] < free


def test_cli_writes_results_and_resolved_scene(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('name = "swell"\n[effects]\nflow = false\nfsi = "none"\n[stages]\npH = [3.0, 5.0]\n')
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--mesh", "coarse", "--quiet"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["complete"] and len(res["stages"]) == 2
    assert "[mesh]" in (out / "scene.toml").read_text() and 'level = "coarse"' in (out / "scene.toml").read_text()
    # same scene again with --resume reuses both stages
    assert main(["run", str(scene), "--out", str(out), "--mesh", "coarse", "--resume"]) == 0
    assert "2 stage(s) reused" in capsys.readouterr().out
    # another scene into the same directory is refused without --fresh, and nothing is touched
    other = tmp_path / "o.toml"
    other.write_text('name = "other"\n[effects]\nflow = false\nfsi = "none"\n')
    before = (out / "results.json").read_text()
    assert main(["run", str(other), "--out", str(out)]) == 2
    assert (out / "results.json").read_text() == before


def test_changed_input_reruns_that_stage_and_later(tmp_path):
    a = parse_scene({**SWELL, "stages": {"pH": [3.0, 4.0, 5.0]}})
    run_scene(a, tmp_path)
    b = parse_scene({**SWELL, "stages": {"pH": [3.0, 4.5, 5.0]}})
    outcome = run_scene(b, tmp_path, resume=True)
    assert outcome.reused_stages == 1  # stage 1 unchanged; stage 2 changed, so stage 3 (its successor) reruns


def test_corrupted_stage_is_rerun(tmp_path):
    scene = parse_scene({**SWELL, "stages": {"pH": [3.0, 4.0, 5.0]}})
    first = run_scene(scene, tmp_path).results
    stage2 = sorted(tmp_path.glob("stage-02-*"))[0]
    (stage2 / "solid_state.npz").write_bytes(b"PK\x03\x04truncated")
    again = run_scene(scene, tmp_path, resume=True)
    assert again.reused_stages == 2  # stage 2 rerun, stages 1 and 3 reused
    for s0, s1 in zip(first["stages"], again.results["stages"], strict=True):
        assert s1["radius_no_fsi_mm"] == pytest.approx(s0["radius_no_fsi_mm"], rel=1e-9)


def test_sigkill_then_resume_gives_the_same_results(tmp_path):
    """Kill the whole run (SIGKILL) after some stages finished; --resume ends with identical results."""
    pH = [round(2.5 + 0.2 * i, 2) for i in range(20)]
    scene = tmp_path / "s.toml"
    scene.write_text(f'name = "kill"\n[effects]\nflow = false\nfsi = "none"\n[stages]\npH = {pH}\n'
                     '[mesh]\nlevel = "fine"\n')
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert main(["run", str(scene), "--out", str(ref), "--quiet"]) == 0
    cmd = [sys.executable, "-m", "cosim", "run", str(scene), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        done = [p for p in out.glob("stage-*/status.json") if '"done"' in p.read_text()]
        if len(done) >= 3:
            os.killpg(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait(timeout=30)
    # 20 fine-mesh stages take several seconds; the watcher polls every 20 ms, so the kill lands mid-run
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    partial = len([p for p in out.glob("stage-*/status.json") if '"done"' in p.read_text()])
    assert 3 <= partial < len(pH)
    assert main(["run", str(scene), "--out", str(out), "--quiet", "--resume"]) == 0
    a = json.loads((ref / "results.json").read_text())["stages"]
    b = json.loads((out / "results.json").read_text())["stages"]
    assert len(a) == len(b) == len(pH)
    for x, y in zip(a, b, strict=True):
        assert y["radius_no_fsi_mm"] == pytest.approx(x["radius_no_fsi_mm"], rel=1e-9, abs=0)


def test_fluid_numerics_names_the_fallback_and_says_so_for_first_order():
    """The stage row's fluid_numerics is the settings name without its part/continuation suffix; a flow
    that settled only on the first-order upwind fallback is reported aloud with its log."""
    import io
    from types import SimpleNamespace

    from cosim.progress import Reporter
    from cosim.stage import flow_numerics

    stage = SimpleNamespace(index=4)
    buf = io.StringIO()
    rep = Reporter(buf, bar=False)
    for settings, name in (("default (part 2)", "default"), ("relaxed (continued 1)", "relaxed")):
        assert flow_numerics(SimpleNamespace(settings=settings, log="l"), stage, rep, "with FSI") == name
    assert buf.getvalue() == ""
    flow = SimpleNamespace(settings="upwind", log="/case/log.simpleFoam")
    assert flow_numerics(flow, stage, rep, "with FSI") == "upwind"
    assert "stage 4" in buf.getvalue() and "first-order" in buf.getvalue() and "/case/log.simpleFoam" in buf.getvalue()


def test_a_failed_stage_says_why_in_its_status_file(tmp_path, monkeypatch):
    """A solver error in stage 2: stage 1 stays done, stage 2's status file holds the error and its log, and
    results.json says the run is incomplete and why."""
    from cosim import runner
    from cosim.errors import ConvergenceError

    real = runner.run_stage

    def failing(run):
        if run.stage.index == 2:
            raise ConvergenceError("stage 2: flow without FSI did not converge", log="/case/log.simpleFoam")
        return real(run)

    monkeypatch.setattr(runner, "run_stage", failing)
    outcome = run_scene(parse_scene({**SWELL, "stages": {"pH": [3.0, 4.0, 5.0]}}), tmp_path / "out")
    assert isinstance(outcome.error, ConvergenceError)
    first, second = sorted((tmp_path / "out").glob("stage-*"))
    assert json.loads((first / "status.json").read_text())["status"] == "done"
    status = json.loads((second / "status.json").read_text())
    assert status["status"] == "failed" and status["log"] == "/case/log.simpleFoam"
    assert "did not converge" in status["error"]
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert not res["complete"] and "did not converge" in res["error"] and len(res["stages"]) == 2
    # the failed stage has its row: outcome "failed", what failed and where the log is; nothing else computed
    done, failed = res["stages"]
    assert done["outcome"] == "open" and failed["outcome"] == "failed" and failed["stage"] == 2
    assert "did not converge" in failed["outcome_detail"] and "/case/log.simpleFoam" in failed["outcome_detail"]
    assert failed["radius_no_fsi_mm"] is None and failed["converged"] is False


def test_a_file_blocking_a_stage_directory_is_an_output_error(tmp_path, capsys):
    """A regular file where OUT/stage-02-pH5.60/ goes: exit 4 naming that path (it was "solver failed", 3),
    the finished stage kept."""
    scene = tmp_path / "s.toml"
    scene.write_text('name = "swell"\n[effects]\nflow = false\nfsi = "none"\n[stages]\npH = [4.15]\n')
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--mesh", "coarse", "-q"]) == 0
    blocker = out / "stage-02-pH5.60"
    blocker.write_text("not a directory\n")
    scene.write_text('name = "swell"\n[effects]\nflow = false\nfsi = "none"\n[stages]\npH = [4.15, 5.6]\n')
    capsys.readouterr()
    assert main(["run", str(scene), "--out", str(out), "--mesh", "coarse", "-q", "--resume"]) == 4
    err = capsys.readouterr().err
    assert "output not written" in err and str(blocker) in err and "solver failed" not in err
    assert blocker.read_text() == "not a directory\n"
    stages = json.loads((out / "results.json").read_text())["stages"]
    assert stages[0]["pH"] == 4.15 and stages[0]["outcome"] == "open"
