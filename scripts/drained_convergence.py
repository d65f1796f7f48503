"""Mesh convergence of the drained gel response over the gel mesh levels (solid/mesh.py LEVELS).

The bonded shell swollen to pH 5 under a flow-like drained load: surface pressure 1000 (1 - cos theta) Pa
(2000 Pa at the upstream pole, 0 at the downstream one) and shear 60 sin theta Pa. For each level it
reports the effective radius, its change under the load, the axial displacement of the outer equator,
the axial force on the core and the drop of mu/v across the core (upstream minus downstream core pole),
with the difference to the finest level and the observed order log2(|q_(h) - q_(h/2)| / |q_(h/2) - q_(h/4)|)
(each level halves h). Prints the table and writes benchmarks/drained_convergence.csv.

    python scripts/drained_convergence.py [--levels coarse medium fine xfine] [--csv PATH]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from solid import GelMaterial, GelShellSolver, SurfaceLoad
from solid.mesh import LEVELS

PH = 5.0
QUANTITIES = ("r_eff_mm", "dr_eff_um", "equator_shift_um", "core_force_mN", "core_mu_drop_pa")
CSV_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "drained_convergence.csv"


def flow_like_load() -> SurfaceLoad:
    """The drained load of the study (Pa), tabulated finely enough (0.05 deg) that the kinks of its linear
    interpolant do not limit the convergence of the surface quadrature on the finest mesh."""
    theta = np.linspace(0.0, np.pi, 3601)
    return SurfaceLoad(theta, 1000.0 * (1.0 - np.cos(theta)), 60.0 * np.sin(theta), drained=True)


def _node(solver: GelShellSolver, x: float, r: float) -> int:
    """Mesh node at the reference point (x, r) in m (exact: every level has a node there)."""
    d = np.linalg.norm(solver.mesh.doflocs * solver.gel_radius - np.array([[x], [r]]), axis=0)
    k = int(np.argmin(d))
    if d[k] > 1e-12:
        raise ValueError(f"no mesh node at ({x}, {r}) m (nearest {d[k]:.3e} m away)")
    return k


def solve_level(level: str, material: GelMaterial | None = None) -> dict:
    """One row of the study: the drained response on the gel mesh ``level``."""
    material = material or GelMaterial()
    solver = GelShellSolver(material, level=level)
    solver.solve(PH)
    free_radius = solver.effective_radius()
    info = solver.solve(PH, flow_like_load())
    f = solver.fields()
    a, b = solver.core_radius, solver.gel_radius
    equator = _node(solver, 0.0, b)
    mu = f["mu_over_v"]
    return {
        "level": level,
        "n_theta": LEVELS[level]["n_theta"],
        "dofs": solver.dofs + solver.mesh.doflocs.shape[1],
        "newton_iterations": info.newton_iterations,
        "r_eff_mm": solver.effective_radius() * 1e3,
        "dr_eff_um": (solver.effective_radius() - free_radius) * 1e6,
        "equator_shift_um": f["displacement"][equator, 0] * 1e6,
        "core_force_mN": solver.core_axial_force() * 1e3,
        "core_mu_drop_pa": mu[_node(solver, -a, 0.0)] - mu[_node(solver, a, 0.0)],
    }


def add_errors(rows: list[dict]) -> list[dict]:
    """Differences to the finest level and observed orders from three consecutive levels (in place)."""
    for q in QUANTITIES:
        finest = rows[-1][q]
        for i, row in enumerate(rows):
            row[f"{q}_err_finest"] = row[q] - finest
            if i + 2 < len(rows):
                d1, d2 = rows[i][q] - rows[i + 1][q], rows[i + 1][q] - rows[i + 2][q]
                row[f"{q}_order"] = float(np.log2(abs(d1 / d2))) if d2 != 0.0 else float("nan")
            else:
                row[f"{q}_order"] = float("nan")
    return rows


def print_table(rows: list[dict]) -> None:
    head = f"{'level':>7} {'dofs':>6} {'newton':>6}" + "".join(f" {q:>17} {'err':>9} {'order':>5}" for q in QUANTITIES)
    print(head)
    for r in rows:
        line = f"{r['level']:>7} {r['dofs']:>6d} {r['newton_iterations']:>6d}"
        for q in QUANTITIES:
            line += f" {r[q]:>17.10g} {r[q + '_err_finest']:>9.2e} {r[q + '_order']:>5.2f}"
        print(line)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", default=list(LEVELS), choices=list(LEVELS))
    parser.add_argument("--csv", type=Path, default=CSV_PATH)
    args = parser.parse_args(argv)
    rows = add_errors([solve_level(level) for level in args.levels])
    print(f"drained bonded shell, pH {PH}, p = 1000 (1 - cos theta) Pa, tau = 60 sin theta Pa")
    print_table(rows)
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.csv}")
    return rows


if __name__ == "__main__":
    main()
