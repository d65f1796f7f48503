"""The fluid participant: mesh the pipe around a gel profile, run simpleFoam, read the loads back.

One case directory is reused for every solve: it is re-meshed from the profile each time, and when
the block topology (hence the cell count and order) and the case parameters are unchanged the
previous solve's final fields are copied into ``0/`` as a warm start.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .. import ownership
from ..choices import (
    LES_MODELS,
    FlowModel,
    InletKind,
    MeshLevelName,
    MeshMotion,
    check_levels,
    options,
)
from ..errors import ConvergenceError, MeshError, SolverError
from ..hydraulics import (
    INLET_TURBULENCE_INTENSITY,
    choose_model,
    full_pipe_factor,
    inlet_turbulent_energy,
    jet_speed,
    omega_from_mixing_length,
    omega_from_viscosity_ratio,
    pressure_drop,
    transition_onset_reynolds,
    wedge_fraction,
)
from .case import FIELDS, HELD_DIRECTORY, TEMPLATE, FoamCase, own_case, time_dirs
from .foamdict import write_foam_dict
from .live import LIVE_EXCHANGE, REPLIES, LiveRun, exchange_entry, write_points
from .mesh import MESH_LEVELS
from .meshers import MESHERS, FluidLayout, fluid_layout, mesher_outline, outline_objection, switch_layout
from .motion import move_mesh, read_points
from .native import find_library
from .results import GelSurface, Monitors, execution_time, log_progress, read_gel_surface
from .run import log_tail, run_app
from .settling import (
    CHUNK_ITERATIONS,
    CONTINUATION_ITERATIONS,
    LADDER,
    SETTLE_WINDOW,
    Progress,
    Verdict,
    crashed,
    judge,
    measure,
    next_progress,
)

__all__ = ["FluidSolver", "FlowResult", "flow_result", "TEMPLATE"]

# a run ends early in a settled limit cycle only after this many settling windows of its own (the decay of a
# warm start's first disturbance is not a cycle)
LIMIT_CYCLE_AFTER = 3
#: The solver's named choices, checked in __init__ (name in the message, the Literal type of its values)
_CHOICES = (("inlet", InletKind), ("flow model", FlowModel), ("mesh_motion", MeshMotion))
# Iteration caps per level (SIMPLE iterations per attempt)
_MAX_ITERATIONS = check_levels("SIMPLE iteration caps", {"coarse": 3000, "medium": 4000, "fine": 6000, "xfine": 8000})


@dataclass
class FlowResult:
    """Outcome of one steady fluid solve. Forces and flow rates are for the full 360-degree pipe.

    flow_rate_m3s: outlet volume flow rate; drag_n: axial (x) force of the fluid on the gel,
    pressure + viscous; pipe_force_n: axial force on the pipe wall; max_velocity_ms: max |U|;
    reynolds: Reynolds number of the narrowest passage (the sphere's gap, a lining's bore) in the solution,
    (Q / A_gap) * 2 gap / nu with gap the layout's gap_min; model, model_reason:
    the flow model and why it was chosen; surface: per-face loads on the gel (GelSurface).
    """

    flow_rate_m3s: float
    drag_n: float
    drag_pressure_n: float
    drag_viscous_n: float
    pipe_force_n: float
    inlet_pressure_force_n: float  # int p n_x dA over the inlet (n out of the fluid), N
    outlet_pressure_force_n: float
    max_velocity_ms: float
    reynolds: float
    model: str
    model_reason: str
    cells: int
    iterations: int
    converged: bool
    wall_time_s: float
    case_dir: Path
    log: Path
    surface: GelSurface
    settings: str = "default"
    tolerance: float | None = None  # the relative settling this solve was run to
    warm_started: bool = False
    attempts: list[dict] = field(default_factory=list)
    mesh: str = "blockMesh"  # how this solve's mesh was made: blockMesh, moveMesh, or blockMesh after a rejected move
    mesher: str = "blocks"  # the fluid mesher that laid the mesh out (cosim.foam.meshers)
    mesher_reason: str = ""  # why that mesher
    mesh_time_s: float = 0.0
    execution_time_s: float = 0.0  # simpleFoam's own ExecutionTime (CPU time) summed over this solve's runs, s
    solver_wall_s: float = 0.0  # wall time of the simpleFoam processes of this solve, s
    # the flow regime (cosim.foam.averaged): "steady", or "time-averaged" with its averaging window's length, the
    # simulated time in all and the batch-means standard errors of the mean drag (N) and flow rate (m^3/s)
    regime: str = "steady"
    window_s: float | None = None
    simulated_s: float | None = None
    drag_stderr_n: float | None = None
    flow_rate_stderr_m3s: float | None = None

    def summary(self) -> dict[str, Any]:
        """Scalars as plain data (for JSON/CSV)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("surface", "attempts")}
        d["case_dir"] = str(self.case_dir)
        d["log"] = str(self.log)
        return d


def _check_arguments(*, level: str, inlet: str, model: str, mesh_motion: str, fluid_mesher: str, transient: bool,
                     inlet_turbulence_intensity: float, inlet_viscosity_ratio: float | None,
                     wedge_angle_deg: float) -> None:
    """SolverError naming the first of FluidSolver's arguments it cannot take."""
    if level not in MESH_LEVELS:
        raise SolverError(f"unknown mesh level {level!r}; use one of {', '.join(MESH_LEVELS)}")
    for (name, choice), value in zip(_CHOICES, (inlet, model, mesh_motion), strict=True):
        if value not in options(choice):
            raise SolverError(f"unknown {name} {value!r}; use one of {', '.join(options(choice))}")
    # the registry, not cosim.choices.FluidMesherName: a device's own mesher (the lining's), which a scene chooses
    # through its device and not through mesh.fluid_mesher, is a solver's choice too
    if fluid_mesher not in MESHERS:
        raise SolverError(f"unknown fluid_mesher {fluid_mesher!r}; use one of {', '.join(MESHERS)}")
    if fluid_mesher == "lining" and mesh_motion != "regenerate":
        raise SolverError(f"fluid_mesher 'lining' runs with mesh_motion 'regenerate' only, not {mesh_motion!r}: "
                          "the moved meshes (moveMesh, live) follow a gel outline from pole to pole on the axis")
    if model in LES_MODELS and not transient:
        raise SolverError(f"flow model {model!r} is LES: it needs the time-averaged regime (cosim.foam.averaged)")
    if not 0 < inlet_turbulence_intensity < 1:
        raise SolverError(f"inlet turbulence intensity must be in (0, 1), got {inlet_turbulence_intensity!r}")
    if inlet_viscosity_ratio is not None and not inlet_viscosity_ratio > 0:
        raise SolverError(f"inlet viscosity ratio must be > 0 (or None), got {inlet_viscosity_ratio!r}")
    if not 0 < wedge_angle_deg <= 10:
        raise SolverError(f"wedge angle must be in (0, 10] degrees, got {wedge_angle_deg!r}")


class FluidSolver:
    """Steady incompressible flow in the pipe around the gel on an axisymmetric OpenFOAM wedge.

    Lengths in m, pressures in Pa (gauge), density kg/m^3, dynamic viscosity Pa s.
    ``inlet='total'`` prescribes the inlet total pressure (reservoir), ``'static'`` the static one.
    ``model``: cosim.choices.FlowModel ("auto" resolves by cosim.hydraulics.choose_model).
    ``inlet_turbulence_intensity``: the RANS inlet's I (a fraction, k = 3/2 (I U)^2); ``inlet_viscosity_ratio``:
    nu_t / nu there, a fixed inlet omega = k / (ratio nu) (None: omega from the mixing length 0.1 x pipe radius).
    ``tolerance`` is the relative settling of the flow rate and the gel force that counts as
    converged (simpleFoam stops when the flow rate is within 1x that of its running mean; the
    result must then vary by less than 10x over the last SETTLE_WINDOW iterations); ``residual_tolerance``
    bounds the initial residuals of p, Ux and Ur. ``wedge_angle_deg``: opening of the wedge mesh.
    ``mesh_motion``: a warm solve on the same block topology regenerates the mesh with blockMesh
    ("regenerate") or moves the previous one with moveMesh ("moveMesh", cosim.foam.motion; a moved mesh
    outside the quality bounds there is regenerated).
    ``transient`` (a class attribute): whether the driver resolves the flow in time (LES models need it).
    ``fluid_mesher``: a cosim.foam.meshers.MESHERS name (blocks, the unstructured gmsh mesh, auto: blocks where they
    are valid, or lining: the pipe through a gel lining bonded to the wall, whose outline runs from one bonded
    corner on the wall to the other; mesh_motion "regenerate" only). A moved mesh (moveMesh, live) keeps its
    topology; an unstructured mesh is made again for every new shape, and its first solve starts from the
    template's fields.
    ``case_dir`` is created and marked as a cosim fluid case (``.cosim``, cosim.ownership) before the first
    solve empties it; an existing non-empty directory without that marker raises SceneError, untouched.
    """

    transient: bool = False

    def __init__(
        self,
        case_dir: str | Path,
        *,
        pipe_radius: float,
        upstream: float,
        downstream: float,
        inlet_pressure_pa: float = 2000.0,
        outlet_pressure_pa: float = 0.0,
        density: float = 1000.0,
        viscosity: float = 1e-3,
        model: FlowModel = "auto",
        inlet: InletKind = "total",
        inlet_turbulence_intensity: float = INLET_TURBULENCE_INTENSITY,
        inlet_viscosity_ratio: float | None = None,
        level: MeshLevelName = "coarse",
        tolerance: float = 1e-6,
        timeout_s: float = 600,
        wedge_angle_deg: float = 2.0,
        progress: Callable[[str], None] | None = None,
        check_mesh: bool = True,
        max_iterations: int | None = None,
        residual_tolerance: float = 1e-3,
        max_attempts: int = len(LADDER),
        processes: int = 1,
        mesh_motion: MeshMotion = "regenerate",
        fluid_mesher: str = "auto",
        status: Callable[[str], None] | None = None,
        detail: Callable[[str], None] | None = None,
    ):
        _check_arguments(level=level, inlet=inlet, model=model, mesh_motion=mesh_motion, fluid_mesher=fluid_mesher,
                         transient=self.transient, inlet_turbulence_intensity=inlet_turbulence_intensity,
                         inlet_viscosity_ratio=inlet_viscosity_ratio, wedge_angle_deg=wedge_angle_deg)
        self.case_dir = Path(case_dir)
        self.pipe_radius = float(pipe_radius)
        self.upstream = float(upstream)
        self.downstream = float(downstream)
        self.inlet_pressure_pa = float(inlet_pressure_pa)
        self.outlet_pressure_pa = float(outlet_pressure_pa)
        self.density = float(density)
        self.viscosity = float(viscosity)
        self.model = model
        self.inlet = inlet
        self.inlet_turbulence_intensity = float(inlet_turbulence_intensity)
        self.inlet_viscosity_ratio = None if inlet_viscosity_ratio is None else float(inlet_viscosity_ratio)
        self.level = level
        self.tolerance = float(tolerance)
        self.timeout_s = float(timeout_s)
        self.wedge_angle_deg = float(wedge_angle_deg)
        self.progress = progress
        self.check_mesh = check_mesh
        self.max_iterations = int(max_iterations or _MAX_ITERATIONS[level])
        self.residual_tolerance = float(residual_tolerance)
        self.max_attempts = max(1, min(int(max_attempts), len(LADDER)))
        self._last: dict[str, Any] | None = None  # signature and time of the previous converged solve
        self._seed: Path | None = None  # fields of another case with the same block topology (warm start)
        self._numerics = 0  # rung of LADDER the last converged solve used
        self._solver_wall_s = 0.0  # wall time of the last simpleFoam run, s
        self._ended_at: int | None = None  # the iteration the last run was ended at from outside (None: itself)
        self._case = FoamCase(self.case_dir)
        self._empty = False  # whether the current solve is the empty pipe's (no gel patch, no radial flow)
        #: live progress of a running simpleFoam (iteration, residuals, the settling window), about every second
        self.status = status
        #: the settling judge's verdict on every simpleFoam run (cosim -v)
        self.detail = detail
        if not 1 <= int(processes) <= 256:
            raise SolverError(f"processes must be in [1, 256], got {processes!r}")
        self.processes = int(processes)
        self.mesh_motion = mesh_motion
        self.fluid_mesher = fluid_mesher
        self._live: LiveRun | None = None  # the running simpleFoam of mesh_motion "live" (between solves)

    # ----------------------------------------------------------------------------------------- API

    def admissible(self, profile: np.ndarray) -> str | None:
        """Why this solver cannot mesh ``profile`` (its mesher's objection, found without running OpenFOAM),
        None when it can."""
        return outline_objection(self.fluid_mesher, profile, pipe_radius=self.pipe_radius, upstream=self.upstream,
                                 downstream=self.downstream, level=MESH_LEVELS[self.level])

    def _layout(self, profile: np.ndarray | None, *, failed: str | None = None) -> FluidLayout:
        """The layout of the solver's mesher around ``profile`` (m); ``failed``: the blocks' mesh failed its check
        (auto then switches to the unstructured mesher)."""
        geometry = dict(pipe_radius=self.pipe_radius, upstream=self.upstream, downstream=self.downstream,
                        level=MESH_LEVELS[self.level])
        if failed is not None:
            return switch_layout(profile, why=failed, **geometry)
        return fluid_layout(self.fluid_mesher, profile, **geometry)

    def solve(self, profile: np.ndarray | None, warm_start: bool = True, *, tolerance: float | None = None
              ) -> FlowResult:
        """Mesh around ``profile`` ((n, 2) x, r in m; None = empty pipe), run simpleFoam, read the loads.

        ``tolerance``: the relative settling of this solve (default: the solver's ``tolerance``).
        """
        if tolerance is not None:
            self.tolerance = float(tolerance)
        t0 = time.perf_counter()
        layout = self._layout(profile)
        prof = None if profile is None else mesher_outline(self.fluid_mesher, profile, pipe_radius=self.pipe_radius,
                                                           upstream=self.upstream, downstream=self.downstream)
        self._empty = prof is None
        model, reason, params, signature = self._physics(layout, prof)
        own_case(self.case_dir)  # before anything in it is touched: refuses a directory cosim did not create
        if self.mesh_motion == "live" and warm_start and prof is not None and self.processes == 1:
            live = self._live_solve(prof, layout, model, reason, params, signature, t0)
            if live is not None:
                return live
        self.finish()
        warm = self._stash_warm_start(signature, warm_start)
        # a warm start keeps the numerics the previous solve needed: near closure the default settings
        # fail there every time, and each failed attempt costs a full run
        start_at = min(self._numerics, self.max_attempts - 1) if warm else 0
        try:
            mesh_kind, mesh_time = self._make_mesh(prof, layout, params, start_at, warm)
        except MeshError as exc:
            # only a block mesh that checkMesh fails switches (a killed or timed-out blockMesh is a failure)
            failed_check = Path(exc.log or "").name == "log.checkMesh"
            if self.fluid_mesher != "auto" or layout.mesher != "blocks" or prof is None or not failed_check:
                raise
            self._say(f"the block mesh failed its check; meshing unstructured ({str(exc).splitlines()[0]})")
            layout = self._layout(prof, failed=f"checkMesh: {str(exc).splitlines()[0]}")
            model, reason, params, signature = self._physics(layout, prof)
            warm, start_at = False, 0
            mesh_kind, mesh_time = self._make_mesh(prof, layout, params, start_at, warm)
        if warm:
            self._case.unstash_fields()
        self._last = None
        result, rung = self._settle(params, layout, model, reason, t0, warm, start_at)
        result.mesh, result.mesh_time_s = mesh_kind, mesh_time
        result.mesher, result.mesher_reason = layout.mesher, layout.reason
        self._remember(signature, result, rung, prof)
        return result

    def _physics(self, layout: FluidLayout, prof: np.ndarray | None) -> tuple[str, str, dict[str, Any], dict[str, Any]]:
        """The flow model (and why), the case parameters and the warm-start signature of a solve on ``layout``:
        fields are copied cell by cell when the mesh's cells (its digest) and the physics are unchanged."""
        model, reason, _ = choose_model(self.model, gap_m=layout.gap_min, pressure_drop_pa=self._dp(),
                                        density=self.density, viscosity=self.viscosity, regime=self._regime())
        params = self._parameters(model, layout)
        signature = {
            "cells": layout.cells(),
            "mesh": layout.digest,
            "empty": prof is None,
            "params": {k: v for k, v in params.items() if k not in ("settleFlowRate", "settleDrag")},
        }
        return model, reason, params, signature

    def prepare_case(self, profile: np.ndarray | None) -> Path:
        """Write and mesh the case around ``profile`` without running simpleFoam (checkMesh included when
        the solver checks meshes); returns the case directory, ready to run by hand."""
        layout = self._layout(profile)
        model, _, _ = choose_model(self.model, gap_m=layout.gap_min, pressure_drop_pa=self._dp(),
                                   density=self.density, viscosity=self.viscosity, regime=self._regime())
        params = self._parameters(model, layout)
        own_case(self.case_dir)
        self._case.fill(params, layout, LADDER[0], self._cap(0), self._config(params, layout))
        self.mesh_case(self.case_dir)
        return self.case_dir

    def mesh_case(self, case: Path) -> None:
        """Mesh the filled case: its layout's slab (blockMesh or gmshToFoam), extrudeMesh and (``check_mesh``)
        checkMesh. The meshers are cosim.foam.meshers; scripts/bench_meshers.py overrides this with snappyHexMesh."""
        self._case.mesh(timeout_s=min(self.timeout_s, 300), check=self.check_mesh)

    def _regime(self) -> str:
        """The flow regime this driver solves (cosim.choices.FlowRegime)."""
        return "time-averaged" if self.transient else "steady"

    def _dp(self) -> float:
        return pressure_drop(self.inlet_pressure_pa, self.outlet_pressure_pa)

    def _cap(self, rung: int) -> int:
        """SIMPLE iterations a rung may take in all (the more robust numerics get twice the level's cap)."""
        return self.max_iterations * LADDER[rung].cap_factor

    def _stash_warm_start(self, signature: dict[str, Any], warm_start: bool) -> bool:
        """Stash the fields a warm start begins from (the previous solve's, or a seed case's); True if any."""
        if not warm_start:
            return False
        if self._last is not None:
            if self._last["signature"] != signature:
                return False
            self._case.stash_fields(Path(self._last.get("fields") or self.case_dir / self._last["time"]))
            return True
        if self._seed is not None:
            seed = self._seed_fields(signature)
            if seed is not None:
                self._case.stash_fields(seed[0])
                self._numerics = seed[1]
                return True
        return False

    def _make_mesh(self, prof, layout, params: dict[str, Any], rung: int, warm: bool) -> tuple[str, float]:
        """Fill the case and mesh it: move the previous mesh (mesh_motion "moveMesh") or run blockMesh."""
        case = self.case_dir
        old_mesh = case / "_mesh"
        ownership.remove_entry(old_mesh, missing_ok=True)
        move_from = None
        if (warm and self.mesh_motion == "moveMesh" and self._last is not None and prof is not None
                and self._last.get("profile") is not None and np.shape(self._last["profile"]) == prof.shape
                and (case / "constant" / "polyMesh").is_dir()):
            move_from = self._last["profile"]
            shutil.copytree(case / "constant" / "polyMesh", old_mesh)
        self._case.fill(params, layout, LADDER[rung], self._cap(rung), self._config(params, layout))
        t_mesh = time.perf_counter()
        mesh_kind = ("blockMesh" if layout.mesher in ("blocks", "lining")
                     else "gmsh (unstructured, made again for this shape)")
        timeout = min(self.timeout_s, 300)
        if move_from is not None:
            self._say(f"moving the mesh ({layout.cells()} cells, level {self.level})")
            shutil.copytree(old_mesh, case / "constant" / "polyMesh")
            template = resources.files("foam_templates").joinpath(TEMPLATE)
            try:
                with resources.as_file(template) as src:
                    moved = move_mesh(case, move_from, prof, motion_files=Path(src) / "motion", timeout_s=timeout)
                ok, why = moved.acceptable()
            except MeshError as exc:
                ok, why = False, str(exc).splitlines()[0]
            mesh_kind = "moveMesh" if ok else f"blockMesh (moved mesh rejected: {why})"
            if ok:
                self._case.record("# constant/polyMesh is the previous solve's mesh moved by cosim with moveMesh "
                                  "(cosim.foam.motion); it is used as it is")
            if not ok:
                self._say(f"moved mesh rejected ({why}); regenerating it with blockMesh")
                ownership.remove_entry(case / "constant" / "polyMesh")
        if not mesh_kind.startswith("moveMesh"):
            self._say(f"meshing ({layout.cells()} cells, level {self.level})")
            self.mesh_case(case)
        ownership.remove_entry(old_mesh, missing_ok=True)
        return mesh_kind, time.perf_counter() - t_mesh

    def _settle(self, params, layout, model: str, reason: str, t0: float, warm: bool, rung: int
                ) -> tuple[FlowResult, int]:
        """Run simpleFoam until a run is accepted (cosim.foam.settling); ConvergenceError past the ladder."""
        progress = Progress(rung=rung, end_time=self._case.end_time, cap=self._cap(rung))
        attempts: list[dict] = []
        earlier = None  # the flow rate and gel force of the earlier parts of the same run
        fields_warm = warm
        while True:
            self._say(f"simpleFoam ({model}, {progress.label}{', warm start' if fields_warm else ''})")
            verdict, log = self._run_once(progress, earlier)
            attempts.append({**verdict.record(), "execution_time_s": execution_time(log) if log else 0.0,
                             "solver_wall_s": self._solver_wall_s if log else 0.0})
            if self.detail is not None:
                self.detail(_verdict_line(verdict))
            if verdict.outcome == "accept":
                if verdict.cycle_mean:
                    self._say(f"accepted a {verdict.reason}")
                return self._result(log, verdict, model, reason, layout, t0, warm, attempts), progress.rung
            if verdict.outcome == "rerun":
                self._say("simpleFoam was stopped by a signal; rerunning it with the same settings")
            elif verdict.outcome != "next_part":
                self._say(f"attempt '{verdict.label}' did not converge: {verdict.reason}")
            # a sane but unfinished run is a good start for the next one; a diverged one is not
            fields_warm = verdict.window is not None and verdict.window.sane
            earlier = verdict.window.series if verdict.outcome == "next_part" else None
            progress = next_progress(verdict, progress)
            if progress.rung >= self.max_attempts:
                raise self._not_converged(model, attempts)
            self._restart(verdict, progress, params, fields_warm)
            progress = replace(progress, end_time=self._case.end_time, cap=self._cap(progress.rung))

    def _run_once(self, progress: Progress, earlier) -> tuple[Verdict, Path | None]:
        """One simpleFoam run and the verdict on it."""
        try:
            t0 = time.perf_counter()
            log = self._run_simplefoam(earlier)
            self._solver_wall_s = time.perf_counter() - t0
        except SolverError as exc:
            if exc.signal is None:
                raise  # a fatal error or a timeout, not a divergence
            return crashed(exc.signal, str(exc).splitlines()[0], progress, self._reached()), None
        if self._ended_at is not None:  # ended from outside: judged as a part's end at that iteration
            progress = replace(progress, end_time=self._ended_at)
        window = self._measure(Monitors.read(self.case_dir, density=self.density), earlier, progress.end_time)
        return judge(window, progress, tolerance=self.tolerance), log

    def _measure(self, mon: Monitors, earlier, end_time: int):
        """The judge's window test (``settling.measure``) on monitors of this solver's case and settings."""
        return measure(mon, earlier=earlier, dp=self._dp(), density=self.density, pipe_radius=self.pipe_radius,
                       wedge_angle_deg=self.wedge_angle_deg, tolerance=self.tolerance,
                       residual_tolerance=self.residual_tolerance, end_time=end_time, radial=not self._empty)

    def _settled_now(self, earlier, *, at: int) -> bool:
        """Whether the held simpleFoam would be accepted if its part ended at iteration ``at`` (``settling.judge``,
        on the monitors up to ``at``): at least two settling windows of iterations (with the earlier parts of the
        same run), then either the window test (residuals, flow rate and gel force spreads below 10x the
        tolerance, sane fields) with a window mean that moved by less than 2x the tolerance since the window
        before, or, after ``LIMIT_CYCLE_AFTER`` windows of this run, a settled limit cycle (the same mean test,
        spreads below LIMIT_CYCLE_SPREAD times the tolerance), whose loads are then the window means. Monitors
        that cannot be read say no (the run goes on)."""
        if at + (0 if earlier is None else len(earlier[0])) < 2 * SETTLE_WINDOW:
            return False
        try:
            mon = Monitors.read(self.case_dir, density=self.density)
        except (SolverError, OSError, ValueError, IndexError):
            return False
        mon = mon.until(at)
        n = len(mon.iteration)
        if n == 0 or n + (0 if earlier is None else len(earlier[0])) < 2 * SETTLE_WINDOW:
            return False
        w = self._measure(mon, earlier, int(mon.iteration[-1]))
        if w.settled and w.mean_change < 2.0 * self.tolerance:
            return True
        return w.limit_cycle and n >= LIMIT_CYCLE_AFTER * SETTLE_WINDOW

    def _run_held(self, library: Path, earlier) -> Path:
        """A serial simpleFoam held by the exchange (cosim.foam.live) every HOLD_EVERY iterations. At each hold
        the judge's test (``_settled_now``, on the monitors up to that iteration) answers "go" or "end"; on "end"
        simpleFoam writes the next iteration and ends, and the run is judged as a part that ended there
        (``_ended_at``). The answers are kept for the Allrun (``FoamCase.held_run``). The whole run stays within
        the solver's timeout; the status line (display only) is shown about every second."""
        case = self.case_dir
        replies = self._case.held_run(library)
        run = LiveRun(case, timeout_s=self.timeout_s, directory=HELD_DIRECTORY, replies=replies)
        deadline = time.monotonic() + self.timeout_s
        shown, ended_at, held = time.monotonic(), None, None
        try:
            run.start()
            while (i := run.next_hold(deadline, what="did not end")) is not None:
                if self.status is not None and time.monotonic() - shown >= 1.0:
                    shown = time.monotonic()
                    try:
                        self._watch(run.log)
                    except Exception:  # progress display never costs the run
                        pass
                # (the same iteration held again: the run is ending, its function objects' last call)
                first, held = i != held, i
                if ended_at is None and first and self._settled_now(earlier, at=i):
                    ended_at = i
                run.answer("end" if first and ended_at == i else "go")
            rc = run.returncode
        finally:
            run.kill()
            (case / "system" / LIVE_EXCHANGE).unlink(missing_ok=True)
        if rc != 0:
            raise SolverError(f"simpleFoam failed with exit code {rc} in {case}", log=str(run.log),
                              tail=log_tail(run.log), returncode=rc)
        times = time_dirs(case)
        # ended by cosim: it wrote the iteration after the hold (one that simpleFoam's own test ended at that
        # hold is judged as such)
        if ended_at is not None and times and int(float(times[-1].name)) == ended_at + 1:
            self._ended_at = ended_at + 1
        return run.log

    def _restart(self, verdict: Verdict, progress: Progress, params: dict[str, Any], fields_warm: bool) -> None:
        """Prepare the run after ``verdict``: another part, a short continuation, or a new start."""
        numerics, cap = LADDER[progress.rung], self._cap(progress.rung)
        if verdict.outcome == "next_part":
            # the same run goes on from its fields, with simpleFoam's own stop (whose exact window, like
            # the loads' average, must fill again first: at least SETTLE_WINDOW iterations)
            self._case.restart(params, numerics, cap, keep_fields=True,
                               end_time=min(CHUNK_ITERATIONS, cap - progress.done))
        elif verdict.outcome == "continue":
            # a continuation runs a fixed, short stretch with the same numerics and is judged over its
            # last window: long runs near closure drift between the states of the RANS limit cycle
            self._case.restart(params, numerics, cap, keep_fields=fields_warm, settle_scale=1e-6,
                               end_time=min(cap, CONTINUATION_ITERATIONS * cap // self.max_iterations))
        else:  # rerun (from the template's fields) or the next rung of the ladder
            self._case.restart(params, numerics, cap, keep_fields=fields_warm)

    def _reached(self) -> dict[str, Any]:
        """What a crashed run reached (iterations), for the error report."""
        try:
            mon = Monitors.read(self.case_dir, density=self.density)
            return {"iterations": int(mon.iteration[-1]), "u_max": float(mon.u_max[-1])}
        except (SolverError, OSError, ValueError, IndexError):
            return {"iterations": 0}

    def _not_converged(self, model: str, attempts: list[dict]) -> ConvergenceError:
        last = attempts[-1]
        return ConvergenceError(
            f"simpleFoam ({model}) did not converge in {self.case_dir} after {len(attempts)} attempts "
            f"({', '.join(a['settings'] + ': ' + a['why'] for a in attempts)})",
            reached={k: v for k, v in last.items() if not isinstance(v, np.ndarray)},
            log=str(self.case_dir / "log.simpleFoam"),
        )

    def _remember(self, signature: dict[str, Any], result: FlowResult, rung: int, prof,
                  time_dir: int | str | None = None) -> None:
        """Keep what the next solve warm-starts from, also on disk (the next stage's seed); ``time_dir``: the
        time directory of the result (default: the last attempt's iteration count, a run from time 0)."""
        case = self.case_dir
        self._last = {
            "signature": signature,
            "time": str(int(result.attempts[-1]["iterations"]) if time_dir is None else time_dir),
            "flow_rate": result.flow_rate_m3s,
            "numerics": rung,
            "profile": prof,
        }
        self._numerics = rung
        ownership.remove_entry(self._case.stash, missing_ok=True)
        self._case.write_allrun()
        (case / "cosim-fluid-result.json").write_text(json.dumps(result.summary(), indent=2, default=str))
        (case / "cosim-fluid-warm.json").write_text(
            json.dumps({k: v for k, v in self._last.items() if k != "profile"}, default=str))

    def _run_simplefoam(self, earlier=None) -> Path:
        """simpleFoam in serial, or decomposePar + mpirun -np N simpleFoam -parallel + reconstructPar.

        A serial run with cosim's function object built is held (``_run_held``): at fixed iterations the
        judge's test decides whether it ends there. Without the library, and in parallel, a run goes on to
        simpleFoam's own stop (its runTimeControl test, or its part's endTime). Either way where a run ends
        is fixed by its input, never by timing. ``earlier``: the flow rate and gel force of the run's
        earlier parts, judged together with this one's.
        """
        case = self.case_dir
        self._ended_at = None
        watch = self._watch if self.status is not None else None
        if self.processes == 1:
            library = find_library()
            if library is not None:
                return self._run_held(library, earlier)
            self._case.record("simpleFoam > log.simpleFoam 2>&1")
            return run_app("simpleFoam", case=case, timeout_s=self.timeout_s, watch=watch)
        self._case.remove_processor_dirs()
        self._case.write_decomposition(self.processes)
        run_app("decomposePar", case=case, args=["-force"], timeout_s=self.timeout_s)
        # mpirun refuses root unless told; CI machines run as root. --oversubscribe: more ranks than cores is
        # allowed (slower, not wrong). run_app protects mpirun itself: it gets SIGKILL when cosim dies. The ranks
        # are mpirun's children, each in a process group of its own (Open MPI's launcher calls setpgid), so a
        # group kill does not reach them; mpirun forwards SIGTERM to them, and when mpirun dies even by SIGKILL
        # they lose their local daemon (mpirun hosts their PMIx server) and exit within about a second
        # (Open MPI 4.1.4 here; tests/test_no_orphans.py).
        mpi = ["--allow-run-as-root", "--oversubscribe", "-np", str(self.processes), "simpleFoam", "-parallel"]
        log = run_app("mpirun", case=case, args=mpi, log_name="log.simpleFoam", timeout_s=self.timeout_s, watch=watch,
                      env={"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                           "OMPI_MCA_btl_vader_single_copy_mechanism": "none"})
        run_app("reconstructPar", case=case, args=["-latestTime"], timeout_s=self.timeout_s)
        self._case.remove_processor_dirs()
        self._case.record("rm -rf processor*", "decomposePar -force > log.decomposePar 2>&1",
                          f"mpirun {' '.join(mpi)} > log.simpleFoam 2>&1",
                          "reconstructPar -latestTime > log.reconstructPar 2>&1", "rm -rf processor*")
        return log

    # ------------------------------------------------------------------------------------ live runs

    def finish(self) -> None:
        """End the live run of mesh_motion "live", if one runs (it writes one more iteration and exits)."""
        if self._live is not None:
            self._live.end()
            self._live = None
            # the case is a plain case again: simpleFoam run by hand in it must not wait for cosim
            (self.case_dir / "system" / LIVE_EXCHANGE).unlink(missing_ok=True)

    def __del__(self) -> None:
        live = getattr(self, "_live", None)
        if live is not None:
            live.kill()

    def _live_solve(self, prof, layout, model: str, reason: str, params: dict[str, Any], signature: dict[str, Any],
                    t0: float) -> FlowResult | None:
        """A warm solve inside the running simpleFoam (cosim.foam.live): the new shape is meshed in a scratch
        case and the run moves its mesh to those points, then goes on until the judge accepts the solve at a
        hold. None when this solve cannot be live (no previous solve of the same topology, or the live run
        went insane or hit its cap: it is ended and the solve runs the usual way from the last fields)."""
        if self._last is None or self._last["signature"] != signature:
            return None
        library = find_library()
        if library is None:
            raise SolverError("fluid.mesh_motion = 'live' needs cosim's OpenFOAM function object, which is not built; "
                              "scripts/install.sh builds it (cosim doctor says whether it is there)")
        case, rung = self.case_dir, min(self._numerics, self.max_attempts - 1)
        cap = self._cap(rung)
        t_mesh = time.perf_counter()
        scratch = ownership.fresh_dir(ownership.fresh_dir(case / "_live", keep=True) / "mesh")
        mesher = FoamCase(scratch)
        mesher.fill(params, layout, LADDER[rung], cap, self._config(params, layout))
        self._say(f"meshing ({layout.cells()} cells, level {self.level}) for the live run")
        mesher.mesh(timeout_s=min(self.timeout_s, 300), check=self.check_mesh)
        for name in ("blockGeometry", "caseParameters"):  # the case describes the shape it runs on
            shutil.copy2(scratch / "system" / name, case / "system" / f"{name}.live")
        mesh_time = time.perf_counter() - t_mesh
        live = self._live
        if live is None or not live.running:
            live = self._start_live(scratch, params, rung, cap, library)
            moved_at = 0
        else:
            moved_at = live.at
            name = f"Allrun.d/live/points.{live.at}"  # relative: the run reads it from the case directory
            write_points(read_points(scratch), case / name)
            live.answer(f"move {name}")
        i = live.hold()
        self._say(f"simpleFoam ({model}, live, mesh moved at iteration {moved_at})")
        t_run, exec0 = time.perf_counter(), (execution_time(live.log) if moved_at else 0.0)
        written, last_hold = None, moved_at  # written: how the run was ended ("stop" or "cycle")
        while True:
            mon = Monitors.read(case, density=self.density).since(moved_at)
            n = len(mon.iteration)
            w = self._measure(mon, None, i) if n >= 2 else None
            if w is not None and not w.sane:
                self._say(f"the live run went insane ({w.why}); ending it and solving the usual way")
                self.finish()
                return None
            if written is not None:
                # judged as a run that simpleFoam's own test stopped, or (a limit cycle) as a part that ended
                end = i if written == "cycle" else cap + i + 1
                verdict = judge(w, Progress(rung=rung, end_time=end, cap=cap + i + 1), tolerance=self.tolerance)
                if verdict.outcome == "accept":
                    break
            written = None
            if n >= SETTLE_WINDOW and w.settled and (
                    _own_stop_passed(mon, params, self.density, after=last_hold)
                    or (n >= 2 * SETTLE_WINDOW and w.mean_change < 2.0 * self.tolerance)):
                written = "stop"
            elif w is not None and w.limit_cycle and n >= LIMIT_CYCLE_AFTER * SETTLE_WINDOW:
                written = "cycle"
            elif i - moved_at >= cap:
                self._say(f"the live run did not settle in {cap} iterations; ending it and solving the usual way")
                self.finish()
                return None
            live.answer("go" if written is None else "write")
            last_hold = i
            i = live.hold()
        attempt = {**verdict.record(), "iterations": i - moved_at,
                   "execution_time_s": execution_time(live.log) - exec0, "solver_wall_s": time.perf_counter() - t_run}
        if self.detail is not None:
            self.detail(_verdict_line(verdict))
        result = self._result(live.log, verdict, model, reason, layout, t0, True, [attempt])
        result.mesh, result.mesh_time_s = "blockMesh (live: moved in place)", mesh_time
        self._remember(signature, result, rung, prof, time_dir=i)
        return result

    def _start_live(self, scratch: Path, params: dict[str, Any], rung: int, cap: int, library: Path) -> LiveRun:
        """The first live solve: simpleFoam started on the scratch case's mesh from the last solve's fields, its
        own stop off (a residual below -1 never happens): the run ends when cosim says so. Allrun.d/live keeps
        what the case's Allrun needs to replay the run: this mesh, every move's points, cosim's replies."""
        case = self.case_dir
        record = ownership.fresh_dir(case / "Allrun.d" / "live")
        shutil.copytree(scratch / "constant" / "polyMesh", record / "polyMesh")
        ownership.remove_entry(case / "constant" / "polyMesh")
        shutil.copytree(record / "polyMesh", case / "constant" / "polyMesh")
        self._case.record("rm -rf constant/polyMesh; cp -r Allrun.d/live/polyMesh constant/polyMesh   "
                          "# the first live shape's mesh")
        self._case.restart(dict(params, settleResidual=-1.0), LADDER[rung], cap, keep_fields=True, end_time=cap)
        write_foam_dict(case / "system" / LIVE_EXCHANGE, {"exchange": exchange_entry(library)}, header=False)
        write_foam_dict(case / "Allrun.d" / "liveExchange.replay",
                        {"exchange": exchange_entry(library, replies=REPLIES)}, header=False)
        # a replay by hand starts with no exchange (one left by a live run would hold the first solve)
        self._case.record_first(f"rm -f system/{LIVE_EXCHANGE}")
        self._case.record(
            "# the live run (cosim.foam.live): one simpleFoam for the loop's flow solves, its mesh moved in place;",
            f"# its exchange answers every hold from {REPLIES} as cosim answered it",
            f"cp Allrun.d/liveExchange.replay system/{LIVE_EXCHANGE}",
            "simpleFoam > log.simpleFoam 2>&1", f"rm -f system/{LIVE_EXCHANGE}")
        live = self._live = LiveRun(case, timeout_s=self.timeout_s, replies=case / REPLIES)
        live.start()
        return live

    def warm_state(self) -> dict[str, Any] | None:
        """What the next solve warm-starts from, as plain data for a checkpoint (None before the first solve):
        the last solve's record (``record``, JSON text), its final fields (``fields``: file name -> bytes) and
        its profile (m, None for the empty pipe). ``restore_warm`` takes it back, so that a resumed run's next
        solve starts exactly where the uninterrupted run's would have."""
        last = self._last
        if last is None:
            return None
        src = Path(last.get("fields") or self.case_dir / last["time"])
        fields = {f: (src / f).read_bytes() for f in FIELDS if (src / f).is_file()}
        record = json.dumps({k: v for k, v in last.items() if k not in ("profile", "fields")})
        return {"record": record, "fields": fields, "profile": last["profile"]}

    def restore_warm(self, state: dict[str, Any]) -> None:
        """The warm start of ``warm_state`` (a checkpoint's): its fields are put in ``<case>/_resumed`` for the
        next solve, which is then the solve the uninterrupted run made. ValueError for a record that is not
        one."""
        record = json.loads(state["record"])
        if not isinstance(record, dict) or not {"signature", "time", "flow_rate", "numerics"} <= set(record):
            raise ValueError("is not a fluid warm-start record")
        own_case(self.case_dir)
        dest = ownership.fresh_dir(self.case_dir / "_resumed")
        for name, data in state["fields"].items():
            if name not in FIELDS:
                raise ValueError(f"holds a field {name!r} a warm start does not copy")
            (dest / name).write_bytes(data)
        profile = state.get("profile")
        self._last = {**record, "profile": None if profile is None else np.asarray(profile, dtype=float),
                      "fields": str(dest)}
        self._numerics = int(record["numerics"])

    def warm_start_from(self, other_case: str | Path) -> None:
        """Start the next solve from the converged fields of another case with the same block topology.

        Used between pH stages: the mesh of every stage has the same cells in the same order, so the
        previous stage's flow is a close initial field. Ignored when the topology or the model differ.
        """
        self._seed = Path(other_case)

    def _seed_fields(self, signature: dict[str, Any]) -> tuple[Path, int] | None:
        """The seed case's final time directory and the index of the numerics it converged with."""
        try:
            info = json.loads((self._seed / "cosim-fluid-warm.json").read_text())
        except (OSError, ValueError, TypeError):
            return None
        other = info.get("signature", {})
        same = (
            other.get("cells") == signature["cells"]
            and other.get("mesh", signature["mesh"]) == signature["mesh"]
            and other.get("empty") == signature["empty"]
            and all(other.get("params", {}).get(k) == signature["params"].get(k)
                    for k in ("simulationType", "RASModel", "nu", "pInlet", "pOutlet", "pInletType", "wedgeAngle",
                              # the fields carry their inlet conditions (a warm start copies them whole)
                              "turbIntensity", "inletViscosityRatio", "ReThetatInlet"))
        )
        src = self._seed / str(info.get("time", ""))
        numerics = min(int(info.get("numerics", 0) or 0), self.max_attempts - 1)
        return (src, numerics) if same and src.is_dir() else None

    # ------------------------------------------------------------------------------------ helpers

    def _watch(self, log: Path) -> None:
        """One status line of a running simpleFoam: its iteration, residuals and the flow rate's window spread."""
        it, res = log_progress(log)
        if not it:
            return
        shown = ", ".join(f"{k} {res[k]:.1e}" for k in ("p", "Ux", "Uy", "k", "omega") if k in res)
        text = f"simpleFoam iteration {it}: residuals {shown}"
        try:
            q = Monitors.read(self.case_dir, density=self.density).flow_rate[-SETTLE_WINDOW:]
            if len(q) >= 2 and q.mean() != 0:
                spread = float((q.max() - q.min()) / abs(q.mean()))
                text += (f"; flow rate spread {spread:.1e} over the last {len(q)} "
                         f"(settled below {10 * self.tolerance:.0e})")
        except Exception:  # the monitors are being written: show the residuals alone
            pass
        self.status(text)

    def _say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    def _config(self, params: dict[str, Any], layout) -> dict[str, Any]:
        """The resolved configuration written into the case (cosim-fluid.json)."""
        return {
            "solver": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(self).items()
                       if not k.startswith("_") and k not in ("progress", "status", "detail")},
            "caseParameters": params,
            "cells": layout.cells(),
            "gap_min_m": layout.gap_min,
        }

    def _parameters(self, model: str, layout) -> dict[str, Any]:
        """The values written into system/caseParameters (kinematic pressures)."""
        dp = self._dp()
        u_jet = jet_speed(dp, self.density)
        q_est = min(
            math.pi * self.pipe_radius**4 * abs(dp) / (8 * self.viscosity * (self.upstream + self.downstream)),
            0.4 * math.pi * _passage(layout, self.pipe_radius)[0] * u_jet,
        ) * wedge_fraction(self.wedge_angle_deg)
        if self._last is not None:  # the previous solve's flow rate is a better scale
            q_est = self._last["flow_rate"] * wedge_fraction(self.wedge_angle_deg)
        # scale of the gel's pressure force on the wedge: the pressure drop on the gel's frontal area
        wedge = wedge_fraction(self.wedge_angle_deg)
        f_est = abs(dp) * math.pi * _passage(layout, self.pipe_radius)[1] * wedge
        # the inlet turbulence (RANS): k from the intensity at the jet speed, omega from the mixing length or,
        # when the scene gives one, the viscosity ratio (then a fixed inlet value, cosim.foam.case)
        intensity, ratio = self.inlet_turbulence_intensity, self.inlet_viscosity_ratio
        nu = self.viscosity / self.density
        k0 = inlet_turbulent_energy(intensity, max(u_jet, 1e-3))
        mixing = 0.1 * self.pipe_radius
        omega0 = (omega_from_mixing_length(k0, mixing) if ratio is None
                  else omega_from_viscosity_ratio(k0, ratio, nu))
        transition = {"ReThetatInlet": transition_onset_reynolds(intensity)} if model == "kOmegaSSTLM" else {}
        viscosity_ratio = {} if ratio is None else {"inletViscosityRatio": ratio}
        return {
            "nu": nu,
            "density": self.density,
            "pInlet": self.inlet_pressure_pa / self.density,
            "pOutlet": self.outlet_pressure_pa / self.density,
            "pInletType": "totalPressure" if self.inlet == "total" else "fixedValue",
            "simulationType": "laminar" if model == "laminar" else "LES" if model in LES_MODELS else "RAS",
            "RASModel": "kOmegaSSTLM" if model == "kOmegaSSTLM" else "kOmegaSST",
            "kInit": k0,
            "omegaInit": omega0,
            "turbIntensity": intensity,
            "mixingLength": mixing,
            **viscosity_ratio,
            **transition,
            "wedgeAngle": self.wedge_angle_deg,
            "gelPatch": layout.has_gel,
            "endTime": self.max_iterations,
            "writeInterval": self.max_iterations,
            "settleResidual": self.residual_tolerance,
            "settleFlowRate": 1.0 * self.tolerance * q_est,
            "settleDrag": max(self.tolerance * f_est * 2.0 / self.density, 1e-30),
            "settleWindow": SETTLE_WINDOW,
            "loadWindow": SETTLE_WINDOW,
        }

    def _gap_reynolds(self, flow_rate: float, layout) -> float:
        """The Reynolds number of the narrowest passage: its mean speed times its hydraulic diameter, 2 gap_min
        (the annular gap's and the bore's alike)."""
        a_gap = math.pi * _passage(layout, self.pipe_radius)[0]
        return flow_rate / a_gap * 2 * layout.gap_min * self.density / self.viscosity

    def _read_surface(self, layout, time_dir: float) -> GelSurface:
        """The gel surface's loads at ``time_dir`` about the layout's pole (empty for the empty pipe); layouts
        without a pole (the unstructured one) are the sphere's, about the origin."""
        if not (layout.gap_min < self.pipe_radius and layout.has_gel):
            return GelSurface.empty()
        return read_gel_surface(self.case_dir, time=time_dir, density=self.density,
                                wedge_angle_deg=self.wedge_angle_deg, pole=getattr(layout, "pole", (0.0, 0.0)),
                                facing=getattr(layout, "facing", 1.0))

    def _result(self, log, verdict: Verdict, model, reason, layout, t0, warm, attempts) -> FlowResult:
        mon: Monitors = verdict.window.monitors
        it = verdict.window.iterations
        surface = self._read_surface(layout, it)
        loads = flow_result(mon, cycle_mean=verdict.cycle_mean, wedge_angle_deg=self.wedge_angle_deg,
                            density=self.density)
        return FlowResult(
            **loads,
            reynolds=self._gap_reynolds(loads["flow_rate_m3s"], layout),
            model=model,
            model_reason=reason,
            cells=layout.cells(),
            iterations=sum(int(a.get("iterations", 0)) for a in attempts),  # over all attempts
            converged=True,
            wall_time_s=time.perf_counter() - t0,
            case_dir=self.case_dir,
            log=Path(log),
            surface=surface,
            settings=verdict.label,
            tolerance=self.tolerance,
            warm_started=warm,
            attempts=attempts,
            execution_time_s=sum(float(a.get("execution_time_s", 0.0)) for a in attempts),
            solver_wall_s=sum(float(a.get("solver_wall_s", 0.0)) for a in attempts),
        )


def _passage(layout, pipe_radius: float) -> tuple[float, float]:
    """(the narrowest flow area, the gel's frontal area) over pi, m^2 (360 deg): for the sphere the annular gap
    ``gap_min`` wide and the gel's disc; for a lining (a layout whose gel faces the axis from the wall, ``facing``
    -1) the bore of radius ``gap_min`` and the annulus outside it. In units of pi, so that the sphere's estimates
    keep their values to the last bit."""
    gap, r_out = layout.gap_min, pipe_radius
    if getattr(layout, "facing", 1.0) < 0:
        return gap**2, r_out**2 - gap**2
    return r_out**2 - (r_out - gap) ** 2, max(r_out - gap, 0.0) ** 2


def _own_stop_passed(mon: Monitors, params: dict[str, Any], density: float, *, after: int) -> bool:
    """Whether simpleFoam's own stop test (the template's runTimeControl ``converged``, off in a live run)
    passed at an iteration after ``after``: the initial residuals of p, Ux and Ur below settleResidual, and the
    outlet flow rate and the gel's drag coefficient within settleFlowRate / settleDrag of their means over the
    last SETTLE_WINDOW iterations (fewer while the window fills; not in the first 10 iterations, its start-up)."""
    cd = mon.gel_force[:, 0] * 2.0 / density
    res = np.max([mon.residuals[f"{k}_initial"] for k in ("p", "Ux", "Uy")], axis=0)
    for j in np.nonzero(mon.iteration > after)[0]:
        if j < 11 or res[j] >= params["settleResidual"]:
            continue
        q, c = mon.flow_rate[max(0, j + 1 - SETTLE_WINDOW): j + 1], cd[max(0, j + 1 - SETTLE_WINDOW): j + 1]
        if abs(q.mean() - q[-1]) < params["settleFlowRate"] and abs(c.mean() - c[-1]) < params["settleDrag"]:
            return True
    return False


def _verdict_line(v: Verdict) -> str:
    """The settling judge's verdict on one run, in one line (cosim -v)."""
    w = v.window
    if w is None:
        return f"judge: {v.label}: {v.outcome} ({v.reason})"
    return (f"judge: {v.label}: {v.outcome} after {w.iterations} iterations; spreads flow rate "
            f"{w.flow_rate_spread:.2g} / gel force {w.force_spread:.2g}, window mean change {w.mean_change:.2g}; "
            f"{v.reason}")


def flow_result(mon: Monitors, *, cycle_mean: bool, wedge_angle_deg: float, density: float) -> dict[str, float]:
    """The integral loads of an accepted run for the full pipe: the last iteration's values, or for a run
    accepted in a limit cycle the means over the loads' window (what the gel is loaded with); the gel
    force's pressure / viscous split and the pipe wall's force are the last iteration's in both cases."""
    scale = full_pipe_factor(wedge_angle_deg)
    w = SETTLE_WINDOW if cycle_mean else 1

    def last(a: np.ndarray) -> float:
        return float(np.mean(a[-w:], axis=0))

    def final(a: np.ndarray) -> float:
        return float(a[-1, 0]) if len(a) else math.nan

    return {
        "flow_rate_m3s": last(mon.flow_rate) * scale,
        "drag_n": last(mon.gel_force[:, 0]) * scale,
        # the split and the pipe force: the run's final iteration (the template evaluates them at write times)
        "drag_pressure_n": final(mon.gel_pressure_force) * scale,
        "drag_viscous_n": final(mon.gel_viscous_force) * scale,
        "pipe_force_n": final(mon.pipe_force) * scale,
        "inlet_pressure_force_n": -last(mon.inlet_p_area) * density * scale,
        "outlet_pressure_force_n": last(mon.outlet_p_area) * density * scale,
        "max_velocity_ms": last(mon.u_max),
    }
