"""Meridian meshes of the gel: a half annulus (shell on a rigid core) or a half disk (free sphere).

Coordinates are dimensionless, in units of the outer (reference) radius: x along the axis, r >= 0.
The meshes are quadratic and isoparametric (``MeshTri2``): every mid-side node sits on the exact image
of the polar map, so the outer circle and the core circle are represented to O(h^3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from skfem import MeshTri1, MeshTri2

__all__ = ["LEVELS", "ShellMesh", "shell_mesh"]

#: Mesh levels: angular divisions of the half circle for the shell (radial divisions follow from
#: near-square log-polar cells), and refinements of the half disk for the core-less sphere.
LEVELS: dict[str, dict[str, int]] = {
    "coarse": {"n_theta": 8, "disk_refs": 2},
    "medium": {"n_theta": 16, "disk_refs": 3},
    "fine": {"n_theta": 32, "disk_refs": 4},
    "xfine": {"n_theta": 64, "disk_refs": 5},
}

_GEOM_TOL = 1e-9


@dataclass(frozen=True)
class ShellMesh:
    """A meridian mesh with its labelled boundary facets (indices into ``mesh.facets``)."""

    mesh: MeshTri2
    outer: NDArray[np.int64]
    axis: NDArray[np.int64]
    core: NDArray[np.int64]
    centre_vertex: int | None


def _log_polar_shell(inner: float, n_theta: int) -> tuple[NDArray, NDArray, NDArray]:
    """Vertices (in (s, phi) with rho = exp(s)) and triangles of a structured half annulus."""
    # near-square log-polar cells on the coarsest level, then both directions refined together
    n_rad = int(np.ceil(8 * np.log(1.0 / inner) / np.pi)) * max(1, n_theta // 8)
    s = np.linspace(np.log(inner), 0.0, n_rad + 1)
    phi = np.linspace(0.0, np.pi, n_theta + 1)
    S, PHI = np.meshgrid(s, phi, indexing="ij")
    idx = np.arange(S.size).reshape(S.shape)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    flip = ((np.arange(n_rad)[:, None] + np.arange(n_theta)[None, :]) % 2).ravel().astype(bool)
    t1 = np.where(flip, np.array([a, b, c]), np.array([a, b, d]))
    t2 = np.where(flip, np.array([a, c, d]), np.array([b, c, d]))
    return S.ravel(), PHI.ravel(), np.hstack([t1, t2])


def _polar(s: NDArray, phi: NDArray) -> NDArray:
    rho = np.exp(s)
    return np.array([rho * np.cos(phi), np.clip(rho * np.sin(phi), 0.0, None)])


def _label(mesh: MeshTri2, inner: float) -> tuple[NDArray, NDArray, NDArray]:
    bf = mesh.boundary_facets()
    v = mesh.doflocs[:, mesh.facets[:, bf]]  # (2, 2, nbf): coordinate, end, facet
    rho = np.linalg.norm(v, axis=0)
    outer = bf[np.all(np.abs(rho - 1.0) < _GEOM_TOL, axis=0)]
    axis = bf[np.all(np.abs(v[1]) < _GEOM_TOL, axis=0)]
    core = bf[np.all(np.abs(rho - inner) < _GEOM_TOL, axis=0)] if inner > 0 else bf[:0]
    return outer, axis, core


def shell_mesh(inner: float, level: str = "medium") -> ShellMesh:
    """Mesh the meridian half annulus inner <= rho <= 1, or the half disk if ``inner == 0``."""
    if level not in LEVELS:
        raise ValueError(f"level: unknown mesh level {level!r}, expected one of {sorted(LEVELS)}")
    if not 0.0 <= inner < 1.0:
        raise ValueError(f"inner radius ratio must lie in [0, 1), got {inner}")
    if inner > 0.0:
        s, phi, t = _log_polar_shell(inner, LEVELS[level]["n_theta"])
        m1 = MeshTri1(_polar(s, phi), t)
        m2 = MeshTri2.from_mesh(m1)
        # mid-side nodes on the exact image of the (s, phi) map: arcs stay arcs, rays stay rays
        ends = m2.facets
        locs = m2.doflocs.copy()
        locs[:, m2.nvertices + np.arange(ends.shape[1])] = _polar(
            0.5 * (s[ends[0]] + s[ends[1]]), 0.5 * (phi[ends[0]] + phi[ends[1]])
        )
        mesh = MeshTri2(np.ascontiguousarray(locs), np.ascontiguousarray(m2.t))
        centre = None
    else:
        disk = MeshTri1.init_circle(nrefs=LEVELS[level]["disk_refs"])
        keep = disk.p[1, disk.t].mean(axis=0) > 0.0
        half = MeshTri1(disk.p, np.ascontiguousarray(disk.t[:, keep])).remove_unused_nodes()
        half = MeshTri1(np.array([half.p[0], np.clip(half.p[1], 0.0, None)]), np.ascontiguousarray(half.t))
        m2 = MeshTri2.from_mesh(half)
        locs = m2.doflocs.copy()
        bf = m2.boundary_facets()
        on_arc = bf[np.all(np.abs(np.linalg.norm(m2.doflocs[:, m2.facets[:, bf]], axis=0) - 1) < 1e-9, axis=0)]
        mid = m2.nvertices + on_arc
        locs[:, mid] /= np.linalg.norm(locs[:, mid], axis=0)
        mesh = MeshTri2(np.ascontiguousarray(locs), np.ascontiguousarray(m2.t))
        centre = int(np.argmin(np.linalg.norm(mesh.doflocs[:, : mesh.nvertices], axis=0)))
    outer, axis, core = _label(mesh, inner)
    return ShellMesh(mesh=mesh, outer=outer, axis=axis, core=core, centre_vertex=centre)
