"""Nothing a user owns is deleted or mixed up: one test per reproduction of the data-safety probes.

Each probe is run through the CLI as a user would, and each asserts both the exit code and that the files
involved are untouched byte for byte (docs/robustness.md, "Data safety", lists them with their commands).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.ownership import MARKER, OutputLock, claim

SWELL = 'name = "{name}"\n[effects]\nflow = false\nfsi = "none"\n[stages]\npH = [3.0, 5.0]\n[mesh]\nlevel = "coarse"\n'
FLOW = 'name = "flowy"\n[stages]\npH = [4.15]\n[mesh]\nlevel = "coarse"\n'


def _snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (symlinks as their target text) with its bytes."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = b"->" + os.readlink(p).encode()
        elif p.is_file():
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


def _victim(root: Path) -> Path:
    v = root / "victim"
    (v / "sub").mkdir(parents=True)
    (v / "t.tex").write_text("\\documentclass{article}\n")
    (v / "sub" / "data.csv").write_text("1,2\n")
    return v


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line_error(code, err, *words):
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture
def swell_scene(tmp_path):
    def make(name="swell"):
        p = tmp_path / f"{name}.toml"
        p.write_text(SWELL.format(name=name))
        return p

    return make


# ---------------------------------------------------------------------------------------------------- names
@pytest.mark.parametrize("name", [".", "..", ".hidden", "-dash", "a/b", "a b", "x\x7f", "x\ny", "é", "a" * 65, ""])
def test_unsafe_scene_names_are_refused(name, tmp_path, capsys, monkeypatch):
    """``name = ".."`` made runs/.. the current directory (and --fresh deleted it)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("mine")
    scene = tmp_path / "s.toml"
    scene.write_text(f"name = {json.dumps(name)}\n[effects]\nflow = false\nfsi = \"none\"\n")
    before = _snapshot(tmp_path)
    code, _, err = _run(["run", scene, "--fresh", "--quiet"], capsys)
    _one_line_error(code, err, "name")
    assert _snapshot(tmp_path) == before


# --------------------------------------------------------------------------------------------- ownership
@pytest.mark.parametrize("fresh", [False, True])
def test_a_directory_cosim_did_not_create_is_never_touched(fresh, tmp_path, swell_scene, capsys):
    victim = _victim(tmp_path)
    before = _snapshot(victim)
    code, _, err = _run(["run", swell_scene(), "--out", victim, "--quiet"] + (["--fresh"] if fresh else []), capsys)
    _one_line_error(code, err, "--out", "not created by cosim")
    assert _snapshot(victim) == before


def test_fresh_through_a_symlink_is_refused_and_the_target_kept(tmp_path, swell_scene, capsys):
    real = tmp_path / "real"
    assert _run(["run", swell_scene(), "--out", real, "--quiet"], capsys)[0] == 0
    link = tmp_path / "link"
    link.symlink_to(real)
    before = _snapshot(real)
    code, _, err = _run(["run", swell_scene(), "--out", link, "--fresh", "--quiet"], capsys)
    _one_line_error(code, err, "--out", "symlink")
    assert _snapshot(real) == before


def test_fresh_does_not_follow_a_symlink_inside_the_run_directory(tmp_path, swell_scene, capsys):
    out = tmp_path / "out"
    assert _run(["run", swell_scene(), "--out", out, "--quiet"], capsys)[0] == 0
    victim = _victim(tmp_path)
    (out / "stage-01-pH3.00" / "escape").symlink_to(victim)
    before = _snapshot(victim)
    assert _run(["run", swell_scene(), "--out", out, "--fresh", "--quiet"], capsys)[0] == 0
    assert _snapshot(victim) == before
    # the link is the user's, not cosim's: kept as it was (the manifest records no such entry)
    assert (out / "stage-01-pH3.00" / "escape").is_symlink()
    assert os.readlink(out / "stage-01-pH3.00" / "escape") == str(victim)


def test_dangling_symlink_and_path_under_a_file_are_input_errors(tmp_path, swell_scene, capsys):
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    code, _, err = _run(["run", swell_scene(), "--out", dangling, "--quiet"], capsys)
    _one_line_error(code, err, "--out", "dangling symlink")
    afile = tmp_path / "afile"
    afile.write_text("x")
    code, _, err = _run(["run", swell_scene(), "--out", afile / "sub", "--quiet"], capsys)
    _one_line_error(code, err, "--out", "not a directory")
    assert afile.read_text() == "x" and not (tmp_path / "nowhere").exists()


def test_kernel_file_systems_are_input_errors(swell_scene, capsys):
    code, _, err = _run(["run", swell_scene(), "--out", "/proc/cosim-test", "--quiet"], capsys)
    _one_line_error(code, err, "--out")


def test_fresh_never_deletes_the_current_directory(tmp_path, swell_scene, capsys, monkeypatch):
    """``--out . --fresh`` inside another run directory deleted its contents, then crashed."""
    other = tmp_path / "other"
    assert _run(["run", swell_scene("other"), "--out", other, "--quiet"], capsys)[0] == 0
    before = _snapshot(other)
    monkeypatch.chdir(other)
    code, _, err = _run(["run", swell_scene(), "--out", ".", "--fresh", "--quiet"], capsys)
    _one_line_error(code, err, "--out", "current directory")
    code, _, err = _run(["run", swell_scene(), "--out", ".", "--quiet"], capsys)  # without --fresh
    _one_line_error(code, err, "--out", "belongs to scene 'other'")
    assert _snapshot(other) == before


def test_fresh_empties_a_marked_run_directory_of_another_scene(tmp_path, swell_scene, capsys):
    out = tmp_path / "out"
    assert _run(["run", swell_scene("other"), "--out", out, "--quiet"], capsys)[0] == 0
    assert (out / MARKER).is_file()
    assert _run(["run", swell_scene(), "--out", out, "--fresh", "--quiet"], capsys)[0] == 0
    assert json.loads((out / "run.json").read_text())["scene"] == "swell"
    assert json.loads((out / "results.json").read_text())["scene"] == "swell"


# -------------------------------------------------------------------------------------------------- paths
@pytest.mark.parametrize("bad", ["with space", "quote'd", "semi;colon", "hash#", "dollar$"])
def test_a_flow_run_refuses_a_path_openfoam_cannot_take_before_any_work(bad, tmp_path, capsys):
    """A space in --out made every flow stage fail in blockMesh (exit 3) after the gel results were written."""
    scene = tmp_path / "flow.toml"
    scene.write_text(FLOW)
    out = tmp_path / bad / "out"
    code, _, err = _run(["run", scene, "--out", out, "--quiet"], capsys)
    _one_line_error(code, err, "--out", "OpenFOAM")
    assert not (tmp_path / bad).exists()


def test_a_swelling_only_run_takes_a_path_with_a_space(tmp_path, swell_scene, capsys):
    out = tmp_path / "my runs" / "out"
    assert _run(["run", swell_scene(), "--out", out, "--quiet"], capsys)[0] == 0
    assert (out / "results.json").is_file()


# ---------------------------------------------------------------------------------------- one writer
def test_a_second_run_on_the_same_directory_exits_2_naming_the_holder(tmp_path, swell_scene, capsys):
    out = tmp_path / "out"
    assert _run(["run", swell_scene(), "--out", out, "--quiet"], capsys)[0] == 0
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from cosim.ownership import OutputLock
            lock = OutputLock({str(out)!r}).acquire()
            print("locked", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = _snapshot(out)
        code, _, err = _run(["run", swell_scene("other"), "--out", out, "--fresh", "--quiet"], capsys)
        _one_line_error(code, err, "--out", f"in use by pid {holder.pid}")
        assert _snapshot(out) == before
        holder.send_signal(signal.SIGKILL)  # a lock left by a dead process does not block
        holder.wait(timeout=10)
    finally:
        holder.kill()
        holder.wait(timeout=10)
    assert _run(["run", swell_scene(), "--out", out, "--resume", "--quiet"], capsys)[0] == 0


def test_two_runs_at_once_never_mix_their_files(tmp_path):
    """Two ``cosim run`` on one --out: one wins, the other exits 2, and every file names one scene."""
    out = tmp_path / "out"
    scenes = []
    for name in ("alpha", "beta"):
        p = tmp_path / f"{name}.toml"
        p.write_text(SWELL.format(name=name).replace("pH = [3.0, 5.0]", "pH = [3.0, 4.0, 4.5, 5.0, 5.5, 6.0]"))
        scenes.append(p)
    procs = [subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(s), "--out", str(out), "--quiet"],
                              stderr=subprocess.PIPE, text=True) for s in scenes]
    codes = [p.wait(timeout=300) for p in procs]
    errs = [p.stderr.read() for p in procs]
    assert sorted(codes) in ([0, 0], [0, 2]), (codes, errs)
    winner = json.loads((out / "run.json").read_text())["scene"]
    assert json.loads((out / "results.json").read_text())["scene"] == winner
    assert f'name = "{winner}"' in (out / "scene.toml").read_text()
    assert json.loads((out / "plan.json").read_text())["scene"] == winner
    for code, err in zip(codes, errs, strict=True):
        if code == 2:
            assert "in use by pid" in err or "belongs to scene" in err, err


def test_lock_is_held_for_the_run_and_released_after(tmp_path):
    lock = claim(tmp_path / "d", "run")
    with pytest.raises(Exception, match="in use by pid"):
        OutputLock(tmp_path / "d").acquire()
    lock.release()
    OutputLock(tmp_path / "d").acquire().release()


# -------------------------------------------------------------------------------------- output errors
def _mount_tmpfs(mnt: Path, options: str) -> None:
    """Mount a small tmpfs at ``mnt``; without root a laptop skips, CI (CI=true, run as root) fails instead."""
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mnt)], capture_output=True, text=True)
    if done.returncode:
        message = f"cannot mount a tmpfs here: {done.stderr.strip()}"
        if os.environ.get("CI") == "true":
            pytest.fail(message + " (CI runs as root and must run every test)")
        pytest.skip(message)


@pytest.fixture
def tiny_fs(tmp_path):
    """A real 100 KiB file system (tmpfs; needs root), filled by the run."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    _mount_tmpfs(mnt, "size=100k")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_is_an_output_error_and_keeps_the_finished_stages(tiny_fs, tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(SWELL.format(name="disk").replace("pH = [3.0, 5.0]", "pH = [3.0, 4.0, 4.5, 5.0, 5.5, 6.0]"))
    out = tiny_fs / "out"
    code, _, err = _run(["run", scene, "--out", out, "--quiet"], capsys)
    assert code == 4, err
    assert "Traceback" not in err and "solver failed" not in err
    assert "output not written" in err and "No space left on device" in err
    assert "finished stage(s) are kept" in err and "--resume" in err
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["complete"] is False and 1 <= len(on_disk["stages"]) < 6


def test_a_read_only_file_system_is_refused_up_front(tmp_path, swell_scene, capsys):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    _mount_tmpfs(mnt, "size=100k,ro")
    try:
        code, _, err = _run(["run", swell_scene(), "--out", mnt / "out", "--quiet"], capsys)
        # an output problem (exit 4, as the README lists it), found before anything is written
        assert code == 4 and len(err.strip().splitlines()) == 1, err
        assert "--out" in err and "read-only" in err and "nothing was written" in err
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


# -------------------------------------------------------------------------------------- input hygiene
@pytest.mark.parametrize("section, key, value, field", [
    ("gel", "chi", "1.0", "gel.chi"),          # passed the scene check, then ValueError in the material
    ("gel", "chi", "-0.1", "gel.chi"),
    ("fluid", "density", "1e-308", "fluid.density"),  # wrote inf into caseParameters
    ("fluid", "viscosity_pa_s", "1e-308", "fluid.viscosity_pa_s"),
])
def test_ranges_come_from_the_material_and_derived_values_must_be_finite(section, key, value, field, tmp_path,
                                                                         capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(f'name = "r"\n[{section}]\n{key} = {value}\n')
    out = tmp_path / "out"
    code, _, err = _run(["run", scene, "--out", out, "--quiet"], capsys)
    _one_line_error(code, err, field)
    assert not out.exists()


def test_the_scene_checks_the_gel_with_the_material_s_own_ranges():
    """Every bound of the material is the scene's: just inside it parses and builds, just outside it is refused."""
    import math

    from cosim.bridge import gel_material
    from cosim.errors import SceneError
    from cosim.scene import parse_scene
    from solid import GelMaterial
    from solid.material import RANGES

    for name, (lo, hi, lo_inc, hi_inc) in RANGES.items():
        for bound, inclusive, step in ((lo, lo_inc, -1.0), (hi, hi_inc, 1.0)):
            if not math.isfinite(bound):
                continue
            outside = bound if not inclusive else bound + step * max(1e-9, 1e-9 * abs(bound))
            inside = bound if inclusive else bound - step * max(1e-9, 1e-9 * abs(bound))
            with pytest.raises(SceneError, match=f"gel.{name}"):
                parse_scene({"gel": {name: outside}})
            with pytest.raises(ValueError):
                GelMaterial(**{name: outside})
            gel_material(parse_scene({"name": "ok", "gel": {name: inside}, "effects": {"flow": False, "fsi": "none"}}))


@pytest.mark.parametrize("argv, field", [
    (["flow", "--np", "-3"], "--np"),
    (["flow", "--np", "0"], "--np"),
    (["flow", "--np", "two"], "--np"),
    (["sweep", "x.toml", "--jobs", "0"], "--jobs"),
])
def test_process_counts_must_be_positive_integers(argv, field, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(argv, capsys)
    _one_line_error(code, err, field)
    assert list(tmp_path.iterdir()) == []


def test_a_huge_bad_value_is_echoed_short(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('[gel]\ncore = "' + "x" * 500_000 + '"\n')
    code, _, err = _run(["plan", scene], capsys)
    _one_line_error(code, err, "gel.core")
    assert len(err) < 600


def test_an_endless_scene_file_is_refused_by_size(capsys):
    t0 = time.monotonic()
    code, _, err = _run(["plan", "/dev/zero"], capsys)
    _one_line_error(code, err, "scene", "larger than")
    assert time.monotonic() - t0 < 30  # it used to hang


def test_dash_reads_the_scene_from_stdin_and_a_bom_is_accepted(monkeypatch, capsys):
    text = "\ufeff" + SWELL.format(name="piped")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(text.encode("utf-8"))))
    code, out, err = _run(["plan", "-", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["scene"] == "piped"


def test_a_refused_directory_keeps_even_a_file_named_like_the_lock(tmp_path, swell_scene, capsys):
    """The ownership check runs under the lock, which writes nothing: refused, the directory is as it was."""
    victim = _victim(tmp_path)
    (victim / ".cosim.lock").write_text("a user's file\n")
    before = _snapshot(victim)
    code, _, err = _run(["run", swell_scene(), "--out", victim, "--quiet"], capsys)
    _one_line_error(code, err, "--out", "not created by cosim")
    assert _snapshot(victim) == before
