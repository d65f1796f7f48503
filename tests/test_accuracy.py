"""Richardson extrapolation used by the accuracy-versus-cost study."""

from __future__ import annotations

import pytest

from cosim.budget import richardson


@pytest.mark.parametrize("order", [1.0, 2.0, 3.3])
def test_richardson_recovers_exact_value_and_order(order):
    h = [0.1, 0.066, 0.045]  # non-constant refinement ratio, as for the fluid levels
    f = [2.0 + 0.7 * x**order for x in h]
    ext, p = richardson(f, h)
    assert p == pytest.approx(order, rel=1e-6)
    assert ext == pytest.approx(2.0, abs=1e-9)


def test_richardson_refuses_non_monotone_data():
    assert richardson([1.0, 1.1, 1.05], [0.1, 0.05, 0.025]) == (None, None)


@pytest.mark.foam
def test_rerunning_the_coarse_case_reproduces_the_committed_table(tmp_path):
    """benchmarks/accuracy_vs_cost.csv: the coarse stage-1 case rerun here gives the committed numbers within
    the accuracy budget of the coarse level (a tenth of the mesh error the study measured there,
    ``numerics_budget``): the committed rows predate numerics changes that were accepted within that budget
    (docs/accuracy.md), and a change of mesh level, scheme or model moves these outputs by the mesh error or
    more, ten times the tolerance. Wall times are not compared."""
    import csv
    from pathlib import Path

    from cosim.accuracy import accuracy_study
    from cosim.budget import OUTPUTS, numerics_budget
    from cosim.progress import Reporter
    from cosim.scene import default_scene

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy_vs_cost.csv"
    assert path.is_file(), "benchmarks/accuracy_vs_cost.csv is missing; regenerate it with scripts/accuracy_vs_cost.py"
    with open(path, newline="") as fh:
        committed = [r for r in csv.DictReader(fh)
                     if r["stage"] == "1" and r["fluid_level"] == "coarse" and r["solid_level"] == "coarse"
                     and float(r["tolerance"]) == 1e-4]
    assert committed, "the committed table has no coarse stage-1 case at tolerance 1e-4"
    budget = numerics_budget("coarse")
    assert set(budget) == set(OUTPUTS), budget
    # the committed study was run with the paper's transfer (before "drained" became the default) and the flow
    # of the earlier default, kOmegaSST at a 5% inlet (before the 3D comparison chose kOmegaSSTLM at 1%)
    scene = (default_scene().replace("effects", pressure_reference="outlet")
             .replace("fluid", model="kOmegaSST", inlet_turbulence_intensity=0.05))
    rows = accuracy_study(scene, tmp_path, stages=[1], levels=["coarse"], reference_level="coarse",
                          studies=("both",), reporter=Reporter(quiet=True))
    (row,) = rows
    assert row["converged"] and abs(row["coupling_iterations"] - int(committed[0]["coupling_iterations"])) <= 1
    for key in OUTPUTS:
        tol = {"abs": budget[key]} if key == "far" else {"rel": budget[key]}
        assert row[key] == pytest.approx(float(committed[0][key]), **tol), key


def test_the_numerics_budget_is_a_tenth_of_the_smallest_mesh_error_of_the_level(tmp_path):
    """``numerics_budget`` on a table written here: per output the smallest error against the extrapolation
    over the stages of that level, times NUMERICS_SHARE; FAR's error absolute; levels, studies and tolerances
    other than the committed ones ignored; a stage without an extrapolation contributes nothing."""
    from cosim.budget import NUMERICS_SHARE, mesh_errors, numerics_budget
    from cosim.casedir import write_csv

    def row(stage, level, r_err, far, far_ext, q_err, study="both", tol=1e-4):
        return {"study": study, "stage": stage, "fluid_level": level, "solid_level": level, "tolerance": tol,
                "radius_fsi_mm_extrapolated": 1.0, "radius_fsi_mm_err_extrapolated": r_err,
                "far": far, "far_extrapolated": far_ext,
                "flow_rate_fsi_m3s_extrapolated": 1.0 if q_err is not None else None,
                "flow_rate_fsi_m3s_err_extrapolated": q_err}

    path = tmp_path / "study.csv"
    write_csv([row(1, "medium", 0.004, 0.07, 0.075, 0.006), row(6, "medium", 0.002, -0.03, -0.01, None),
               row(4, "medium", 1e-9, 0.0, 0.0, 1e-9, study="fluid"), row(1, "medium", 1e-9, 0.0, 0.0, 1e-9, tol=1e-2),
               row(1, "coarse", 0.01, 0.05, 0.07, 0.02)], path)
    errs = mesh_errors("medium", path)
    assert errs["radius_fsi_mm"] == [0.004, 0.002] and errs["flow_rate_fsi_m3s"] == [0.006]
    assert errs["far"] == pytest.approx([0.005, 0.02])
    budget = numerics_budget("medium", path)
    assert budget["radius_fsi_mm"] == pytest.approx(NUMERICS_SHARE * 0.002)
    assert budget["far"] == pytest.approx(NUMERICS_SHARE * 0.005)
    assert budget["flow_rate_fsi_m3s"] == pytest.approx(NUMERICS_SHARE * 0.006)
    assert numerics_budget("xfine", path) == {} and numerics_budget("medium", tmp_path / "none.csv") == {}
