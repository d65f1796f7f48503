"""How well the shape-pressure surrogate's F' predicts the real pressure change from no-FSI to FSI flow.

For every stage directory of a finished run (``cosim run``), the carried-pressure model of the no-FSI
flow (cosim.surrogate.CarriedPressureModel, calibrated on surface_no_fsi.csv and profile_no_fsi.csv) is
linearised and applied to the FSI displacement (profile_fsi.csv - profile_no_fsi.csv); the prediction is
compared with the real change of the surface pressure (surface_fsi.csv), as a root mean square over the
surface weighted by sin(theta) (the surface-of-revolution area), relative to the change itself (zero
prediction: 100%).

    python scripts/surrogate_check.py runs/paper
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cosim.surrogate import CarriedPressureModel


def _surface(path: Path) -> tuple[np.ndarray, np.ndarray]:
    s = np.genfromtxt(path, delimiter=",", names=True)
    order = np.argsort(s["theta"])
    return s["theta"][order], s["pressure_pa"][order]


def prediction_error(stage_dir: Path) -> tuple[float, float]:
    """(relative r.m.s. error of the linearised prediction, r.m.s. of the real change in Pa) for a stage."""
    theta, p0 = _surface(stage_dir / "surface_no_fsi.csv")
    theta1, p1 = _surface(stage_dir / "surface_fsi.csv")
    x0 = np.genfromtxt(stage_dir / "profile_no_fsi.csv", delimiter=",", skip_header=1)
    x1 = np.genfromtxt(stage_dir / "profile_fsi.csv", delimiter=",", skip_header=1)
    real = np.interp(theta, theta1, p1) - p0
    predicted = CarriedPressureModel(theta, x0, p0).jacobian() @ (x1 - x0).ravel()
    w = np.sin(theta)
    return (float(np.sqrt(np.sum(w * (predicted - real) ** 2) / np.sum(w * real**2))),
            float(np.sqrt(np.sum(w * real**2) / np.sum(w))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a finished run's output directory")
    args = ap.parse_args(argv)
    stages = sorted(d for d in Path(args.run).glob("stage-*") if (d / "surface_fsi.csv").exists())
    if not stages:
        print(f"no stage with surface_fsi.csv in {args.run}", file=sys.stderr)
        return 1
    for d in stages:
        err, size = prediction_error(d)
        print(f"{d.name}: real change {size:.1f} Pa r.m.s., linearised carried-pressure prediction off by "
              f"{100 * err:.0f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
