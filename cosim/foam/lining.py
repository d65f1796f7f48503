"""Structured five-block mesh of the pipe through a gel lining bonded to the wall (the second device's fluid side).

The gel is an annular lining bonded to the pipe wall along a length; the flow passes through its bore and
through the empty pipe up- and downstream. Its wetted outline in the (x, r) half plane runs from the upstream
bonded corner W1 (on the wall) down the upstream end face to the bore corner C1, along the bore to C2 and up
the downstream end face to W2. Five blocks, each with a fixed cell count per level (a warm start maps cell by
cell, as for the sphere's blocks)::

    T0 -------------- W1                    W2 -------------------- T3     r = R (wall)
    |   inlet upper   |       gel           |      outlet upper      |
    J0 -------------- C1 ~~~~~ bore ~~~~~~ C2 --------------------- J3
    |   inlet lower   |       bore block    |      outlet lower      |
    X0 -------------- A1 ------------------ A2 --------------------- X3    r = 0 (axis)

The end faces (W1-C1, C2-W2) and the bore (C1-C2) are polyLine edges through the outline's points. The
patches are those of the sphere's layout (cosim.foam.mesh), so the same template, boundary conditions and
function objects run on either device.
"""

from __future__ import annotations

import numpy as np

from solid.mesh import surface_angle

from ..errors import MeshError
from .mesh import (
    BlockLayout,
    MeshLevel,
    axial_cells,
    axial_extension,
    block_layout,
    check_blocks,
    two_sided_grading,
)

__all__ = ["LINING_FACING", "lining_corners", "lining_pole", "normalise_lining", "lining_layout"]

#: The orientation of a lining's surface angle: it is measured from the wall towards the axis
LINING_FACING = -1.0


def normalise_lining(outline: np.ndarray, pipe_radius: float | None = None) -> np.ndarray:
    """Validate a lining's wetted outline and return it as a float (n, 2) array with its ends exactly on the wall.

    Checks: (x, r) points in m from the upstream bonded corner to the downstream one (larger x), both on the wall
    (r = ``pipe_radius`` within 1e-9 of it; None: the first point's r is the wall), interior points strictly
    inside the pipe (0 < r < R) and the surface angle about the bonded corners' midpoint strictly decreasing
    (the outline is star-shaped about that point, so sorting faces by the angle keeps the outline's order)."""
    p = np.array(outline, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 4:
        raise MeshError(f"lining outline must be an (n >= 4, 2) array of (x, r) points, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise MeshError("lining outline contains NaN or infinite coordinates")
    R = float(p[0, 1] if pipe_radius is None else pipe_radius)
    if not R > 0:
        raise MeshError(f"pipe radius must be positive, got {R!r} m")
    tol = 1e-9 * R
    if abs(p[0, 1] - R) > tol or abs(p[-1, 1] - R) > tol:
        raise MeshError(f"lining outline must start and end on the pipe wall (r = {R:.6g} m, its bonded corners); "
                        f"got r = {p[0, 1]:.9g} m at the start and {p[-1, 1]:.9g} m at the end")
    if not p[-1, 0] > p[0, 0]:
        raise MeshError(f"lining outline must run from the upstream bonded corner to the downstream one; got x = "
                        f"{p[0, 0]:.6g} m to {p[-1, 0]:.6g} m")
    inner = p[1:-1, 1]
    if np.any(inner <= 0) or np.any(inner >= R):
        i = 1 + int(np.argmax((inner <= 0) | (inner >= R)))
        raise MeshError(f"lining outline interior points must lie strictly inside the pipe (0 < r < {R:.6g} m); "
                        f"point {i} of {len(p)} has r = {p[i, 1]:.6g} m")
    p[0, 1] = p[-1, 1] = R
    theta = surface_angle(p[:, 0], p[:, 1], pole=lining_pole(p, R), facing=LINING_FACING)
    if np.any(np.diff(theta) >= 0):
        i = int(np.argmax(np.diff(theta) >= 0))
        raise MeshError(f"lining outline is not star-shaped about the bonded corners' midpoint (surface angle not "
                        f"decreasing at point {i + 1} of {len(p)}: x = {p[i + 1, 0]:.6g} m, r = {p[i + 1, 1]:.6g} m)")
    return p


def lining_pole(outline: np.ndarray, pipe_radius: float) -> tuple[float, float]:
    """The centre of a lining's surface angle: the midpoint of its two bonded corners (x, R), m."""
    return 0.5 * (float(outline[0, 0]) + float(outline[-1, 0])), float(pipe_radius)


def lining_corners(outline: np.ndarray, *, pipe_radius: float | None = None) -> tuple[int, int]:
    """The indices of the bore corners C1 and C2 of a lining outline (``normalise_lining`` checks it): the interior
    point of sharpest turning upstream and downstream of the bonded corners' midpoint."""
    p = normalise_lining(outline, pipe_radius)
    a, b = p[1:-1] - p[:-2], p[2:] - p[1:-1]
    turning = np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1)))
    x = p[1:-1, 0]
    xm = lining_pole(p, p[0, 1])[0]
    corners = []
    for side, half in (("upstream", x < xm), ("downstream", x > xm)):
        if not half.any():
            raise MeshError(f"lining outline has no interior point {side} of the bonded corners' midpoint "
                            f"x = {xm:.6g} m (no bore corner there)")
        corners.append(1 + int(np.flatnonzero(half)[np.argmax(turning[half])]))
    return corners[0], corners[1]


def _edge_points(p: np.ndarray, i: int, j: int) -> np.ndarray:
    """The outline's points strictly between indices i < j: a polyLine's interior (the midpoint of a straight
    side without any, so that every gel side is an edge of the layout)."""
    inner = p[i + 1 : j]
    return inner if len(inner) else 0.5 * (p[i] + p[j])[None, :]


def lining_layout(outline: np.ndarray | None, *, pipe_radius: float, upstream: float, downstream: float,
                  level: MeshLevel) -> BlockLayout:
    """The block structure of the pipe through a lining ``outline`` (None: the empty pipe, ``block_layout``'s);
    lengths in m, ``upstream`` / ``downstream`` the pipe before / after x = 0. MeshError for an outline that is
    not a lining's or that leaves too little pipe beside it."""
    if outline is None:
        return block_layout(None, pipe_radius=pipe_radius, upstream=upstream, downstream=downstream, level=level)
    R, U, D = float(pipe_radius), float(upstream), float(downstream)
    p = normalise_lining(outline, R)
    i1, i2 = lining_corners(p, pipe_radius=R)
    W1, C1, C2, W2 = p[0], p[i1], p[i2], p[-1]
    if p[:, 0].min() <= -U + 0.1 * R or p[:, 0].max() >= D - 0.1 * R:
        raise MeshError(f"pipe too short for the lining: the gel spans x = {p[:, 0].min():.4g} .. "
                        f"{p[:, 0].max():.4g} m, pipe from {-U:.4g} to {D:.4g} m")
    names = ["X0", "A1", "A2", "X3", "J3", "T3", "W2", "C2", "C1", "W1", "T0", "J0"]
    coords = [(-U, 0), (C1[0], 0), (C2[0], 0), (D, 0), (D, C2[1]), (D, R), W2, C2, C1, W1, (-U, R), (-U, C1[1])]
    v = np.array(coords, dtype=float)
    ix = {n: i for i, n in enumerate(names)}
    blocks = _lining_blocks(ix, level, C1[0] + U, D - C2[0],
                            axial_extension(level, pipe_radius=R, upstream=U, downstream=D))
    edges = [(ix["W1"], ix["C1"], _edge_points(p, 0, i1)), (ix["C1"], ix["C2"], _edge_points(p, i1, i2)),
             (ix["C2"], ix["W2"], _edge_points(p, i2, len(p) - 1))]
    patches = {  # each patch's edges in the boundary's counter-clockwise order, as the sphere's layout
        "inlet": ("patch", [(ix["T0"], ix["J0"]), (ix["J0"], ix["X0"])]),
        "outlet": ("patch", [(ix["X3"], ix["J3"]), (ix["J3"], ix["T3"])]),
        "pipe": ("wall", [(ix["T3"], ix["W2"]), (ix["W1"], ix["T0"])]),
        "gel": ("wall", [(ix["W2"], ix["C2"]), (ix["C2"], ix["C1"]), (ix["C1"], ix["W1"])]),
        "axis": ("empty", [(ix["X0"], ix["A1"]), (ix["A1"], ix["A2"]), (ix["A2"], ix["X3"])]),
    }
    check_blocks(v, blocks, names)
    return BlockLayout(v, blocks, edges, patches, gap_min=float(p[:, 1].min()), names=ix, mesher="lining",
                       reason="fluid_mesher = 'lining'", pole=lining_pole(p, R), facing=LINING_FACING)


def _lining_blocks(ix: dict[str, int], level: MeshLevel, inlet_length: float, outlet_length: float,
                   ext: tuple[tuple[int, float], ...]) -> list:
    """The five blocks (corners, cells, grading): radially n_cap cells below the bore corners' radius, graded
    to the bore, and n_gap across the end faces, refined at the wall and at the corners' radius; axially the
    inlet / outlet counts graded towards the gel (``axial_cells``) and n_arc uniform cells along the bore."""
    L = level
    g_gap = two_sided_grading(L.gap_grading)
    n_in, g_in = axial_cells(L.n_inlet, 1.0 / L.axial_grading, inlet_length, ext[0], far_end="first")
    n_out, g_out = axial_cells(L.n_outlet, L.axial_grading, outlet_length, ext[1], far_end="last")
    return [
        ((ix["X0"], ix["A1"], ix["C1"], ix["J0"]), (n_in, L.n_cap), [g_in, L.wall_grading]),
        ((ix["J0"], ix["C1"], ix["W1"], ix["T0"]), (n_in, L.n_gap), [g_in, g_gap]),
        ((ix["A1"], ix["A2"], ix["C2"], ix["C1"]), (L.n_arc, L.n_cap), [1.0, L.wall_grading]),
        ((ix["A2"], ix["X3"], ix["J3"], ix["C2"]), (n_out, L.n_cap), [g_out, L.wall_grading]),
        ((ix["C2"], ix["J3"], ix["T3"], ix["W2"]), (n_out, L.n_gap), [g_out, g_gap]),
    ]
