"""Three-dimensional mesh of the full pipe around a rigid gel: the wedge's block layout revolved about the axis.

Why this and not a tetrahedral mesh of the pipe minus the body: the five-block layout of ``cosim.foam.mesh``
puts its cells where the axisymmetric study found the error (across the gel-wall gap, graded to gel and wall),
and revolving it keeps that structure in 3D: hexahedra everywhere but a fan of prisms along the axis. A
tetrahedral mesh with the same resolution across a 0.12 mm gap has tens of times more cells (isotropic cells
there), more than a transient run on one core can afford.

The 2D layout (x, r) becomes gmsh's transfinite, recombined quadrilateral surfaces in the z = 0 plane,
revolved about the x axis in four quarter turns of ``n_azimuth / 4`` layers each (gmsh's geometry kernel
revolves by less than pi per step) and merged at the seams. gmshToFoam reads the result; the boundary
surfaces are named by where they lie (inlet x = -upstream, outlet x = downstream, pipe r = R, gel the rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .mesh import MeshLevel, block_layout, uniform_level

__all__ = ["Level3D", "LEVELS_3D", "Mesh3D", "build_mesh3d", "fluid_volume"]


@dataclass(frozen=True)
class Level3D:
    """One level of the 3D reference: the meridian plane's block counts and the cells around the axis."""

    name: str
    meridian: MeshLevel
    n_azimuth: int  # cells around the axis (a multiple of 4)

    @property
    def h(self) -> float:
        """A relative cell size (1 / cube root of the cell count of the empty-gel layout), for Richardson."""
        return (self.meridian.cells() * self.n_azimuth) ** (-1.0 / 3.0)


# Two levels a factor of about 1.4 apart in every direction: the wedge's uniform family at 0.7 and 1.0 times its
# coarse counts, 24 and 32 cells around the axis. Sized for a time-averaged transient run of each within about
# 25 minutes on one core (scripts/model_reference.py).
LEVELS_3D: dict[str, Level3D] = {
    "ref1": Level3D("ref1", uniform_level("ref1", 0.7), 24),
    "ref2": Level3D("ref2", uniform_level("ref2", 1.0), 32),
}


@dataclass(frozen=True)
class Mesh3D:
    """What gmsh built: the file, its cell count and the fluid volume of its cells (m^3)."""

    path: Path
    cells: int
    volume_m3: float
    patches: dict[str, int]  # boundary name -> number of faces


def fluid_volume(profile: np.ndarray, *, pipe_radius: float, upstream: float, downstream: float) -> float:
    """The pipe's volume minus the body of revolution of the (x, r) ``profile`` (m^3): pi (R^2 L - int r^2 dx)."""
    p = np.asarray(profile, dtype=float)
    body = math.pi * float(np.trapezoid(p[:, 1] ** 2, p[:, 0]))
    return math.pi * pipe_radius**2 * (upstream + downstream) - body


def _grading(spec, n: int) -> tuple[str, float]:
    """gmsh's transfinite law for a blockMesh grading over ``n`` cells: an expansion ratio (last / first cell)
    becomes a progression, the two-sided grading (cosim.foam.mesh.two_sided_grading: middle / end ratio g) a bump."""
    if isinstance(spec, list | tuple):
        g = float(spec[0][2])
        if len(spec) != 2 or not math.isclose(float(spec[1][2]), 1.0 / g):  # an extended axial block
            raise MeshError("the 3D mesher takes pipes within the reference lengths (cosim.foam.mesh.AXIAL_REFERENCE) "
                            "only: its axial blocks have one grading")
        return "Bump", 1.0 / g
    e = float(spec)
    return "Progression", e ** (1.0 / max(n - 1, 1))


def _edges(layout) -> dict[tuple[int, int], tuple[int, str, float]]:
    """Each block edge (a, b) with its cell count and the law from a to b (shared edges agree)."""
    out: dict[tuple[int, int], tuple[int, str, float]] = {}
    for (a, b, c, d), (n1, n2), (g1, g2) in layout.blocks:
        for (p, q), n, g in (((a, b), n1, g1), ((d, c), n1, g1), ((a, d), n2, g2), ((b, c), n2, g2)):
            out.setdefault((p, q), (n, *_grading(g, n)))
    return out


def _meridian(gmsh, layout) -> list[int]:
    """The layout's blocks as transfinite recombined surfaces in the z = 0 plane; their tags."""
    geo = gmsh.model.geo
    pts = [geo.addPoint(float(x), float(r), 0.0) for x, r in layout.vertices]
    curved = {(a, b): inner for a, b, inner in layout.edges}
    curves: dict[tuple[int, int], int] = {}
    for (a, b), (n, law, coef) in _edges(layout).items():
        if (b, a) in curves:
            continue
        if (a, b) in curved or (b, a) in curved:
            inner = curved[(a, b)] if (a, b) in curved else curved[(b, a)][::-1]
            mids = [geo.addPoint(float(x), float(r), 0.0) for x, r in inner]
            tag = geo.addSpline([pts[a], *mids, pts[b]])
        else:
            tag = geo.addLine(pts[a], pts[b])
        geo.mesh.setTransfiniteCurve(tag, n + 1, law, coef)
        curves[(a, b)] = tag

    def curve(p: int, q: int) -> int:
        return curves[(p, q)] if (p, q) in curves else -curves[(q, p)]

    surfaces = []
    for (a, b, c, d), _, _ in layout.blocks:
        loop = geo.addCurveLoop([curve(a, b), curve(b, c), -curve(d, c), -curve(a, d)])
        s = geo.addPlaneSurface([loop])
        geo.mesh.setTransfiniteSurface(s, cornerTags=[pts[a], pts[b], pts[c], pts[d]])
        geo.mesh.setRecombine(2, s)
        surfaces.append(s)
    return surfaces


def _revolve(gmsh, surfaces: list[int], n_azimuth: int) -> list[int]:
    """Revolve the meridian surfaces about the x axis in four quarter turns; the volume tags."""
    if n_azimuth % 4 or n_azimuth < 8:
        raise MeshError(f"n_azimuth must be a multiple of 4 and at least 8, got {n_azimuth}")
    geo = gmsh.model.geo
    volumes: list[int] = []
    current = [(2, s) for s in surfaces]
    for _ in range(4):
        out = geo.revolve(current, 0, 0, 0, 1, 0, 0, math.pi / 2, numElements=[n_azimuth // 4], recombine=True)
        tops, k = [], 0
        while k < len(out):
            if out[k][0] == 2 and k + 1 < len(out) and out[k + 1][0] == 3:
                tops.append(out[k])
                volumes.append(out[k + 1][1])
                k += 2
            else:
                k += 1
        current = tops
    geo.removeAllDuplicates()
    return volumes


def _classify(gmsh, *, pipe_radius: float, upstream: float, downstream: float) -> dict[str, list[int]]:
    """The boundary surfaces by name, from the coordinates of their mesh nodes."""
    tol = 1e-6 * pipe_radius
    names: dict[str, list[int]] = {"inlet": [], "outlet": [], "pipe": [], "gel": []}
    boundary = gmsh.model.getBoundary(gmsh.model.getEntities(3), combined=True, oriented=False)
    for _, tag in boundary:
        _, xyz, _ = gmsh.model.mesh.getNodes(2, abs(tag), includeBoundary=True)
        xyz = np.asarray(xyz).reshape(-1, 3)
        r = np.hypot(xyz[:, 1], xyz[:, 2])
        if np.all(np.abs(xyz[:, 0] + upstream) < tol):
            names["inlet"].append(abs(tag))
        elif np.all(np.abs(xyz[:, 0] - downstream) < tol):
            names["outlet"].append(abs(tag))
        elif np.all(np.abs(r - pipe_radius) < tol):
            names["pipe"].append(abs(tag))
        else:
            names["gel"].append(abs(tag))
    return names


def build_mesh3d(profile: np.ndarray | None, path: str | Path, *, pipe_radius: float, upstream: float,
                 downstream: float, level: Level3D) -> Mesh3D:
    """Mesh the full pipe around the body of revolution of ``profile`` ((x, r) in m, None: the empty pipe) and
    write it to ``path`` (gmsh's MSH 2.2, what gmshToFoam reads); lengths in m."""
    import gmsh

    layout = block_layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                          level=level.meridian)
    path = Path(path)
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("valve3d")
        volumes = _revolve(gmsh, _meridian(gmsh, layout), level.n_azimuth)
        gmsh.model.geo.synchronize()
        gmsh.model.mesh.generate(3)
        names = _classify(gmsh, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream)
        if profile is not None and not names["gel"]:
            raise MeshError("the 3D mesh has no gel surface")
        for name, tags in names.items():
            if tags:
                gmsh.model.addPhysicalGroup(2, tags, name=name)
        gmsh.model.addPhysicalGroup(3, volumes, name="fluid")
        cells, volume = _cells_and_volume(gmsh)
        patches = {name: _face_count(gmsh, tags) for name, tags in names.items()}
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.option.setNumber("Mesh.Binary", 0)
        gmsh.write(str(path))
    except Exception as exc:  # gmsh raises plain Exceptions with its own message
        if isinstance(exc, MeshError):
            raise
        raise MeshError(f"gmsh failed to mesh the 3D domain ({level.name}): {exc}") from None
    finally:
        gmsh.finalize()
    return Mesh3D(path=path, cells=cells, volume_m3=volume, patches=patches)


def _face_count(gmsh, tags: list[int]) -> int:
    return sum(len(t) for tag in tags for t in gmsh.model.mesh.getElements(2, tag)[1])


def _cells_and_volume(gmsh) -> tuple[int, float]:
    """Number of 3D elements and the sum of their volumes (m^3; exact for the flat-faced cells gmsh writes)."""
    cells, volume = 0, 0.0
    for etype in gmsh.model.mesh.getElementTypes(3):
        tags, _ = gmsh.model.mesh.getElementsByType(etype)
        cells += len(tags)
        # gmsh's quality measure "volume" is the element volume
        volume += float(np.sum(gmsh.model.mesh.getElementQualities(tags, "volume")))
    return cells, volume
