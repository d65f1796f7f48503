"""The gel lining of the pipe wall against its 1D radial reference: the mid-length bore radius over pH at each
mesh level, the narrowest bore (the ends' effect), and the cost.

A lining 20 thicknesses long (0.3 mm of gel in a 1.7 mm pipe, bonded along its length, no flow) is continued
in pH by the FE solver (``GelShellSolver.lining``) at each level; ``solid.reference.lining_reference`` solves the
long lining's generalised plane-strain problem. Writes benchmarks/lining_reference.csv; a pH the FE path does
not reach (past the bore surface's instability) is a row with the solver's reason and the pH of the fold.

    python scripts/lining_reference.py [--levels coarse medium fine] [--out benchmarks/lining_reference.csv]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from cosim.casedir import write_csv
from solid import GelMaterial
from solid.fem import GelShellSolver
from solid.reference import lining_reference
from solid.state import SolidError

PIPE, THICK, LENGTH = 1.7e-3, 0.3e-3, 6.0e-3
PH = [float(p) for p in np.round(np.arange(2.5, 6.01, 0.25), 2)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", nargs="+", default=["coarse", "medium", "fine"])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "benchmarks" / "lining_reference.csv"))
    args = ap.parse_args(argv)
    mat = GelMaterial()
    refs = {pH: lining_reference(mat, pH, pipe_radius=PIPE, thickness=THICK).bore_radius for pH in PH}
    rows = []
    for level in args.levels:
        solver = GelShellSolver.lining(mat, pipe_radius=PIPE, thickness=THICK, length=LENGTH, level=level)
        for pH in PH:
            row = {"level": level, "dofs": solver.dofs, "pH": pH, "bore_reference_mm": refs[pH] * 1e3}
            start = time.perf_counter()
            try:
                solver.solve(pH)
            except SolidError as exc:
                folds = [lp.pH for lp in getattr(getattr(exc, "info", None), "limit_points", ())]
                row.update(bore_fe_mm=None, relative_error=None, narrowest_mm=None,
                           limit_pH=folds[0] if folds else None, solve_time_s=time.perf_counter() - start,
                           note=str(exc).splitlines()[0][:160])
                rows.append(row)
                print(f"{level} pH {pH}: {row['note']}")
                break
            bore = solver.bore_radius()
            row.update(bore_fe_mm=bore * 1e3, relative_error=bore / refs[pH] - 1.0,
                       narrowest_mm=solver.narrowest_radius() * 1e3, limit_pH=None,
                       solve_time_s=time.perf_counter() - start, note="")
            rows.append(row)
            print(f"{level} pH {pH}: bore {bore * 1e3:.6f} mm, reference {refs[pH] * 1e3:.6f} mm, "
                  f"relative error {row['relative_error']:+.2e}, narrowest {row['narrowest_mm']:.5f} mm")
    write_csv(rows, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
