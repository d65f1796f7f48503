"""Parameter sweeps on Dask: a scene with parameter grids becomes one task per scene.

The pH stages of one scene are a continuation chain (each stage starts from the previous one's gel
state), so a scene is one task; scenes are independent and run in parallel. A local Dask cluster sized
by ``jobs`` runs them by default; ``scheduler`` sends the same tasks to an existing Dask distributed
cluster (for a batch system, start one with dask-jobqueue, see docs/scale_out.md). Every scene writes its
own resumable output directory, so a resumed sweep skips finished stages.

Sweep file (TOML)::

    [sweep]
    name = "ph-by-pressure"
    scene = "base.toml"              # optional; default: the paper's valve
    [grid]                           # one scene per combination of these values
    "fluid.inlet_pressure_pa" = [1000.0, 2000.0]
    [set]                            # fixed changes for every scene
    "mesh.level" = "coarse"
    "stages.pH" = [4.15, 4.8, 5.6]   # the chain every scene runs
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import casedir
from .errors import SceneError
from .ownership import claim
from .scene import Scene, check_name, default_scene, load_scene, parse_scene

__all__ = ["Sweep", "load_sweep", "parse_sweep", "run_sweep"]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the scenes it expands to and the grid values of each."""

    name: str
    scenes: tuple[Scene, ...]
    values: tuple[dict[str, Any], ...]
    grid_keys: tuple[str, ...]


def _apply(data: dict, dotted: str, value: Any, where: str) -> None:
    section, _, key = dotted.partition(".")
    if not key or section not in data or not isinstance(data[section], dict):
        raise SceneError(where, f"'{dotted}' is not a 'section.key' of a scene")
    data[section][key] = value


def parse_sweep(raw: dict, base_dir: Path | None = None) -> Sweep:
    """Validate sweep data; every expanded scene is validated like a scene file (errors name the field)."""
    for key in raw:
        if key not in ("sweep", "grid", "set"):
            raise SceneError(key, f"unknown section '{key}' in a sweep file; allowed: sweep, grid, set")
    head = raw.get("sweep", {})
    if not isinstance(head, dict):
        raise SceneError("sweep", "expected a table [sweep]")
    for key in head:
        if key not in ("name", "scene"):
            raise SceneError(f"sweep.{key}", f"unknown key '{key}' in [sweep]; allowed: name, scene")
    name = head.get("name", "sweep")
    check_name("sweep.name", name)
    if len(name) > 60:  # its scenes are named <name>-000, ...
        raise SceneError("sweep.name", f"at most 60 characters, got {len(name)}")
    if "scene" in head:
        path = Path(head["scene"])
        base = load_scene(path if path.is_absolute() or base_dir is None else base_dir / path)
    else:
        base = default_scene()
    grid = raw.get("grid", {})
    fixed = raw.get("set", {})
    if not isinstance(grid, dict) or not isinstance(fixed, dict):
        raise SceneError("grid", "expected tables [grid] and [set]")
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise SceneError(f"grid.{k}", f"expected a non-empty list of values, got {v!r}")
    keys = tuple(grid)
    scenes, values = [], []
    for i, combo in enumerate(itertools.product(*(grid[k] for k in keys))):
        data = base.to_dict()
        for k, v in fixed.items():
            _apply(data, k, v, f"set.{k}")
        for k, v in zip(keys, combo, strict=True):
            _apply(data, k, v, f"grid.{k}")
        data["name"] = f"{name}-{i:03d}"
        try:
            scenes.append(parse_scene(data))
        except SceneError as exc:
            raise SceneError(f"grid combination {i} ({dict(zip(keys, combo, strict=True))})", str(exc)) from None
        values.append(dict(zip(keys, combo, strict=True)))
    return Sweep(name=name, scenes=tuple(scenes), values=tuple(values), grid_keys=keys)


def load_sweep(path: str | Path) -> Sweep:
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError("sweep", f"file not found: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("sweep", f"{p} is not valid TOML: {exc}") from None
    return parse_sweep(raw, p.parent)


def _run_one(scene_data: dict, out: str, resume: bool) -> dict:
    """One task: run a scene (all its stages, in order) into its own directory. Runs on a Dask worker."""
    from .runner import run_scene

    scene = parse_scene(scene_data)
    outcome = run_scene(scene, out, resume=resume)
    return {"results": outcome.results, "reused": outcome.reused_stages,
            "error": None if outcome.error is None else str(outcome.error)}


def run_sweep(sweep: Sweep, out: str | Path, *, jobs: int = 1, scheduler: str | None = None,
              resume: bool = True, progress=None) -> list[dict]:
    """Run all scenes of ``sweep`` into OUT/<scene name>/ and write OUT/sweep_summary.csv (+ figure).

    OUT is claimed for the sweep (a marked directory, locked while the sweep runs).
    """
    lock = claim(out, "sweep", field="--out")
    try:
        return _run_sweep_locked(sweep, lock.path, jobs=jobs, scheduler=scheduler, resume=resume, progress=progress)
    finally:
        lock.release()


def _run_sweep_locked(sweep: Sweep, out: Path, *, jobs: int, scheduler: str | None, resume: bool, progress
                      ) -> list[dict]:
    import dask

    tasks = [dask.delayed(_run_one, pure=False)(s.to_dict(), str(out / s.name), resume) for s in sweep.scenes]
    if scheduler:
        from distributed import Client

        with Client(scheduler) as client:
            outcomes = client.gather(client.compute(tasks))
    elif jobs > 1:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            outcomes = client.gather(client.compute(tasks))
    else:
        outcomes = dask.compute(*tasks, scheduler="synchronous")
    rows = []
    for scene, vals, oc in zip(sweep.scenes, sweep.values, outcomes, strict=True):
        for st in oc["results"]["stages"]:
            rows.append({"scene": scene.name, **vals, **st, "error": oc["error"]})
        if progress:
            progress(f"{scene.name}: {len(oc['results']['stages'])} stage(s), {oc['reused']} reused"
                     + (f", error: {oc['error']}" if oc["error"] else ""))
    _write_summary(out, sweep, rows)
    return rows


def _write_summary(out: Path, sweep: Sweep, rows: list[dict]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r[k]) for k in fields})
    casedir.atomic_write_text(out / "sweep_summary.csv", buf.getvalue())
    casedir.atomic_write_text(out / "sweep_summary.json", json.dumps(rows, indent=2, allow_nan=False))
    try:
        _figure(out, sweep, rows)
    except Exception:  # a figure never costs the results
        pass


def _figure(out: Path, sweep: Sweep, rows: list[dict]) -> None:
    """sweep.pdf and sweep.png: flow rate (or, for gel-only scenes, the gel radius) against pH, one colour a scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import PNG_DPI, distinct_colours, figure_caption

    captions = [figure_caption({"mesh_level": {"fluid": s.mesh.fluid, "solid": s.mesh.solid},
                                "pressure_reference": s.effects.pressure_reference,
                                "stages": [r for r in rows if r["scene"] == s.name]}) for s in sweep.scenes]
    common = captions[0] if len(set(captions)) == 1 else None
    series = {"flow": [], "radius": []}
    for scene, vals, caption in zip(sweep.scenes, sweep.values, captions, strict=True):
        mine = [r for r in rows if r["scene"] == scene.name]
        q = [r.get("flow_rate_fsi_m3s") if r.get("flow_rate_fsi_m3s") is not None else r.get("flow_rate_no_fsi_m3s")
             for r in mine]
        label = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in vals.items()) or scene.name
        if common is None:
            label += f" ({caption})"
        if any(v is not None for v in q):
            series["flow"].append((label, [r["pH"] for r in mine], [None if v is None else v * 6e7 for v in q]))
        else:
            series["radius"].append((label, [r["pH"] for r in mine], [r.get("radius_no_fsi_mm") for r in mine]))
    panels = [(k, v) for k, v in series.items() if v]
    if not panels:
        return
    labels = [label for _, lines in panels for label, _, _ in lines]
    colours = dict(zip(labels, distinct_colours(len(labels)), strict=True))
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False, layout="constrained")
    for ax, (kind, lines) in zip(axes[0], panels, strict=True):
        for label, x, y in lines:
            ax.plot(x, y, "o-", color=colours[label], label=label)
        ax.set(xlabel="pH", ylabel="flow rate (ml/min)" if kind == "flow" else "gel radius (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"sweep '{sweep.name}'" + (f"\n{common}" if common else ""), fontsize=9)
    with matplotlib.rc_context({"pdf.fonttype": 42}):
        for suffix in (".pdf", ".png"):
            fig.savefig(out / f"sweep{suffix}", dpi=PNG_DPI)
    plt.close(fig)
