"""scripts/paper_comparison.py on a synthetic run directory: Table 1's columns, the steps, the mean pressure."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.report import paper_table

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("paper_comparison", ROOT / "scripts" / "paper_comparison.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(out: Path, scale: float) -> Path:
    """Six stages at the paper's values times ``scale``; surfaces with a pressure p = a + b cos(theta)."""
    stages = []
    for i, ref in enumerate(paper_table(), start=1):
        r_no, r_fsi = ref["radius_no_fsi_mm"] * scale, ref["radius_fsi_mm"] * scale
        stages.append({"stage": i, "pH": ref["pH"], "radius_no_fsi_mm": r_no, "radius_fsi_mm": r_fsi,
                       "far": (r_fsi**2 - r_no**2) / (1.7**2 - r_no**2),
                       "bulk_velocity_no_fsi_ms": ref["velocity_no_fsi"] * scale,
                       # a run from before the bulk velocity: only its flow rate
                       "flow_rate_fsi_m3s": ref["velocity_fsi"] * scale * math.pi * 1.7e-3**2,
                       "wall_time_s": 1.0, "solid_time_s": 0.1})
        d = out / f"stage-{i:02d}-pH{ref['pH']:.2f}"
        d.mkdir(parents=True)
        theta = np.linspace(0.1, 3.0, 30)
        area = np.sin(theta)  # a sphere's ring areas
        np.savetxt(d / "surface_no_fsi.csv", np.column_stack([theta, 100.0 * i + 50.0 * np.cos(theta), area]),
                   delimiter=",", header="theta,pressure_pa,area_m2", comments="")
    (out / "results.json").write_text(json.dumps({"stages": stages, "pipe_radius_mm": 1.7,
                                                  "mesh_level": {"fluid": "coarse", "solid": "coarse"}}))
    return out


def test_every_column_of_table_1_with_its_relative_difference(tmp_path):
    pc = _script()
    runs = {"exact": json.loads((_run(tmp_path / "a", 1.0) / "results.json").read_text()),
            "larger": json.loads((_run(tmp_path / "b", 1.01) / "results.json").read_text())}
    rows = pc.comparison_rows(runs)
    assert len(rows) == 2 * 6 * 5  # runs x stages x Table 1 columns
    for r in rows:
        if r["quantity"] in ("radius_no_fsi_mm", "radius_fsi_mm", "bulk_velocity_no_fsi_ms") and r["paper"]:
            want = 0.0 if r["run"] == "exact" else 0.01
            assert r["relative_difference"] == pytest.approx(want, abs=1e-12), r
        if r["quantity"] == "bulk_velocity_fsi_ms" and r["paper"]:  # from the flow rate over pi R^2
            assert r["value"] == pytest.approx(r["paper"] * (1.0 if r["run"] == "exact" else 1.01), rel=1e-12)
    far = [r for r in rows if r["run"] == "exact" and r["quantity"] == "far"]
    for r in far:  # the paper's FAR follows from its radii to its rounding
        assert r["value"] == pytest.approx(r["paper"], abs=0.06)
    path = tmp_path / "rows.csv"
    pc.write_csv(rows, path)
    assert len(list(csv.DictReader(path.open()))) == len(rows)
    steps = pc.steps_table(runs)
    assert steps.count("\n") == 7 and "1.6635 (+0.0165)" in steps  # 1.01 x 1.647 mm, its change at pH 5.6


def test_area_mean_pressure_is_the_area_weighted_mean(tmp_path):
    pc = _script()
    means = pc.surface_mean_pressure(_run(tmp_path / "a", 1.0))
    theta = np.linspace(0.1, 3.0, 30)
    w = np.sin(theta)
    for i, (pH, rigid, fsi) in enumerate(means, start=1):
        assert pH == paper_table()[i - 1]["pH"]
        assert rigid == pytest.approx(100.0 * i + 50.0 * np.sum(w * np.cos(theta)) / np.sum(w), rel=1e-12)
        assert math.isnan(fsi)  # no FSI surface written
