"""Equilibrium paths of the gel under the first coupling load: load factor against peak displacement.

The loads are the first coupling loads of coarse runs at pH 4.15 (tests/data/gel_loads/README.md): the soft
gel (Nv = 2.5e-4) at the paper's 2000 Pa and at 20 kPa, the paper's gel (Nv = 1e-3) at 20 kPa, each with the
paper's transfer (gauge pressure to the outlet) and, at 20 kPa, with pressure_reference = mean (the uniform
part removed) and drained (the default transfer, the solvent's potential v p on the surface); the paper's
gel at 2000 Pa is the stable reference, and the soft gel at 2000 Pa without the
wall shows what a stage without contact (cosim.plan turns the wall off when the unloaded gel stays below 0.9
of the pipe radius) computes. Each case runs ``GelShellSolver.solve``
with its default continuation (load steps, arc-length where they fail) on the coarse gel mesh with the wall
at 1.7 mm, and records ``SolveInfo.path`` (for a load without an equilibrium: ``GelNoEquilibriumError.info``).

Writes benchmarks/limit_point_path.csv (every path point), benchmarks/limit_points.csv (the critical
points) and docs/figures/limit_point_path.png; prints the limit load factors.

    python scripts/limit_point_path.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
import csv
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solid import GelMaterial, GelNoEquilibriumError, GelShellSolver, SolveInfo, SurfaceLoad

ROOT = Path(__file__).resolve().parents[1]
LOADS = ROOT / "tests" / "data" / "gel_loads"
PATH_CSV = ROOT / "benchmarks" / "limit_point_path.csv"
LIMITS_CSV = ROOT / "benchmarks" / "limit_points.csv"
FIGURE = ROOT / "docs" / "figures" / "limit_point_path.png"
PH, PIPE = 4.15, 1.7e-3


@dataclass(frozen=True)
class Case:
    name: str
    label: str
    Nv: float
    load_file: str
    reference: str  # "outlet", "mean" or "drained" (the default transfer)
    wall: bool = True  # False: no pipe wall (how cosim.plan runs a stage whose unloaded gel is far from it)


CASES = (
    Case("soft-2000Pa", "soft gel, 2000 Pa, outlet", 2.5e-4, "soft2000", "outlet"),
    Case("soft-20kPa", "soft gel, 20 kPa, outlet", 2.5e-4, "soft20k", "outlet"),
    Case("soft-20kPa-mean", "soft gel, 20 kPa, mean", 2.5e-4, "soft20k", "mean"),
    Case("paper-20kPa", "paper gel, 20 kPa, outlet", 1e-3, "paper20k", "outlet"),
    Case("paper-2000Pa", "paper gel, 2000 Pa, outlet", 1e-3, "paper2000", "outlet"),
    Case("soft-2000Pa-nowall", "soft gel, 2000 Pa, outlet, no wall", 2.5e-4, "soft2000", "outlet", wall=False),
    Case("soft-2000Pa-drained", "soft gel, 2000 Pa, drained", 2.5e-4, "soft2000", "drained"),
    Case("soft-20kPa-drained", "soft gel, 20 kPa, drained", 2.5e-4, "soft20k", "drained"),
)


def surface_load(case: Case) -> SurfaceLoad:
    """The committed flow load with the case's pressure reference (as cosim.participants builds it)."""
    d = np.genfromtxt(LOADS / f"{case.load_file}-pH4.15.csv", delimiter=",", names=True)
    order = np.argsort(d["theta"])
    p, area = d["pressure_pa"][order], d["area_m2"][order]
    if case.reference == "drained":  # the gauge pressure as the solvent's potential v p (cosim.participants)
        return SurfaceLoad(d["theta"][order], p, drained=True)
    p_ref = 0.0 if case.reference == "outlet" else float(np.sum(p * area) / np.sum(area))
    return SurfaceLoad(d["theta"][order], p - p_ref)


def run(case: Case) -> tuple[SolveInfo, float, str]:
    solver = GelShellSolver(GelMaterial(Nv=case.Nv), 0.25e-3, 1e-3, 2.0, level="coarse",
                            pipe_radius=PIPE if case.wall else None)
    solver.solve(PH)
    t0 = time.perf_counter()
    try:
        info = solver.solve(PH, surface_load(case))
        message = ""
    except GelNoEquilibriumError as err:
        info, message = err.info, str(err)
    return info, time.perf_counter() - t0, message


def write_csvs(results: dict[str, tuple[Case, SolveInfo]]) -> None:
    PATH_CSV.parent.mkdir(parents=True, exist_ok=True)
    with PATH_CSV.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "Nv", "reference", "wall", "index", "method", "load_factor", "peak_displacement_mm",
                    "peak_radial_displacement_mm", "effective_radius_mm", "min_eigenvalue", "det_sign",
                    "negative_eigenvalues", "stable", "in_contact"])
        for case, info in results.values():
            for i, p in enumerate(info.path):
                w.writerow([case.name, case.Nv, case.reference, int(case.wall), i, p.method, f"{p.load_factor:.10f}",
                            f"{p.peak_displacement_m * 1e3:.6f}", f"{p.peak_radial_displacement_m * 1e3:.6f}",
                            f"{p.effective_radius_m * 1e3:.6f}", f"{p.min_eigenvalue:.6e}", p.det_sign,
                            p.negative_eigenvalues, int(p.stable), int(p.in_contact)])
    with LIMITS_CSV.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "outcome", "kind", "load_factor", "peak_displacement_mm", "in_contact",
                    "eigenvalue_before", "eigenvalue_after", "det_sign_before", "det_sign_after",
                    "contact_load_factor", "path_end"])
        for case, info in results.values():
            rows = info.limit_points or (None,)
            for lp in rows:
                w.writerow([case.name, info.outcome, lp.kind if lp else "", f"{lp.load_factor:.8f}" if lp else "",
                            f"{lp.peak_displacement_m * 1e3:.6f}" if lp else "", int(lp.in_contact) if lp else "",
                            f"{lp.eigenvalues[0]:.3e}" if lp else "", f"{lp.eigenvalues[1]:.3e}" if lp else "",
                            lp.det_signs[0] if lp else "", lp.det_signs[1] if lp else "",
                            "" if info.contact_load_factor is None else f"{info.contact_load_factor:.6f}",
                            info.path_end])


def plot(results: dict[str, tuple[Case, SolveInfo]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for (case, info), colour in zip(results.values(), plt.rcParams["axes.prop_cycle"].by_key()["color"],
                                    strict=False):
        u = np.array([p.peak_displacement_m * 1e3 for p in info.path])
        t = np.array([p.load_factor for p in info.path])
        stable = np.array([p.stable for p in info.path])
        order = [i for i, p in enumerate(info.path) if p.method != "landing"]
        ax.plot(u[order], t[order], "-" if case.wall else "--", color=colour, lw=1.0, alpha=0.5)
        ax.plot(u[stable], t[stable], "o", color=colour, ms=3.5, label=f"{case.label} ({info.outcome})")
        ax.plot(u[~stable], t[~stable], "o", color=colour, ms=3.5, mfc="none")
        contact = np.array([p.in_contact for p in info.path])
        ax.plot(u[contact], t[contact], "s", color=colour, ms=6, mfc="none", mew=0.6)
        for lp in info.limit_points:
            if lp.kind == "maximum":
                ax.plot(lp.peak_displacement_m * 1e3, lp.load_factor, "*", color=colour, ms=11, mec="k", mew=0.5)
                ax.annotate(f"{lp.load_factor:.3f}", (lp.peak_displacement_m * 1e3, lp.load_factor),
                            textcoords="offset points", xytext=(4, 5), fontsize=8, color=colour)
                break
    ax.axhline(1.0, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel("peak displacement of the gel surface from the pH-2 reference state (mm)")
    ax.set_ylabel("load factor (share of the first coupling load)")
    ax.set_title("Gel under the first coupling load, pH 4.15, coarse mesh, wall at 1.7 mm", fontsize=9)
    ax.text(0.99, 0.02, "filled: stable, open: unstable (tangent), square: on the wall, star: limit point",
            transform=ax.transAxes, ha="right", fontsize=7, color="0.3")
    ax.set_ylim(0.0, 1.08)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=200)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="case names (default: all)")
    args = parser.parse_args(argv)
    results: dict[str, tuple[Case, SolveInfo]] = {}
    for case in CASES:
        if args.only and case.name not in args.only:
            continue
        info, seconds, message = run(case)
        results[case.name] = (case, info)
        limit = info.limit_load_factor
        print(f"{case.name:16s} {info.outcome:15s} limit point {'-' if limit is None else f'{limit:.5f}':>8s}  "
              f"first contact {'-' if info.contact_load_factor is None else f'{info.contact_load_factor:.4f}':>7s}  "
              f"{len(info.path):3d} points  {seconds:5.1f} s  {info.path_end}")
        if message:
            print(f"    {message}")
    write_csvs(results)
    plot(results)
    print(f"wrote {PATH_CSV.relative_to(ROOT)}, {LIMITS_CSV.relative_to(ROOT)}, {FIGURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
