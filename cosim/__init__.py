"""Partitioned fluid-structure co-simulation of a pH-sensitive hydrogel valve (scikit-fem + OpenFOAM)."""

from importlib import metadata as _metadata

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

try:
    __version__ = _metadata.version("hydrogel-cosim")  # written once, in pyproject.toml
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
