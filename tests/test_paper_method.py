"""The paper's own method (the shipped scene ``paper-method``) against Table 1, and the bulk velocity
against an independent sum of the outlet flux (OpenFOAM, coarse mesh, the first and last stages).

One run of the two stages is shared by the tests of this module.
"""

from __future__ import annotations

import csv
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from cosim.cli import main
from cosim.report import paper_table
from cosim.scene import load_scene, shipped_scene_text

pytestmark = [pytest.mark.foam, pytest.mark.slow]

#: The largest relative error of a coarse FSI radius against its Richardson extrapolation
#: (docs/accuracy.md, benchmarks/accuracy_vs_cost.csv: 0.95% at coarse, 0.32% at medium).
COARSE_MESH_ERROR = 0.0095
#: The bulk velocity against the paper's velocity column: ours is the steady kOmegaSST flow past the bonded
#: shell, which swells 0.8-1.7% less than the paper's gel and so leaves a wider gap, while a time-averaged
#: laminar flow carries about 6% less (docs/paper_comparison.md). Measured on coarse over the six stages:
#: -12% to +4% without FSI, 0% to +11% with FSI; at the two stages tested -2.1% / +7.3% (pH 4.15, no FSI /
#: FSI). Where the paper's value is 0.20 or 0.00 (pH 5.6: 0.00 is a closed valve, which its own FAR of 46%
#: contradicts) the difference is absolute, within 5% of the largest velocity of the column (1.30 m/s).
VELOCITY_REL = 0.10
VELOCITY_ABS = 0.065  # m/s


def _scene_file(tmp: Path) -> Path:
    """The shipped paper-method scene, its stages cut to the first and the last (CI's budget)."""
    data = tomllib.loads(shipped_scene_text("paper-method"))
    data["stages"]["pH"] = [4.15, 5.6]
    path = tmp / "paper-method-2.toml"
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture(scope="module")
def method_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper-method")
    out = tmp / "out"
    code = main(["run", str(_scene_file(tmp)), "--mesh", "coarse", "--out", str(out)])
    results = json.loads((out / "results.json").read_text())
    return code, out, results


def _paper_rows(stages: list[dict]) -> list[dict]:
    by_pH = {r["pH"]: r for r in paper_table()}
    return [by_pH[s["pH"]] for s in stages]


def test_the_shipped_scene_is_the_papers_method():
    scene = load_scene("paper-method")
    assert scene.name == "paper-method"
    assert scene.effects.fsi == "one-way" and scene.effects.pressure_reference == "mean"
    assert scene.fluid.inlet_pressure_pa == 2000.0 and scene.fluid.outlet_pressure_pa == 0.0
    assert scene.stages.pH == tuple(r["pH"] for r in paper_table())
    assert load_scene(None).name == "paper-valve"  # `cosim run` without a scene stays the default study
    assert load_scene("paper-method.toml") == scene


def test_a_file_of_the_shipped_name_comes_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("paper-method").write_text('name = "mine"\n')
    assert load_scene("paper-method").name == "mine"


def test_fsi_radii_match_table_1(method_run):
    """Each stage's FSI radius within its own bonded-core offset (the no-FSI radius against the paper's: the
    paper's gel swells like a free gel without a core) plus the coarse mesh error."""
    code, _, res = method_run
    assert code == 0
    stages = res["stages"]
    assert [s["pH"] for s in stages] == [4.15, 5.6]
    for s, ref in zip(stages, _paper_rows(stages), strict=True):
        assert s["outcome"] == "open" and s["fsi"] == "one-way" and s["pressure_reference"] == "mean"
        core = abs(s["radius_no_fsi_mm"] / ref["radius_no_fsi_mm"] - 1.0)
        assert core < 0.02  # the bonded shell swells 0.8-1.7% less than the paper's radii
        assert s["radius_fsi_mm"] == pytest.approx(ref["radius_fsi_mm"], rel=core + COARSE_MESH_ERROR), s
        assert s["radius_fsi_mm"] > s["radius_no_fsi_mm"]  # the gap suction pulls the gel out
    # the FAR grows with pH, as in the paper
    assert 0.0 < stages[0]["far"] < stages[1]["far"]


def test_bulk_velocities_match_the_velocity_column(method_run):
    _, _, res = method_run
    for s, ref in zip(res["stages"], _paper_rows(res["stages"]), strict=True):
        for ours, paper in ((s["bulk_velocity_no_fsi_ms"], ref["velocity_no_fsi"]),
                            (s["bulk_velocity_fsi_ms"], ref["velocity_fsi"])):
            if paper > 0.25:
                assert ours == pytest.approx(paper, rel=VELOCITY_REL), (s["pH"], ours, paper)
            else:
                assert abs(ours - paper) < VELOCITY_ABS, (s["pH"], ours, paper)
        # the one-way FSI flow is solved past the deformed gel: a narrower gap carries less
        assert s["bulk_velocity_fsi_ms"] < s["bulk_velocity_no_fsi_ms"]
        assert s["max_velocity_fsi_ms"] > 2 * s["bulk_velocity_fsi_ms"]  # the peak is the gap jet, not the bulk


def _last_time(case: Path) -> Path:
    times = [p for p in case.iterdir() if p.is_dir() and re.fullmatch(r"[0-9.eE+-]+", p.name)]
    return max(times, key=lambda p: float(p.name))


def _patch_values(field_file: Path, patch: str) -> np.ndarray:
    """The face values of ``patch`` in an ascii OpenFOAM field file (uniform or nonuniform List<scalar>)."""
    text = field_file.read_text()
    body = text[text.index("boundaryField"):]
    block = body[re.search(rf"\b{patch}\b\s*\{{", body).end():]
    block = block[: block.index("}")]
    uniform = re.search(r"value\s+uniform\s+([^;]+);", block)
    if uniform:
        return np.array([float(uniform.group(1))])
    m = re.search(r"value\s+nonuniform\s+List<scalar>\s*(\d+)\s*\(([^)]*)\)", block, re.S)
    values = np.array(m.group(2).split(), dtype=float)
    assert len(values) == int(m.group(1))
    return values


def _wedge_angle_deg(case: Path) -> float:
    """The wedge's opening angle from the mesh points themselves (symmetric about the x-y plane)."""
    text = (case / "constant" / "polyMesh" / "points").read_text()
    pts = np.array(re.findall(r"\(([^()\s]+)\s+([^()\s]+)\s+([^()\s]+)\)", text), dtype=float)
    return 2.0 * math.degrees(float(np.max(np.arctan2(np.abs(pts[:, 2]), pts[:, 1]))))


def test_bulk_velocity_is_the_outlet_flux_over_the_pipe_area(method_run):
    """The last stage's FSI flow (the case its fluid/ keeps): the sum of phi on the outlet patch of the last
    time directory, times 360 / wedge angle, over pi R^2, equals bulk_velocity_fsi_ms to round-off."""
    _, out, res = method_run
    last = res["stages"][-1]
    case = next(out.glob("stage-02-*")) / "fluid"
    phi = _patch_values(_last_time(case) / "phi", "outlet")
    angle = _wedge_angle_deg(case)
    assert angle == pytest.approx(2.0, rel=1e-6)
    pipe = res["pipe_radius_mm"] * 1e-3
    bulk = float(np.sum(phi)) * 360.0 / angle / (math.pi * pipe**2)
    assert last["bulk_velocity_fsi_ms"] == pytest.approx(bulk, rel=1e-9)
    assert last["bulk_velocity_fsi_ms"] == pytest.approx(last["flow_rate_fsi_m3s"] / (math.pi * pipe**2), rel=1e-12)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert float(rows[-1]["bulk_velocity_fsi_ms"]) == pytest.approx(bulk, rel=1e-9)
    assert float(rows[0]["bulk_velocity_no_fsi_ms"]) == pytest.approx(res["stages"][0]["bulk_velocity_no_fsi_ms"])
