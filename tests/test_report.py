"""Report helpers: the paper's table, the closure estimate, the comparison table and the figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_hex

from cosim.budget import stage_bands
from cosim.closure import closure_estimate
from cosim.report import (
    build_figures,
    distinct_colours,
    figure_caption,
    make_figures,
    paper_comparison_markdown,
    paper_table,
)


def test_paper_table_is_table_1():
    t = paper_table()
    assert [r["pH"] for r in t] == [4.15, 4.55, 4.80, 5.05, 5.30, 5.60]
    # FAR from the paper's radii alone (docs/theory.md §7: stage 1 gives 3.3 %, stage 6 gives 46.2 %)
    for r, far in ((t[0], 3.3), (t[-1], 46.2)):
        a_no, a_fsi = 1.7**2 - r["radius_no_fsi_mm"] ** 2, 1.7**2 - r["radius_fsi_mm"] ** 2
        assert 100 * (a_no - a_fsi) / a_no == pytest.approx(far, abs=0.1)


def test_closure_estimate_linear_gap():
    # gap 0.3 mm at pH 5, 0.1 mm at pH 6: closes at pH 6.5
    assert closure_estimate([5.0, 6.0], [0.3, 0.1]) == pytest.approx(6.5)
    assert closure_estimate([5.0, 6.0], [0.1, 0.2]) is None  # gap opens: no closure ahead
    assert closure_estimate([5.0, 6.0, 6.5], [0.1, 0.0, 0.0]) == 6.0  # already closed
    assert closure_estimate([5.0, 6.0], [None, 0.2]) is None  # one stage with a gap: no line


def test_comparison_markdown_has_every_stage():
    res = {"stages": [{"radius_no_fsi_mm": 1.0, "radius_fsi_mm": 1.1, "far": 0.05, "max_velocity_no_fsi_ms": 2.0,
                       "max_velocity_fsi_ms": None}] * 6}
    md = paper_comparison_markdown({"run": res})
    assert md.count("\n") == 8 and "| 4.15 |" in md and "5.0" in md


# --- figures on a small synthetic run directory ---------------------------------------------------

PAPER_PH = [4.15, 4.55, 4.80, 5.05, 5.30, 5.60]


def _synthetic_run(out: Path, *, mesh=("coarse", "coarse"), reference="mean", closure=(5.98, 6.83)) -> Path:
    """A results.json and per-stage CSVs shaped like the runner's, for six stages with FSI."""
    stages = []
    for i, p in enumerate(PAPER_PH, start=1):
        r_no, r_fsi = 1.1 + 0.1 * (i - 1), 1.12 + 0.1 * (i - 1)
        a_no, a_fsi = 1.7**2 - r_no**2, 1.7**2 - r_fsi**2
        stages.append({
            "stage": i, "pH": p, "radius_no_fsi_mm": r_no, "radius_fsi_mm": r_fsi, "far": (a_no - a_fsi) / a_no,
            "max_velocity_no_fsi_ms": 1.3 - 0.2 * i, "max_velocity_fsi_ms": 1.2 - 0.2 * i,
            "flow_rate_no_fsi_m3s": 1e-6 / i, "flow_rate_fsi_m3s": 0.9e-6 / i,
            "bulk_velocity_no_fsi_ms": 1.25 - 0.2 * i, "bulk_velocity_fsi_ms": 1.1 - 0.2 * i,
            "fsi": "two-way", "pressure_reference": reference, "flow_model": "kOmegaSSTLM", "flow_regime": "steady",
            "flow_inlet_intensity": 0.01,
        })
        stages[-1].update(stage_bands(stages[-1], mesh[0] if mesh[0] == mesh[1] else None))
        d = out / f"stage-{i:02d}-pH{p:.2f}"
        d.mkdir(parents=True)
        theta = np.linspace(0.05, np.pi - 0.05, 20)
        for name, r, dp in (("no_fsi", r_no, 0.0), ("fsi", r_fsi, 100.0)):
            surface = np.column_stack([theta, 2000 * np.cos(theta) - dp * i])
            np.savetxt(d / f"surface_{name}.csv", surface, delimiter=",", header="theta,pressure_pa", comments="")
            outline = 1e-3 * r * np.column_stack([np.cos(theta[::-1]), np.sin(theta[::-1])])
            np.savetxt(d / f"profile_{name}.csv", outline, delimiter=",", header="x_m,r_m", comments="")
    res = {"scene": "synthetic", "pressure_reference": reference,
           "mesh_level": {"fluid": mesh[0], "solid": mesh[1]}, "stages": stages, "complete": True,
           "pipe_radius_mm": 1.7,
           "closure": {"pH_fsi_extrapolated": closure[0], "pH_no_fsi": closure[1]}}
    (out / "results.json").write_text(json.dumps(res))
    return out


def _texts(fig) -> str:
    parts = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        parts += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        parts += [t.get_text() for t in ax.texts]
        legend = ax.get_legend()
        if legend is not None:
            parts += [t.get_text() for t in legend.get_texts()] + [legend.get_title().get_text()]
    return "\n".join(" ".join(p.split()) for p in parts)  # a wrapped caption reads as one line


@pytest.fixture()
def figures(tmp_path):
    import matplotlib.pyplot as plt

    figs = build_figures(_synthetic_run(tmp_path / "run", mesh=("coarse", "medium")),
                         free_swelling=(np.linspace(3, 7, 9), np.linspace(1.0, 2.0, 9)))
    yield figs
    for fig in figs.values():
        plt.close(fig)


def test_all_figures_are_built(figures):
    assert set(figures) == {"free_swelling", "effective_radius", "far", "max_velocity", "flow_rate",
                            "surface_pressure", "gel_outlines"}


def test_every_line_of_an_axes_has_its_own_colour(figures):
    for stem, fig in figures.items():
        for ax in fig.axes:
            colours = [to_hex(line.get_color()) for line in ax.get_lines()]
            assert len(colours) == len(set(colours)), (stem, ax.get_title(), colours)


def test_many_stages_are_small_multiples(figures):
    for stem in ("surface_pressure", "gel_outlines"):
        panels = [ax for ax in figures[stem].axes if ax.get_visible() and ax.get_lines()]
        assert len(panels) == len(PAPER_PH), stem
        assert [ax.get_title() for ax in panels] == [f"pH {p:.2f}" for p in PAPER_PH]


def test_every_figure_names_mesh_level_and_load_transfer(figures):
    for stem, fig in figures.items():
        text = _texts(fig)
        assert "fluid coarse" in text and "gel medium" in text, (stem, text)
        assert "area-weighted mean" in text, (stem, text)
        assert "pH4" not in text and "pH5" not in text  # "pH 4.15", with a space


def test_caption_words():
    assert figure_caption({"mesh_level": {"fluid": "fine", "solid": "fine"}, "pressure_reference": "outlet"}) == (
        "mesh fine; gel loaded by the pressure above the outlet pressure, as a traction (the paper's transfer)")
    gel_only = {"mesh_level": {"fluid": "coarse", "solid": "coarse"}, "pressure_reference": "outlet",
                "stages": [{"fsi": "none"}, {"fsi": "none"}]}
    assert figure_caption(gel_only) == "mesh coarse; no fluid load on the gel (no FSI stage)"


def test_far_axis_spans_the_stages_and_paper_not_the_closure(figures):
    ax = figures["far"].axes[0]
    lo, hi = ax.get_xlim()
    assert lo < 4.15 and 5.60 < hi < 5.8
    text = _texts(figures["far"])
    assert "5.98" in text and "6.83" in text  # both closures are still named, at the right edge
    paper = [line for line in ax.get_lines() if line.get_label() == "paper"]
    np.testing.assert_allclose(paper[0].get_ydata(), [r["far_percent"] for r in paper_table()])


def test_a_closure_inside_the_axis_is_a_line(tmp_path):
    import matplotlib.pyplot as plt

    figs = build_figures(_synthetic_run(tmp_path / "run", closure=(5.2, 6.83)))
    labels = [line.get_label() for line in figs["far"].axes[0].get_lines()]
    assert "closure with FSI, extrapolated (not computed) ~ pH 5.20" in labels
    for fig in figs.values():
        plt.close(fig)


def test_a_continuation_closure_replaces_the_extrapolation(tmp_path):
    """With the coupled continuation's closure in results.json the figure shows it, and never the
    extrapolation beside it (here 0.5 pH below it, as the paper valve's 5.93 against 6.416)."""
    import matplotlib.pyplot as plt

    out = _synthetic_run(tmp_path / "run", closure=(5.93, 6.83))
    res = json.loads((out / "results.json").read_text())
    res["closure"].update({"pH_fsi": 6.416, "method_fsi_search": "coupled stages"})
    (out / "results.json").write_text(json.dumps(res))
    figs = build_figures(out)
    text = _texts(figs["far"])
    assert "closure with FSI (coupled continuation) at pH 6.42" in text
    assert "5.93" not in text and "extrapolated" not in text
    for fig in figs.values():
        plt.close(fig)


def test_a_search_without_closure_shows_no_extrapolation():
    from cosim.closure import closure_marks

    marks = closure_marks({"pH_fsi": None, "method_fsi_search": "coupled stages", "pH_fsi_extrapolated": 5.9,
                           "pH_no_fsi": 6.8})
    assert [key for key, _, _ in marks] == ["pH_no_fsi"]
    marks = closure_marks({"pH_fsi_extrapolated": 5.9, "pH_no_fsi": 6.8})
    assert [key for key, _, _ in marks] == ["pH_fsi_extrapolated", "pH_no_fsi"]
    assert "extrapolated" in marks[0][2]


def test_paper_points_are_kept(figures):
    for stem, key in (("effective_radius", "radius_fsi_mm"), ("max_velocity", "velocity_fsi")):
        lines = {line.get_label(): line for ax in figures[stem].axes for line in ax.get_lines()}
        np.testing.assert_allclose(lines["paper, FSI"].get_xdata(), PAPER_PH)
        np.testing.assert_allclose(lines["paper, FSI"].get_ydata(), [r[key] for r in paper_table()])


def test_paper_velocity_is_drawn_against_the_bulk_velocity(figures):
    """The speed figure: peak speeds in one panel, the bulk velocities beside the paper's column in the other."""
    peak, bulk = figures["max_velocity"].axes[:2]
    peak_labels = [line.get_label() for line in peak.get_lines()]
    assert not any(label.startswith("paper") for label in peak_labels)
    lines = {line.get_label(): line for line in bulk.get_lines()}
    assert {"paper, no FSI", "paper, FSI", "this work, no FSI", "this work, FSI"} <= set(lines)
    np.testing.assert_allclose(lines["this work, no FSI"].get_ydata(), [1.25 - 0.2 * i for i in range(1, 7)])
    np.testing.assert_allclose(lines["this work, FSI"].get_ydata(), [1.1 - 0.2 * i for i in range(1, 7)])
    np.testing.assert_allclose(lines["paper, no FSI"].get_ydata(), [r["velocity_no_fsi"] for r in paper_table()])
    assert "bulk velocity" in bulk.get_title()


def test_figures_are_written_as_pdf_and_png_at_200_dpi(tmp_path):
    from PIL import Image

    out = _synthetic_run(tmp_path / "run")
    written = make_figures(out)
    stems = {p.stem for p in written}
    assert stems == {"effective_radius", "far", "max_velocity", "flow_rate", "surface_pressure", "gel_outlines"}
    for stem in stems:
        pdf, png = out / "figures" / f"{stem}.pdf", out / "figures" / f"{stem}.png"
        assert pdf.read_bytes().startswith(b"%PDF") and b"/Type3" not in pdf.read_bytes()  # TrueType text
        with Image.open(png) as im:
            dpi = im.info["dpi"]
            assert min(dpi) >= 199.5, (stem, dpi)


@pytest.mark.parametrize("n", [1, 6, 8, 9, 12, 20, 21, 40])
def test_distinct_colours(n):
    colours = distinct_colours(n)
    assert len(colours) == n == len(set(colours))


def test_the_radius_figure_shades_the_measured_mesh_error_of_its_level(tmp_path):
    """The bands are the stage rows' (the runner's cosim.budget.stage_bands): inside, the accuracy study's
    largest r_FSI error against the extrapolation at the run's level (coarse: 0.95% in
    benchmarks/accuracy_vs_cost.csv); outside, the flow model's error against the 3D reference
    (benchmarks/model_reference.csv); a level the study did not measure gets no mesh band."""
    import matplotlib.pyplot as plt

    from cosim.budget import accuracy_band, mesh_band, model_band

    assert accuracy_band("coarse") == pytest.approx(0.0095, abs=5e-4)
    assert mesh_band("coarse")["radius_fsi_mm"] == accuracy_band("coarse")
    assert accuracy_band("medium") < accuracy_band("coarse") and accuracy_band("nonsense") is None
    model = model_band("kOmegaSSTLM", "steady", intensity=0.01)
    assert model is not None and model["radius_fsi_mm"] > 0 and model_band("laminar", "nonsense") is None
    figs = build_figures(_synthetic_run(tmp_path / "run"))
    ax = figs["effective_radius"].axes[0]
    outer, inner = ax.collections[:2]
    r_top = 1.12 + 0.5  # the synthetic last stage's FSI radius
    for band, rel in ((inner, accuracy_band("coarse")), (outer, model["radius_fsi_mm"])):
        ys = band.get_paths()[0].vertices[:, 1]
        assert ys.max() == pytest.approx(r_top * (1 + rel), rel=1e-9)
    texts = _texts(figs["effective_radius"])
    assert "mesh error at this level" in texts and "against the 3D reference" in texts
    assert "against the 3D reference" in _texts(figs["far"])
    for fig in figs.values():
        plt.close(fig)
    mixed = build_figures(_synthetic_run(tmp_path / "mixed", mesh=("coarse", "medium")))
    assert "mesh error at this level" not in _texts(mixed["effective_radius"])  # none measured for a mixed pair
    for fig in mixed.values():
        plt.close(fig)
