"""Accuracy against cost: mesh levels and tolerances with their error and wall time, side by side.

For chosen stages of a scene, every case reruns that stage alone (the gel is hyperelastic, so its
equilibrium at a pH does not depend on the path there) with one setting changed:

- ``both``: fluid and gel refined together (coarse, medium, fine, ...);
- ``fluid``: the fluid refined, the gel at the reference level;
- ``solid``: the gel refined, the fluid at the reference level;
- ``tolerance``: the coupling tolerance from loose to tight on the reference level.

Errors are measured against a Richardson extrapolation of the three finest ``both`` levels (with the
observed order of convergence) and against the finest level itself.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from .bridge import gel_solver
from .budget import OUTPUTS, richardson
from .devices import device_of
from .ownership import claim
from .progress import Reporter
from .runner import run_scene
from .scene import Scene, parse_scene

__all__ = ["accuracy_study", "case_scene", "figure", "table_markdown"]

def case_scene(base: Scene, pH: float, name: str, **changes: dict[str, Any]) -> Scene:
    data = base.to_dict()
    data["name"] = name
    data["stages"]["pH"] = [pH]
    data["coupling"]["reuse_stages"] = 0
    for section, values in changes.items():
        data[section].update(values)
    return parse_scene(data)


def accuracy_study(
    base: Scene,
    out: str | Path,
    *,
    stages: list[int],
    levels: list[str],
    reference_level: str = "medium",
    tolerances: list[float] = (1e-2, 1e-3, 1e-4),
    studies: tuple[str, ...] = ("both", "fluid", "solid", "tolerance"),
    split_levels: list[str] | None = None,
    reporter: Reporter | None = None,
) -> list[dict]:
    """Run the study into ``out`` (one directory per case) and return one row per case.

    ``split_levels`` (default: ``levels``) are the levels of the one-at-a-time ``fluid`` and ``solid``
    studies, so that the most expensive level can be run for ``both`` alone. ``out`` is claimed for the
    study (a marked directory, locked while it runs).
    """
    lock = claim(out, "accuracy", field="--out")
    try:
        return _run_cases(base, lock.path, stages=stages, levels=levels, reference_level=reference_level,
                          tolerances=tolerances, studies=studies, split_levels=split_levels,
                          rep=reporter or Reporter())
    finally:
        lock.release()


def _run_cases(base: Scene, out: Path, *, stages, levels, reference_level, tolerances, studies, split_levels,
               rep: Reporter) -> list[dict]:
    rows: list[dict] = []
    cases: list[tuple[str, str, str, float, int]] = []  # study, fluid level, solid level, tolerance, stage
    for st in stages:
        if "both" in studies:
            cases += [("both", lv, lv, base.coupling.tolerance, st) for lv in levels]
        split = levels if split_levels is None else split_levels
        if "fluid" in studies:
            cases += [("fluid", lv, reference_level, base.coupling.tolerance, st) for lv in split]
        if "solid" in studies:
            cases += [("solid", reference_level, lv, base.coupling.tolerance, st) for lv in split]
        if "tolerance" in studies:
            cases += [("tolerance", reference_level, reference_level, tol, st) for tol in tolerances]
    seen: dict[tuple, dict] = {}
    for study, fl, sl, tol, st in cases:
        pH = base.stages.pH[st - 1]
        key = (fl, sl, tol, st)
        if key in seen:  # the same run appears in several studies
            rows.append({**seen[key], "study": study})
            continue
        name = f"acc-s{st}-{fl}-{sl}-tol{tol:g}"
        scene = case_scene(base, pH, name, mesh={"level": fl, "fluid_level": fl, "solid_level": sl},
                            coupling={"tolerance": tol})
        rep.line(f"accuracy case {name}")
        t0 = time.perf_counter()
        outcome = run_scene(scene, out / name, resume=True, reporter=Reporter(quiet=True))
        wall = time.perf_counter() - t0
        r = outcome.results["stages"][0] if outcome.results["stages"] else {}
        dofs = gel_solver(scene, contact=False).dofs  # the case scene's gel level is sl
        row = {
            "study": study, "stage": st, "pH": pH, "fluid_level": fl, "solid_level": sl, "tolerance": tol,
            "fluid_cells": device_of(scene).fluid_cells(fl), "gel_dofs": dofs,
            "wall_time_s": r.get("wall_time_s", wall), "coupling_iterations": r.get("coupling_iterations"),
            "fluid_iterations": r.get("fluid_iterations"), "converged": r.get("converged"),
            "error": None if outcome.error is None else str(outcome.error).splitlines()[0],
            **{k: r.get(k) for k in OUTPUTS},
        }
        seen[key] = row
        rows.append(row)
        rep.line(f"  r_fsi {row['radius_fsi_mm']} mm, Q {row['flow_rate_fsi_m3s']}, {row['wall_time_s']:.1f} s")
    _add_errors(rows, levels)
    return rows


def _add_errors(rows: list[dict], levels: list[str]) -> None:
    """Relative errors against the finest 'both' level and against the Richardson extrapolation."""
    for st in sorted({r["stage"] for r in rows}):
        both = {r["fluid_level"]: r for r in rows if r["study"] == "both" and r["stage"] == st}
        finest = both.get(levels[-1])
        ext: dict[str, tuple[float | None, float | None]] = {}
        if len(levels) >= 3 and all(lv in both for lv in levels[-3:]):
            h = [1.0 / math.sqrt(both[lv]["fluid_cells"]) for lv in levels[-3:]]
            for k in OUTPUTS:
                vals = [both[lv].get(k) for lv in levels[-3:]]
                ext[k] = richardson(vals, h) if all(v is not None for v in vals) else (None, None)
        for r in rows:
            if r["stage"] != st:
                continue
            for k in OUTPUTS:
                v = r.get(k)
                ref = None if finest is None else finest.get(k)
                r[f"{k}_err_finest"] = None if v is None or not ref else abs(v - ref) / abs(ref)
                e, p = ext.get(k, (None, None))
                r[f"{k}_extrapolated"] = e
                r[f"{k}_order"] = p
                r[f"{k}_err_extrapolated"] = None if v is None or not e else abs(v - e) / abs(e)


def figure(rows: list[dict], path: str | Path) -> None:
    """Error against wall time, one curve per output, levels marked (the 'both' study)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = sorted({r["stage"] for r in rows})
    fig, axes = plt.subplots(1, len(stages), figsize=(5 * len(stages), 4), squeeze=False)
    for ax, st in zip(axes[0], stages, strict=True):
        both = [r for r in rows if r["study"] == "both" and r["stage"] == st]
        for k in OUTPUTS:
            key = f"{k}_err_extrapolated" if any(r.get(f"{k}_err_extrapolated") for r in both) else f"{k}_err_finest"
            pts = [(r["wall_time_s"], r[key], r["fluid_level"]) for r in both if r.get(key)]
            if pts:
                t, e, lv = zip(*pts, strict=True)
                ax.loglog(t, e, "o-", label=f"{k} ({'vs extrapolated' if 'extra' in key else 'vs finest'})")
                for ti, ei, li in pts:
                    ax.annotate(li, (ti, ei), fontsize=7)
        ax.set(xlabel="wall time of the stage (s)", ylabel="relative error", title=f"stage {st}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def table_markdown(rows: list[dict]) -> str:
    cols = ["study", "stage", "fluid_level", "solid_level", "tolerance", "fluid_cells", "gel_dofs", "wall_time_s",
            "coupling_iterations", "radius_fsi_mm", "radius_fsi_mm_err_extrapolated", "flow_rate_fsi_m3s",
            "flow_rate_fsi_m3s_err_extrapolated", "far", "max_velocity_fsi_ms", "drag_fsi_n"]
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            cells.append("-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
