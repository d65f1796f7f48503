"""Partitioned fluid-structure co-simulation of a pH-sensitive hydrogel valve (scikit-fem + OpenFOAM)."""

from .errors import ConvergenceError, CosimError, MeshError, SceneError, SolverError
from .scene import Scene, default_scene, load_scene, parse_scene

__all__ = [
    "Scene",
    "load_scene",
    "parse_scene",
    "default_scene",
    "CosimError",
    "SceneError",
    "MeshError",
    "ConvergenceError",
    "SolverError",
]

__version__ = "0.1.0"
