"""Float64 patch geometry from a case's ASCII polyMesh (``points``, ``faces``, ``boundary``; ``.gz`` too).

Face centres and area vectors are computed as OpenFOAM computes them (primitiveMeshFaceCentresAndAreas:
a triangle fan about the point average, centre weighted by the triangles' areas), so they match the
solver's own ``Cf`` and ``Sf`` to round-off, where pyvista's reader gives float32 geometry.

Which polyMesh belongs to the fields of a time directory follows OpenFOAM's ``findInstance``: the
latest time directory at or before that time holding ``polyMesh/<file>``, else ``constant``.
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError

__all__ = [
    "PatchGeometry",
    "polymesh_file",
    "mesh_instance",
    "read_points",
    "read_faces",
    "read_patch_range",
    "face_centres_and_areas",
    "patch_geometry",
]

_HEADER = re.compile(r"FoamFile\s*\{.*?\}", re.S)
_TIME_DIR = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _file(folder: Path, name: str) -> Path | None:
    for cand in (folder / name, folder / f"{name}.gz"):
        if cand.is_file():
            return cand
    return None


def polymesh_file(folder: str | Path, name: str) -> Path:
    """``<folder>/<name>`` or ``<folder>/<name>.gz``; raises MeshError if neither exists."""
    found = _file(Path(folder), name)
    if found is None:
        raise MeshError(f"no {name} (or {name}.gz) in {folder}")
    return found


def mesh_instance(case: str | Path, name: str, time: float | None = None) -> Path:
    """The ``polyMesh/<name>`` file (plain or ``.gz``) that the fields at ``time`` belong to.

    ``time=None`` means the latest time directory. Raises MeshError if neither a time directory nor
    ``constant`` holds the file.
    """
    case = Path(case)
    times = sorted(
        (float(d.name), d) for d in case.iterdir() if d.is_dir() and _TIME_DIR.match(d.name)
    ) if case.is_dir() else []
    for t, d in reversed(times):
        if time is not None and t > time * (1 + 1e-12) + 1e-12:
            continue
        found = _file(d / "polyMesh", name)
        if found is not None:
            return found
    found = _file(case / "constant" / "polyMesh", name)
    if found is None:
        raise MeshError(f"{case}: no polyMesh/{name} in constant or in a time directory")
    return found


def _body(path: Path) -> str:
    try:
        text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    except (OSError, EOFError, gzip.BadGzipFile, UnicodeDecodeError) as exc:
        raise MeshError(f"cannot read {path}: {exc}") from None
    m = _HEADER.search(text)
    if m and re.search(r"\bformat\s+binary\s*;", m.group(0)):
        raise MeshError(f"{path}: binary polyMesh files are not read (the template writes ascii)")
    text = text[m.end():] if m else text
    return re.sub(r"//.*", "", text)


def _list_body(path: Path) -> tuple[int, str]:
    body = _body(path)
    m = re.search(r"(\d+)\s*\(", body)
    if not m:
        raise MeshError(f"{path}: no list found")
    return int(m.group(1)), body[m.end():body.rindex(")")]


def read_points(path: str | Path) -> np.ndarray:
    """A ``points`` file as a float64 (n, 3) array, m."""
    path = Path(path)
    n, inner = _list_body(path)
    values = np.array(inner.replace("(", " ").replace(")", " ").split(), dtype=np.float64)
    if values.size != 3 * n:
        raise MeshError(f"{path}: expected {n} points, read {values.size / 3:g}")
    return values.reshape(n, 3)


def read_faces(path: str | Path) -> list[list[int]]:
    """A ``faces`` file (faceList, ascii) as lists of point labels."""
    path = Path(path)
    n, inner = _list_body(path)
    faces = [[int(v) for v in m.group(1).split()] for m in re.finditer(r"\d+\s*\(([^()]*)\)", inner)]
    if len(faces) != n:
        raise MeshError(f"{path}: expected {n} faces, read {len(faces)}")
    return faces


def read_patch_range(path: str | Path, patch: str) -> tuple[int, int]:
    """(nFaces, startFace) of a patch in a ``boundary`` file."""
    path = Path(path)
    body = _body(path)
    m = re.search(rf"(?<![\w.]){re.escape(patch)}\s*\{{([^}}]*)\}}", body)
    if not m:
        raise MeshError(f"{path}: no patch '{patch}'")
    n = re.search(r"\bnFaces\s+(\d+)", m.group(1))
    s = re.search(r"\bstartFace\s+(\d+)", m.group(1))
    if not (n and s):
        raise MeshError(f"{path}: patch '{patch}' lacks nFaces or startFace")
    return int(n.group(1)), int(s.group(1))


@dataclass(frozen=True)
class PatchGeometry:
    """Face centres (n, 3), m, and area vectors (n, 3), m^2, out of the domain, in the patch's face order."""

    centre: np.ndarray
    area_vector: np.ndarray

    @property
    def area(self) -> np.ndarray:
        return np.linalg.norm(self.area_vector, axis=1)

    @property
    def normal(self) -> np.ndarray:
        a = self.area
        return self.area_vector / np.where(a > 0, a, 1.0)[:, None]


def face_centres_and_areas(points: np.ndarray, faces: list[list[int]]) -> PatchGeometry:
    """OpenFOAM's face centres and area vectors, vectorised over the faces of each size."""
    n = len(faces)
    centre = np.zeros((n, 3))
    area = np.zeros((n, 3))
    sizes = np.fromiter((len(f) for f in faces), dtype=int, count=n)
    for k in np.unique(sizes):
        sel = np.flatnonzero(sizes == k)
        p = points[np.array([faces[i] for i in sel], dtype=int)]  # (m, k, 3)
        if k == 3:
            centre[sel] = p.mean(axis=1)
            area[sel] = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
            continue
        mid = p.mean(axis=1, keepdims=True)
        nxt = np.roll(p, -1, axis=1)
        tri_n = np.cross(nxt - p, mid - p)  # twice the triangles' area vectors
        tri_a = np.linalg.norm(tri_n, axis=2)
        tri_c = p + nxt + mid  # three times the triangles' centroids
        sum_a = tri_a.sum(axis=1)
        ok = sum_a > 1e-300
        centre[sel] = np.where(ok[:, None], (tri_a[..., None] * tri_c).sum(axis=1)
                               / (3 * np.where(ok, sum_a, 1.0)[:, None]), mid[:, 0])
        area[sel] = np.where(ok[:, None], 0.5 * tri_n.sum(axis=1), 0.0)
    return PatchGeometry(centre=centre, area_vector=area)


def patch_geometry(case: str | Path, patch: str, time: float | None = None) -> PatchGeometry:
    """Float64 centres and area vectors of a patch's faces in the polyMesh the fields at ``time`` belong to."""
    n, start = read_patch_range(mesh_instance(case, "boundary", time), patch)
    faces = read_faces(mesh_instance(case, "faces", time))[start:start + n]
    if len(faces) != n:
        raise MeshError(f"{case}: patch '{patch}' faces {start}..{start + n} beyond the faces list")
    return face_centres_and_areas(read_points(mesh_instance(case, "points", time)), faces)
