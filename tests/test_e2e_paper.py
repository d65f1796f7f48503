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
        assert st["pressure_reference"] == "drained"  # the default transfer
        assert st["fluid_numerics"] == "default"  # every coarse paper flow settles on the second-order numerics
        # the error budget beside the answer: the coarse level's mesh error, and the default flow model's error
        # against the 3D reference (cosim.budget, from the committed studies)
        assert 0 < st["mesh_band"]["radius_fsi_mm"] < 0.02 and st["mesh_band"]["far"] > 0
        assert (st["flow_model"], st["flow_regime"], st["flow_inlet_intensity"]) == ("kOmegaSSTLM", "steady", 0.01)
        assert st["model_band"]["radius_fsi_mm"] > 0 and st["model_band"]["far"] > 0


def test_no_fsi_radii_match_table_1(paper_run):
    """The bonded shell swells slightly less than free swelling: within 2.5% of the paper's radii (theory.md §9)."""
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
    assert 6.6 < closure["pH_no_fsi"] < 7.0  # docs/theory.md §9: the bonded shell reaches the wall at pH ~ 6.83
    assert (out / "scene.toml").exists() and (out / "plan.json").exists()


@pytest.fixture(scope="module")
def single_stages(tmp_path_factory):
    """One-stage runs: pH 4.15 drained, and with inlet and outlet raised together by 5000 Pa; pH 5.6 with the
    'outlet' and the 'mean' transfers. They test the load transfers, not the flow model, so they run the
    cheaper fully turbulent model (the default transition model doubles each coarse solve)."""
    cases = {("drained", 4.15, 0.0), ("drained", 4.15, 5000.0), ("outlet", 5.6, 0.0), ("mean", 5.6, 0.0)}
    runs = {}
    for ref, pH, offset in sorted(cases):
        d = tmp_path_factory.mktemp(f"{ref}-{pH:g}-{offset:g}")
        scene = d / "scene.toml"
        scene.write_text(f'name = "one-{ref}"\n[stages]\npH = [{pH}]\n[effects]\npressure_reference = "{ref}"\n'
                         f'[fluid]\ninlet_pressure_pa = {2000.0 + offset}\noutlet_pressure_pa = {offset}\n'
                         'model = "kOmegaSST"\ninlet_turbulence_intensity = 0.05\n'
                         '[mesh]\nlevel = "coarse"\n')
        assert main(["run", str(scene), "--out", str(d / "out"), "--quiet"]) == 0
        runs[ref, pH, offset] = json.loads((d / "out" / "results.json").read_text())["stages"][0]
    return runs


def test_drained_transfer_is_invariant_to_the_bath_pressure(single_stages):
    """Raising inlet and outlet pressure together by 5000 Pa leaves the drained FSI state unchanged (to the
    flow's settling and the coupling tolerance): the flow is the same, the drained transfer hands the gel the
    gauge pressure itself (5000 Pa more everywhere), and a uniform solvent pressure changes a permeable gel's
    state not at all.

    The 'outlet' transfer would be unchanged here only because its reference moves with the outlet; the same
    uniform 5000 Pa applied as a traction shrinks the gel by 12.8% (tests/test_solid_drained.py, docs/drained.md).
    """
    base, raised = single_stages["drained", 4.15, 0.0], single_stages["drained", 4.15, 5000.0]
    assert base["converged"] and raised["converged"] and raised["pressure_reference"] == "drained"
    # Two settled solves of one flow are not bit-identical here: the raised pressure changes the round-off,
    # so the judge may accept each at another hold. A settled flow lies within 1.6e-5 of its steady state
    # (docs/fluid.md, "How far a settled flow is from the steady state"), so two of them within 5e-5; the
    # radius, within the coupling tolerance (1e-4 of the 17 um FSI displacement: 2e-6 of the radius), to 1e-5.
    # The 'outlet' transfer's response to the same 5000 Pa is 12.8% of the radius.
    assert raised["flow_rate_no_fsi_m3s"] == pytest.approx(base["flow_rate_no_fsi_m3s"], rel=5e-5)
    assert raised["radius_fsi_mm"] == pytest.approx(base["radius_fsi_mm"], rel=1e-5)
    assert base["radius_fsi_mm"] > base["radius_no_fsi_mm"]  # the gap's suction pulls the gel out


def test_uniform_pressure_only_compresses(paper_run, single_stages):
    """The 'outlet' transfer adds a uniform compression to the 'mean' one, so its FSI radius is smaller at
    pH 5.6; the drained gel (the paper run's last stage) is not compressed by the mean pressure at all.

    docs/theory.md §4: a uniform solvent pressure shrinks the shell when applied as a traction.
    """
    mean, outlet = single_stages["mean", 5.6, 0.0], single_stages["outlet", 5.6, 0.0]
    drained = paper_run[2]["stages"][-1]
    assert mean["converged"] and mean["pressure_reference"] == "mean"
    assert mean["radius_no_fsi_mm"] == pytest.approx(outlet["radius_no_fsi_mm"], rel=1e-9)
    assert mean["radius_fsi_mm"] > outlet["radius_fsi_mm"]
    assert mean["radius_fsi_mm"] > mean["radius_no_fsi_mm"]
    assert outlet["radius_fsi_mm"] < outlet["radius_no_fsi_mm"] < drained["radius_fsi_mm"]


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
