"""Viewer files: ParaView collections (.pvd) and the fluid's last iterate as one .vtu file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from . import casedir

__all__ = ["write_pvd", "export_fluid_vtu", "latest_fluid_mesh"]


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection (.pvd) of (time, relative file) entries: a series to step through."""
    rows = "\n".join(f'    <DataSet timestep="{t:.10g}" part="0" file="{f}"/>' for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
            f"{rows}\n  </Collection>\n</VTKFile>\n")
    casedir.atomic_write_text(Path(path), text)


def latest_fluid_mesh(case: str | Path) -> Any:
    """The internal mesh of an OpenFOAM case at its last time, with its fields (a pyvista grid)."""
    import pyvista as pv

    case = Path(case)
    if not (case / "case.foam").exists():
        (case / "case.foam").touch()
    reader = pv.OpenFOAMReader(str(case / "case.foam"))
    times = reader.time_values
    if times:
        reader.set_active_time_value(times[-1])
    return reader.read()["internalMesh"]


def export_fluid_vtu(case: str | Path, path: str | Path) -> None:
    """The fluid's last iterate (U, p, k, omega on the wedge) as one .vtu file for ParaView."""
    latest_fluid_mesh(case).cast_to_unstructured_grid().save(str(path))
