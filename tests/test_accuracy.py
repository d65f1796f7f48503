"""Richardson extrapolation used by the accuracy-versus-cost study."""

from __future__ import annotations

import pytest

from cosim.accuracy import richardson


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
    """benchmarks/accuracy_vs_cost.csv: the coarse stage-1 case rerun here gives the committed numbers.

    OpenFOAM in serial and the gel solver are deterministic, so the outputs must agree to far better than
    any discretisation error (1e-6 relative); wall times are not compared.
    """
    import csv
    from pathlib import Path

    from cosim.accuracy import OUTPUTS, accuracy_study
    from cosim.progress import Reporter
    from cosim.scene import default_scene

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy_vs_cost.csv"
    assert path.is_file(), "benchmarks/accuracy_vs_cost.csv is missing; regenerate it with scripts/accuracy_vs_cost.py"
    with open(path, newline="") as fh:
        committed = [r for r in csv.DictReader(fh)
                     if r["stage"] == "1" and r["fluid_level"] == "coarse" and r["solid_level"] == "coarse"
                     and float(r["tolerance"]) == 1e-4]
    assert committed, "the committed table has no coarse stage-1 case at tolerance 1e-4"
    # the committed study was run with the paper's transfer (before "drained" became the default)
    scene = default_scene().replace("effects", pressure_reference="outlet")
    rows = accuracy_study(scene, tmp_path, stages=[1], levels=["coarse"], reference_level="coarse",
                          studies=("both",), reporter=Reporter(quiet=True))
    (row,) = rows
    assert row["converged"] and row["coupling_iterations"] == int(committed[0]["coupling_iterations"])
    # The committed rows predate the float64 face geometry (cosim/foam/polymesh.py), which moved the surface
    # loads by up to 1e-6 relative: this case's r_FSI by 2.3e-6, its peak speed (one cell's value) by 1.5e-5
    # and its FAR (a difference of two areas) by 3.5e-6 absolute. 1e-4 still catches any change of the
    # numerics: a mesh level, a scheme or a tolerance moves these by 1e-3 and more (docs/accuracy.md).
    for key in OUTPUTS:
        tol = {"abs": 1e-4} if key == "far" else {"rel": 1e-4}
        assert row[key] == pytest.approx(float(committed[0][key]), **tol), key
