"""Mesh motion for the small interface increments of a coupling loop: OpenFOAM's ``moveMesh``.

The gel patch's points are moved with the interface and the rest of the wedge follows a
displacementLaplacian motion solve (diffusivity falling off with the distance from the gel). Each
gel point keeps its place along the profile (its segment and fraction on the polyline the mesh was
built or last moved on) and its own wedge plane: a radial displacement dr becomes (dr cos phi,
dr sin phi) at the point's angle phi about the axis, so front and back points stay on their planes.

The mesh must then still pass checkMesh and the quality bounds below; otherwise the caller
regenerates it with blockMesh (same topology, the fields are copied cell by cell either way).

The polyMesh readers here read OpenFOAM's ASCII ``points``, ``faces`` and ``boundary`` files of a
case this package wrote itself (``writeFormat ascii`` in the template); the flow results are read
with pyvista (``results.py``).
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError, SolverError
from ._case import check_owned
from ._foamdict import Words, write_foam_dict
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

#: A moved mesh is accepted while checkMesh passes and it stays within these bounds (checkMesh's own
#: limits, beyond which it reports the mesh as failing). The regenerated blockMesh meshes (coarse) reach
#: 55 degrees and skewness 0.8 at the stage-1 gel and 65 degrees and 1.25 at stage 6 (0.12 mm gap).
MAX_NON_ORTHOGONALITY_DEG = 70.0
MAX_SKEWNESS = 4.0

_HEADER_END = re.compile(r"FoamFile\s*\{.*?\}", re.S)


def _body(path: Path) -> str:
    try:
        text = path.read_text()
    except OSError as exc:
        raise MeshError(f"cannot read {path}: {exc}") from None
    m = _HEADER_END.search(text)
    text = text[m.end():] if m else text
    return re.sub(r"//.*", "", text)


def _list_body(path: Path) -> tuple[int, str]:
    """The count and the text between the outer parentheses of an OpenFOAM list file."""
    body = _body(path)
    m = re.search(r"(\d+)\s*\(", body)
    if not m:
        raise MeshError(f"{path}: no list found (binary format? the template writes ascii)")
    start, end = m.end(), body.rindex(")")
    return int(m.group(1)), body[start:end]


def read_points(case: str | Path, time: str = "constant") -> np.ndarray:
    """The mesh points (n, 3), m, from ``<case>/<time>/polyMesh/points``."""
    path = Path(case) / time / "polyMesh" / "points"
    n, inner = _list_body(path)
    values = np.array(inner.replace("(", " ").replace(")", " ").split(), dtype=float)
    if values.size != 3 * n:
        raise MeshError(f"{path}: expected {n} points, read {values.size / 3:g}")
    return values.reshape(n, 3)


def _read_faces(case: Path) -> list[list[int]]:
    path = case / "constant" / "polyMesh" / "faces"
    n, inner = _list_body(path)
    faces = [[int(v) for v in m.group(2).split()] for m in re.finditer(r"(\d+)\s*\(([^()]*)\)", inner)]
    if len(faces) != n:
        raise MeshError(f"{path}: expected {n} faces, read {len(faces)}")
    return faces


def _read_patch(case: Path, patch: str) -> tuple[int, int]:
    body = _body(case / "constant" / "polyMesh" / "boundary")
    m = re.search(rf"\b{re.escape(patch)}\s*\{{([^}}]*)\}}", body)
    if not m:
        raise MeshError(f"{case}: no patch '{patch}' in constant/polyMesh/boundary")
    n = re.search(r"nFaces\s+(\d+)", m.group(1))
    s = re.search(r"startFace\s+(\d+)", m.group(1))
    return int(n.group(1)), int(s.group(1))


def patch_points(case: str | Path, patch: str) -> np.ndarray:
    """Mesh point labels of a patch in OpenFOAM's patch order (first appearance over its faces).

    That is the order of a patch's values in a point field's ``boundaryField`` (PrimitivePatch::meshPoints).
    """
    case = Path(case)
    n, start = _read_patch(case, patch)
    faces = _read_faces(case)[start:start + n]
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


@dataclass(frozen=True)
class MeshQuality:
    """checkMesh's verdict and the two measures a moved mesh is judged on."""

    ok: bool
    max_non_orthogonality_deg: float
    max_skewness: float
    failed: tuple[str, ...] = ()

    def acceptable(self) -> tuple[bool, str]:
        if not self.ok:
            return False, "checkMesh failed: " + "; ".join(self.failed)
        if self.max_non_orthogonality_deg > MAX_NON_ORTHOGONALITY_DEG:
            return False, (f"max non-orthogonality {self.max_non_orthogonality_deg:.1f} deg > "
                           f"{MAX_NON_ORTHOGONALITY_DEG:g}")
        if self.max_skewness > MAX_SKEWNESS:
            return False, f"max skewness {self.max_skewness:.2f} > {MAX_SKEWNESS:g}"
        return True, "ok"


def mesh_quality(log: str | Path) -> MeshQuality:
    """Parse a checkMesh log."""
    text = Path(log).read_text(errors="replace")
    non = re.search(r"Mesh non-orthogonality Max:\s*([-+0-9.eE]+)", text)
    skew = re.search(r"Max skewness\s*=\s*([-+0-9.eE]+)", text)
    failed = tuple(ln.strip() for ln in text.splitlines() if ln.strip().startswith("***"))
    return MeshQuality(
        ok="Mesh OK." in text,
        max_non_orthogonality_deg=float(non.group(1)) if non else float("inf"),
        max_skewness=float(skew.group(1)) if skew else float("inf"),
        failed=failed,
    )


def move_mesh(case: str | Path, old_profile: np.ndarray, new_profile: np.ndarray, *, timeout_s: float) -> MeshQuality:
    """Move the case's mesh (constant/polyMesh) from ``old_profile`` to ``new_profile`` with moveMesh.

    Copies the template's motion/ files (0/pointDisplacement, constant/dynamicMeshDict), writes the gel
    patch's displacements into system/gelDisplacement, runs one motion step (``moveMesh
    -noFunctionObjects`` with endTime 1; the controlDict is restored) and makes the moved points the
    case's mesh. Returns checkMesh's quality of the moved mesh; raises MeshError if moveMesh fails.
    """
    from importlib import resources

    from .solver import TEMPLATE

    case = Path(case)
    check_owned(case, "move the mesh of")  # it writes and deletes inside the case: only in one cosim made
    labels = patch_points(case, "gel")
    disp = profile_displacement(read_points(case)[labels], old_profile, new_profile)
    template = resources.files("foam_templates").joinpath(TEMPLATE)
    with resources.as_file(template) as src:
        shutil.copy2(Path(src) / "motion" / "pointDisplacement", case / "0" / "pointDisplacement")
        shutil.copy2(Path(src) / "motion" / "dynamicMeshDict", case / "constant" / "dynamicMeshDict")
    values = Words(["nonuniform", "List<vector>", len(disp), [[float(c) for c in v] for v in disp]])
    write_foam_dict(case / "system" / "gelDisplacement", {"gelDisplacement": values}, header=False)
    control = case / "system" / "controlDict"
    saved = control.read_text()
    one_step = re.sub(r"\bendTime\s+[^;]+;", "endTime 1;", saved, count=1)
    one_step = re.sub(r"\bwriteInterval\s+[^;]+;", "writeInterval 1;", one_step, count=1)
    one_step = re.sub(r"\bstartTime\s+[^;]+;", "startTime 0;", one_step, count=1)
    control.write_text(one_step)
    try:
        run_app("moveMesh", case=case, args=["-noFunctionObjects"], timeout_s=timeout_s)
    except SolverError as exc:
        raise MeshError(f"moveMesh failed in {case}: {exc}", log=exc.log) from None
    finally:
        control.write_text(saved)
    moved = case / "1" / "polyMesh" / "points"
    if not moved.is_file():
        raise MeshError(f"moveMesh wrote no moved points in {case} (expected {moved})",
                        log=str(case / "log.moveMesh"))
    shutil.copy2(moved, case / "constant" / "polyMesh" / "points")
    shutil.rmtree(case / "1")
    (case / "0" / "pointDisplacement").unlink(missing_ok=True)
    (case / "constant" / "dynamicMeshDict").unlink(missing_ok=True)
    log = run_app("checkMesh", case=case, timeout_s=timeout_s)
    quality = mesh_quality(log)
    if not np.isfinite(quality.max_non_orthogonality_deg):
        raise MeshError(f"checkMesh gave no quality measures for the moved mesh in {case}: {log_tail(log, 5)}",
                        log=str(log))
    return quality
