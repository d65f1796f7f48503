"""Mesh motion for the small interface increments of a coupling loop: OpenFOAM's ``moveMesh``.

The gel patch's points are moved with the interface and the rest of the wedge follows a
displacementLaplacian motion solve (diffusivity falling off with the distance from the gel). Each
gel point keeps its place along the profile (its segment and fraction on the polyline the mesh was
built or last moved on) and its own wedge plane: a radial displacement dr becomes (dr cos phi,
dr sin phi) at the point's angle phi about the axis, so front and back points stay on their planes.

The mesh must then still pass checkMesh and the quality bounds below; otherwise the caller
regenerates it with blockMesh (same topology, the fields are copied cell by cell either way).

The ASCII ``points``, ``faces`` and ``boundary`` files of a case this package wrote itself
(``writeFormat ascii`` in the template) are read with ``polymesh.py``, as are the result geometries.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .. import ownership
from ..errors import MeshError, SolverError
from . import polymesh
from .case import MAX_NON_ORTHOGONALITY_DEG, MAX_SKEWNESS, MeshQuality, check_owned, mesh_quality
from .foamdict import Words, write_foam_dict
from .run import log_tail, run_app

__all__ = [
    "MAX_NON_ORTHOGONALITY_DEG",
    "MAX_SKEWNESS",
    "MeshQuality",
    "read_points",
    "patch_points",
    "profile_displacement",
    "mesh_quality",
    "move_mesh",
]


def read_points(case: str | Path, time: str = "constant") -> np.ndarray:
    """The mesh points (n, 3), m, from ``<case>/<time>/polyMesh/points``."""
    return polymesh.read_points(polymesh.polymesh_file(Path(case) / time / "polyMesh", "points"))


def patch_points(case: str | Path, patch: str) -> np.ndarray:
    """Mesh point labels of a patch in OpenFOAM's patch order (first appearance over its faces).

    That is the order of a patch's values in a point field's ``boundaryField`` (PrimitivePatch::meshPoints).
    """
    mesh = Path(case) / "constant" / "polyMesh"
    n, start = polymesh.read_patch_range(polymesh.polymesh_file(mesh, "boundary"), patch)
    faces = polymesh.read_faces(polymesh.polymesh_file(mesh, "faces"))[start:start + n]
    seen: dict[int, None] = {}
    for f in faces:
        for p in f:
            seen.setdefault(p, None)
    return np.fromiter(seen, dtype=int, count=len(seen))


def profile_displacement(xyz: np.ndarray, old_profile: np.ndarray, new_profile: np.ndarray) -> np.ndarray:
    """Displacement (n, 3) of points on the surface of revolution of ``old_profile`` to that of ``new_profile``.

    Each point is projected onto the old (x, r) polyline (its nearest segment and the fraction along
    it) and sent to the same segment and fraction of the new one; the radial change is applied in the
    point's own plane through the axis. Both profiles must have the same number of points.
    """
    old = np.asarray(old_profile, dtype=float)
    new = np.asarray(new_profile, dtype=float)
    if old.shape != new.shape or old.ndim != 2 or old.shape[1] != 2 or len(old) < 2:
        raise ValueError(f"profiles must both be (n, 2) with n >= 2, got {old.shape} and {new.shape}")
    xyz = np.asarray(xyz, dtype=float)
    x, r = xyz[:, 0], np.hypot(xyz[:, 1], xyz[:, 2])
    a, d = old[:-1], np.diff(old, axis=0)  # segments a + t d
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    px = np.column_stack([x, r])
    t = np.clip(((px[:, None, :] - a[None]) * d[None]).sum(-1) / dd[None], 0.0, 1.0)  # (n_points, n_seg)
    dist = np.linalg.norm(a[None] + t[..., None] * d[None] - px[:, None, :], axis=-1)
    seg = np.argmin(dist, axis=1)
    tt = t[np.arange(len(px)), seg]
    moved = new[seg] + tt[:, None] * (new[seg + 1] - new[seg])
    delta = moved - (old[seg] + tt[:, None] * d[seg])  # a point off the polyline keeps its offset
    r_new = np.maximum(r + delta[:, 1], 0.0)
    out = np.zeros_like(xyz)
    out[:, 0] = delta[:, 0]
    safe = np.where(r > 0, r, 1.0)
    cos, sin = np.where(r > 0, xyz[:, 1] / safe, 1.0), np.where(r > 0, xyz[:, 2] / safe, 0.0)
    out[:, 1] = np.where(r > 0, r_new * cos - xyz[:, 1], 0.0)
    out[:, 2] = np.where(r > 0, r_new * sin - xyz[:, 2], 0.0)
    return out


def move_mesh(case: str | Path, old_profile: np.ndarray, new_profile: np.ndarray, *, motion_files: Path,
              timeout_s: float) -> MeshQuality:
    """Move the case's mesh (constant/polyMesh) from ``old_profile`` to ``new_profile`` with moveMesh.

    Copies the template's motion files (``motion_files``: pointDisplacement, dynamicMeshDict), writes the gel
    patch's displacements into system/gelDisplacement, runs one motion step (``moveMesh -noFunctionObjects``;
    system/motionStep, which the template's controlDict includes if present, sets endTime 1) and makes the
    moved points the case's mesh. Returns checkMesh's quality of the moved mesh; MeshError if moveMesh fails.
    """
    case = Path(case)
    check_owned(case, "move the mesh of")  # it writes and deletes inside the case: only in one cosim made
    labels = patch_points(case, "gel")
    disp = profile_displacement(read_points(case)[labels], old_profile, new_profile)
    shutil.copy2(Path(motion_files) / "pointDisplacement", case / "0" / "pointDisplacement")
    shutil.copy2(Path(motion_files) / "dynamicMeshDict", case / "constant" / "dynamicMeshDict")
    values = Words(["nonuniform", "List<vector>", len(disp), [[float(c) for c in v] for v in disp]])
    write_foam_dict(case / "system" / "gelDisplacement", {"gelDisplacement": values}, header=False)
    step = write_foam_dict(case / "system" / "motionStep", {"endTime": 1, "writeInterval": 1}, header=False)
    try:
        run_app("moveMesh", case=case, args=["-noFunctionObjects"], timeout_s=timeout_s)
    except SolverError as exc:
        raise MeshError(f"moveMesh failed in {case}: {exc}", log=exc.log) from None
    finally:
        step.unlink(missing_ok=True)
    moved = case / "1" / "polyMesh" / "points"
    if not moved.is_file():
        raise MeshError(f"moveMesh wrote no moved points in {case} (expected {moved})",
                        log=str(case / "log.moveMesh"))
    shutil.copy2(moved, case / "constant" / "polyMesh" / "points")
    ownership.remove_entry(case / "1")
    (case / "0" / "pointDisplacement").unlink(missing_ok=True)
    (case / "constant" / "dynamicMeshDict").unlink(missing_ok=True)
    log = run_app("checkMesh", case=case, timeout_s=timeout_s)
    quality = mesh_quality(log)
    if not np.isfinite(quality.max_non_orthogonality_deg):
        raise MeshError(f"checkMesh gave no quality measures for the moved mesh in {case}: {log_tail(log, 5)}",
                        log=str(log))
    return quality
