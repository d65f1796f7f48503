"""blockMesh against snappyHexMesh for the fluid mesh around the gel, on the narrow-gap geometries.

The framework meshes the pipe with a structured blockMesh whose block edges follow the gel profile
(cosim/foam/mesh.py). The alternative the OpenFOAM recipe offers is a uniform blockMesh slab, cut and
snapped to the gel surface by snappyHexMesh, then extruded to the wedge. This script builds both for the
same spherical gels (the swollen stage-1 and stage-6 gels and one with a gap of 2% of the pipe radius),
and reports cells, cells across the gap, checkMesh, meshing time, and the flow (flow rate, drag, SIMPLE
iterations, time) with the same simpleFoam settings.

    python scripts/bench_meshers.py [--radii-mm 1.0906 1.5816 1.666] [--snappy-levels 3 4 5]

Writes benchmarks/meshers.csv.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.accuracy import write_csv
from cosim.errors import CosimError
from cosim.foam import FluidSolver, run_app, sphere_profile
from cosim.foam.mesh import BlockLayout, write_block_geometry
from cosim.foam.solver import check_mesh
from cosim.scene import default_scene

SNAPPY_DICT = """FoamFile {{ version 2.0; format ascii; class dictionary; object snappyHexMeshDict; }}
castellatedMesh true;
snap            true;
addLayers       false;
geometry
{{
    gel.stl {{ type triSurfaceMesh; name gel; }}
}}
castellatedMeshControls
{{
    maxLocalCells 2000000; maxGlobalCells 4000000; minRefinementCells 0; maxLoadUnbalance 0.1;
    nCellsBetweenLevels 3;
    features ();
    refinementSurfaces {{ gel {{ level ({level} {level}); patchInfo {{ type wall; }} }} }}
    resolveFeatureAngle 30;
    refinementRegions {{ gel {{ mode distance; levels (({band} {level})); }} }}
    locationInMesh ({loc_x} {loc_r} {loc_z});
    allowFreeStandingZoneFaces true;
}}
snapControls
{{
    nSmoothPatch 3; tolerance 2.0; nSolveIter 100; nRelaxIter 5;
    nFeatureSnapIter 10; implicitFeatureSnap true; explicitFeatureSnap false; multiRegionFeatureSnap false;
}}
addLayersControls
{{
    relativeSizes true; layers {{}}; expansionRatio 1.0; finalLayerThickness 0.3; minThickness 0.1;
    nGrow 0; featureAngle 60; nRelaxIter 3; nSmoothSurfaceNormals 1; nSmoothNormals 3;
    nSmoothThickness 10; maxFaceThicknessRatio 0.5; maxThicknessToMedialRatio 0.3;
    minMedialAxisAngle 90; nBufferCellsNoExtrude 0; nLayerIter 50;
}}
meshQualityControls
{{
    maxNonOrtho 65; maxBoundarySkewness 20; maxInternalSkewness 4; maxConcave 80; minVol 1e-30;
    minTetQuality 1e-30; minArea -1; minTwist 0.02; minDeterminant 0.001; minFaceWeight 0.05;
    minVolRatio 0.01; minTriangleTwist -1; nSmoothScale 4; errorReduction 0.75;
    relaxed {{ maxNonOrtho 75; }}
}}
mergeTolerance 1e-6;
"""


def write_prismatic_stl(path: Path, profile: np.ndarray, z0: float, z1: float) -> None:
    """The gel profile swept along z from z0 to z1 (a surface the slab cuts through), as ASCII STL.

    The poles are pushed just below the axis so that the surface meets the slab's axis boundary cleanly.
    """
    p = np.array(profile, dtype=float)
    p[0, 1] = p[-1, 1] = -1e-3 * np.abs(p[:, 0]).max()
    lines = ["solid gel"]
    for (xa, ra), (xb, rb) in zip(p[:-1], p[1:], strict=True):
        n = np.array([rb - ra, -(xb - xa), 0.0])
        n /= np.linalg.norm(n) or 1.0
        for tri in (((xa, ra, z0), (xb, rb, z0), (xb, rb, z1)), ((xa, ra, z0), (xb, rb, z1), (xa, ra, z1))):
            lines.append(f"facet normal {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}\n outer loop")
            lines += [f"  vertex {x:.12g} {y:.12g} {z:.12g}" for x, y, z in tri]
            lines.append(" endloop\nendfacet")
    lines.append("endsolid gel")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


class SnappySolver(FluidSolver):
    """FluidSolver whose mesh is a uniform slab snapped to the gel by snappyHexMesh (cold solves only)."""

    def __init__(self, *args, surface_level: int = 4, background_cells_r: int = 16, **kw):
        super().__init__(*args, **kw)
        self.surface_level = surface_level
        self.background_cells_r = background_cells_r
        self.mesh_time_s = 0.0
        self._profile: np.ndarray | None = None

    def solve(self, profile, warm_start=False):
        self._profile = np.asarray(profile, dtype=float)
        return super().solve(profile, warm_start=False)

    def _mesh(self, case: Path) -> None:
        t0 = time.perf_counter()
        R, U, D = self.pipe_radius, self.upstream, self.downstream
        h = R / self.background_cells_r
        nx = int(round((U + D) / h))
        v = np.array([[-U, 0.0], [D, 0.0], [D, R], [-U, R]])
        patches = {"inlet": ("patch", [(3, 0)]), "outlet": ("patch", [(1, 2)]), "pipe": ("wall", [(2, 3)]),
                   "gel": ("wall", []), "axis": ("empty", [(0, 1)])}
        layout = BlockLayout(v, [((0, 1, 2, 3), (nx, self.background_cells_r), [1.0, 1.0])], [], patches, gap_min=R)
        write_block_geometry(layout, case / "system" / "blockGeometry", thickness=h)
        write_prismatic_stl(case / "constant" / "triSurface" / "gel.stl", self._profile, -0.5 * h, 1.5 * h)
        a = float(np.max(self._profile[:, 1]))
        band = max(R - a, h / 2 ** self.surface_level)  # the whole gap at the surface level
        (case / "system" / "snappyHexMeshDict").write_text(SNAPPY_DICT.format(
            level=self.surface_level, band=f"{band:.6g}",
            loc_x=f"{-0.9 * U:.6g}", loc_r=f"{0.5 * R:.6g}", loc_z=f"{0.5 * h:.6g}"))
        t = min(self.timeout_s, 900)
        run_app("blockMesh", case=case, timeout_s=t)
        run_app("snappyHexMesh", case=case, args=["-overwrite"], timeout_s=t)
        run_app("extrudeMesh", case=case, timeout_s=t)
        for f in ("cellLevel", "pointLevel", "level0Edge", "surfaceIndex"):
            stale = case / "constant" / "polyMesh" / f
            if stale.exists():
                stale.unlink()
        check_mesh(case, timeout_s=t)
        self.mesh_time_s = time.perf_counter() - t0


def mesh_stats(case: Path, a: float, R: float, wedge_deg: float) -> dict:
    """Cells, cells across the gap above the gel's equator, and checkMesh's verdict for a case."""
    import pyvista as pv

    (case / "case.foam").touch()
    reader = pv.POpenFOAMReader(str(case / "case.foam"))
    reader.enable_all_patch_arrays()
    mesh = reader.read()["internalMesh"]
    phi = math.radians(wedge_deg) / 2
    p0 = (0.0, (a + 1e-9) * math.cos(phi), (a + 1e-9) * math.sin(phi))
    p1 = (0.0, (R - 1e-9) * math.cos(phi), (R - 1e-9) * math.sin(phi))
    across = len(mesh.find_cells_intersecting_line(p0, p1))
    log = (case / "log.checkMesh").read_text()
    failed = "Failed" in log and "mesh checks" in log
    nonorth = next((ln.split("Max:")[1].split()[0] for ln in log.splitlines() if "non-orthogonality Max" in ln), "")
    return {"cells": int(mesh.n_cells), "cells_across_gap": across, "checkmesh_ok": not failed,
            "max_non_orthogonality": float(nonorth) if nonorth else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radii-mm", type=float, nargs="+", default=[1.0906, 1.5816, 1.666])
    ap.add_argument("--block-levels", nargs="+", default=["coarse", "medium"])
    ap.add_argument("--snappy-levels", type=int, nargs="+", default=[3, 4, 5])
    ap.add_argument("--out", default="benchmarks/meshers.csv")
    ap.add_argument("--work", default=None)
    args = ap.parse_args(argv)
    sc = default_scene()
    g, fl = sc.geometry, sc.fluid
    R = g.pipe_radius_mm * 1e-3
    common = dict(pipe_radius=R, upstream=g.upstream_mm * 1e-3, downstream=g.downstream_mm * 1e-3,
                  inlet_pressure_pa=fl.inlet_pressure_pa, outlet_pressure_pa=fl.outlet_pressure_pa,
                  density=fl.density, viscosity=fl.viscosity_pa_s, model="kOmegaSST", inlet=fl.inlet,
                  tolerance=1e-5, timeout_s=1800)
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-meshers-"))
    rows = []
    for a_mm in args.radii_mm:
        a = a_mm * 1e-3
        profile = sphere_profile(a)
        variants = [("blockMesh", lv, None) for lv in args.block_levels]
        variants += [("snappyHexMesh", "coarse", s) for s in args.snappy_levels]
        for mesher, level, s_level in variants:
            name = f"r{a_mm:g}-{mesher}-{level if s_level is None else s_level}"
            case = work / name
            shutil.rmtree(case, ignore_errors=True)
            if s_level is None:
                fs = FluidSolver(case, level=level, **common)
            else:
                fs = SnappySolver(case, level=level, surface_level=s_level, **common)
            row = {"gel_radius_mm": a_mm, "gap_mm": (R - a) * 1e3, "mesher": mesher,
                   "level": level if s_level is None else f"surface level {s_level}"}
            t0 = time.perf_counter()
            try:
                res = fs.solve(profile, warm_start=False)
            except CosimError as exc:
                row["error"] = str(exc).splitlines()[0]
                print(f"{name}: {row['error']}")
                if (case / "log.checkMesh").exists():
                    row.update(mesh_stats(case, a, R, fs.wedge_angle_deg))
                rows.append(row)
                continue
            row.update(mesh_stats(case, a, R, fs.wedge_angle_deg))
            row.update(mesh_time_s=getattr(fs, "mesh_time_s", None), converged=res.converged,
                       iterations=res.iterations, wall_time_s=time.perf_counter() - t0,
                       flow_rate_m3s=res.flow_rate_m3s, drag_n=res.drag_n, settings=res.settings)
            rows.append(row)
            print(f"{name}: {row['cells']} cells, {row['cells_across_gap']} across the gap, "
                  f"Q {res.flow_rate_m3s:.5g}, drag {res.drag_n:.5g}, {res.iterations} its, "
                  f"{row['wall_time_s']:.1f} s", flush=True)
    write_csv(rows, args.out)
    print(f"written {args.out} (cases in {work})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
