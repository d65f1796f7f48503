"""End-to-end: the paper's scene, all six stages, coarse mesh, two-way FSI, through the CLI (OpenFOAM).

One run of the study is shared by the tests of this module; the resume test reruns two of its stages.
"""

from __future__ import annotations

import csv
import json
import shutil

import pytest

from cosim.cli import main
from cosim.report import paper_table
from cosim.stage import RESULT_FIELDS

pytestmark = [pytest.mark.foam, pytest.mark.slow]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    code = main(["run", "--mesh", "coarse", "--out", str(out)])
    results = json.loads((out / "results.json").read_text())
    return code, out, results


def test_all_stages_converge(paper_run):
    code, out, res = paper_run
    assert code == 0
    assert res["complete"] and len(res["stages"]) == 6
    for st in res["stages"]:
        assert st["converged"], st
        assert 1 <= st["coupling_iterations"] <= 30
        assert set(RESULT_FIELDS) <= set(st)
        assert st["pressure_reference"] == "outlet"
        assert st["fluid_numerics"] == "default"  # every coarse paper flow settles on the second-order numerics


def test_no_fsi_radii_match_table_1(paper_run):
    """The bonded shell swells slightly less than free swelling: within 2.5% of the paper's radii (physics.md)."""
    _, _, res = paper_run
    for st, ref in zip(res["stages"], paper_table(), strict=True):
        assert st["pH"] == ref["pH"]
        assert st["radius_no_fsi_mm"] == pytest.approx(ref["radius_no_fsi_mm"], rel=0.025)
        assert st["radius_no_fsi_mm"] < ref["radius_no_fsi_mm"] * 1.005


def test_fsi_changes_the_gap_and_the_flow_consistently(paper_run):
    _, _, res = paper_run
    st = res["stages"]
    for s in st:
        assert s["radius_fsi_mm"] != s["radius_no_fsi_mm"]
        assert -1.0 < s["far"] < 1.0
        # a wider effective radius means less flow, and the other way round
        dr = s["radius_fsi_mm"] - s["radius_no_fsi_mm"]
        dq = s["flow_rate_fsi_m3s"] - s["flow_rate_no_fsi_m3s"]
        assert dr * dq < 0, s
    # at low pH the low pressure in the gap pulls the gel towards the wall (the paper's FSI effect)
    assert st[0]["radius_fsi_mm"] > st[0]["radius_no_fsi_mm"]
    q = [s["flow_rate_no_fsi_m3s"] for s in st]
    assert all(a > b for a, b in zip(q, q[1:], strict=False))  # the valve characteristic falls with pH
    # the FAR implied by the radii: (A_no - A_fsi) / A_no
    R = res["pipe_radius_mm"]
    for s in st:
        a_no, a_fsi = R**2 - s["radius_no_fsi_mm"] ** 2, R**2 - s["radius_fsi_mm"] ** 2
        assert s["far"] == pytest.approx((a_no - a_fsi) / a_no, rel=1e-9)


def test_outputs_a_user_can_open(paper_run):
    _, out, res = paper_run
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [float(r["pH"]) for r in rows] == [s["pH"] for s in res["stages"]]
    for name in ("effective_radius.png", "far.png", "max_velocity.png", "flow_rate.png", "surface_pressure.png",
                 "gel_outlines.png", "free_swelling.png"):
        assert (out / "figures" / name).stat().st_size > 10_000, name
    closure = res["closure"]
    assert 6.6 < closure["pH_no_fsi"] < 7.0  # physics.md: the bonded shell reaches the wall at pH ~ 6.83
    assert (out / "scene.toml").exists() and (out / "plan.json").exists()


def test_uniform_pressure_only_compresses(paper_run, tmp_path):
    """The 'outlet' transfer adds a uniform compression to the 'mean' one, so its FSI radius is smaller.

    physics.md section 4: a uniform solvent pressure shrinks the shell when applied as a traction.
    """
    _, _, res = paper_run
    scene = tmp_path / "mean.toml"
    scene.write_text('name = "mean"\n[stages]\npH = [5.6]\n[effects]\npressure_reference = "mean"\n'
                     '[mesh]\nlevel = "coarse"\n')
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    mean = json.loads((out / "results.json").read_text())["stages"][0]
    outlet = res["stages"][-1]
    assert mean["converged"] and mean["pressure_reference"] == "mean"
    assert mean["radius_no_fsi_mm"] == pytest.approx(outlet["radius_no_fsi_mm"], rel=1e-6)
    assert mean["radius_fsi_mm"] > outlet["radius_fsi_mm"]
    assert mean["radius_fsi_mm"] > mean["radius_no_fsi_mm"]


def test_resume_reruns_only_damaged_stages(paper_run, tmp_path):
    _, out, res = paper_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "stage-06-pH5.60" / "status.json").unlink()  # killed during stage 6
    status5 = copy / "stage-05-pH5.30" / "status.json"
    status5.write_text(status5.read_text()[:40])  # a truncated status file
    assert main(["run", "--mesh", "coarse", "--out", str(copy), "--resume", "--quiet"]) == 0
    again = json.loads((copy / "results.json").read_text())
    for a, b in zip(res["stages"], again["stages"], strict=True):
        assert b["radius_no_fsi_mm"] == pytest.approx(a["radius_no_fsi_mm"], rel=1e-9)
        # reruns converge to the same fixed point within the coupling tolerance (1e-4 of the FSI displacement)
        assert b["radius_fsi_mm"] == pytest.approx(a["radius_fsi_mm"], rel=2e-4)
