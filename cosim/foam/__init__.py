"""The fluid side: OpenFOAM simpleFoam on an axisymmetric wedge around the gel (docs/theory.md §5).

``FluidSolver(case_dir, ...).solve(profile)`` meshes the pipe around an (x, r) gel profile with a
structured blockMesh (``cosim.foam.mesh``), runs simpleFoam from the ``foam_templates`` case and
returns a ``FlowResult`` with the flow rate, the forces and the per-face loads on the gel.
"""

from .case import CASE_KIND, FoamCase, check_mesh
from .mesh import MESH_LEVELS, MeshLevel, block_layout, sphere_profile
from .results import GelSurface
from .run import FoamInstall, find_openfoam, run_app
from .solver import FlowResult, FluidSolver, flow_result

__all__ = [
    "CASE_KIND",
    "FluidSolver",
    "FlowResult",
    "GelSurface",
    "sphere_profile",
    "find_openfoam",
    "FoamInstall",
    "run_app",
    "check_mesh",
    "FoamCase",
    "flow_result",
    "block_layout",
    "MeshLevel",
    "MESH_LEVELS",
]
