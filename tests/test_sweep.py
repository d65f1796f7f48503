"""Sweeps on Dask: grid expansion, validation, and a two-worker local cluster matching the serial run."""

from __future__ import annotations

import json

import pytest

from cosim.cli import main
from cosim.errors import SceneError
from cosim.sweep import parse_sweep, run_sweep

SWEEP = {
    "sweep": {"name": "nv"},
    "grid": {"gel.Nv": [5e-4, 1e-3, 2e-3], "gel.salt_vc": [6.02e-5, 6.02e-4]},
    "set": {"effects.flow": False, "effects.fsi": "none", "mesh.level": "coarse", "stages.pH": [4.5, 5.5]},
}


def test_grid_expands_to_the_product():
    sw = parse_sweep(SWEEP)
    assert len(sw.scenes) == 6
    assert {s.gel.Nv for s in sw.scenes} == {5e-4, 1e-3, 2e-3}
    assert all(s.stages.pH == (4.5, 5.5) for s in sw.scenes)
    assert len({s.name for s in sw.scenes}) == 6


@pytest.mark.parametrize(
    "raw, field",
    [
        ({**SWEEP, "grid": {"gel.Nv": [-1.0]}}, "gel.Nv"),
        ({**SWEEP, "grid": {"gel.nv": [1e-3]}}, "gel.nv"),
        ({**SWEEP, "grid": {"gelNv": [1e-3]}}, "grid.gelNv"),
        ({**SWEEP, "grid": {"gel.Nv": []}}, "grid.gel.Nv"),
        ({**SWEEP, "extra": {}}, "extra"),
    ],
)
def test_bad_sweeps_name_the_field(raw, field):
    with pytest.raises(SceneError) as info:
        parse_sweep(raw)
    assert field in str(info.value)


def test_two_workers_match_serial(tmp_path):
    sw = parse_sweep(SWEEP)
    serial = run_sweep(sw, tmp_path / "serial", jobs=1)
    parallel = run_sweep(sw, tmp_path / "parallel", jobs=2)
    assert len(serial) == len(parallel) == 12
    for a, b in zip(serial, parallel, strict=True):
        assert a["scene"] == b["scene"] and a["pH"] == b["pH"]
        assert b["radius_no_fsi_mm"] == pytest.approx(a["radius_no_fsi_mm"], rel=1e-12)
    # softer network and less salt swell more: a physical check on the sweep's content
    r = {(x["gel.Nv"], x["gel.salt_vc"], x["pH"]): x["radius_no_fsi_mm"] for x in serial}
    assert r[(5e-4, 6.02e-5, 5.5)] > r[(1e-3, 6.02e-5, 5.5)] > r[(2e-3, 6.02e-5, 5.5)]
    assert r[(1e-3, 6.02e-5, 5.5)] > r[(1e-3, 6.02e-4, 5.5)]
    assert (tmp_path / "parallel" / "sweep_summary.csv").exists()
    # a resumed sweep reuses every finished stage
    again = run_sweep(sw, tmp_path / "parallel", jobs=1)
    assert [x["radius_no_fsi_mm"] for x in again] == [x["radius_no_fsi_mm"] for x in parallel]
    status = json.loads(next((tmp_path / "parallel" / "nv-000").glob("stage-01-*/status.json")).read_text())
    assert status["status"] == "done"


def test_cli_sweep(tmp_path, capsys):
    f = tmp_path / "sweep.toml"
    f.write_text('[sweep]\nname = "s"\n[grid]\n"gel.Nv" = [1e-3, 2e-3]\n[set]\n"effects.flow" = false\n'
                 '"effects.fsi" = "none"\n"mesh.level" = "coarse"\n"stages.pH" = [5.0]\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert "2 stage rows" in capsys.readouterr().out
    for suffix in (".pdf", ".png"):  # the sweep figure, vector and raster
        assert (tmp_path / "out" / f"sweep{suffix}").stat().st_size > 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\n"gel.Nv" = [0.0]\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "bad")]) == 2
