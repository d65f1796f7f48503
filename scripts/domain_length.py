"""How far the answer depends on the pipe's length: flow rate and FAR against upstream and downstream length.

The scene fixes 2000 Pa between the inlet (total pressure) and the outlet (static), so a longer pipe
spends more of the drive on wall friction and less on the valve. This reruns the paper's first and last
stages (two-way FSI, the default drained load, coarse mesh unless --mesh says otherwise) with one length
changed at a time (halved and doubled), and reports the change of the FSI flow rate and the FAR against
the default lengths; the defaults are adequate where doubling a length moves the answer less than the mesh
error of the level (docs/accuracy.md). A row whose flow needed the fallback numerics says so (``fluid_numerics``):
its change is the discretisation's, and the error budget leaves it out.
Prints a table and writes benchmarks/domain_length.csv.

    python scripts/domain_length.py [--mesh coarse] [--stages 1 6] [--work DIR]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from cosim.casedir import stage_dir_name, write_csv
from cosim.progress import Reporter
from cosim.runner import run_scene
from cosim.scene import load_scene

# (upstream, downstream) in mm: the default (6, 15), then each length halved and doubled with the other fixed,
# and the downstream pipe at 4x and 8x (where the gap's jet has room to mix out before the open end)
VARIANTS = {"default": (6.0, 15.0), "up3": (3.0, 15.0), "up12": (12.0, 15.0), "down7.5": (6.0, 7.5),
            "down30": (6.0, 30.0), "down60": (6.0, 60.0), "down120": (6.0, 120.0)}
QUANTITIES = ("flow_rate_no_fsi_m3s", "flow_rate_fsi_m3s", "radius_fsi_mm", "far", "drag_fsi_n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default="coarse", help="mesh level (default coarse)")
    ap.add_argument("--stages", type=int, nargs="+", default=[1, 6], help="paper stages (1-6)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default="benchmarks/domain_length.csv")
    ap.add_argument("--work", default=None, help="directory for the runs (default: a temporary one)")
    args = ap.parse_args(argv)
    base = load_scene(None)
    work = Path(args.work or tempfile.mkdtemp(prefix="domain-length-"))
    rep = Reporter()
    rows = []
    pH = [base.stages.pH[s - 1] for s in args.stages]
    for name in args.variants:
        up, down = VARIANTS[name]
        scene = (base.replace("geometry", upstream_mm=up, downstream_mm=down)
                 .replace("stages", pH=pH).replace("mesh", level=args.mesh))
        scene = scene.replace("closure", fsi=False)
        rep.line(f"{name}: upstream {up} mm, downstream {down} mm")
        outcome = run_scene(scene, work / name, fresh=True, reporter=Reporter(quiet=True))
        if outcome.error is not None:
            rep.line(f"  failed: {str(outcome.error).splitlines()[0]}")
        for i, (stage, r) in enumerate(zip(args.stages, outcome.results["stages"], strict=False), start=1):
            heads = end_heads(work / name / stage_dir_name(i, r["pH"]) / "fluid", scene.fluid.density)
            rows.append({"variant": name, "upstream_mm": up, "downstream_mm": down, "stage": stage, "pH": r["pH"],
                         "outcome": r["outcome"], "fluid_numerics": r.get("fluid_numerics"),
                         **{q: r.get(q) for q in QUANTITIES}, **heads,
                         "wall_time_s": r.get("wall_time_s")})
            rep.line(f"  stage {stage}: Q_FSI {r.get('flow_rate_fsi_m3s')}, FAR {r.get('far')}")
    _changes(rows)
    if rows:
        write_csv(rows, args.out)
    print("| variant | up (mm) | down (mm) | stage | numerics | Q no-FSI (m^3/s) | Q FSI | FAR | dQ_FSI | dFAR | "
          "dissipated (Pa) | exit kinetic (Pa) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        lost = (None if r.get("inlet_total_pa") is None else r["inlet_total_pa"] - r["outlet_total_pa"])
        print(f"| {r['variant']} | {r['upstream_mm']:g} | {r['downstream_mm']:g} | {r['stage']} | "
              f"{r.get('fluid_numerics')} | "
              f"{_g(r['flow_rate_no_fsi_m3s'])} | {_g(r['flow_rate_fsi_m3s'])} | {_g(r['far'])} | "
              f"{_pct(r.get('flow_rate_fsi_change'))} | {_pct(r.get('far_change'))} | {_f(lost)} | "
              f"{_f(r.get('outlet_kinetic_pa'))} |")
    print(f"written {args.out}")
    return 0


def end_heads(case: Path, density: float) -> dict[str, float | None]:
    """Where the drive goes, from the final flow of the coupled stage's case: the flux-weighted total pressure
    (static + 1/2 rho |U|^2, Pa) through the inlet and the outlet and the outlet's kinetic part. The inlet's
    total is the drive; inlet minus outlet is what the valve and the pipe dissipate; the outlet's kinetic head
    leaves through the open end (an exit loss, part of "2000 Pa" as the scene states it). None where the case
    is not there."""
    import numpy as np
    import pyvista as pv

    if not (case / "case.foam").is_file():
        return {"inlet_total_pa": None, "outlet_total_pa": None, "outlet_kinetic_pa": None}
    reader = pv.POpenFOAMReader(str(case / "case.foam"))
    reader.set_active_time_value(reader.time_values[-1])
    boundary = reader.read()["boundary"]  # one read of the final time for both ends
    out = {}
    for name in ("inlet", "outlet"):
        patch = boundary[name].compute_cell_sizes(length=False, area=True, volume=False)
        area, u, p = patch.cell_data["Area"], patch.cell_data["U"], patch.cell_data["p"]
        flux = u[:, 0] * area  # both ends are planes normal to the axis, the flow along +x
        kinetic = 0.5 * np.sum(u * u, axis=1)
        out[f"{name}_total_pa"] = float(density * np.sum((p + kinetic) * flux) / np.sum(flux))
        if name == "outlet":
            out["outlet_kinetic_pa"] = float(density * np.sum(kinetic * flux) / np.sum(flux))
    return out


def _changes(rows: list[dict]) -> None:
    """Each row's relative change in Q_FSI and FAR against the default lengths' run of the same stage."""
    for r in rows:
        ref = next((o for o in rows if o["variant"] == "default" and o["stage"] == r["stage"]), None)
        for q, key in (("flow_rate_fsi_m3s", "flow_rate_fsi_change"), ("far", "far_change")):
            if ref is not None and r.get(q) is not None and ref.get(q):
                r[key] = r[q] / ref[q] - 1.0


def _g(v) -> str:
    return "-" if v is None else f"{v:.5g}"


def _f(v) -> str:
    return "-" if v is None else f"{v:.0f}"


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:+.3f}%"


if __name__ == "__main__":
    raise SystemExit(main())
