"""The batch driver: runs a scene's plan stage by stage into a resumable output directory.

Per pH stage (each step only when the plan asks for it):
  1. swell the gel (continuation from the previous stage's state)       -> radius without FSI
  2. if the gel reaches the wall: the valve is closed, no CFD runs
  3. mesh the flow around the swollen shape and solve it (rigid gel)    -> the paper's "without FSI"
  4. couple gel and flow to a steady fixed point                        -> "with FSI"
The stage's results, its status and the gel state are written atomically before the next stage starts.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import importlib.metadata
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import casedir
from .casedir import OutputWriteError
from .coupling import InexactFluid, couple, make_accelerator
from .errors import ConvergenceError, CosimError, SolverError
from .participants import (
    FlowLoad,
    FluidParticipant,
    GelParticipant,
    gap_of,
    peak_radius,
    resample_profile,
    surface_arrays,
    surface_force,
)
from .plan import Plan, StagePlan, gel_material, make_plan
from .progress import Reporter
from .report import export_fluid_vtu, write_pvd
from .scene import Scene, scene_to_toml

__all__ = ["run_scene", "RunOutcome", "RESULT_FIELDS", "CLOSURE_GAP_FRACTION", "flow_area_reduction", "code_versions"]

# A gap below this fraction of the pipe radius counts as a closed valve: no CFD, blocked-flow loads.
CLOSURE_GAP_FRACTION = 0.01
_FORMAT = 2  # the stage directory's layout (2: npz state files and verified file lists in status.json)
_GEL_STATE = "solid_state.npz"
_ACCELERATOR_STATE = "accelerator.npz"

RESULT_FIELDS = (
    "stage",
    "pH",
    "radius_no_fsi_mm",
    "radius_fsi_mm",
    "far",
    "max_velocity_no_fsi_ms",
    "max_velocity_fsi_ms",
    "flow_rate_no_fsi_m3s",
    "flow_rate_fsi_m3s",
    "drag_no_fsi_n",
    "drag_fsi_n",
    "coupling_iterations",
    "predicted_start",
    "fluid_solves",
    "fluid_iterations",
    "fluid_iterations_no_fsi",
    "converged",
    "valve_closed_no_fsi",
    "valve_closed",
    "fsi",
    "flow_model",
    "fluid_numerics",
    "pressure_reference",
    "stretch_outer",
    "fluid_time_s",
    "fluid_time_no_fsi_s",
    "solid_time_s",
    "wall_time_s",
)


def flow_area_reduction(pipe_radius: float, r_no_fsi: float, r_fsi: float) -> float:
    """FAR = (A_noFSI - A_FSI) / A_noFSI with A = pi (R_pipe^2 - r_eff^2), clipped to [.., 1] at closure."""
    a_no = math.pi * (pipe_radius**2 - min(r_no_fsi, pipe_radius) ** 2)
    a_fsi = math.pi * (pipe_radius**2 - min(r_fsi, pipe_radius) ** 2)
    if a_no <= 0.0:
        return 1.0
    return (a_no - a_fsi) / a_no


@dataclass
class RunOutcome:
    """The results of a run and where they were written."""

    out: Path
    results: dict
    reused_stages: int
    error: CosimError | None = None


def _gel_solver(scene: Scene, contact: bool):
    from solid import GelShellSolver

    geo = scene.geometry
    return GelShellSolver(
        gel_material(scene),
        core_radius=geo.core_radius_mm * 1e-3,
        gel_radius=geo.gel_radius_mm * 1e-3,
        reference_pH=scene.gel.reference_pH,
        core=scene.gel.core,
        level=scene.mesh.solid,
        pipe_radius=geo.pipe_radius_mm * 1e-3 if contact else None,
    )


def _fluid_solver(scene: Scene, case_dir: Path, model: str, reporter: Reporter):
    from .foam import FluidSolver

    geo, fl = scene.geometry, scene.fluid
    return FluidSolver(
        case_dir,
        pipe_radius=geo.pipe_radius_mm * 1e-3,
        upstream=geo.upstream_mm * 1e-3,
        downstream=geo.downstream_mm * 1e-3,
        inlet_pressure_pa=fl.inlet_pressure_pa,
        outlet_pressure_pa=fl.outlet_pressure_pa,
        density=fl.density,
        viscosity=fl.viscosity_pa_s,
        model=model,
        inlet=fl.inlet,
        level=scene.mesh.fluid,
        tolerance=_fluid_tolerance(scene.coupling.tolerance),
        progress=reporter,
        status=reporter.status,
        detail=reporter.detail,
        processes=fl.processes,
        timeout_s=fl.timeout_s,
        mesh_motion=fl.mesh_motion,
    )


def _fluid_tolerance(coupling_tolerance: float) -> float:
    """Fluid settling tolerance of a converged coupling iterate: two decades below the coupling's, floored at 1e-6.

    Measured with scripts/bench_coupling.py (coarse, IQN-ILS, coupling 1e-4, docs/coupling.md): with the
    early iterations solved loosely (coupling.inexact_fluid) the final 1e-6 costs fewer SIMPLE iterations
    per stage than 1e-5 for every solve did, and the coupling residual no longer stalls on fluid noise
    (stages 4-6 took 6 iterations instead of 7-8). Below 1e-6 runs near closure wander (RANS limit cycle).
    """
    return max(1e-6, 0.01 * coupling_tolerance)


def _rigid_profile(scene: Scene, n: int = 121) -> np.ndarray:
    a = scene.geometry.gel_radius_mm * 1e-3
    t = np.linspace(np.pi, 0.0, n)
    return np.column_stack([a * np.cos(t), a * np.sin(t)])


def _clean(value: Any) -> Any:
    """JSON-safe value: numpy scalars to Python, non-finite floats to None (never NaN in an output)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _numerics(flow: Any, stage: StagePlan, reporter: Reporter, which: str) -> str:
    """The numerics the reported flow settled with ("default", "relaxed" or "upwind"); a first-order
    "upwind" flow is said aloud, since its results are first-order ones."""
    name = str(getattr(flow, "settings", "default")).split(" (")[0]
    if name == "upwind":
        reporter.line(f"stage {stage.index}: the flow {which} settled only with the first-order upwind fallback; "
                      f"its results are first-order (log: {getattr(flow, 'log', '?')})")
    return name


def _empty_row(stage: StagePlan, scene: Scene) -> dict:
    row: dict[str, Any] = {k: None for k in RESULT_FIELDS}
    row.update(
        stage=stage.index,
        pH=stage.pH,
        fsi=stage.fsi,
        flow_model=stage.flow_model,
        pressure_reference=scene.effects.pressure_reference if stage.fsi != "none" else None,
        coupling_iterations=0,
        fluid_solves=0,
        fluid_iterations=0,
        converged=True,
        valve_closed_no_fsi=False,
        valve_closed=False,
    )
    return row


def _stage_inputs(scene: Scene, stage: StagePlan) -> dict:
    import dataclasses

    from solid.mesh import LEVELS as GEL_LEVELS

    from .foam.mesh import MESH_LEVELS as FLUID_LEVELS

    d = scene.to_dict()
    d.pop("name")
    d["stages"] = None  # a stage depends on its own pH and its predecessors, not on later stages
    # the levels' cell counts, not only their names: a redefined level must not reuse old results
    levels = {"fluid": dataclasses.asdict(FLUID_LEVELS[scene.mesh.fluid]), "gel": GEL_LEVELS[scene.mesh.solid]}
    return {"scene": d, "pH": stage.pH, "plan": stage.fsi, "model": stage.flow_model, "levels": levels,
            "format": _FORMAT}


def code_versions(stage: StagePlan) -> dict[str, str]:
    """The code a stage's results depend on, part of its key: this package's version and, for a stage that
    runs the flow, the OpenFOAM version and a hash of the case templates. An upgrade reruns the stage."""
    versions = {"hydrogel-cosim": _package_version()}
    if "openfoam" in stage.solvers:
        from .foam import find_openfoam

        versions["openfoam"] = str(find_openfoam().version)
        versions["foam_templates"] = _template_digest()
    return versions


def _package_version() -> str:
    try:
        return importlib.metadata.version("hydrogel-cosim")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        from . import __version__

        return __version__


@functools.cache
def _template_digest() -> str:
    """sha256 over the files of the ``foam_templates`` package (relative path and content, sorted by path)."""
    from importlib import resources

    def walk(node: Any, prefix: str):
        for child in node.iterdir():
            if child.is_dir():
                if child.name != "__pycache__":
                    yield from walk(child, f"{prefix}{child.name}/")
            elif not child.name.endswith(".pyc"):
                yield f"{prefix}{child.name}", child

    digest = hashlib.sha256()
    for rel, item in sorted(walk(resources.files("foam_templates"), ""), key=lambda t: t[0]):
        data = item.read_bytes()
        digest.update(f"{rel}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def _load_saved(sdir: Path, stage: StagePlan, solver: Any, accel: Any) -> tuple[Any, Any]:
    """The gel state and accelerator a finished stage saved, checked against their schemas and this run's
    gel mesh and accelerator settings. StateFileError (the stage is rerun) for anything else."""
    from solid import SolidState

    from .coupling import Accelerator

    state = None
    if stage.swelling:
        state = _read_state(sdir / _GEL_STATE, lambda a: SolidState.from_arrays(a, dofs=solver.dofs))
    saved = _read_state(sdir / _ACCELERATOR_STATE, Accelerator.from_state)
    if saved.name != accel.name or saved.parameters != accel.parameters:
        raise casedir.StateFileError(sdir / _ACCELERATOR_STATE, f"holds a {saved.name} accelerator "
                                     f"{saved.parameters}, this run uses {accel.name} {accel.parameters}")
    return state, saved


def _read_state(path: Path, parse: Any) -> Any:
    """``parse`` applied to the arrays of an npz state file; its ValueError becomes a StateFileError."""
    arrays = casedir.load_arrays(path)
    try:
        return parse(arrays)
    except ValueError as exc:
        raise casedir.StateFileError(path, str(exc)) from None


def _results_dict(scene: Scene, plan: Plan, rows: list[dict], extra: dict) -> dict:
    return {
        "scene": scene.name,
        "pressure_reference": scene.effects.pressure_reference,
        "mesh_level": {"fluid": scene.mesh.fluid, "solid": scene.mesh.solid},
        "needs_openfoam": plan.needs_openfoam,
        "stages": [{k: _clean(r.get(k)) for k in RESULT_FIELDS} for r in rows],
        **extra,
    }


def _write_results(out: Path, scene: Scene, plan: Plan, rows: list[dict], extra: dict) -> dict:
    results = _results_dict(scene, plan, rows, extra)
    casedir.atomic_write_text(out / "results.json", json.dumps(results, indent=2, allow_nan=False))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(RESULT_FIELDS), lineterminator="\n")
    writer.writeheader()
    for r in results["stages"]:
        writer.writerow({k: ("" if v is None else v) for k, v in r.items()})
    casedir.atomic_write_text(out / "results.csv", buf.getvalue())
    return results


def run_scene(
    scene: Scene,
    out: str | Path,
    *,
    resume: bool = False,
    fresh: bool = False,
    reporter: Reporter | None = None,
) -> RunOutcome:
    """Run every stage of ``scene`` into ``out``; returns the results (also written to ``out``).

    A solver failure stops the run after writing what is finished; the outcome then carries the error
    (the CLI turns it into exit code 3) and the finished stages stay reusable with ``resume``. ``out`` is
    claimed first (cosim.ownership): a directory cosim did not create, another scene's, or one another
    process is writing, raises SceneError with nothing touched; it stays locked until the run returns.
    """
    locks: list = []
    try:
        return _run_scene(scene, out, resume=resume, fresh=fresh, reporter=reporter, locks=locks)
    finally:
        for lock in locks:
            lock.release()


def _run_scene(scene: Scene, out: str | Path, *, resume: bool, fresh: bool, reporter: Reporter | None,
               locks: list) -> RunOutcome:
    reporter = reporter or Reporter(quiet=True)
    out = Path(out)
    plan = make_plan(scene)
    if plan.needs_openfoam:  # fail before any work when the plan needs OpenFOAM and it is not there
        from .foam import find_openfoam

        try:
            find_openfoam()
        except CosimError as exc:
            return RunOutcome(out=out, results={"scene": scene.name, "stages": [], "complete": False},
                              reused_stages=0, error=exc)
    locks.append(casedir.prepare_output(out, scene.name, scene_to_toml(scene), fresh=fresh,
                                        foam=plan.needs_openfoam))
    casedir.atomic_write_text(out / "plan.json", json.dumps(plan.to_dict(), indent=2))
    rows: list[dict] = []
    reused = 0
    solver = None
    prev_key = ""
    prev_fluid_case: Path | None = None
    error: CosimError | None = None
    accel = make_accelerator(scene.coupling.acceleration, scene.coupling.relaxation,
                             reuse=scene.coupling.reuse_stages, first_step=scene.coupling.first_step)
    reporter.start(len(plan.stages), f"scene '{scene.name}'")
    running: tuple[Path, str] | None = None  # the stage directory and key of the stage being computed
    try:
        for stage in plan.stages:
            sdir = out / casedir.stage_dir_name(stage.index, stage.pH)
            code = code_versions(stage)
            key = casedir.stage_key(_stage_inputs(scene, stage), prev_key, code)
            check = casedir.check_stage(sdir, key, code) if resume else casedir.StageCheck("run")
            if check.outcome == "reuse":
                if stage.swelling:
                    solver = solver or _gel_solver(scene, any(s.contact for s in plan.stages))
                try:
                    state, saved_accel = _load_saved(sdir, stage, solver, accel)
                except casedir.StateFileError as exc:
                    check = casedir.StageCheck("rerun", str(exc))
                else:
                    if stage.swelling:
                        solver.set_state(state)
                    accel = saved_accel
                    rows.append(dict(check.results))
                    reused += 1
                    prev_key = key
                    if (sdir / "fluid").is_dir():
                        prev_fluid_case = sdir / "fluid"
                    reporter.advance(f"stage {stage.index} pH {stage.pH:g}: reused")
                    continue
            if check.outcome == "rerun":
                reporter.line(f"stage {stage.index}: {check.reason}; rerunning it")
            sdir.mkdir(parents=True, exist_ok=True)
            before = casedir.snapshot(sdir)
            casedir.write_status(sdir, {"key": key, "status": "running", "results": None})
            running = (sdir, key)
            if stage.swelling and solver is None:
                solver = _gel_solver(scene, any(s.contact for s in plan.stages))
            row = _run_stage(scene, stage, sdir, solver, prev_fluid_case, accel, reporter)
            if stage.swelling:
                casedir.save_arrays(sdir / _GEL_STATE, solver.get_state().to_arrays())
            casedir.save_arrays(sdir / _ACCELERATOR_STATE, accel.to_state())
            clean = {k: _clean(v) for k, v in row.items()}
            casedir.mark_done(sdir, key, clean, before=before, code=code)
            running = None
            rows.append(row)
            prev_key = key
            if (sdir / "fluid").is_dir():
                prev_fluid_case = sdir / "fluid"
            _write_results(out, scene, plan, rows, {"complete": False})
            fsi_text = "" if row["radius_fsi_mm"] is None else f", with FSI {_fmt(row['radius_fsi_mm'])} mm"
            reporter.advance(
                f"stage {stage.index} pH {stage.pH:g} done: r = {_fmt(row['radius_no_fsi_mm'])} mm{fsi_text}"
                f"{', valve closed' if row['valve_closed'] else ''}, {row['wall_time_s']:.1f} s"
            )
    except CosimError as exc:
        error = exc
        reporter.line(f"stopped: {exc}")
    except OSError as exc:  # a write outside casedir (VTU, profiles, fluid case): report it like the others
        error = _os_error(exc)
        reporter.line(f"stopped: {error}")
    except _gel_failure() as exc:
        error = ConvergenceError(f"{exc}", reached={"pH": exc.reached_pH, "target_pH": exc.target_pH})
        reporter.line(f"stopped: {error}")
    finally:
        reporter.close()
    if error is not None and running is not None:  # the failed stage says why in its status file
        try:
            casedir.write_status(running[0], {"key": running[1], "status": "failed", "results": None,
                                              "error": str(error), "log": getattr(error, "log", None)})
        except (OSError, OutputWriteError):
            pass  # a full disk: the error is still returned and reported
    extra = {"complete": error is None, "pipe_radius_mm": scene.geometry.pipe_radius_mm,
             "pressure_drop_pa": scene.fluid.inlet_pressure_pa - scene.fluid.outlet_pressure_pa,
             "density_kg_m3": scene.fluid.density}
    if error is not None:
        extra["error"] = str(error).splitlines()[0]
    if error is None and rows and scene.effects.swelling and scene.effects.flow:
        extra["closure"] = _closure(scene, rows, solver, reporter)
    try:
        results = _write_results(out, scene, plan, rows, extra)
    except OutputWriteError as exc:  # the disk is still full: keep what is on disk, report the first error
        error = error or exc
        results = _results_dict(scene, plan, rows, {**extra, "complete": False})
    if error is None:
        try:
            from .report import make_figures

            make_figures(out, free_swelling=_free_swelling_curve(scene) if scene.effects.swelling else None)
        except Exception as exc:  # figures are a convenience; never lose results over them
            reporter.line(f"figures not written: {exc}")
    return RunOutcome(out=out, results=results, reused_stages=reused, error=error)


def _closure(scene: Scene, rows: list[dict], solver: Any, reporter: Reporter) -> dict:
    """pH at which the valve closes: without FSI by bisection on the gel alone, with FSI by extrapolation."""
    from .report import closure_estimate

    pipe_mm = scene.geometry.pipe_radius_mm
    info: dict[str, Any] = {
        "pH_fsi_extrapolated": closure_estimate([r["pH"] for r in rows], [r["radius_fsi_mm"] for r in rows], pipe_mm),
        "pH_no_fsi_extrapolated": closure_estimate(
            [r["pH"] for r in rows], [r["radius_no_fsi_mm"] for r in rows], pipe_mm
        ),
        "method_fsi": "linear extrapolation of the FSI gap over the last two stages (an estimate, as in the paper)",
    }
    closed = [r["pH"] for r in rows if r.get("valve_closed")]
    info["first_closed_stage_pH"] = closed[0] if closed else None
    try:
        info["pH_no_fsi"] = _closure_no_fsi(scene, solver, rows[-1]["pH"])
        info["method_no_fsi"] = "bisection on pH with the gel solver alone (no contact) for r_eff = pipe radius"
        if info["pH_no_fsi"] is None:  # a stiff or salty gel may never reach the wall
            info["method_no_fsi"] += "; the gel does not reach the wall up to pH 14"
            reporter.line("the valve does not close without FSI up to pH 14")
        else:
            reporter.line(f"valve closes without FSI at pH {info['pH_no_fsi']:.3f}")
    except (CosimError, _gel_failure()) as exc:
        info["pH_no_fsi"] = None
        info["method_no_fsi"] = f"not found: {exc}"
    return info


def _gel_failure() -> type[Exception]:
    from solid import GelConvergenceError

    return GelConvergenceError


def _os_error(exc: OSError) -> CosimError:
    """A framework error for an OSError that escaped a stage: a full disk or read-only output is a write error."""
    import errno

    where = f" ({exc.filename})" if exc.filename else ""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES):
        return OutputWriteError(f"cannot write output{where}: {exc.strerror or exc}; earlier results are kept")
    return SolverError(f"file operation failed{where}: {exc}")


def _closure_no_fsi(scene: Scene, solver: Any, start_pH: float, tol: float = 1e-3) -> float | None:
    pipe = scene.geometry.pipe_radius_mm * 1e-3
    gel = _gel_solver(scene, contact=False)
    if solver is not None:
        gel.set_state(solver.get_state())
    lo = start_pH
    gel.solve(lo)
    if gel.effective_radius() >= pipe:
        return lo
    lo_state = gel.get_state()
    hi = None
    p = lo
    while p < 14.0:
        p = min(p + 0.25, 14.0)
        gel.solve(p)
        if gel.effective_radius() >= pipe:
            hi = p
            break
        lo, lo_state = p, gel.get_state()
    if hi is None:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        gel.set_state(lo_state)
        gel.solve(mid)
        if gel.effective_radius() >= pipe:
            hi = mid
        else:
            lo, lo_state = mid, gel.get_state()
    return 0.5 * (lo + hi)


def _free_swelling_curve(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Free (core-less) swelling radius against pH, mm, for the figures."""
    from solid import free_swelling_stretch

    grid = np.linspace(2.0, 7.5, 221)
    lam = free_swelling_stretch(gel_material(scene), np.concatenate([[scene.gel.reference_pH], grid]))
    return grid, scene.geometry.gel_radius_mm * lam[1:] / lam[0]


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.4f}"


def _predicted_profile(prev_dir: Path, profile: np.ndarray, drag_no_fsi: float | None, pipe: float
                       ) -> np.ndarray | None:
    """First coupling iterate predicted from the previous stage: its FSI displacement of the gel surface,
    scaled by the ratio of this stage's no-FSI drag to that stage's (the load grows with the swelling).

    None (start from the unloaded shape) when the previous stage has no converged open-valve FSI result,
    its surface has other nodes, or the prediction would close more than half of the gap.
    """
    try:
        prev = (casedir.read_status(prev_dir) or {}).get("results") or {}
        ref_prev = np.genfromtxt(prev_dir / "profile_no_fsi.csv", delimiter=",", skip_header=1)
        fsi_prev = np.genfromtxt(prev_dir / "profile_fsi.csv", delimiter=",", skip_header=1)
    except (OSError, ValueError):
        return None
    drag_prev = prev.get("drag_no_fsi_n")
    if (not prev.get("converged") or prev.get("valve_closed") or not drag_prev or not drag_no_fsi
            or ref_prev.shape != profile.shape or fsi_prev.shape != profile.shape):
        return None
    x0 = profile + (fsi_prev - ref_prev) * (drag_no_fsi / drag_prev)
    x0[[0, -1], 1] = 0.0  # the poles stay on the axis
    if not np.all(np.isfinite(x0)) or gap_of(x0, pipe) < 0.5 * gap_of(profile, pipe):
        return None
    return x0


def _run_stage(scene: Scene, stage: StagePlan, sdir: Path, solver: Any, prev_fluid_case: Path | None,
               accel: Any, reporter: Reporter) -> dict:
    t0 = time.monotonic()
    geo, fl, eff = scene.geometry, scene.fluid, scene.effects
    pipe = geo.pipe_radius_mm * 1e-3
    row = _empty_row(stage, scene)
    closure_gap = CLOSURE_GAP_FRACTION * pipe

    if stage.swelling:
        reporter.line(f"stage {stage.index} pH {stage.pH:g}: swelling the gel")
        ts = time.monotonic()
        info = solver.solve(stage.pH, load=None)
        row["solid_time_s"] = time.monotonic() - ts
        if not info.converged:
            raise ConvergenceError(f"gel swelling did not converge at pH {stage.pH:g}", reached={"pH": info.pH})
        profile = np.asarray(solver.surface_points(), dtype=float)
        row["radius_no_fsi_mm"] = solver.effective_radius() * 1e3
        row["stretch_outer"] = _hoop_stretch(solver)
        solver.write_vtu(str(sdir / "gel_no_fsi.vtu"))
    else:
        profile = _rigid_profile(scene)
        row["radius_no_fsi_mm"] = geo.gel_radius_mm
    unloaded_state = solver.get_state() if stage.swelling else None

    if not stage.flow:
        row["wall_time_s"] = time.monotonic() - t0
        return row

    closed = gap_of(profile, pipe) <= closure_gap
    fluid_solver = None
    if closed:
        row.update(valve_closed_no_fsi=True, valve_closed=True, flow_rate_no_fsi_m3s=0.0,
                   max_velocity_no_fsi_ms=0.0)
        reporter.line(f"stage {stage.index}: the swollen gel reaches the wall; valve closed, no CFD")
        first_load = FlowLoad(force=(fl.inlet_pressure_pa - fl.outlet_pressure_pa) * math.pi * pipe**2,
                              flow=None, closed=True)
    else:
        fluid_solver = _fluid_solver(scene, sdir / "fluid", stage.flow_model, reporter)
        if prev_fluid_case is not None and hasattr(fluid_solver, "warm_start_from"):
            fluid_solver.warm_start_from(prev_fluid_case)
        reporter.line(f"stage {stage.index}: flow past the swollen gel ({stage.flow_model})")
        flow = fluid_solver.solve(resample_profile(profile), warm_start=True)
        if not flow.converged:
            raise ConvergenceError(f"stage {stage.index}: flow without FSI did not converge", log=str(flow.log))
        row.update(
            flow_rate_no_fsi_m3s=flow.flow_rate_m3s,
            max_velocity_no_fsi_ms=flow.max_velocity_ms,
            drag_no_fsi_n=flow.drag_n,
            fluid_solves=1,
            fluid_iterations=int(flow.iterations),
            fluid_time_s=float(flow.wall_time_s),
            fluid_iterations_no_fsi=int(flow.iterations),
            fluid_time_no_fsi_s=float(flow.wall_time_s),
        )
        row["fluid_numerics"] = _numerics(flow, stage, reporter, "without FSI")
        first_load = FlowLoad(force=surface_force(flow), flow=flow, closed=False,
                              tolerance=getattr(fluid_solver, "tolerance", None))
        _save_surface(sdir / "surface_no_fsi.csv", flow)

    if stage.fsi == "none" or not stage.swelling:
        row["radius_fsi_mm"] = None
        row["wall_time_s"] = time.monotonic() - t0
        return row

    fluid_part = FluidParticipant(
        fluid_solver, pipe_radius=pipe, closure_gap=closure_gap, inlet_pressure_pa=fl.inlet_pressure_pa,
        outlet_pressure_pa=fl.outlet_pressure_pa, pressure_reference=eff.pressure_reference,
    )
    if fluid_solver is None:
        fluid_part.fluid = _LazyFluid(lambda: _fluid_solver(scene, sdir / "fluid", stage.flow_model, reporter))
    fluid_part.seed(profile, first_load)
    gel_part = GelParticipant(
        solver, stage.pH, pressure_reference=eff.pressure_reference, inlet_pressure_pa=fl.inlet_pressure_pa,
        outlet_pressure_pa=fl.outlet_pressure_pa, wall_shear=stage.wall_shear,
    )
    initial = None
    if scene.coupling.predictor and stage.fsi == "two-way" and prev_fluid_case is not None and not first_load.closed:
        initial = _predicted_profile(prev_fluid_case.parent, profile, row["drag_no_fsi_n"], pipe)
    row["predicted_start"] = initial is not None
    if stage.fsi == "one-way":
        final_profile = gel_part.solve(first_load)
        result_load, iterations, converged = first_load, 1, True
    else:
        acc = accel

        iter_dir = sdir / "iterations"
        iter_dir.mkdir(exist_ok=True)
        series: list[tuple[float, str]] = []

        fluid_seen = [0, 0.0]  # fluid iterations and seconds up to the previous coupling iteration
        logged: list[dict] = []  # the history so far, on disk after every iteration (a failed loop keeps it)

        def log_iteration(entry: dict) -> None:
            k = entry["iteration"]
            # the cost of this iteration's flow solve (0 when it was reused), kept in the history
            entry["fluid_iterations"] = fluid_part.iterations - fluid_seen[0]
            entry["fluid_time_s"] = round(fluid_part.wall_time_s - fluid_seen[1], 3)
            if entry["fluid_iterations"]:  # the simpleFoam runs of this solve: settings and iterations reached
                flow = fluid_part.last_flow
                entry["fluid_mesh"] = getattr(flow, "mesh", None)
                entry["fluid_runs"] = [
                    f"{a.get('settings')}: {a.get('iterations')}" + ("" if a.get("converged") else f" ({a.get('why')})")
                    for a in (getattr(flow, "attempts", None) or [])
                ]
            fluid_seen[:] = [fluid_part.iterations, fluid_part.wall_time_s]
            logged.append(entry)
            casedir.atomic_write_text(sdir / "coupling_history.json", json.dumps(logged, indent=2, default=str))
            try:
                solver.write_vtu(str(iter_dir / f"gel_{k:02d}.vtu"))
                series.append((k, f"gel_{k:02d}.vtu"))
                write_pvd(iter_dir / "gel_iterations.pvd", series)
            except Exception as exc:  # a viewer file never costs the run
                reporter.line(f"gel VTU of iteration {k} not written: {exc}")
            if fluid_part.fluid is not None and (sdir / "fluid" / "system").is_dir():
                try:
                    export_fluid_vtu(sdir / "fluid", iter_dir / f"fluid_{k:02d}.vtu")
                    done = [(i, f"fluid_{i:02d}.vtu") for i in range(1, k + 1)
                            if (iter_dir / f"fluid_{i:02d}.vtu").exists()]
                    write_pvd(iter_dir / "fluid_iterations.pvd", done)
                except Exception as exc:  # a viewer file never costs the run
                    reporter.line(f"fluid VTU of iteration {k} not written: {exc}")
            reporter.line(
                f"stage {stage.index} coupling {entry['iteration']}: residual {entry['residual']:.2e}, "
                f"force change {entry['force_change']:.2e}, max displacement {entry['max_displacement'] * 1e6:.2f} um"
                + (f", fluid settled to {entry['fluid_tolerance']:.1e}" if entry.get("fluid_tolerance") else "")
            )

        try:
            final = _fluid_tolerance(scene.coupling.tolerance)
            inexact = InexactFluid(final=final, loosest=max(final, 1e-4)) if scene.coupling.inexact_fluid else None
            res = couple(gel_part, fluid_part, acc, tolerance=scene.coupling.tolerance,
                         max_iterations=scene.coupling.max_iterations, reference=profile, initial=initial,
                         length_scale=geo.gel_radius_mm * 1e-3, on_iteration=log_iteration, inexact=inexact)
        except ValueError as exc:  # e.g. a non-finite fluid load rejected by solid.SurfaceLoad
            raise ConvergenceError(f"stage {stage.index}: invalid data in the coupling loop: {exc}") from exc
        if not res.converged:
            reporter.line(f"stage {stage.index}: {res.message}")
            if hasattr(acc, "forget"):
                acc.forget()  # do not carry a failed stage's Jacobian into the next one
            # keep the last iterate for the report; the gel state was rolled back by the loop
            final_profile, result_load, iterations, converged = res.profile, res.load, res.iterations, False
        else:
            final_profile, result_load, iterations, converged = res.profile, res.load, res.iterations, True
    final_profile = np.asarray(final_profile, dtype=float)
    # the wall bounds the surface: between contact nodes the interpolated peak may overshoot it
    row["radius_fsi_mm"] = min(peak_radius(final_profile), max(pipe, float(final_profile[:, 1].max()))) * 1e3
    row["far"] = flow_area_reduction(pipe, row["radius_no_fsi_mm"] * 1e-3, row["radius_fsi_mm"] * 1e-3)
    row["coupling_iterations"] = iterations
    row["converged"] = converged
    row["fluid_solves"] = fluid_part.solves + row["fluid_solves"]
    row["fluid_iterations"] = fluid_part.iterations + row["fluid_iterations"]
    row["fluid_time_s"] = fluid_part.wall_time_s + (row["fluid_time_s"] or 0.0)
    row["solid_time_s"] = gel_part.wall_time_s + (row["solid_time_s"] or 0.0)
    if result_load.closed or gap_of(final_profile, pipe) <= closure_gap:
        row.update(valve_closed=True, flow_rate_fsi_m3s=0.0, max_velocity_fsi_ms=0.0, far=1.0,
                   drag_fsi_n=result_load.force)
    else:  # open with FSI, even when the unloaded gel touched the wall (the load can push it off)
        flow = result_load.flow
        row.update(valve_closed=False, flow_rate_fsi_m3s=flow.flow_rate_m3s, max_velocity_fsi_ms=flow.max_velocity_ms,
                   drag_fsi_n=flow.drag_n, fluid_numerics=_numerics(flow, stage, reporter, "with FSI"))
        if row["valve_closed_no_fsi"]:
            row["far"] = None  # no open area without FSI: the reduction is undefined
        _save_surface(sdir / "surface_fsi.csv", flow)
    if converged:
        solver.write_vtu(str(sdir / "gel_fsi.vtu"))
    if (sdir / "fluid" / "system").is_dir():
        try:
            export_fluid_vtu(sdir / "fluid", sdir / "fluid_final.vtu")
        except Exception as exc:  # a viewer file never costs the run
            reporter.line(f"fluid VTU not written: {exc}")
    np.savetxt(sdir / "profile_no_fsi.csv", profile, delimiter=",", header="x_m,r_m", comments="")
    np.savetxt(sdir / "profile_fsi.csv", final_profile, delimiter=",", header="x_m,r_m", comments="")
    # continuation to the next stage starts from the traction-free state at this pH
    solver.set_state(unloaded_state)
    row["wall_time_s"] = time.monotonic() - t0
    return row


def _save_surface(path: Path, flow: Any) -> None:
    """The gel-surface pressure and shear of a flow solve, one row per fluid face (for figures)."""
    s = surface_arrays(flow.surface)
    cols = list(s)
    data = np.column_stack([np.asarray(s[k], dtype=float) for k in cols])
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(cols), comments="")
    casedir.atomic_write_text(path, buf.getvalue())


def _hoop_stretch(solver: Any) -> float | None:
    for name in ("outer_hoop_stretch", "outer_radius_hoop_stretch", "hoop_stretch"):
        fn = getattr(solver, name, None)
        if callable(fn):
            return float(fn())
    return None


class _LazyFluid:
    """Builds the OpenFOAM driver only if a coupling iterate reopens a closed valve."""

    def __init__(self, factory):
        self._factory = factory
        self._solver = None
        self.tolerance: float | None = None  # passed on to the driver when it is built and at each solve

    def solve(self, profile, warm_start=True):
        if self._solver is None:
            self._solver = self._factory()
        if self.tolerance is None:
            self.tolerance = self._solver.tolerance
        self._solver.tolerance = self.tolerance
        result = self._solver.solve(profile, warm_start=warm_start)
        if not result.converged:
            raise SolverError("flow solve inside the coupling loop did not converge", log=str(result.log))
        return result
