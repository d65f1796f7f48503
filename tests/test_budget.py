"""The error budget's lookups (cosim.budget) on tables written here: the flow model's band against the 3D
reference, and the stage rows' bands as the runner writes them."""

from __future__ import annotations

import pytest

from cosim.budget import BANDED, model_band, model_errors, stage_bands
from cosim.casedir import write_csv


def _table(path):
    """A 3D reference (two levels) and two wedge models at two pH values, numbers chosen by hand."""
    rows = []
    for pH, q3, r3, far3 in (("4.15", 1.0e-5, 1.10, 0.020), ("5.6", 2.0e-6, 1.60, 0.300)):
        rows.append({"case": f"pH{pH}", "solver": "3D pimpleFoam", "level": "ref2", "pH": pH,
                     "inlet_pressure_pa": 2000, "flow_rate_m3s": q3, "flow_rate_stderr": 0.01 * q3,
                     "flow_rate_mesh_error": 0.02 * q3, "radius_fsi_mm": r3, "radius_fsi_mesh_error": 0.001 * r3,
                     "far": far3, "far_mesh_error": 0.005})
        rows.append({"case": f"pH{pH}", "solver": "3D pimpleFoam", "level": "ref1", "pH": pH,
                     "inlet_pressure_pa": 2000, "flow_rate_m3s": 0.9 * q3, "radius_fsi_mm": r3, "far": far3})
        rows.append({"case": f"pH{pH}", "solver": "wedge simpleFoam kOmegaSST", "level": "medium", "pH": pH,
                     "inlet_pressure_pa": 2000, "flow_rate_m3s": 1.1 * q3, "radius_fsi_mm": 1.01 * r3,
                     "far": far3 + 0.01})
        rows.append({"case": f"pH{pH}", "solver": "wedge pimpleFoam laminar", "level": "medium", "pH": pH,
                     "inlet_pressure_pa": 2000, "flow_rate_m3s": 0.99 * q3, "radius_fsi_mm": r3, "far": far3})
    rows.append({"case": "pH4.15", "solver": "wedge simpleFoam laminar", "level": "medium", "pH": "4.15",
                 "inlet_pressure_pa": 2000, "flow_rate_m3s": "", "radius_fsi_mm": "", "far": ""})  # no answer
    write_csv(rows, path)
    return path


def test_the_model_error_is_its_distance_from_the_reference_plus_the_references_uncertainty(tmp_path):
    """Flow rate: 10% off, the reference uncertain by 2% (mesh) + 1% (window): 13%; radius: 1% + 0.1%; FAR: 1
    point + 0.5 points (absolute). The largest over the pH values is the band."""
    path = _table(tmp_path / "model_reference.csv")
    errs = model_errors("kOmegaSST", "steady", path)
    assert errs["flow_rate_fsi_m3s"] == pytest.approx([0.13, 0.13])
    assert errs["radius_fsi_mm"] == pytest.approx([0.011, 0.011])
    assert errs["far"] == pytest.approx([0.015, 0.015])
    assert model_band("kOmegaSST", "steady", path) == pytest.approx({"radius_fsi_mm": 0.011, "far": 0.015})
    averaged = model_band("laminar", "time-averaged", path)
    assert averaged == pytest.approx({"radius_fsi_mm": 0.001, "far": 0.005})  # the reference's own uncertainty
    assert model_band("laminar", "steady", path) is None  # a model without an answer has no band
    assert model_band("WALE", "time-averaged", path) is None and model_band(None, None, path) is None
    assert model_errors("kOmegaSST", "steady", tmp_path / "missing.csv") == {}


def test_a_stage_without_fsi_has_no_bands_and_one_with_fsi_has_both_keys():
    assert stage_bands({"radius_fsi_mm": None}, "coarse") == {"mesh_band": None, "model_band": None}
    bands = stage_bands({"radius_fsi_mm": 1.1, "flow_model": "kOmegaSST", "flow_regime": "steady"}, "coarse")
    assert set(bands) == {"mesh_band", "model_band"}
    assert set(bands["mesh_band"]) <= set(BANDED)


def test_the_error_budget_has_a_row_per_choice_with_its_error_and_cost(tmp_path):
    """Mesh: the level against the extrapolation; tolerance: against the 1e-4 row; domain: the change from the
    default lengths; flow model: as model_errors; the 3D reference: its own uncertainty."""
    from cosim.budget import error_budget

    acc = [{"study": "both", "stage": 1, "pH": 4.15, "fluid_level": "coarse", "tolerance": 1e-4, "wall_time_s": 13,
            "radius_fsi_mm": 1.10, "radius_fsi_mm_extrapolated": 1.11, "radius_fsi_mm_err_extrapolated": -0.009,
            "far": 0.02, "far_extrapolated": 0.021,
            "flow_rate_fsi_m3s": 1e-5, "flow_rate_fsi_m3s_err_extrapolated": ""},
           {"study": "tolerance", "stage": 1, "pH": 4.15, "fluid_level": "medium", "tolerance": 1e-4,
            "wall_time_s": 38, "radius_fsi_mm": 1.0, "far": 0.02, "flow_rate_fsi_m3s": 1e-5},
           {"study": "tolerance", "stage": 1, "pH": 4.15, "fluid_level": "medium", "tolerance": 1e-2,
            "wall_time_s": 28, "radius_fsi_mm": 1.001, "far": 0.0203, "flow_rate_fsi_m3s": 1.02e-5}]
    dom = [{"variant": "default", "upstream_mm": 6.0, "downstream_mm": 15.0, "stage": 1, "pH": 4.15,
            "radius_fsi_mm": 1.0, "far": 0.02, "flow_rate_fsi_change": 0.0, "wall_time_s": 60},
           {"variant": "down30", "upstream_mm": 6.0, "downstream_mm": 30.0, "stage": 1, "pH": 4.15,
            "radius_fsi_mm": 0.998, "far": 0.018, "flow_rate_fsi_change": -0.047, "wall_time_s": 50},
           {"variant": "down60", "upstream_mm": 6.0, "downstream_mm": 60.0, "stage": 1, "pH": 4.15,
            "fluid_numerics": "upwind",  # the fallback discretisation's change, not the length's: left out
            "radius_fsi_mm": 0.99, "far": 0.01, "flow_rate_fsi_change": -0.1, "wall_time_s": 70}]
    write_csv(acc, tmp_path / "accuracy.csv")
    write_csv(dom, tmp_path / "domain.csv")
    rows = error_budget(tmp_path / "accuracy.csv", tmp_path / "domain.csv", _table(tmp_path / "model.csv"))
    by = {(r["pH"], r["source"], r["choice"]): r for r in rows}
    mesh = by[(4.15, "mesh", "coarse")]
    assert (mesh["radius_fsi_error"], mesh["flow_rate_error"], mesh["cost_s"]) == (0.009, None, 13.0)
    assert mesh["far_error"] == pytest.approx(0.001)
    tol = by[(4.15, "coupling tolerance", "0.01")]
    assert tol["radius_fsi_error"] == pytest.approx(1e-3) and tol["far_error"] == pytest.approx(3e-4)
    assert tol["flow_rate_error"] == pytest.approx(0.02) and tol["cost_s"] == 28.0
    dom_row = by[(4.15, "domain length", "6.0 / 30.0 mm")]
    assert dom_row["radius_fsi_error"] == pytest.approx(2e-3) and dom_row["far_error"] == pytest.approx(2e-3)
    assert dom_row["flow_rate_error"] == pytest.approx(0.047)
    assert (4.15, "domain length", "6.0 / 60.0 mm") not in by
    model = by[(4.15, "flow model", "kOmegaSST steady (medium)")]
    assert model["far_error"] == pytest.approx(0.015) and model["flow_rate_error"] == pytest.approx(0.13)
    ref = by[(5.6, "3D reference", "ref2")]
    assert ref["far_error"] == 0.005 and ref["flow_rate_error"] == pytest.approx(0.03)
    assert ("4.15", "flow model", "laminar steady (medium)") not in by  # no answer, no row


def test_cosim_accuracy_budget_prints_the_committed_budget_and_runs_nothing(capsys):
    from cosim.budget import error_budget
    from cosim.cli import main

    assert main(["accuracy", "--budget"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("pH | source | choice")
    assert len(lines) == len(error_budget()) + 2


def _choices_table(path):
    """The 3D reference at both pH values of the default's band (flow rate uncertain by 3%, FAR by 0.5 points)
    and four wedge choices, costs and answers chosen by hand."""
    rows = []
    choices = (  # solver, CPU s per pH, flow rate factor, FAR offset, pH values run
        ("wedge simpleFoam kOmegaSST Tu 0.05", 10.0, 1.10, 0.004, ("4.15", "5.6")),    # cheapest, Q 7% beyond
        ("wedge simpleFoam kOmegaSST Tu 0.01", 5.0, 1.00, 0.000, ("4.15",)),           # within, one pH only
        ("wedge simpleFoam kOmegaSSTLM Tu 0.01", 20.0, 1.05, 0.007, ("4.15", "5.6")),  # 2% and 0.2 pt beyond
        ("wedge pimpleFoam laminar", 1000.0, 1.00, 0.001, ("4.15", "5.6")))            # within, dear
    for pH, q3, far3 in (("4.15", 1.0e-5, 0.020), ("5.6", 2.0e-6, 0.300)):
        rows.append({"case": f"pH{pH}", "solver": "3D pimpleFoam", "level": "ref2", "pH": pH,
                     "inlet_pressure_pa": 2000, "flow_rate_m3s": q3, "flow_rate_stderr": 0.01 * q3,
                     "flow_rate_mesh_error": 0.02 * q3, "radius_fsi_mm": 1.0, "far": far3, "far_mesh_error": 0.005})
        for solver, cpu, fq, dfar, run_at in choices:
            if pH in run_at:
                rows.append({"case": f"pH{pH}", "solver": solver, "level": "medium", "pH": pH,
                             "inlet_pressure_pa": 2000, "flow_rate_m3s": fq * q3, "radius_fsi_mm": 1.0,
                             "far": far3 + dfar, "cpu_s": cpu})
    rows.append({"case": "check-20Pa", "solver": "wedge simpleFoam laminar", "level": "medium", "pH": "4.15",
                 "inlet_pressure_pa": 20, "flow_rate_m3s": 1e-7, "radius_fsi_mm": 1.0, "far": 0.0,
                 "cpu_s": 1.0})  # a check at 20 Pa is not a choice for the valve's 2000 Pa
    write_csv(rows, path)
    return path


def test_the_default_choice_is_the_cheapest_within_the_band_at_both_ph_values(tmp_path):
    """Excess = distance beyond the reference's uncertainty: kOmegaSST Tu 5% is 10% - 3% = 7% off in flow rate
    (out); kOmegaSST Tu 1% ran at one pH only (not certified); kOmegaSSTLM Tu 1% is 2% and 0.2 points beyond
    (within 3% and 0.5 points) and cheaper than the time-averaged laminar run."""
    from cosim.budget import DEFAULT_BAND, default_choice, model_choices

    path = _choices_table(tmp_path / "model_reference.csv")
    choices = model_choices(path)
    assert [c["label"] for c in choices] == ["kOmegaSST steady, Tu 1%", "kOmegaSST steady, Tu 5%",
                                             "kOmegaSSTLM steady, Tu 1%", "laminar time-averaged"]
    assert [c["cost_s"] for c in choices] == pytest.approx([5.0, 20.0, 40.0, 2000.0])
    assert [c["within"] for c in choices] == [False, False, True, True]
    sst5 = choices[1]["excess"]
    assert sst5["flow_rate_fsi_m3s"] == pytest.approx(0.07) and sst5["far"] == pytest.approx(-0.001)
    lm = choices[2]["excess"]
    assert lm["flow_rate_fsi_m3s"] == pytest.approx(0.02) and lm["far"] == pytest.approx(0.002)
    assert lm["flow_rate_fsi_m3s"] <= DEFAULT_BAND["flow_rate_fsi_m3s"] and lm["far"] <= DEFAULT_BAND["far"]
    best = default_choice(path)
    assert (best["model"], best["regime"], best["intensity"]) == ("kOmegaSSTLM", "steady", 0.01)
    assert default_choice(tmp_path / "missing.csv") is None


def test_the_scenes_default_flow_is_the_studys_default_choice():
    """The default scene's flow (auto at the valve's Reynolds numbers, its regime and inlet intensity) is the one
    the committed 3D comparison selects (cosim.budget.default_choice): a changed default, or a study that selects
    another choice, fails here until the two agree again."""
    from cosim.budget import default_choice
    from cosim.choices import RANS_MODELS
    from cosim.hydraulics import choose_model
    from cosim.scene import Fluid

    best = default_choice()
    assert best is not None, "benchmarks/model_reference.csv certifies no flow choice"
    fluid = Fluid()
    model, _, re = choose_model(fluid.model, gap_m=0.5e-3, pressure_drop_pa=2000.0, density=fluid.density,
                                viscosity=fluid.viscosity_pa_s, regime=fluid.regime)
    assert re > 100  # the paper valve's open gap at 2000 Pa: not creeping flow
    intensity = fluid.inlet_turbulence_intensity if model in RANS_MODELS else None
    assert (model, fluid.regime, intensity) == (best["model"], best["regime"], best["intensity"])
