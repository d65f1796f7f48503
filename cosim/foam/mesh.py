"""Structured multi-block mesh of the pipe around an arbitrary (star-shaped) gel profile.

Why blockMesh and not snappyHexMesh: a fixed block topology per mesh level means the cell count
and cell order do not change when the gel profile moves, so the previous coupling iteration's fields
can be copied onto the regenerated mesh as a warm start (the cheap equivalent of moveMesh plus field
mapping); the gap between gel and wall (down to 2% of the pipe radius) gets a guaranteed number of
cells across; and the mesh is body-fitted and graded to the gel and the wall. snappyHexMesh gives
castellated, level-dependent layers in a 0.03 mm gap and a cell count that changes with the
profile (a 2.8k-cell snappy mesh of this geometry also blew up: kOmegaSST reported small residuals
while its velocity reached 1e10 m/s), so it is not used.

Layout in the (x, r) half plane (x = flow direction, core centre at the origin), five blocks::

    T0 ------------- W1 ---------------------- W2 ------------------ T3     r = R (wall)
    |   inlet        |  \\        gap          /  |       outlet        |
    |                |   S1 ~~~~ gel ~~~~~ S2   |                     |
    |                | cap1 ~              ~ cap2                     |
    X0 ------------- A1 ---- P1        P2 ---- A2 ------------------- X3    r = 0 (axis)

P1/P2 are the gel poles, S1/S2 the profile points at polar angles 135 and 45 degrees; the gel arcs
are polyLine edges through the profile points. The slab is one cell thick (z in [0, dz], front patch
on z = 0 containing the axis) and extrudeMesh turns it into a wedge symmetric about z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..choices import check_levels
from ..errors import MeshError
from .foamdict import Words, write_foam_dict
from .run import run_app

__all__ = [
    "MeshLevel",
    "MESH_LEVELS",
    "BlockLayout",
    "sphere_profile",
    "normalise_profile",
    "block_layout",
    "write_block_geometry",
    "SLAB_THICKNESS",
    "AXIAL_REFERENCE",
    "axial_extension",
    "axial_cells",
    "check_blocks",
    "two_sided_grading",
]

#: m, z extent of the slab a mesher builds in the (x, r) plane (only its z = 0 face survives the extrusion)
SLAB_THICKNESS = 1e-4

#: The pipe lengths (m, upstream and downstream of the core centre) the levels' inlet and outlet cell counts are
#: set for: the paper valve's, which are cosim.scene.Geometry's defaults (tests/test_foam_mesh.py checks that they
#: agree). A longer pipe keeps the cells these lengths have next to the gel and adds cells of the block's far-end
#: size over the rest (``axial_extension``), so a longer pipe is not a coarser mesh; a shorter one has the level's
#: cells in its shorter blocks (a finer mesh).
AXIAL_REFERENCE = (6e-3, 15e-3)

SHOULDER_UPSTREAM_DEG = 135.0
SHOULDER_DOWNSTREAM_DEG = 45.0


@dataclass(frozen=True)
class MeshLevel:
    """Cell counts of one refinement level (per block edge) and the gradings (last/first cell)."""

    name: str
    n_gap: int  # across the gel-wall gap and along the axis in front of / behind the poles
    n_cap: int  # along the gel from a pole to its shoulder (and radially in the inlet/outlet blocks)
    n_arc: int  # along the gel between the two shoulders
    n_inlet: int  # axially in the inlet block
    n_outlet: int  # axially in the outlet block
    n_pipe_r: int  # radially in the empty pipe
    n_pipe_x: int  # axially in the empty pipe
    gap_grading: float = 3.0  # middle/end cell size across the gap (refined at gel and wall)
    wall_grading: float = 0.3  # last/first cell towards the wall in the cap/inlet/outlet blocks
    axial_grading: float = 6.0  # far-end/near-gel cell size in the inlet/outlet blocks

    def cells(self, empty: bool = False) -> int:
        """Number of cells of the (wedge) mesh at this level."""
        if empty:
            return self.n_pipe_r * self.n_pipe_x
        return self.n_cap * (self.n_inlet + self.n_outlet) + 2 * self.n_gap * self.n_cap + self.n_gap * self.n_arc


def uniform_level(name: str, f: float) -> MeshLevel:
    """Every block edge at f times the coarse level's count (the family of levels before the gap-first one)."""
    def n(base: int) -> int:
        return int(round(base * f))

    # n_gap must be even: the two-sided grading across the gap splits it in halves, and an odd
    # count rounds differently on the two sides of a shared block edge (blockMesh then fails)
    n_gap = 2 * int(round(5 * f))
    return MeshLevel(name, n_gap, n(16), n(24), n(24), n(48), n(16), n(100))


def gap_first_level(name: str, f: float) -> MeshLevel:
    """f times the counts of the gap-first medium level: 24 cells across the gap, 24 / 36 along the gel,
    24 / 48 axially in the inlet / outlet blocks (the coarse level's counts there)."""
    def n(base: int) -> int:
        return int(round(base * f))

    return MeshLevel(name, 2 * int(round(12 * f)), n(24), n(36), n(24), n(48), n(24), n(150))


# coarse is CI's level (1712 cells). The finer levels refine by a factor 1.4 per level in every direction
# from a medium that puts its cells where the error is (docs/accuracy.md, "Where the error lives"): on
# the stage-1 medium mesh of the uniform family (16 cells across the gap, 3936 cells), 30 across the gap
# moved r_FSI by 0.31%, xfine's counts along the gel or in the inlet/outlet blocks by 0.03% or less, and
# those blocks held two thirds of the cells. So medium has 24 across the gap and the coarse level's
# inlet/outlet counts: 3744 cells.
MESH_LEVELS: dict[str, MeshLevel] = check_levels("fluid", {
    "coarse": uniform_level("coarse", 1.0),
    "medium": gap_first_level("medium", 1.0),
    "fine": gap_first_level("fine", 1.4),
    "xfine": gap_first_level("xfine", 1.96),
})


def sphere_profile(radius: float, n: int = 91) -> np.ndarray:
    """(n, 2) array of (x, r) in m on a sphere of ``radius`` m, from the upstream pole to the downstream one."""
    if not radius > 0:
        raise MeshError(f"sphere radius must be positive, got {radius!r} m")
    theta = np.linspace(math.pi, 0.0, n)
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])


def normalise_profile(profile: np.ndarray, pipe_radius: float) -> np.ndarray:
    """Validate a gel profile and return it as a float (n, 2) array with exact poles on the axis.

    Checks: (x, r) points ordered from the upstream pole (x < 0, r = 0) to the downstream pole
    (x > 0, r = 0), star-shaped about the origin (polar angle strictly decreasing), inside the pipe.
    """
    p = np.array(profile, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 5:
        raise MeshError(f"gel profile must be an (n >= 5, 2) array of (x, r) points, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise MeshError("gel profile contains NaN or infinite coordinates")
    scale = float(np.max(np.hypot(p[:, 0], p[:, 1])))
    if p[0, 0] >= 0 or p[-1, 0] <= 0:
        raise MeshError(
            f"gel profile must start at the upstream pole (x < 0) and end at the downstream pole (x > 0); "
            f"got x[0] = {p[0, 0]:.6g} m, x[-1] = {p[-1, 0]:.6g} m"
        )
    tol = 1e-6 * scale
    if abs(p[0, 1]) > tol or abs(p[-1, 1]) > tol:
        raise MeshError(f"gel profile poles must lie on the axis (r = 0); got r = {p[0, 1]:.3g}, {p[-1, 1]:.3g} m")
    if np.any(p[1:-1, 1] <= 0):
        raise MeshError("gel profile interior points must have r > 0")
    p[0, 1] = p[-1, 1] = 0.0
    theta = np.arctan2(p[:, 1], p[:, 0])
    if np.any(np.diff(theta) >= 0):
        i = int(np.argmax(np.diff(theta) >= 0))
        raise MeshError(
            f"gel profile is not star-shaped about the origin (polar angle not decreasing at point {i + 1} "
            f"of {len(p)}: x = {p[i + 1, 0]:.6g} m, r = {p[i + 1, 1]:.6g} m)"
        )
    r_max = float(p[:, 1].max())
    if r_max >= pipe_radius:
        raise MeshError(f"gel touches the pipe wall: max r = {r_max:.6g} m >= pipe radius {pipe_radius:.6g} m")
    return p


def _split_at_angle(p: np.ndarray, theta_split: float) -> tuple[np.ndarray, int]:
    """Insert the point where the ray at polar angle ``theta_split`` crosses the profile; return (p, index)."""
    theta = np.arctan2(p[:, 1], p[:, 0])
    i = int(np.searchsorted(-theta, -theta_split))  # first index with theta <= theta_split
    if math.isclose(theta[i], theta_split, abs_tol=1e-12):
        return p, i
    a, b = p[i - 1], p[i]
    d = np.array([math.cos(theta_split), math.sin(theta_split)])
    # solve a + t (b - a) = s d for t in [0, 1]
    m = np.column_stack([b - a, -d])
    t, _ = np.linalg.solve(m, -a)
    q = a + t * (b - a)
    return np.insert(p, i, q, axis=0), i


@dataclass
class BlockLayout:
    """The 2D block structure (x, r) of one mesh: vertices, blocks, curved edges and patches."""

    vertices: np.ndarray  # (nv, 2) in m
    blocks: list[tuple[tuple[int, int, int, int], tuple[int, int], object]]
    edges: list[tuple[int, int, np.ndarray]]  # polyLine (start, end, interior points (k, 2))
    patches: dict[str, tuple[str, list[tuple[int, int]]]]  # name -> (type, 2D edges)
    gap_min: float = math.nan  # smallest gel-wall distance, m
    names: dict[str, int] = field(default_factory=dict)
    mesher: str = "blocks"  # the registry entry that made it (cosim.foam.meshers)
    reason: str = "fluid_mesher = 'blocks'"  # why that mesher was chosen
    # the centre (x, r in m) and orientation of the gel's surface angle (``solid.mesh.surface_angle``): the core centre
    # and +1 for the sphere, the midpoint of the bonded corners on the wall and -1 for a lining
    pole: tuple[float, float] = (0.0, 0.0)
    facing: float = 1.0

    def cells(self) -> int:
        return sum(n[0] * n[1] for _, n, _ in self.blocks)

    @property
    def has_gel(self) -> bool:
        """Whether the mesh has gel faces (False for the empty pipe)."""
        return bool(self.edges)

    @property
    def digest(self) -> str:
        """What a cell-by-cell warm start needs to be equal: the block topology (its cell counts)."""
        return f"{self.mesher}:{self.cells()}"

    def write(self, case: Path, *, thickness: float = SLAB_THICKNESS) -> None:
        """The layout's geometry into the filled case (system/blockGeometry, which blockMeshDict includes)."""
        write_block_geometry(self, Path(case) / "system" / "blockGeometry", thickness=thickness)

    def make_slab(self, case: Path, *, timeout_s: float) -> list[str]:
        """blockMesh: the slab the wedge is extruded from; returns the Allrun lines of what ran."""
        run_app("blockMesh", case=case, timeout_s=timeout_s)
        return ["blockMesh > log.blockMesh 2>&1"]


def two_sided_grading(g: float) -> list[list[float]]:
    """blockMesh's grading of an edge refined at both ends: middle/end cell size ``g`` over its two halves."""
    return [[0.5, 0.5, g], [0.5, 0.5, 1.0 / g]]


def axial_extension(level: MeshLevel, *, pipe_radius: float, upstream: float, downstream: float
                    ) -> tuple[tuple[int, float], ...]:
    """(cells, length in m) added at the far end of the inlet and of the outlet block beyond ``AXIAL_REFERENCE``:
    (0, 0.0) for a pipe end at or within its reference length; beyond it, uniform cells no larger than the far-end
    cell of the level's graded block at the reference length, taken for a sphere's layout (whose block corners
    sit 1.25 pipe radii from the centre: the 45-degree shoulder's ray meets the wall at one radius, moved a
    quarter radius away). The counts depend on the pipe alone, so every gel shape of a scene has the same cell
    topology (warm starts map cell by cell)."""
    out = []
    for n, length, ref in ((level.n_inlet, upstream, AXIAL_REFERENCE[0]),
                           (level.n_outlet, downstream, AXIAL_REFERENCE[1])):
        extra = float(length) - ref
        if extra <= 1e-9 * ref:
            out.append((0, 0.0))
            continue
        g = level.axial_grading
        r = g ** (1.0 / (n - 1))  # the ratio of neighbouring cells
        block = ref - 1.25 * float(pipe_radius)
        far = g * block * (r - 1.0) / (r**n - 1.0)  # the last of n cells graded g over the block
        out.append((max(1, math.ceil(extra / far - 1e-9)), extra))
    return tuple(out)


def axial_cells(n: int, grading: float, length: float, ext: tuple[int, float], far_end: str) -> tuple[int, object]:
    """Cell count and blockMesh grading of an inlet or outlet block ``length`` m long: the level's ``n`` cells
    graded ``grading`` (last/first) over the block, or, extended by ``ext`` (``axial_extension``), those cells over
    all but the extension and the extension's uniform cells at the ``far_end`` ("first" or "last")."""
    m, extra = ext
    if m == 0:
        return n, grading
    graded = length - extra
    if graded <= 0.0:
        raise MeshError(f"pipe too short beside the gel for its axial cells: {graded:.3g} m left for the graded part")
    total = n + m
    parts = [[float(graded / length), n / total, float(grading)], [float(extra / length), m / total, 1.0]]
    return total, parts[::-1] if far_end == "first" else parts


def block_layout(
    profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float, level: MeshLevel
) -> BlockLayout:
    """The block structure for a gel ``profile`` (or the empty pipe for ``None``); lengths in m.

    The blocks are laid out about the core centre (the origin). A gel carried so far along the axis that
    this layout folds (a core-less gel pushed downstream by the flow) is laid out about the midpoint of
    its poles instead: the same blocks and cell counts (a warm start still maps cell by cell), so every
    shape the origin's layout takes keeps exactly its mesh.
    """
    ext = axial_extension(level, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream)
    try:
        return _block_layout(profile, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream,
                             level=level, ext=ext)
    except MeshError as first:
        if profile is None:
            raise
        p = np.asarray(profile, dtype=float)
        xc = 0.5 * (float(p[0, 0]) + float(p[-1, 0]))
        if not abs(xc) > 1e-3 * float(np.abs(p).max()):
            raise
        shifted = p - np.array([xc, 0.0])
        try:
            layout = _block_layout(shifted, pipe_radius=pipe_radius, upstream=upstream + xc,
                                   downstream=downstream - xc, level=level, ext=ext)
        except MeshError:
            raise first from None
    layout.vertices = layout.vertices + np.array([xc, 0.0])
    layout.edges = [(a, b, inner + np.array([xc, 0.0])) for a, b, inner in layout.edges]
    return layout


def _block_layout(
    profile: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float, level: MeshLevel,
    ext: tuple[tuple[int, float], ...] = ((0, 0.0), (0, 0.0)),
) -> BlockLayout:
    R, U, D = float(pipe_radius), float(upstream), float(downstream)
    if profile is None:
        v = np.array([[-U, 0.0], [D, 0.0], [D, R], [-U, R]])
        # the empty pipe's uniform axial cells keep their reference size in a longer pipe
        n_x = max(level.n_pipe_x, math.ceil(level.n_pipe_x * (U + D) / sum(AXIAL_REFERENCE) - 1e-9))
        blocks = [((0, 1, 2, 3), (n_x, level.n_pipe_r), [1.0, level.wall_grading])]
        patches = {
            "inlet": ("patch", [(3, 0)]),
            "outlet": ("patch", [(1, 2)]),
            "pipe": ("wall", [(2, 3)]),
            "gel": ("wall", []),  # kept (empty) so that every case has the same patches
            "axis": ("empty", [(0, 1)]),
        }
        return BlockLayout(v, blocks, [], patches, gap_min=R)

    p = normalise_profile(profile, R)
    p, i1 = _split_at_angle(p, math.radians(SHOULDER_UPSTREAM_DEG))
    p, i2 = _split_at_angle(p, math.radians(SHOULDER_DOWNSTREAM_DEG))
    P1, S1, S2, P2 = p[0], p[i1], p[i2], p[-1]
    # Where the rays through the shoulders meet the wall, moved away from the gel by a quarter radius.
    xa1 = min(S1[0] * R / S1[1], P1[0]) - 0.25 * R
    xa2 = max(S2[0] * R / S2[1], P2[0]) + 0.25 * R
    if xa1 <= -U + 0.1 * R or xa2 >= D - 0.1 * R:
        raise MeshError(
            f"pipe too short for the gel: block corners at x = {xa1:.4g}, {xa2:.4g} m, pipe from {-U:.4g} to {D:.4g} m"
        )
    names = ["X0", "A1", "P1", "P2", "A2", "X3", "T3", "W2", "W1", "T0", "S1", "S2"]
    coords = [(-U, 0), (xa1, 0), P1, P2, (xa2, 0), (D, 0), (D, R), (xa2, R), (xa1, R), (-U, R), S1, S2]
    v = np.array(coords, dtype=float)
    ix = {n: i for i, n in enumerate(names)}
    L = level
    g_gap = two_sided_grading(L.gap_grading)
    n_in, g_in = axial_cells(L.n_inlet, 1.0 / L.axial_grading, xa1 + U, ext[0], far_end="first")
    n_out, g_out = axial_cells(L.n_outlet, L.axial_grading, D - xa2, ext[1], far_end="last")
    blocks = [
        (
            (ix["X0"], ix["A1"], ix["W1"], ix["T0"]),
            (n_in, L.n_cap),
            [g_in, L.wall_grading],
        ),
        ((ix["A1"], ix["P1"], ix["S1"], ix["W1"]), (L.n_gap, L.n_cap), [g_gap, L.wall_grading]),
        ((ix["S1"], ix["S2"], ix["W2"], ix["W1"]), (L.n_arc, L.n_gap), [1.0, g_gap]),
        ((ix["P2"], ix["A2"], ix["W2"], ix["S2"]), (L.n_gap, L.n_cap), [g_gap, L.wall_grading]),
        ((ix["A2"], ix["X3"], ix["T3"], ix["W2"]), (n_out, L.n_cap), [g_out, L.wall_grading]),
    ]
    edges = [
        (ix["P1"], ix["S1"], p[1:i1]),
        (ix["S1"], ix["S2"], p[i1 + 1 : i2]),
        (ix["S2"], ix["P2"], p[i2 + 1 : -1]),
    ]
    patches = {
        "inlet": ("patch", [(ix["T0"], ix["X0"])]),
        "outlet": ("patch", [(ix["X3"], ix["T3"])]),
        "pipe": ("wall", [(ix["T3"], ix["W2"]), (ix["W2"], ix["W1"]), (ix["W1"], ix["T0"])]),
        "gel": ("wall", [(ix["P1"], ix["S1"]), (ix["S1"], ix["S2"]), (ix["S2"], ix["P2"])]),
        "axis": (
            "empty",
            [(ix["X0"], ix["A1"]), (ix["A1"], ix["P1"]), (ix["P2"], ix["A2"]), (ix["A2"], ix["X3"])],
        ),
    }
    check_blocks(v, blocks, names)
    # smallest distance from the gel points to the wall
    gap_min = float(R - p[:, 1].max())
    return BlockLayout(v, blocks, edges, patches, gap_min=gap_min, names=ix)


def check_blocks(v: np.ndarray, blocks: list, names: list[str]) -> None:
    """MeshError for a block blockMesh would refuse with inward-pointing faces: its corner quadrilateral has
    a non-positive area, or one of its side faces points towards the block centre (the pyramid on that face
    has a negative volume). A gel shape the layout cannot follow, e.g. one displaced so far along the axis
    that a shoulder passes its wall corner; found here, before any OpenFOAM run."""
    for (a, b, c, d), _, _ in blocks:
        quad = v[[a, b, c, d]]
        nxt = np.roll(quad, -1, axis=0)
        area = 0.5 * float(np.sum(quad[:, 0] * nxt[:, 1] - nxt[:, 0] * quad[:, 1]))
        edge = nxt - quad
        outward = np.column_stack([edge[:, 1], -edge[:, 0]])  # for a counter-clockwise quad
        pyramids = np.sum(outward * (0.5 * (quad + nxt) - quad.mean(axis=0)), axis=1)
        if area <= 0.0 or np.any(pyramids <= 0.0):
            corners = "-".join(names[i] for i in (a, b, c, d))
            raise MeshError(f"the gel shape folds the mesh block {corners} (a face points inwards): the block "
                            f"layout around the core centre cannot follow this shape")


def write_block_geometry(layout: BlockLayout, path: str | Path, *, thickness: float) -> Path:
    """Write the layout as the ``vertices/blocks/edges/boundary`` entries the template blockMeshDict includes.

    The slab spans z in [0, thickness] (m); its ``front`` patch (z = 0) is extruded to the wedge.
    """
    v2 = layout.vertices
    nv = len(v2)
    pts = [(float(x), float(r), 0.0) for x, r in v2] + [(float(x), float(r), float(thickness)) for x, r in v2]
    blocks = []
    for (a, b, c, d), (n1, n2), grading in layout.blocks:
        gx, gy = grading
        blocks.append(
            Words(
                [
                    "hex",
                    [a, b, c, d, a + nv, b + nv, c + nv, d + nv],
                    [n1, n2, 1],
                    "simpleGrading",
                    [gx, gy, 1.0],
                ]
            )
        )
    edges = []
    for a, b, inner in layout.edges:
        for z, off in ((0.0, 0), (float(thickness), nv)):
            line = [(float(x), float(r), z) for x, r in inner]
            edges.append(Words(["polyLine", a + off, b + off, line]))
    boundary = []
    for name, (ptype, segs) in layout.patches.items():
        faces = [[a, b, b + nv, a + nv] for a, b in segs]
        boundary.append(Words([name, {"type": ptype, "faces": faces}]))
    front = [[a, d, c, b] for (a, b, c, d), _, _ in layout.blocks]
    back = [[a + nv, b + nv, c + nv, d + nv] for (a, b, c, d), _, _ in layout.blocks]
    boundary.append(Words(["front", {"type": "patch", "faces": front}]))
    boundary.append(Words(["back", {"type": "patch", "faces": back}]))
    entries = {"vertices": pts, "blocks": blocks, "edges": edges, "boundary": boundary}
    return write_foam_dict(path, entries, header=False)
