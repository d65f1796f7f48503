"""A full disk while the figures are drawn: the figure not written completely is removed, a good figure
from an earlier run is never replaced by a truncated one, and the run exits 4 naming it (it exited 0 with
a truncated PDF, and said nothing with -q). The disk is simulated: the figure writer puts part of the bytes
out and then raises OSError(ENOSPC)."""

from __future__ import annotations

import errno
import io
import json
import os
from pathlib import Path

from matplotlib.figure import Figure

from cosim.cli import main

SCENE = 'name = "swell"\n[effects]\nflow = false\nfsi = "none"\n[mesh]\nlevel = "coarse"\n[stages]\npH = [4.8]\n'


def _full_disk(real):
    """A Figure.savefig that writes the first half of a PDF's bytes (to a path or a file) and then fails."""

    def savefig(self, fname, *args, **kwargs):
        fmt = kwargs.pop("format", None) or Path(fname).suffix[1:]
        if fmt != "pdf":
            return real(self, fname, *args, format=fmt, **kwargs)
        buf = io.BytesIO()
        real(self, buf, *args, format=fmt, **kwargs)
        part = buf.getvalue()[: len(buf.getvalue()) // 2]
        if hasattr(fname, "write"):
            fname.write(part)
        else:
            Path(fname).write_bytes(part)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    return savefig


def test_a_figure_cut_by_a_full_disk_is_removed_and_the_run_exits_4(tmp_path, capsys, monkeypatch):
    scene, out = tmp_path / "s.toml", tmp_path / "out"
    scene.write_text(SCENE)
    assert main(["run", str(scene), "--out", str(out), "-q"]) == 0
    figures = out / "figures"
    good = {p.name: p.read_bytes() for p in figures.glob("*.pdf")}
    assert good and all(data.rstrip().endswith(b"%%EOF") for data in good.values())
    results = (out / "results.json").read_bytes()
    capsys.readouterr()

    monkeypatch.setattr(Figure, "savefig", _full_disk(Figure.savefig))
    assert main(["run", str(scene), "--out", str(out), "-q", "--resume"]) == 4
    err = capsys.readouterr().err
    assert "output not written" in err and "No space left on device" in err
    named = [name for name in good if str(figures / name) in err]
    assert len(named) == 1, err  # the one figure the disk refused, by its path
    # every PDF there is complete: the earlier run's, byte for byte; no partial or temporary file stays
    assert {p.name: p.read_bytes() for p in figures.glob("*.pdf")} == good
    assert not [p for p in figures.iterdir() if p.name.startswith(".")]
    # the results written before the figures are kept
    assert json.loads((out / "results.json").read_bytes())["complete"]
    assert json.loads(results)["stages"] == json.loads((out / "results.json").read_bytes())["stages"]


def test_a_first_figure_cut_by_a_full_disk_leaves_no_file(tmp_path, capsys, monkeypatch):
    scene, out = tmp_path / "s.toml", tmp_path / "out"
    scene.write_text(SCENE)
    monkeypatch.setattr(Figure, "savefig", _full_disk(Figure.savefig))
    assert main(["run", str(scene), "--out", str(out), "-q"]) == 4
    assert "output not written" in capsys.readouterr().err
    assert not list((out / "figures").glob("*.pdf"))
    assert not [p for p in (out / "figures").iterdir() if p.name.startswith(".")]
    assert json.loads((out / "results.json").read_bytes())["stages"][0]["outcome"] == "open"
