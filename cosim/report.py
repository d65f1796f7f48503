"""Figures and the paper comparison from a finished (or partial) run directory.

Reads only what the runner wrote (results.json, per-stage profile and surface CSVs), so it can be
rerun at any time: ``cosim report OUT`` or ``python -m cosim.report OUT``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

__all__ = [
    "paper_table",
    "make_figures",
    "paper_comparison_markdown",
    "closure_estimate",
    "write_pvd",
    "export_fluid_vtu",
    "render_stage",
]

_PAPER_CSV = """stage,pH,radius_no_fsi_mm,radius_fsi_mm,velocity_no_fsi,velocity_fsi,far_percent
1,4.15,1.100,1.125,1.30,1.15,3.3
2,4.55,1.200,1.235,1.25,1.05,5.9
3,4.80,1.300,1.335,1.05,0.80,7.7
4,5.05,1.400,1.450,0.80,0.55,15.3
5,5.30,1.500,1.554,0.50,0.25,25.8
6,5.60,1.600,1.647,0.20,0.00,46.2
"""


def paper_table() -> list[dict]:
    """The source paper's Table 1 (velocities are maximum flow speeds, m/s)."""
    rows = list(csv.DictReader(_PAPER_CSV.splitlines()))
    return [{k: float(v) for k, v in r.items()} for r in rows]


def closure_estimate(pH: list[float], radius_mm: list[float | None], pipe_radius_mm: float) -> float | None:
    """pH where the effective radius would reach the pipe, extrapolating the gap of the last two stages linearly.

    The paper extrapolates FAR -> 1 from its last stages (about pH 6.18 with FSI); this is the same kind of
    estimate, and only that: the real closure needs the coupled solve up to the wall (for the gel alone the
    runner finds it by bisection). Returns the pH of the first closed stage if one is closed, None when the
    gap does not narrow or fewer than two stages have a radius.
    """
    pts = [(p, r) for p, r in zip(pH, radius_mm, strict=True) if r is not None]
    for p, r in pts:
        if r >= pipe_radius_mm:
            return float(p)
    if len(pts) < 2:
        return None
    (p1, r1), (p2, r2) = pts[-2:]
    g1, g2 = pipe_radius_mm - r1, pipe_radius_mm - r2
    if not g2 < g1 or p2 == p1:
        return None
    return float(p2 + g2 * (p2 - p1) / (g1 - g2))


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection (.pvd) of (time, relative file) entries: a series to step through."""
    rows = "\n".join(f'    <DataSet timestep="{t:.10g}" part="0" file="{f}"/>' for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
            f"{rows}\n  </Collection>\n</VTKFile>\n")
    Path(path).write_text(text)


def _latest_fluid_mesh(case: Path):
    import pyvista as pv

    reader = pv.OpenFOAMReader(str(case / "case.foam"))
    times = reader.time_values
    if times:
        reader.set_active_time_value(times[-1])
    return reader.read()["internalMesh"]


def export_fluid_vtu(case: str | Path, path: str | Path) -> None:
    """The fluid's last iterate (U, p, k, omega on the wedge) as one .vtu file for ParaView."""
    case = Path(case)
    if not (case / "case.foam").exists():
        (case / "case.foam").touch()
    _latest_fluid_mesh(case).cast_to_unstructured_grid().save(str(path))


def render_stage(stage_dir: str | Path, png: str | Path) -> Path | None:
    """Off-screen picture of one stage: flow speed around the deformed gel, mirrored about the axis."""
    import pyvista as pv

    stage_dir = Path(stage_dir)
    case = stage_dir / "fluid"
    gel_file = next((stage_dir / n for n in ("gel_fsi.vtu", "gel_no_fsi.vtu") if (stage_dir / n).exists()), None)
    if not (case / "case.foam").exists() and not case.is_dir():
        return None
    if not (case / "case.foam").exists():
        (case / "case.foam").touch()
    fluid = _latest_fluid_mesh(case)
    fluid["speed (m/s)"] = np.linalg.norm(fluid.cell_data["U"], axis=1)
    fluid = fluid.scale(1e3)  # mm
    mirror = fluid.reflect((0, 1, 0), point=(0, 0, 0))
    plotter = pv.Plotter(off_screen=True, window_size=(1400, 520))
    for part in (fluid, mirror):
        plotter.add_mesh(part, scalars="speed (m/s)", cmap="viridis", show_scalar_bar=part is fluid)
    if gel_file is not None:
        gel = pv.read(str(gel_file))
        pts = np.asarray(gel.points, dtype=float).copy()
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        gel.points = pts * 1e3
        plotter.add_mesh(gel, color="tomato", show_edges=True)
        plotter.add_mesh(gel.reflect((0, 1, 0), point=(0, 0, 0)), color="tomato", show_edges=True)
    plotter.view_xy()
    plotter.camera.zoom(2.4)
    plotter.add_text(f"{stage_dir.name}: flow speed and deformed gel (mm)", font_size=10)
    plotter.screenshot(str(png))
    plotter.close()
    return Path(png)


def _load(out: Path) -> dict:
    return json.loads((Path(out) / "results.json").read_text())


def _stage_dirs(out: Path) -> list[Path]:
    return sorted(p for p in Path(out).glob("stage-*") if p.is_dir())


def make_figures(out: str | Path, figdir: str | Path | None = None, *, free_swelling=None) -> list[Path]:
    """Write the study's PNG figures into ``figdir`` (default OUT/figures); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    figdir = Path(figdir) if figdir else out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    res = _load(out)
    st = res["stages"]
    paper = paper_table()
    pH = [s["pH"] for s in st]
    written: list[Path] = []

    def has(key):
        return any(s.get(key) is not None for s in st)

    def save(fig, name):
        path = figdir / name
        fig.tight_layout()
        fig.savefig(path, dpi=130)
        plt.close(fig)
        written.append(path)

    if free_swelling is not None:
        ph_grid, radius_grid = free_swelling
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(ph_grid, radius_grid, "-", label="free swelling (no core)")
        ax.plot(pH, [s["radius_no_fsi_mm"] for s in st], "o", label="bonded shell (FE), stages")
        ax.plot([r["pH"] for r in paper], [r["radius_no_fsi_mm"] for r in paper], "kx", label="paper, no FSI")
        if res.get("pipe_radius_mm"):
            ax.axhline(res["pipe_radius_mm"], color="k", lw=1.5, label="pipe wall")
        ax.set(xlabel="pH", ylabel="gel outer radius (mm)", title="Free swelling of the gel")
        ax.grid(alpha=0.3)
        ax.legend()
        save(fig, "free_swelling.png")

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(pH, [s["radius_no_fsi_mm"] for s in st], "o-", label="this work, no FSI")
    if has("radius_fsi_mm"):
        ax.plot(pH, [s["radius_fsi_mm"] for s in st], "s-", label=f"this work, FSI ({res['pressure_reference']} ref.)")
    ax.plot([r["pH"] for r in paper], [r["radius_no_fsi_mm"] for r in paper], "k--x", label="paper, no FSI")
    ax.plot([r["pH"] for r in paper], [r["radius_fsi_mm"] for r in paper], "k:+", label="paper, FSI")
    ax.set(xlabel="pH", ylabel="effective radius (mm)", title="Effective gel radius")
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, "effective_radius.png")

    if not has("far"):
        return written
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(pH, [None if s["far"] is None else 100 * s["far"] for s in st], "s-", label="this work")
    ax.plot([r["pH"] for r in paper], [r["far_percent"] for r in paper], "k--x", label="paper")
    closure = res.get("closure", {})
    if closure.get("pH_fsi_extrapolated"):
        ax.axvline(closure["pH_fsi_extrapolated"], color="C1", ls=":",
                   label=f"closure with FSI ~ pH {closure['pH_fsi_extrapolated']:.2f}")
    if closure.get("pH_no_fsi"):
        ax.axvline(closure["pH_no_fsi"], color="C0", ls=":", label=f"closure without FSI pH {closure['pH_no_fsi']:.2f}")
    ax.set(xlabel="pH", ylabel="FAR (%)", title="Flow-area reduction by FSI")
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, "far.png")

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(pH, [s["max_velocity_no_fsi_ms"] for s in st], "o-", label="this work, no FSI")
    ax.plot(pH, [s["max_velocity_fsi_ms"] for s in st], "s-", label="this work, FSI")
    ax.plot([r["pH"] for r in paper], [r["velocity_no_fsi"] for r in paper], "k--x", label="paper, no FSI")
    ax.plot([r["pH"] for r in paper], [r["velocity_fsi"] for r in paper], "k:+", label="paper, FSI")
    ax.set(xlabel="pH", ylabel="maximum speed (m/s)", title="Maximum flow speed")
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, "max_velocity.png")

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(pH, [_ml_min(s["flow_rate_no_fsi_m3s"]) for s in st], "o-", label="no FSI (rigid swollen gel)")
    ax.plot(pH, [_ml_min(s["flow_rate_fsi_m3s"]) for s in st], "s-", label="with FSI")
    ax.set(xlabel="pH", ylabel="flow rate (ml/min)", title="Valve characteristic: flow rate against pH")
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, "flow_rate.png")

    dirs = _stage_dirs(out)
    fig, ax = plt.subplots(figsize=(7, 4))
    for d in dirs:
        for name, ls in (("surface_no_fsi.csv", "--"), ("surface_fsi.csv", "-")):
            f = d / name
            if f.exists():
                data = np.genfromtxt(f, delimiter=",", names=True)
                if data.size:
                    ax.plot(np.degrees(data["theta"]), data["pressure_pa"], ls,
                            label=f"{d.name.split('-')[-1]} {'FSI' if ls == '-' else 'no FSI'}")
    if not ax.lines:
        plt.close(fig)
        return written
    ax.set(xlabel="polar angle from the downstream pole (deg)", ylabel="static pressure (Pa, gauge)",
           title="Pressure along the gel surface")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    save(fig, "surface_pressure.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    pipe = res.get("pipe_radius_mm")
    for i, d in enumerate(dirs):
        for name, ls in (("profile_no_fsi.csv", "--"), ("profile_fsi.csv", "-")):
            f = d / name
            if f.exists():
                xy = np.genfromtxt(f, delimiter=",", skip_header=1) * 1e3
                ax.plot(xy[:, 0], xy[:, 1], ls, color=f"C{i}", label=d.name.split("-")[-1] if ls == "-" else None)
    if pipe:
        ax.axhline(pipe, color="k", lw=2)
    ax.set_aspect("equal")
    ax.set(xlabel="x (mm, flow ->)", ylabel="r (mm)", title="Gel outlines (dashed: no FSI, solid: FSI)")
    ax.legend(fontsize=7)
    save(fig, "gel_outlines.png")
    gel_series = []
    for stage, d in zip(st, dirs, strict=False):
        name = next((n for n in ("gel_fsi.vtu", "gel_no_fsi.vtu") if (d / n).exists()), None)
        if name:
            gel_series.append((stage["pH"], f"{d.name}/{name}"))
    if gel_series:
        write_pvd(out / "gel_stages.pvd", gel_series)
    fluid_series = [(s["pH"], f"{d.name}/fluid_final.vtu") for s, d in zip(st, dirs, strict=False)
                    if (d / "fluid_final.vtu").exists()]
    if fluid_series:
        write_pvd(out / "fluid_stages.pvd", fluid_series)
    last = [d for d in dirs if (d / "fluid").is_dir()]
    if last:
        try:
            pic = render_stage(last[-1], figdir / "flow_and_gel.png")
            if pic:
                written.append(pic)
        except Exception:  # a rendering problem (no OpenGL) never costs the results
            pass
    return written


def _ml_min(q):
    return None if q is None else q * 6e7


def _f(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def paper_comparison_markdown(runs: dict[str, dict]) -> str:
    """Markdown table: the paper's Table 1 beside this work's results (one column group per run)."""
    paper = paper_table()
    lines = []
    header = "| pH | paper r no-FSI | paper r FSI | paper FAR % | paper Umax no/FSI |"
    sep = "| --- | --- | --- | --- | --- |"
    for label in runs:
        header += f" {label}: r no-FSI | r FSI | FAR % | Umax no/FSI |"
        sep += " --- | --- | --- | --- |"
    lines += [header, sep]
    for i, p in enumerate(paper):
        line = (f"| {p['pH']:.2f} | {p['radius_no_fsi_mm']:.3f} | {p['radius_fsi_mm']:.3f} | {p['far_percent']:.1f} "
                f"| {p['velocity_no_fsi']:.2f} / {p['velocity_fsi']:.2f} |")
        for res in runs.values():
            s = res["stages"][i] if i < len(res["stages"]) else {}
            far = s.get("far")
            line += (f" {_f(s.get('radius_no_fsi_mm'), '.3f')} | {_f(s.get('radius_fsi_mm'), '.3f')} | "
                     f"{_f(None if far is None else 100 * far, '.1f')} | {_f(s.get('max_velocity_no_fsi_ms'), '.2f')}"
                     f" / {_f(s.get('max_velocity_fsi_ms'), '.2f')} |")
        lines.append(line)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="cosim-report")
    ap.add_argument("out")
    args = ap.parse_args(argv)
    for p in make_figures(args.out):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
