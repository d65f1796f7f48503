"""One pH stage: swell the gel, solve the flow past it, couple the two; the result as a typed StageResult.

Each step runs only when the stage's plan asks for it:
  1. swell the gel (continuation from the previous stage's state)       -> radius without FSI
  2. if the gel reaches the wall: the valve is closed, no CFD runs
  3. mesh the flow around the swollen shape and solve it (rigid gel)    -> the paper's "without FSI"
  4. couple gel and flow to a steady fixed point                        -> "with FSI"
The stage writes its own files (profiles, surfaces, VTU, coupling history) into its directory; the runner
(cosim.runner) decides which stages run, where, and keeps the results. A ``StageResult`` becomes a JSON or
CSV row only at that edge (``StageResult.to_row``, keys ``RESULT_FIELDS``).
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import casedir
from .bridge import FluidFactory, fluid_tolerance, mm
from .coupling import Accelerator, InexactFluid, couple
from .errors import ConvergenceError
from .export import export_fluid_vtu, write_pvd
from .participants import (
    FlowDriver,
    FlowLoad,
    FoamFluid,
    GelSolid,
    gap_of,
    peak_radius,
    resample_profile,
    surface_arrays,
)
from .plan import StagePlan
from .progress import Reporter
from .scene import Scene
from .surrogate import ShapePressureSurrogate

if TYPE_CHECKING:
    from solid import GelShellSolver

__all__ = ["StageResult", "StageRun", "run_stage", "flow_numerics", "RESULT_FIELDS", "CLOSURE_GAP_FRACTION",
           "flow_area_reduction"]

# A gap below this fraction of the pipe radius counts as a closed valve: no CFD, blocked-flow loads.
CLOSURE_GAP_FRACTION = 0.01


@dataclass
class StageResult:
    """What one pH stage found: radii (mm), flow (m^3/s, m/s), drag (N), costs (iterations, s), closure.

    None: not computed by this stage's plan (no flow, no FSI) or undefined (FAR of a valve closed without
    FSI). The field order is the column order of results.csv.
    """

    stage: int
    pH: float
    radius_no_fsi_mm: float | None = None
    radius_fsi_mm: float | None = None
    far: float | None = None
    max_velocity_no_fsi_ms: float | None = None
    max_velocity_fsi_ms: float | None = None
    flow_rate_no_fsi_m3s: float | None = None
    flow_rate_fsi_m3s: float | None = None
    drag_no_fsi_n: float | None = None
    drag_fsi_n: float | None = None
    coupling_iterations: int = 0
    predicted_start: bool | None = None
    fluid_solves: int = 0
    fluid_iterations: int = 0
    fluid_iterations_no_fsi: int | None = None
    converged: bool = True
    valve_closed_no_fsi: bool = False
    valve_closed: bool = False
    fsi: str = "none"
    flow_model: str | None = None
    fluid_numerics: str | None = None
    pressure_reference: str | None = None
    stretch_outer: float | None = None
    fluid_time_s: float | None = None
    fluid_time_no_fsi_s: float | None = None
    solid_time_s: float | None = None
    wall_time_s: float | None = None

    def non_finite(self) -> list[str]:
        """The fields that hold a non-finite number (a result that must not be written as a null)."""
        return [k for k in RESULT_FIELDS
                if isinstance(v := getattr(self, k), float | np.floating) and not math.isfinite(float(v))]

    def to_row(self) -> dict[str, Any]:
        """The JSON/CSV row: every RESULT_FIELDS key, plain Python values, None for non-finite floats."""
        return {k: _clean(getattr(self, k)) for k in RESULT_FIELDS}

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> StageResult:
        """The result a row (a reused stage's status file) holds; keys outside RESULT_FIELDS are ignored,
        missing ones are None."""
        return cls(**{k: row.get(k) for k in RESULT_FIELDS})


#: The keys of a results row, in column order.
RESULT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(StageResult))


@dataclass(frozen=True)
class StageRun:
    """Everything one stage needs: its plan and directory, the run's gel solver (None without swelling),
    the previous stage's fluid case (a warm start and the FSI predictor's source) and the accelerator.

    The inputs of a stage are this one object (and its results one StageResult), so a time axis is an
    added field here, not a new signature (see ``run_stage``).
    """

    scene: Scene
    stage: StagePlan
    sdir: Path
    gel: GelShellSolver | None
    prev_fluid_case: Path | None
    accelerator: Accelerator
    reporter: Reporter
    fluid_factory: FluidFactory


def flow_area_reduction(pipe_radius: float, r_no_fsi: float, r_fsi: float) -> float:
    """FAR = (A_noFSI - A_FSI) / A_noFSI with A = pi (R_pipe^2 - r_eff^2), clipped to [.., 1] at closure."""
    a_no = math.pi * (pipe_radius**2 - min(r_no_fsi, pipe_radius) ** 2)
    a_fsi = math.pi * (pipe_radius**2 - min(r_fsi, pipe_radius) ** 2)
    if a_no <= 0.0:
        return 1.0
    return (a_no - a_fsi) / a_no


def run_stage(run: StageRun) -> StageResult:
    """Compute one stage into ``run.sdir``; the gel solver ends in the stage's unloaded state (the next
    stage continues from it). Solver failures raise (CosimError, solid.GelConvergenceError).

    A stage is one steady state today. A time axis (a pH ramp, swelling kinetics) grows without another
    rewrite: ``StageRun`` gains the stage's time window, ``StageResult`` a ``time_s`` field (None for a
    steady row, so today's rows keep their keys and values), and the body below becomes the step of a loop
    over time steps that yields one StageResult per step, carrying the gel state and the accelerator from
    step to step as the runner now carries them from stage to stage; the step functions stay as they are.
    """
    t0 = time.monotonic()
    stage = run.stage
    res = StageResult(stage=stage.index, pH=stage.pH, fsi=stage.fsi, flow_model=stage.flow_model,
                      pressure_reference=run.scene.effects.pressure_reference if stage.fsi != "none" else None)
    profile = _swell(run, res)
    if stage.flow:
        unloaded = run.gel.get_state() if stage.swelling else None
        first_load, driver = _flow_without_fsi(run, res, profile)
        if stage.fsi != "none" and stage.swelling:
            _coupled(run, res, profile, first_load, driver)
            run.gel.set_state(unloaded)  # the next stage continues from the traction-free state at this pH
    res.wall_time_s = time.monotonic() - t0
    return res


def _swell(run: StageRun, res: StageResult) -> np.ndarray:
    """Step 1: the gel's unloaded shape at the stage's pH (the reference sphere when nothing swells)."""
    if not run.stage.swelling:
        res.radius_no_fsi_mm = run.scene.geometry.gel_radius_mm
        return _rigid_profile(run.scene)
    gel, pH = run.gel, run.stage.pH
    run.reporter.line(f"stage {run.stage.index} pH {pH:g}: swelling the gel")
    ts = time.monotonic()
    info = gel.solve(pH, load=None)
    res.solid_time_s = time.monotonic() - ts
    if not info.converged:
        raise ConvergenceError(f"gel swelling did not converge at pH {pH:g}", reached={"pH": info.pH})
    profile = np.asarray(gel.surface_points(), dtype=float)
    res.radius_no_fsi_mm = gel.effective_radius() * 1e3
    res.stretch_outer = float(gel.outer_radius_hoop_stretch())
    gel.write_vtu(str(run.sdir / "gel_no_fsi.vtu"))
    return profile


def _rigid_profile(scene: Scene, n: int = 121) -> np.ndarray:
    a = mm(scene.geometry.gel_radius_mm)
    t = np.linspace(np.pi, 0.0, n)
    return np.column_stack([a * np.cos(t), a * np.sin(t)])


def _pipe(run: StageRun) -> float:
    return mm(run.scene.geometry.pipe_radius_mm)


def _flow_without_fsi(run: StageRun, res: StageResult, profile: np.ndarray) -> tuple[FlowLoad, FlowDriver | None]:
    """Steps 2-3: the flow past the unloaded (rigid) gel, or a closed valve; its load and the flow driver."""
    stage, fl, pipe = run.stage, run.scene.fluid, _pipe(run)
    if gap_of(profile, pipe) <= CLOSURE_GAP_FRACTION * pipe:
        res.valve_closed_no_fsi = res.valve_closed = True
        res.flow_rate_no_fsi_m3s = res.max_velocity_no_fsi_ms = 0.0
        run.reporter.line(f"stage {stage.index}: the swollen gel reaches the wall; valve closed, no CFD")
        load = FlowLoad.blocked(inlet_pressure_pa=fl.inlet_pressure_pa, outlet_pressure_pa=fl.outlet_pressure_pa,
                                pipe_radius=pipe)
        return load, None
    driver = run.fluid_factory(run.scene, run.sdir / "fluid", model=stage.flow_model, progress=run.reporter,
                               seed=run.prev_fluid_case)
    run.reporter.line(f"stage {stage.index}: flow past the swollen gel ({stage.flow_model})")
    flow = driver.solve(resample_profile(profile), warm_start=True)
    res.flow_rate_no_fsi_m3s = flow.flow_rate_m3s
    res.max_velocity_no_fsi_ms = flow.max_velocity_ms
    res.drag_no_fsi_n = flow.drag_n
    res.fluid_solves = 1
    res.fluid_iterations = res.fluid_iterations_no_fsi = int(flow.iterations)
    res.fluid_time_s = res.fluid_time_no_fsi_s = float(flow.wall_time_s)
    res.fluid_numerics = flow_numerics(flow, stage, run.reporter, "without FSI")
    _save_surface(run.sdir / "surface_no_fsi.csv", flow)
    return FlowLoad.from_flow(flow), driver


def _coupled(run: StageRun, res: StageResult, profile: np.ndarray, first_load: FlowLoad,
             driver: FlowDriver | None) -> None:
    """Step 4: gel and flow to a steady fixed point (one pass for one-way FSI); fills the FSI columns."""
    scene, stage, fl, pipe = run.scene, run.stage, run.scene.fluid, _pipe(run)
    pressure_reference = scene.effects.pressure_reference
    build = None if driver is not None else (
        lambda: run.fluid_factory(scene, run.sdir / "fluid", model=stage.flow_model, progress=run.reporter))
    fluid = FoamFluid(driver, build=build, pipe_radius=pipe, closure_gap=CLOSURE_GAP_FRACTION * pipe,
                      inlet_pressure_pa=fl.inlet_pressure_pa, outlet_pressure_pa=fl.outlet_pressure_pa,
                      pressure_reference=pressure_reference)
    fluid.seed(profile, first_load)
    solid = GelSolid(run.gel, stage.pH, pressure_reference=pressure_reference,
                     inlet_pressure_pa=fl.inlet_pressure_pa, outlet_pressure_pa=fl.outlet_pressure_pa,
                     wall_shear=stage.wall_shear)
    initial = None
    if (scene.coupling.predictor and stage.fsi == "two-way" and run.prev_fluid_case is not None
            and not first_load.closed):
        initial = _predicted_profile(run.prev_fluid_case.parent, profile, res.drag_no_fsi_n, pipe)
    res.predicted_start = initial is not None
    if stage.fsi == "one-way":
        final_profile, load, iterations, converged = solid.solve(first_load), first_load, 1, True
    else:
        final_profile, load, iterations, converged = _two_way(run, solid, fluid, profile, initial)
    _record_coupled(run, res, np.asarray(final_profile, dtype=float), load, iterations, converged)
    res.fluid_solves = fluid.solves + res.fluid_solves
    res.fluid_iterations = fluid.iterations + res.fluid_iterations
    res.fluid_time_s = fluid.wall_time_s + (res.fluid_time_s or 0.0)
    res.solid_time_s = solid.wall_time_s + (res.solid_time_s or 0.0)
    _write_coupled_files(run, res, profile, np.asarray(final_profile, dtype=float))


def _two_way(run: StageRun, solid: GelSolid, fluid: FoamFluid, profile: np.ndarray, initial: np.ndarray | None
             ) -> tuple[np.ndarray, FlowLoad, int, bool]:
    """The coupling loop of a two-way stage: (final profile, its load, iterations, converged)."""
    scene, stage = run.scene, run.stage
    log = _IterationLog(run, fluid)
    final = fluid_tolerance(scene.coupling.tolerance)
    inexact = InexactFluid(final=final, loosest=max(final, 1e-4)) if scene.coupling.inexact_fluid else None
    surrogate = None
    if scene.coupling.surrogate == "shape-pressure":
        surrogate = ShapePressureSurrogate(solid, fluid)
    try:
        out = couple(solid, fluid, run.accelerator, tolerance=scene.coupling.tolerance,
                     max_iterations=scene.coupling.max_iterations, reference=profile, initial=initial,
                     length_scale=mm(scene.geometry.gel_radius_mm), on_iteration=log, inexact=inexact,
                     surrogate=surrogate)
    except ValueError as exc:  # e.g. a non-finite fluid load rejected by solid.SurfaceLoad
        raise ConvergenceError(f"stage {stage.index}: invalid data in the coupling loop: {exc}") from exc
    if surrogate is not None and surrogate.shapes:
        run.reporter.line(f"stage {stage.index}: shape-pressure surrogate: the gel's response to {surrogate.shapes} "
                          f"pressure shapes, {surrogate.wall_time_s:.2f} s")
    if not out.converged:
        run.reporter.line(f"stage {stage.index}: {out.message}")
        run.accelerator.forget()  # do not carry a failed stage's Jacobian into the next one
    # a failed loop keeps its last iterate for the report; the gel state was rolled back by the loop
    return out.profile, out.load, out.iterations, out.converged


def _record_coupled(run: StageRun, res: StageResult, final_profile: np.ndarray, load: FlowLoad, iterations: int,
                    converged: bool) -> None:
    """The FSI columns of the result from the coupled state: radius, FAR, flow or a closed valve."""
    pipe = _pipe(run)
    # the wall bounds the surface: between contact nodes the interpolated peak may overshoot it
    res.radius_fsi_mm = min(peak_radius(final_profile), max(pipe, float(final_profile[:, 1].max()))) * 1e3
    res.far = flow_area_reduction(pipe, res.radius_no_fsi_mm * 1e-3, res.radius_fsi_mm * 1e-3)
    res.coupling_iterations = iterations
    res.converged = converged
    if load.closed or gap_of(final_profile, pipe) <= CLOSURE_GAP_FRACTION * pipe:
        res.valve_closed, res.flow_rate_fsi_m3s, res.max_velocity_fsi_ms, res.far = True, 0.0, 0.0, 1.0
        res.drag_fsi_n = load.force
        return
    # open with FSI, even when the unloaded gel touched the wall (the load can push it off)
    flow = load.flow
    res.valve_closed = False
    res.flow_rate_fsi_m3s, res.max_velocity_fsi_ms = flow.flow_rate_m3s, flow.max_velocity_ms
    res.drag_fsi_n = flow.drag_n
    res.fluid_numerics = flow_numerics(flow, run.stage, run.reporter, "with FSI")
    if res.valve_closed_no_fsi:
        res.far = None  # no open area without FSI: the reduction is undefined
    _save_surface(run.sdir / "surface_fsi.csv", flow)


def _write_coupled_files(run: StageRun, res: StageResult, profile: np.ndarray, final_profile: np.ndarray) -> None:
    """The coupled stage's viewer files and both profiles (the next stage's predictor reads them)."""
    sdir = run.sdir
    if res.converged:
        run.gel.write_vtu(str(sdir / "gel_fsi.vtu"))
    if (sdir / "fluid" / "system").is_dir():
        try:
            export_fluid_vtu(sdir / "fluid", sdir / "fluid_final.vtu")
        except Exception as exc:  # a viewer file never costs the run
            run.reporter.line(f"fluid VTU not written: {exc}")
    np.savetxt(sdir / "profile_no_fsi.csv", profile, delimiter=",", header="x_m,r_m", comments="")
    np.savetxt(sdir / "profile_fsi.csv", final_profile, delimiter=",", header="x_m,r_m", comments="")


class _IterationLog:
    """The coupling loop's ``on_iteration``: the history on disk after every iteration (a failed loop keeps
    it), the gel and fluid of each iterate as VTU series, one progress line."""

    def __init__(self, run: StageRun, fluid: FoamFluid):
        self.run, self.fluid = run, fluid
        self.dir = run.sdir / "iterations"
        self.dir.mkdir(exist_ok=True)
        self.series: list[tuple[float, str]] = []
        self.seen = (0, 0.0)  # fluid iterations and seconds up to the previous coupling iteration
        self.logged: list[dict] = []

    def __call__(self, entry: dict) -> None:
        k = entry["iteration"]
        fluid = self.fluid
        # the cost of this iteration's flow solve (0 when it was reused), kept in the history
        entry["fluid_iterations"] = fluid.iterations - self.seen[0]
        entry["fluid_time_s"] = round(fluid.wall_time_s - self.seen[1], 3)
        if entry["fluid_iterations"]:  # the simpleFoam runs of this solve: settings and iterations reached
            flow = fluid.last_flow
            entry["fluid_mesh"] = flow.mesh
            entry["fluid_runs"] = [
                f"{a.get('settings')}: {a.get('iterations')}" + ("" if a.get("converged") else f" ({a.get('why')})")
                for a in (flow.attempts or [])
            ]
        self.seen = (fluid.iterations, fluid.wall_time_s)
        self.logged.append(entry)
        casedir.atomic_write_text(self.run.sdir / "coupling_history.json",
                                  json.dumps(self.logged, indent=2, default=str))
        self._viewer_files(k)
        self.run.reporter.line(
            f"stage {self.run.stage.index} coupling {entry['iteration']}: residual {entry['residual']:.2e}, "
            f"force change {entry['force_change']:.2e}, max displacement {entry['max_displacement'] * 1e6:.2f} um"
            + (f", fluid settled to {entry['fluid_tolerance']:.1e}" if entry.get("fluid_tolerance") else "")
        )

    def _viewer_files(self, k: int) -> None:
        reporter, sdir = self.run.reporter, self.run.sdir
        try:
            self.run.gel.write_vtu(str(self.dir / f"gel_{k:02d}.vtu"))
            self.series.append((k, f"gel_{k:02d}.vtu"))
            write_pvd(self.dir / "gel_iterations.pvd", self.series)
        except Exception as exc:  # a viewer file never costs the run
            reporter.line(f"gel VTU of iteration {k} not written: {exc}")
        if self.fluid.started and (sdir / "fluid" / "system").is_dir():
            try:
                export_fluid_vtu(sdir / "fluid", self.dir / f"fluid_{k:02d}.vtu")
                done = [(i, f"fluid_{i:02d}.vtu") for i in range(1, k + 1)
                        if (self.dir / f"fluid_{i:02d}.vtu").exists()]
                write_pvd(self.dir / "fluid_iterations.pvd", done)
            except Exception as exc:  # a viewer file never costs the run
                reporter.line(f"fluid VTU of iteration {k} not written: {exc}")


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


def flow_numerics(flow: Any, stage: StagePlan, reporter: Reporter, which: str) -> str:
    """The numerics ``flow`` settled with ("default", "relaxed" or "upwind", without a part or continuation
    suffix); a first-order "upwind" flow is said aloud, since its results are first-order ones."""
    name = str(flow.settings).split(" (")[0]
    if name == "upwind":
        reporter.line(f"stage {stage.index}: the flow {which} settled only with the first-order upwind fallback; "
                      f"its results are first-order (log: {flow.log})")
    return name


def _save_surface(path: Path, flow: Any) -> None:
    """The gel-surface pressure and shear of a flow solve, one row per fluid face (for figures)."""
    s = surface_arrays(flow.surface)
    cols = list(s)
    data = np.column_stack([np.asarray(s[k], dtype=float) for k in cols])
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(cols), comments="")
    casedir.atomic_write_text(path, buf.getvalue())


def _clean(value: Any) -> Any:
    """JSON-safe value: numpy scalars to Python, non-finite floats to None (never NaN in an output)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
