"""Benchmark of the gel solver: bonded shell from pH 2 to 5.6 on every mesh level, and free swelling.

Prints a table (level, DOFs, Newton iterations, continuation steps, wall time, time per Newton iteration
per 1000 DOFs, error of the outer surface against the 1D solve_bvp reference). With --json PATH the rows
are also written as JSON.

    python scripts/bench_solid.py [--levels coarse medium fine xfine] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from solid import GelMaterial, GelShellSolver, core_shell_reference, free_swelling_stretch
from solid.mesh import LEVELS


def bench_levels(levels: list[str], pH: float = 5.6, repeat: int = 2) -> list[dict]:
    material = GelMaterial()
    reference = core_shell_reference(material, pH)
    rows = []
    for level in levels:
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            solver = GelShellSolver(material, level=level)
            t1 = time.perf_counter()
            info = solver.solve(pH)
            t2 = time.perf_counter()
            best = min(best, t2 - t1)
        rho = np.linalg.norm(solver.surface_points(), axis=1)
        rows.append(
            {
                "level": level,
                "dofs": solver.dofs,
                "newton_iterations": info.newton_iterations,
                "continuation_steps": info.continuation_steps,
                "setup_s": t1 - t0,
                "solve_s": best,
                "ms_per_iteration_per_kdof": 1e6 * best / info.newton_iterations / solver.dofs,
                "max_rel_error": float(np.abs(rho / reference.outer_radius - 1).max()),
                "r_eff_rel_error": solver.effective_radius() / reference.outer_radius - 1,
            }
        )
    return rows


def bench_free_swelling(n: int = 10_000, repeat: int = 5) -> float:
    material = GelMaterial()
    pH = np.linspace(0.0, 14.0, n)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        free_swelling_stretch(material, pH)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", default=list(LEVELS), choices=list(LEVELS))
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args()
    rows = bench_levels(args.levels)
    head = f"{'level':<7} {'DOFs':>6} {'Newton':>6} {'steps':>5} {'solve s':>8} {'ms/it/kDOF':>10}"
    print("bonded shell, pH 2 -> 5.6, no load (best of 2)")
    print(head + f" {'max |r/r_ref-1|':>16} {'r_eff/r_ref-1':>14}")
    for r in rows:
        print(
            f"{r['level']:<7} {r['dofs']:>6} {r['newton_iterations']:>6} {r['continuation_steps']:>5} "
            f"{r['solve_s']:>8.3f} {r['ms_per_iteration_per_kdof']:>10.2f} "
            f"{r['max_rel_error']:>16.2e} {r['r_eff_rel_error']:>14.2e}"
        )
    t_free = bench_free_swelling()
    print(f"free swelling, 10^4 pH values in [0, 14]: {t_free * 1e3:.1f} ms")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"levels": rows, "free_swelling_1e4_s": t_free}, fh, indent=2)


if __name__ == "__main__":
    main()
