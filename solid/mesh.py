"""Meridian meshes of the gel: a half annulus (shell on a rigid core), a half disk (free sphere) or a
rectangle (a lining bonded to the pipe wall).

Coordinates are dimensionless, in units of the outer (reference) radius of the sphere or of the pipe radius
for a lining: x along the axis, r >= 0. The meshes are quadratic and isoparametric (``MeshTri2``): every
mid-side node of the sphere's meshes sits on the exact image of the polar map, so the outer circle and the
core circle are represented to O(h^3); the lining's edges are straight.

Each mesh says how a point of its wetted surface is located on it: the *surface angle*, the polar angle of
the point about the mesh's ``pole``, measured from the +x direction towards the gel's side (``facing``).
Every wetted outline runs from angle pi (upstream) to 0 (downstream), so a surface load is tabulated against
this one angle whatever the gel's shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from skfem import MeshTri1, MeshTri2

__all__ = ["LEVELS", "ShellMesh", "lining_mesh", "shell_mesh", "surface_angle"]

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
    """A meridian mesh with its labelled boundary facets (indices into ``mesh.facets``): ``outer`` the wetted
    surface, ``core`` the bonded one (the core, or the pipe wall of a lining), ``axis`` on r = 0."""

    mesh: MeshTri2
    outer: NDArray[np.int64]
    axis: NDArray[np.int64]
    core: NDArray[np.int64]
    centre_vertex: int | None
    #: the centre of the surface angle, and the side of the gel seen from it (+1: r above the pole, -1: below)
    pole: tuple[float, float] = (0.0, 0.0)
    facing: float = 1.0

    def surface_angle(self, x: NDArray, r: NDArray) -> tuple[NDArray, NDArray]:
        """The surface angle of points (x, r) (``surface_angle`` about this mesh's pole) and its gradient in
        (x, r), shape (2, ...)."""
        dx, dy = x - self.pole[0], np.maximum(self.facing * (r - self.pole[1]), 0.0) + 0.0
        gradient = np.array([-dy, self.facing * dx]) / (dx**2 + dy**2)
        return surface_angle(x, r, pole=self.pole, facing=self.facing), gradient


def surface_angle(x: ArrayLike, r: ArrayLike, *, pole: tuple[float, float] = (0.0, 0.0), facing: float = 1.0
                  ) -> NDArray:
    """The surface angle (rad) of points (x, r): atan2(facing (r - pole_r), x - pole_x), pi at the upstream end of
    a wetted outline and 0 at its downstream end, in any unit of length the pole is given in. The one definition
    the gel solver's loads and the fluid's gel faces share. A point on the pole's line (a lining's bonded corner)
    has the angle pi or 0, never -pi."""
    dy = np.maximum(facing * (np.asarray(r, dtype=float) - pole[1]), 0.0) + 0.0  # + 0.0: no -0.0 (-pi)
    return np.arctan2(dy, np.asarray(x, dtype=float) - pole[0])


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


def lining_mesh(inner: float, half_length: float, level: str = "medium") -> ShellMesh:
    """Mesh the meridian rectangle -half_length <= x <= half_length, inner <= r <= 1 of a lining bonded to the
    pipe wall (r = 1) along its length; its bore (r = inner) and its two end faces are wetted.

    Structured: half the level's ``n_theta`` cells across the thickness (at least two) and uniform cells along
    the length, about 1.5 times as long as they are wide.
    """
    if level not in LEVELS:
        raise ValueError(f"level: unknown mesh level {level!r}, expected one of {sorted(LEVELS)}")
    if not 0.0 < inner < 1.0:
        raise ValueError(f"inner radius ratio must lie in (0, 1), got {inner}")
    if not half_length > 0.0:
        raise ValueError(f"half_length must be positive, got {half_length}")
    n_r = max(2, LEVELS[level]["n_theta"] // 2)
    thick = 1.0 - inner
    n_x = max(4, int(np.ceil(2.0 * half_length / (1.5 * thick / n_r))))
    n_x += n_x % 2  # a node column at mid-length
    x = np.linspace(-half_length, half_length, n_x + 1)
    r = np.linspace(inner, 1.0, n_r + 1)
    X, R = np.meshgrid(x, r, indexing="ij")
    idx = np.arange(X.size).reshape(X.shape)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    t = np.hstack([np.array([a, b, c]), np.array([a, c, d])])
    mesh = MeshTri2.from_mesh(MeshTri1(np.array([X.ravel(), R.ravel()]), t))
    bf = mesh.boundary_facets()
    v = mesh.doflocs[:, mesh.facets[:, bf]]
    core = bf[np.all(np.abs(v[1] - 1.0) < _GEOM_TOL, axis=0)]
    outer = np.setdiff1d(bf, core)
    return ShellMesh(mesh=mesh, outer=outer, axis=bf[:0], core=core, centre_vertex=None, pole=(0.0, 1.0),
                     facing=-1.0)
