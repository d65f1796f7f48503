"""``--resume`` reuses a stage only after verifying it: its files, its results, the code that wrote it and
its state files, which are npz archives with a schema read without pickle (unit tier, no OpenFOAM)."""

from __future__ import annotations

import importlib.metadata
import io
import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

import cosim
import cosim.foam
from cosim import casedir
from cosim.coupling import IQNILS, IQNIMVJ, Accelerator, Aitken, ConstantRelaxation, IQNSurrogate, make_accelerator
from cosim.foam import FoamInstall
from cosim.plan import make_plan
from cosim.progress import Reporter
from cosim.runner import code_versions, run_scene
from cosim.scene import parse_scene
from solid import GelMaterial, GelShellSolver, SolidState, SurfaceLoad

SCENE = {"name": "swell", "effects": {"flow": False, "fsi": "none"}, "mesh": {"level": "coarse"},
         "stages": {"pH": [3.0, 4.0, 5.0]}}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, dict]:
    """One finished three-stage swelling run; each test resumes its own copy of it."""
    out = tmp_path_factory.mktemp("finished") / "out"
    outcome = run_scene(parse_scene(SCENE), out)
    assert outcome.error is None
    return out, outcome.results


@pytest.fixture
def out(finished, tmp_path) -> Path:
    copy = tmp_path / "out"
    shutil.copytree(finished[0], copy)
    return copy


def _resume(out: Path):
    buf = io.StringIO()
    outcome = run_scene(parse_scene(SCENE), out, resume=True, reporter=Reporter(buf, bar=False))
    return outcome, buf.getvalue()


def _stage(out: Path, index: int) -> Path:
    return next(out.glob(f"stage-{index:02d}-*"))


def _radii(results: dict) -> list[float]:
    return [s["radius_no_fsi_mm"] for s in results["stages"]]


def _forge(stage_dir: Path, name: str, data: bytes) -> None:
    """Replace a stage file and its record in status.json, as a careless user or a hostile sender could:
    only the loader's own checks stand between the file and the run."""
    (stage_dir / name).write_bytes(data)
    status = json.loads((stage_dir / "status.json").read_text())
    status["files"][name] = casedir.file_record(stage_dir / name)
    (stage_dir / "status.json").write_text(json.dumps(status))


class _Payload:
    """Unpickling this creates ``marker``: proof that a loader ran code from the file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


# -- what a finished stage records -------------------------------------------------------------------------
def test_status_lists_every_file_the_stage_wrote(out):
    status = json.loads((_stage(out, 2) / "status.json").read_text())
    assert set(status["files"]) == {"gel_no_fsi.vtu", "solid_state.npz", "accelerator.npz"}
    for name, rec in status["files"].items():
        assert rec == casedir.file_record(_stage(out, 2) / name) and len(rec["sha256"]) == 64
    assert status["results_sha256"] == casedir.results_digest(status["results"])
    assert status["code"] == {"hydrogel-cosim": importlib.metadata.version("hydrogel-cosim")}
    assert not list(out.rglob("*.pkl"))


def test_intact_run_is_reused_without_unpickling(out, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("pickle used on resume")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, forbidden)
    outcome, text = _resume(out)
    assert outcome.error is None and outcome.reused_stages == 3
    assert "rerunning" not in text
    assert not hasattr(casedir, "load_pickle") and not hasattr(casedir, "save_pickle")


def test_a_file_the_stage_did_not_write_is_not_relied_on(out):
    (_stage(out, 2) / "notes.txt").write_text("mine")
    outcome, _ = _resume(out)
    assert outcome.reused_stages == 3
    assert (_stage(out, 2) / "notes.txt").read_text() == "mine"


# -- damaged outputs and results -------------------------------------------------------------------------
def test_deleted_vtu_reruns_that_stage(out, finished):
    (_stage(out, 2) / "gel_no_fsi.vtu").unlink()
    outcome, text = _resume(out)
    assert outcome.error is None and outcome.reused_stages == 2
    assert "stage 2: gel_no_fsi.vtu missing; rerunning it" in text
    assert (_stage(out, 2) / "gel_no_fsi.vtu").is_file()
    assert _radii(outcome.results) == pytest.approx(_radii(finished[1]), rel=1e-12)
    assert _resume(out)[0].reused_stages == 3  # the rerun stage is whole again


def test_edited_vtu_reruns_that_stage(out):
    vtu = _stage(out, 3) / "gel_no_fsi.vtu"
    data = bytearray(vtu.read_bytes())
    data[len(data) // 2] ^= 0x01  # same size, one bit changed
    vtu.write_bytes(bytes(data))
    outcome, text = _resume(out)
    assert outcome.reused_stages == 2
    assert "stage 3: gel_no_fsi.vtu changed since the stage wrote it; rerunning it" in text


def test_edited_results_rerun_that_stage(out, finished):
    path = _stage(out, 2) / "status.json"
    status = json.loads(path.read_text())
    status["results"]["radius_no_fsi_mm"] = 9.99
    path.write_text(json.dumps(status))
    outcome, text = _resume(out)
    assert outcome.reused_stages == 2
    assert "stage 2: results in status.json do not match their hash" in text
    assert _radii(outcome.results) == pytest.approx(_radii(finished[1]), rel=1e-12)
    assert json.loads(path.read_text())["results"]["radius_no_fsi_mm"] != 9.99


def test_status_without_file_list_reruns(out):
    path = _stage(out, 1) / "status.json"
    status = json.loads(path.read_text())
    del status["files"]
    path.write_text(json.dumps(status))
    outcome, text = _resume(out)
    assert outcome.reused_stages == 2
    assert "stage 1: status.json has no file list" in text


def test_stage_of_an_older_cosim_reruns_and_says_so(out):
    path = _stage(out, 1) / "status.json"
    status = json.loads(path.read_text())
    del status["code"]
    status["key"] = "written-by-format-1"
    path.write_text(json.dumps(status))
    outcome, text = _resume(out)
    assert outcome.reused_stages == 2
    assert "stage 1: written by an older cosim (no code versions recorded); rerunning it" in text


# -- state files: wrong, damaged or hostile data ---------------------------------------------------------
def test_pickle_in_place_of_the_state_runs_no_code(out, finished, tmp_path):
    probe = tmp_path / "probe"
    pickle.loads(pickle.dumps(_Payload(probe)))
    assert probe.exists()  # the payload is live: unpickling it creates its marker
    marker = tmp_path / "code-ran"
    payload = pickle.dumps(_Payload(marker))
    stage = _stage(out, 2)
    for path in list(stage.glob("solid_state.*")) + list(stage.glob("accelerator.*")) + [stage / "solid_state.pkl"]:
        _forge(stage, path.name, payload)  # the .pkl too: the old loader's file name
    outcome, text = _resume(out)
    assert not marker.exists()
    assert outcome.error is None and outcome.reused_stages == 2
    assert "stage 2: solid_state.npz is not an npz archive; rerunning it" in text
    assert _radii(outcome.results) == pytest.approx(_radii(finished[1]), rel=1e-12)


def test_pickled_object_array_inside_an_npz_runs_no_code(out, tmp_path):
    marker = tmp_path / "code-ran"
    data = _npz_bytes({"kind": "gel-state", "format": 1, "u": np.array([_Payload(marker)], dtype=object),
                       "pH": 4.0})
    _forge(_stage(out, 2), "solid_state.npz", data)
    outcome, text = _resume(out)
    assert not marker.exists()
    assert outcome.reused_stages == 2
    assert "stage 2: solid_state.npz unreadable" in text and "rerunning it" in text


def _state_arrays(out: Path, index: int) -> dict:
    return casedir.load_arrays(_stage(out, index) / "solid_state.npz")


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (lambda a, raw, acc: raw[: len(raw) // 2], "unreadable"),
        (lambda a, raw, acc: b"", "not an npz archive (empty)"),
        (lambda a, raw, acc: pickle.dumps(SolidState(u=a["u"], pH=4.0)), "not an npz archive"),
        (lambda a, raw, acc: acc, "is not a gel state"),
        (lambda a, raw, acc: _npz_bytes({**a, "u": a["u"][:-2]}), "has u of shape"),
        (lambda a, raw, acc: _npz_bytes({**a, "u": np.full_like(a["u"], np.nan)}), "non-finite"),
        (lambda a, raw, acc: _npz_bytes({**a, "kind": "iqn-ils"}), "holds kind 'iqn-ils'"),
        (lambda a, raw, acc: _npz_bytes({**a, "format": 7}), "has format 7"),
        (lambda a, raw, acc: _npz_bytes({**a, "pH": 15.0}), "has pH 15.0"),
        (lambda a, raw, acc: _npz_bytes({**a, "load_theta": np.array([0.0, 1.0])}), "is not a gel state"),
    ],
    ids=["truncated", "empty", "pickled-state", "wrong-kind-file", "wrong-shape", "nan", "wrong-kind",
         "wrong-format", "bad-pH", "half-a-load"],
)
def test_wrong_gel_state_reruns_with_a_reason(out, finished, make, why):
    stage = _stage(out, 2)
    data = make(_state_arrays(out, 2), (stage / "solid_state.npz").read_bytes(),
                (stage / "accelerator.npz").read_bytes())
    _forge(stage, "solid_state.npz", data)
    outcome, text = _resume(out)
    assert outcome.error is None and outcome.reused_stages == 2
    line = next(t for t in text.splitlines() if "rerunning" in t)
    assert "stage 2: solid_state.npz" in line and why in line, line
    assert _radii(outcome.results) == pytest.approx(_radii(finished[1]), rel=1e-12)


@pytest.mark.parametrize(
    ("arrays", "why"),
    [
        (Aitken(0.5).to_state(), "holds a aitken accelerator"),
        (IQNILS(0.5, reuse=3).to_state(), "this run uses iqn-ils"),
        ({**IQNILS(0.5, reuse=1).to_state(), "V": np.ones((2, 4))}, "secant columns"),
        ({**IQNILS(0.5, reuse=1).to_state(), "extra": np.ones(2)}, "unexpected arrays"),
        ({"kind": "newton", "format": 1}, "is not an accelerator state"),
    ],
    ids=["other-kind", "other-settings", "inconsistent-columns", "extra-array", "unknown-kind"],
)
def test_wrong_accelerator_state_reruns_with_a_reason(out, arrays, why):
    _forge(_stage(out, 3), "accelerator.npz", _npz_bytes(arrays))
    outcome, text = _resume(out)
    assert outcome.error is None and outcome.reused_stages == 2
    line = next(t for t in text.splitlines() if "rerunning" in t)
    assert "stage 3: accelerator.npz" in line and why in line, line


# -- the code version in the key -------------------------------------------------------------------------
def test_changed_package_version_reruns_every_stage(out, monkeypatch):
    real = importlib.metadata.version
    old = real("hydrogel-cosim")
    monkeypatch.setattr(importlib.metadata, "version",
                        lambda name: "99.0" if name == "hydrogel-cosim" else real(name))
    outcome, text = _resume(out)
    assert outcome.error is None and outcome.reused_stages == 0
    assert f"stage 1: written by other code (hydrogel-cosim {old} -> 99.0); rerunning it" in text
    status = json.loads((_stage(out, 1) / "status.json").read_text())
    assert status["code"] == {"hydrogel-cosim": "99.0"}
    assert _resume(out)[0].reused_stages == 3
    monkeypatch.undo()
    assert _resume(out)[0].reused_stages == 0  # back to the installed version: rerun again


def test_version_falls_back_to_the_source_tree(out, monkeypatch):
    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    monkeypatch.setattr(cosim, "__version__", importlib.metadata.distribution("hydrogel-cosim").version)
    assert _resume(out)[0].reused_stages == 3  # same version either way
    monkeypatch.setattr(cosim, "__version__", "0.0.0+src")
    outcome, text = _resume(out)
    assert outcome.reused_stages == 0 and "-> 0.0.0+src)" in text


def test_flow_stages_key_on_openfoam_and_templates_swelling_only_never_asks(monkeypatch):
    versions = {"v": "v2312"}

    def fake_openfoam():
        return FoamInstall(project_dir=Path("/opt/of"), version=versions["v"], bin_dir=Path("/opt/of/bin"))

    monkeypatch.setattr(cosim.foam, "find_openfoam", fake_openfoam)
    flow_stage = make_plan(parse_scene({"name": "f", "mesh": {"level": "coarse"}, "stages": {"pH": [4.0]}})).stages[0]
    a = code_versions(flow_stage)
    assert a["openfoam"] == "v2312" and len(a["foam_templates"]) == 64
    assert code_versions(flow_stage) == a  # the template hash is stable (and cached)
    versions["v"] = "v2406"
    assert code_versions(flow_stage)["openfoam"] == "v2406"
    assert casedir.stage_key({}, "", code_versions(flow_stage)) != casedir.stage_key({}, "", a)

    def no_openfoam():
        raise AssertionError("a swelling-only stage asked for OpenFOAM")

    monkeypatch.setattr(cosim.foam, "find_openfoam", no_openfoam)
    swell_stage = make_plan(parse_scene(SCENE)).stages[0]
    assert set(code_versions(swell_stage)) == {"hydrogel-cosim"}


# -- round trips -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("loaded", [False, True], ids=["unloaded", "loaded"])
def test_gel_state_round_trip(tmp_path, loaded):
    solver = GelShellSolver(GelMaterial(), level="coarse")
    solver.solve(4.0, load=SurfaceLoad.uniform(40.0, 3.0) if loaded else None)
    state = solver.get_state()
    casedir.save_arrays(tmp_path / "s.npz", state.to_arrays())
    back = SolidState.from_arrays(casedir.load_arrays(tmp_path / "s.npz"), dofs=solver.dofs)
    np.testing.assert_allclose(back.u, state.u, rtol=0, atol=1e-15)
    assert back.pH == state.pH
    assert (back.load is None) == (not loaded)
    if loaded:
        for name in ("theta", "pressure_pa", "shear_pa"):
            np.testing.assert_allclose(getattr(back.load, name), getattr(state.load, name), rtol=0, atol=1e-15)
    other = GelShellSolver(GelMaterial(), level="coarse")
    other.set_state(back)
    np.testing.assert_allclose(other.surface_points(), solver.surface_points(), rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="has u of shape"):
        SolidState.from_arrays(state.to_arrays(), dofs=solver.dofs + 1)


def _drive(acc: Accelerator, problems: int = 3, steps: int = 5) -> None:
    """A few coupled problems of a smooth nonlinear fixed point x = G(x), as a run of pH stages would."""
    rng = np.random.default_rng(7)
    M = 0.4 * rng.normal(size=(8, 8)) / np.sqrt(8)
    for p in range(problems):
        acc.reset()
        x = np.zeros(8)
        for _ in range(steps):
            x = acc.next(x, np.tanh(M @ x) + 0.1 * (p + 1))


class _FixedSurrogate:
    """A coupling surrogate with a fixed Jacobian (the real one is rebuilt per stage, never saved)."""

    def jacobian(self, x, x_tilde):
        return 0.3 * np.eye(x.size) + 0.05 * np.ones((x.size, x.size)) / x.size


def _with_surrogate(acc: Accelerator) -> Accelerator:
    acc.attach(_FixedSurrogate())
    return acc


def _assert_same_state(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for name in a:
        assert a[name].shape == b[name].shape and a[name].dtype.kind == b[name].dtype.kind, name
        if a[name].dtype.kind == "U":
            assert a[name] == b[name]
        else:
            np.testing.assert_allclose(b[name], a[name], rtol=0, atol=1e-15, err_msg=name)


@pytest.mark.parametrize(
    "make",
    [lambda: ConstantRelaxation(0.3), lambda: Aitken(0.4), lambda: make_accelerator("iqn-ils", 0.5, reuse=2),
     lambda: IQNIMVJ(0.25),
     lambda: _with_surrogate(make_accelerator("iqn-ils", 0.5, reuse=2, surrogate="shape-pressure"))],
    ids=["constant", "aitken", "iqn-ils", "iqn-imvj", "iqn-ils-surrogate"],
)
def test_accelerator_round_trip_gives_the_same_next_steps(tmp_path, make):
    acc = make()
    _drive(acc)
    casedir.save_arrays(tmp_path / "a.npz", acc.to_state())
    back = Accelerator.from_state(casedir.load_arrays(tmp_path / "a.npz"))
    assert type(back) is type(acc) and back.parameters == acc.parameters
    _assert_same_state(acc.to_state(), back.to_state())
    if isinstance(acc, IQNILS):
        state = acc.to_state()
        assert state["V"].shape[0] > 0 and (isinstance(acc, IQNIMVJ) or "old_V_1" in state)
        assert not isinstance(acc, IQNIMVJ | IQNSurrogate) or "J" in state
    if isinstance(acc, IQNSurrogate):
        _with_surrogate(back)  # the loop attaches the stage's surrogate to a resumed accelerator
    rng = np.random.default_rng(3)
    x, xt = rng.normal(size=8), rng.normal(size=8)
    np.testing.assert_allclose(back.next(x, xt), acc.next(x, xt), rtol=0, atol=1e-15)  # same data, same step
    acc.reset()
    back.reset()  # the next problem (stage) starts from the same history
    np.testing.assert_allclose(back.next(xt, x), acc.next(xt, x), rtol=0, atol=1e-15)
    _assert_same_state(acc.to_state(), back.to_state())


@pytest.mark.parametrize(
    ("arrays", "match"),
    [
        ({"format": 1}, "not an accelerator state"),
        ({**ConstantRelaxation(0.5).to_state(), "param_omega": 0.0}, "omega"),
        ({k: v for k, v in Aitken().to_state().items() if k != "param_omega_max"}, "param_omega_max"),
        ({**IQNIMVJ().to_state(), "J": np.ones((2, 3))}, "square"),
        ({**IQNILS(reuse=1).to_state(), "old_V_0": np.ones((1, 3))}, "reused problem 0"),
        ({**IQNILS().to_state(), "V": np.ones((1, 3)), "W": np.ones((1, 3))}, "no last residual"),
        ({**Aitken().to_state(), "r_prev": np.array([1.0, np.inf])}, "finite"),
        ({**Aitken().to_state(), "format": 2}, "format"),
    ],
    ids=["no-kind", "bad-parameter", "missing-parameter", "non-square-J", "half-an-old-problem",
         "columns-without-residual", "infinite", "format"],
)
def test_accelerator_state_schema(arrays, match):
    with pytest.raises(ValueError, match=match):
        Accelerator.from_state(arrays)
    with pytest.raises(ValueError, match="expected 'iqn-ils'"):
        IQNILS.from_state(Aitken().to_state())
