"""Nothing a user owns is deleted by the fluid side: ``cosim flow --case`` and FluidSolver empty only a case
cosim made (marked ``.cosim``), and ``cosim flow`` leaves no temporary case behind.

The refusals are unit tests (they happen before any OpenFOAM application runs); the reuse of a marked case
and the removal of a temporary one after a solve are end-to-end (marked ``foam``, coarse mesh).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

from cosim import ownership
from cosim.cli import main
from cosim.errors import MeshError, SceneError, SolverError
from cosim.foam import CASE_KIND, FluidSolver, sphere_profile
from cosim.foam.motion import move_mesh

R, U, D = 1.7e-3, 6e-3, 15e-3


def _victim(root: Path) -> Path:
    """A user's directory: a file, a subdirectory with a file, a symlink."""
    v = root / "victim"
    (v / "sub").mkdir(parents=True)
    (v / "t.tex").write_text("x\n")
    (v / "sub" / "notes.txt").write_bytes(b"\x00keep me\xff")
    (v / "link").symlink_to("t.tex")
    return v


def _snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` with its type, mode and content (bytes or link target)."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        if p.is_symlink():
            out[str(p.relative_to(root))] = ("link", str(p.readlink()))
        elif p.is_dir():
            out[str(p.relative_to(root))] = ("dir", st.st_mode)
        else:
            out[str(p.relative_to(root))] = ("file", st.st_mode, p.read_bytes())
    return out


def _solver(case: Path) -> FluidSolver:
    return FluidSolver(case, pipe_radius=R, upstream=U, downstream=D, level="coarse")


def test_flow_case_refuses_a_users_directory(tmp_path, capsys):
    victim = _victim(tmp_path)
    before = _snapshot(victim)
    code = main(["flow", "--gel-radius-mm", "1.1", "--mesh", "coarse", "--case", str(victim)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "--case" in err and "not empty" in err and "Traceback" not in err
    assert _snapshot(victim) == before  # byte for byte, no marker or lock left either


def test_fluid_solver_refuses_to_empty_an_unmarked_case(tmp_path):
    """Defence in depth below the CLI (a library caller, a run directory of an earlier version)."""
    victim = _victim(tmp_path)
    before = _snapshot(victim)
    with pytest.raises(SceneError, match="not empty and was not created by cosim") as err:
        _solver(victim).solve(sphere_profile(1.1e-3))
    assert str(victim) in str(err.value)
    assert _snapshot(victim) == before


def test_fluid_solver_refuses_a_directory_of_another_kind(tmp_path):
    run = tmp_path / "run"
    ownership.claim(run, "run").release()
    (run / "results.json").write_text("{}")
    before = _snapshot(run)
    with pytest.raises(SceneError, match="cosim run directory, not a fluid case"):
        _solver(run).solve(sphere_profile(1.1e-3))
    assert _snapshot(run) == before


def test_move_mesh_refuses_an_unmarked_case(tmp_path):
    victim = _victim(tmp_path)
    before = _snapshot(victim)
    prof = sphere_profile(1.1e-3)
    with pytest.raises(SceneError, match="refusing to move the mesh of"):
        move_mesh(victim, prof, prof, motion_files=tmp_path, timeout_s=10)
    assert _snapshot(victim) == before


def test_a_new_case_is_created_with_the_marker(tmp_path, monkeypatch):
    """FluidSolver marks a case it creates (a run's stage-XX/fluid) before it writes anything else."""
    seen = {}

    def no_openfoam(*args, **kwargs):
        seen["kind"] = ownership.owner_kind(tmp_path / "stage-01" / "fluid")
        raise SolverError("no OpenFOAM in this test")

    monkeypatch.setattr("cosim.foam.case.run_app", no_openfoam)
    with pytest.raises(MeshError, match="no OpenFOAM in this test"):  # blockMesh is the first application
        _solver(tmp_path / "stage-01" / "fluid").solve(sphere_profile(1.1e-3))
    assert seen["kind"] == CASE_KIND
    assert ownership.is_owned(tmp_path / "stage-01" / "fluid", CASE_KIND)


@pytest.mark.parametrize("failure", [SolverError("simpleFoam failed"), KeyboardInterrupt()])
def test_temporary_case_is_removed_after_an_error_or_ctrl_c(tmp_path, monkeypatch, capsys, failure):
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    cases = []

    def failing_solve(self, profile, warm_start=True):
        cases.append(self.case_dir)
        (self.case_dir / "log.simpleFoam").write_text("partial\n")
        raise failure

    monkeypatch.setattr(FluidSolver, "solve", failing_solve)
    code = main(["flow", "--gel-radius-mm", "1.1", "--mesh", "coarse"])
    err = capsys.readouterr().err
    assert code == (3 if isinstance(failure, SolverError) else 130), err
    assert cases and cases[0].parent == temp
    assert list(temp.iterdir()) == []


def test_given_case_is_kept_after_an_error(tmp_path, monkeypatch, capsys):
    """--case is the user's to keep (with its logs) whatever happens; its lock is released."""

    def failing_solve(self, profile, warm_start=True):
        (self.case_dir / "log.simpleFoam").write_text("partial\n")
        raise SolverError("simpleFoam failed")

    monkeypatch.setattr(FluidSolver, "solve", failing_solve)
    case = tmp_path / "case"
    assert main(["flow", "--gel-radius-mm", "1.1", "--case", str(case)]) == 3
    assert (case / "log.simpleFoam").is_file() and ownership.is_owned(case, CASE_KIND)
    assert not (case / ".cosim.lock").exists()
    ownership.OutputLock(case, "--case").acquire().release()  # nobody holds it any more


@pytest.mark.foam
def test_marked_case_is_reused_and_temporary_case_removed(tmp_path, monkeypatch, capsys):
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    case = tmp_path / "case"
    argv = ["flow", "--gel-radius-mm", "1.1", "--mesh", "coarse", "--json"]
    assert main([*argv, "--case", str(case)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["case"] == str(case.resolve()) and first["converged"]
    assert ownership.owner_kind(case) == CASE_KIND
    (case / "notes.txt").write_text("a user's file in the case\n")  # not cosim's: kept by the next solve
    assert main([*argv, "--case", str(case)]) == 0  # a marked case is taken again
    second = json.loads(capsys.readouterr().out)
    assert second["flow_rate_m3s"] == pytest.approx(first["flow_rate_m3s"], rel=1e-9)
    assert ownership.owner_kind(case) == CASE_KIND
    assert (case / "notes.txt").read_text() == "a user's file in the case\n"
    assert (case / "log.simpleFoam").is_file()
    # without --case: the temporary case is gone and the output names none
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["case"] is None and out["converged"]
    assert out["flow_rate_m3s"] == pytest.approx(first["flow_rate_m3s"], rel=1e-9)
    assert list(temp.iterdir()) == []
