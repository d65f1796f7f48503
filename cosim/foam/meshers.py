"""The fluid meshers: a registry of the ways to lay out the wedge's slab around a gel outline.

Each entry takes the outline (None: the empty pipe), the pipe and the level and returns a layout, the small
interface the case and the solver use: ``cells()``, ``gap_min`` (m), ``has_gel``, ``digest`` (equal digests:
the same cells in the same order, so fields copy cell by cell), ``write(case)``, ``make_slab(case, timeout_s)``
(the OpenFOAM steps to the slab that extrudeMesh turns into the wedge), ``mesher`` and ``reason``.

* ``blocks``: the five-block layout (cosim.foam.mesh), star-shaped outlines about the core centre;
* ``unstructured``: gmsh's mesh of the meridian plane (cosim.foam.unstructured), any simple outline;
* ``auto``: the blocks where their layout is valid, the unstructured mesh where they would fold;
* ``lining``: the five-block layout through a gel lining bonded to the pipe wall (cosim.foam.lining), whose
  outline runs from one bonded corner on the wall to the other; not part of ``auto`` (a lining's outline is
  not a sphere's).

``Mesher.outline`` normalises an outline the way its mesher reads it (the solver keeps that array: the poles
snapped to the axis, or a lining's ends to the wall).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..errors import MeshError
from .lining import lining_layout, normalise_lining
from .mesh import MeshLevel, block_layout, normalise_profile
from .unstructured import check_outline, unstructured_layout

__all__ = ["FluidLayout", "Mesher", "MESHERS", "fluid_layout", "outline_objection", "switch_layout", "expected_mesher",
           "mesher_outline"]


class FluidLayout(Protocol):
    """What the case and the solver need from a mesher's layout."""

    mesher: str
    reason: str

    @property
    def gap_min(self) -> float: ...

    @property
    def has_gel(self) -> bool: ...

    @property
    def digest(self) -> str: ...

    def cells(self) -> int: ...

    def write(self, case, *, thickness: float = ...) -> None: ...

    def make_slab(self, case, *, timeout_s: float) -> list[str]: ...


def _blocks(profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
            level: MeshLevel) -> FluidLayout:
    prof = None if profile is None else normalise_profile(profile, pipe_radius)
    return block_layout(prof, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream, level=level)


def _unstructured(profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
                  level: MeshLevel) -> FluidLayout:
    return unstructured_layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                               level=level)


def _auto(profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
          level: MeshLevel) -> FluidLayout:
    """The blocks when their layout takes the outline; else the unstructured mesh, with the blocks' objection
    as its reason."""
    geometry = dict(pipe_radius=pipe_radius, upstream=upstream, downstream=downstream, level=level)
    try:
        layout = _blocks(profile, **geometry)
    except MeshError as exc:
        return switch_layout(profile, why=str(exc), **geometry)
    layout.reason = "fluid_mesher = 'auto': the block layout takes this outline"
    return layout


def switch_layout(profile: np.ndarray | None, *, why: str, pipe_radius: float, upstream: float, downstream: float,
                  level: MeshLevel) -> FluidLayout:
    """The unstructured layout that ``auto`` switches to where the blocks fail (``why``: their failure)."""
    reason = f"fluid_mesher = 'auto': unstructured, the blocks would fold ({why})"
    return unstructured_layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                               level=level, reason=reason)


def _lining(profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
            level: MeshLevel) -> FluidLayout:
    return lining_layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream, level=level)


def _check_outline(profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float,
                   level: MeshLevel) -> None:
    check_outline(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream)


def _axis_outline(profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float) -> np.ndarray:
    return check_outline(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream)


def _wall_outline(profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float) -> np.ndarray:
    return normalise_lining(profile, pipe_radius)


@dataclass(frozen=True)
class Mesher:
    """A registry entry: the layout function, the cheap check of an outline (no OpenFOAM, no meshing) and the
    outline as the mesher reads it (default: a gel from pole to pole on the axis, cosim.foam.unstructured)."""

    layout: Callable[..., FluidLayout]
    check: Callable[..., object]
    outline: Callable[..., np.ndarray] = _axis_outline


#: The fluid meshers by name (the scene's ``mesh.fluid_mesher``); ``auto`` takes what the unstructured one takes
MESHERS: dict[str, Mesher] = {
    "auto": Mesher(_auto, _check_outline),
    "blocks": Mesher(_blocks, _blocks),
    "unstructured": Mesher(_unstructured, _check_outline),
    "lining": Mesher(_lining, _lining, outline=_wall_outline),
}


def _entry(mesher: str) -> Mesher:
    if mesher not in MESHERS:
        raise MeshError(f"unknown fluid mesher {mesher!r}; use one of {', '.join(MESHERS)}")
    return MESHERS[mesher]


def fluid_layout(mesher: str, profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
                 level: MeshLevel) -> FluidLayout:
    """The layout of ``mesher`` (a MESHERS name) around ``profile`` (m); MeshError when it cannot mesh it."""
    return _entry(mesher).layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                                 level=level)


def mesher_outline(mesher: str, profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float
                   ) -> np.ndarray:
    """``profile`` (m) as ``mesher`` reads it: a float (n, 2) array with its ends snapped (poles on the axis, a
    lining's bonded corners on the wall); MeshError naming what is wrong."""
    return _entry(mesher).outline(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream)


def outline_objection(mesher: str, profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float,
                      level: MeshLevel) -> str | None:
    """Why ``mesher`` cannot mesh ``profile`` (found without OpenFOAM and without meshing), None when it can."""
    try:
        _entry(mesher).check(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream, level=level)
    except MeshError as exc:
        return str(exc)
    return None


def expected_mesher(mesher: str, profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float,
                    level: MeshLevel) -> tuple[str, str]:
    """(the mesher that will mesh ``profile``, why), decided without meshing: for ``auto`` the blocks when their
    layout takes the outline, else the unstructured mesh (a block mesh that fails checkMesh also switches)."""
    if mesher != "auto":
        return mesher, f"fluid_mesher = {mesher!r} (set by the scene)"
    why = outline_objection("blocks", profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                            level=level)
    if why is None:
        return "blocks", ("fluid_mesher auto -> blocks: the block layout takes this outline (an iterate it would "
                          "fold, or a block mesh failing checkMesh, is meshed unstructured; the results say which ran)")
    return "unstructured", f"fluid_mesher auto -> unstructured: the blocks would fold ({why})"
