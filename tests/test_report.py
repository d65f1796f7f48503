"""Report helpers: the paper's table, the closure estimate, the comparison table."""

from __future__ import annotations

import pytest

from cosim.report import closure_estimate, paper_comparison_markdown, paper_table


def test_paper_table_is_table_1():
    t = paper_table()
    assert [r["pH"] for r in t] == [4.15, 4.55, 4.80, 5.05, 5.30, 5.60]
    # FAR from the paper's radii alone (physics.md: stage 1 gives 3.3 %, stage 6 gives 46.2 %)
    for r, far in ((t[0], 3.3), (t[-1], 46.2)):
        a_no, a_fsi = 1.7**2 - r["radius_no_fsi_mm"] ** 2, 1.7**2 - r["radius_fsi_mm"] ** 2
        assert 100 * (a_no - a_fsi) / a_no == pytest.approx(far, abs=0.1)


def test_closure_estimate_linear_gap():
    # gap 0.3 mm at pH 5, 0.1 mm at pH 6: closes at pH 6.5
    assert closure_estimate([5.0, 6.0], [1.4, 1.6], 1.7) == pytest.approx(6.5)
    assert closure_estimate([5.0, 6.0], [1.6, 1.5], 1.7) is None  # gap opens: no closure ahead
    assert closure_estimate([5.0, 6.0, 6.5], [1.6, 1.7, 1.7], 1.7) == 6.0  # already closed


def test_comparison_markdown_has_every_stage():
    res = {"stages": [{"radius_no_fsi_mm": 1.0, "radius_fsi_mm": 1.1, "far": 0.05, "max_velocity_no_fsi_ms": 2.0,
                       "max_velocity_fsi_ms": None}] * 6}
    md = paper_comparison_markdown({"run": res})
    assert md.count("\n") == 8 and "| 4.15 |" in md and "5.0" in md
