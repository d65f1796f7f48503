"""The names a scene chooses from, as ``Literal`` types, and the one list of mesh-level names.

Each side keeps its own data per level (the fluid's block counts in ``cosim.foam.mesh``, its SIMPLE caps
in ``cosim.foam.solver``, the gel's divisions in ``solid.mesh``); ``check_levels`` proves, once at import,
that every such table has exactly these names.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, get_args

__all__ = [
    "DeviceKind",
    "LOAD_TRANSFERS",
    "MeshLevelName",
    "MESH_LEVELS",
    "FlowModel",
    "LES_MODELS",
    "RANS_MODELS",
    "FlowRegime",
    "InletKind",
    "MeshMotion",
    "FluidMesherName",
    "FsiMode",
    "PressureReference",
    "Acceleration",
    "SurrogateName",
    "CoreKind",
    "StageOutcome",
    "options",
    "check_levels",
]

MeshLevelName = Literal["coarse", "medium", "fine", "xfine"]
#: The flow model: "auto" (cosim.hydraulics.choose_model), laminar, RANS kOmegaSST, kOmegaSST with the Langtry-Menter
#: gamma-ReTheta transition model (OpenFOAM's kOmegaSSTLM), or the LES model WALE (time-averaged regime only;
#: docs/fluid.md)
FlowModel = Literal["auto", "laminar", "kOmegaSST", "kOmegaSSTLM", "WALE"]
#: The flow models that are LES (resolved in time): valid only in the time-averaged flow regime
LES_MODELS: frozenset[str] = frozenset({"WALE"})
#: The flow models with a turbulence model of their own (RANS): their inlet turbulence is part of the choice
RANS_MODELS: frozenset[str] = frozenset({"kOmegaSST", "kOmegaSSTLM"})
#: The flow regime: steady simpleFoam, or a transient pimpleFoam run whose time average loads the gel
#: (cosim.foam.averaged; docs/fluid.md)
FlowRegime = Literal["steady", "time-averaged"]
InletKind = Literal["total", "static"]
MeshMotion = Literal["regenerate", "moveMesh", "live"]
#: The fluid mesher (cosim.foam.meshers): the five-block layout, gmsh's unstructured mesh of the meridian plane,
#: or auto (the blocks where their layout is valid, unstructured where they would fold)
FluidMesherName = Literal["auto", "blocks", "unstructured"]
FsiMode = Literal["none", "one-way", "two-way", "auto"]
PressureReference = Literal["outlet", "mean", "drained"]
#: What each load transfer hands the gel, in words (the plan's reasons and the figures' captions)
LOAD_TRANSFERS: dict[str, str] = {
    "drained": "drained gel: the solvent's chemical potential follows the surface pressure (steady seepage; its "
               "uniform part changes nothing)",
    "mean": "gel loaded by the pressure above its area-weighted mean on the gel, as a traction",
    "outlet": "gel loaded by the pressure above the outlet pressure, as a traction (the paper's transfer)",
}
Acceleration = Literal["constant", "aitken", "iqn-ils", "iqn-imvj"]
#: The coupling surrogate under IQN-ILS: none, or the flow's surface pressure carried with the gel's shape,
#: composed with the gel's own response (cosim.surrogate)
SurrogateName = Literal["none", "shape-pressure"]
CoreKind = Literal["bonded", "none"]
#: The kind of valve (cosim.devices.DEVICES): a gel-coated sphere on the pipe's axis
DeviceKind = Literal["coated-sphere", "lined-pipe"]
#: How a stage ended (cosim.stage): a converged open valve, a consistent closed one, no steady state (the
#: open state's load closes the valve and the closed state's load opens it, or the gel has no equilibrium
#: under the flow's load), or a genuine solver failure.
StageOutcome = Literal["open", "closed", "no_steady_state", "failed"]


def options(choice: Any) -> tuple[str, ...]:
    """The allowed values of a ``Literal`` type, in their declared order."""
    return tuple(get_args(choice))


#: Mesh levels from coarse to fine; the one list every side's per-level table is checked against.
MESH_LEVELS: tuple[str, ...] = options(MeshLevelName)


def check_levels(side: str, table: Mapping[str, Any]) -> Mapping[str, Any]:
    """``table`` when its keys are exactly MESH_LEVELS (in order); RuntimeError naming ``side`` otherwise."""
    if tuple(table) != MESH_LEVELS:
        raise RuntimeError(f"{side} mesh levels {tuple(table)} differ from cosim.choices.MESH_LEVELS {MESH_LEVELS}")
    return table
