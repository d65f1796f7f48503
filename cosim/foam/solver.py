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
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConvergenceError, MeshError, SolverError
from ._case import KEEP as KEEP_IN_CASE
from ._case import own_case
from ._foamdict import write_foam_dict
from .mesh import MESH_LEVELS, block_layout, normalise_profile, write_block_geometry
from .motion import mesh_quality, move_mesh
from .results import GelSurface, Monitors, read_gel_surface, read_patch_fluxes
from .run import log_tail, run_app

__all__ = ["FluidSolver", "FlowResult", "choose_model", "LAMINAR_RE_MAX", "TEMPLATE"]

TEMPLATE = "simpleFoam_wedge"

# Gap Reynolds number Re = sqrt(2 dp / rho) * 2 * gap / nu (jet speed, annular-gap hydraulic diameter)
# up to which steady laminar simpleFoam is chosen by model="auto". Measured on this machine (coarse
# mesh, laminar, default numerics; /tmp runs recorded in the fluid report): converged at Re ~ 6
# (Hagen-Poiseuille), Re << 1 (Haberman-Sayre) and at Re = 240 on the stage-1 gel (20 Pa), but on
# the stage-6 gel (gap 0.05 mm) laminar diverged at Re = 63 (200 Pa) and did not settle at Re = 20
# (20 Pa); on stage 1 it diverged at Re = 760 (200 Pa) and 2400 (2000 Pa, also physics.md).
# kOmegaSST converged on both stage geometries at 2000 Pa. The gap Re alone does not separate the
# two behaviours, so the threshold is set conservatively low: laminar only in the creeping regime.
LAMINAR_RE_MAX = 10.0

_FIELDS = ("U", "p", "k", "omega", "nut", "phi")

# Iterations over which a run must have settled, and over which the gel loads are averaged. The
# runTimeControl mean in OpenFOAM is exponential with this memory: a longer window makes every warm
# restart pay for the memory of its first iterations (SIMPLE here gains a decade in about 40
# iterations; a 50-iteration memory fades by a decade only every 115).
SETTLE_WINDOW = 20
# A run that stopped on simpleFoam's own test (the running mean met the current value, which an
# oscillating flow rate does at every crossing) but not on the window spread here continues for
# this many iterations and is judged over its last window. It used to be 200: a 1e-4 flow-rate
# wobble at stage 6 then cost 200 iterations where its first 50 had settled it.
CONTINUATION_ITERATIONS = 3 * SETTLE_WINDOW
# A run is cut into parts of at most this many SIMPLE iterations and judged at each part's end. A flow in
# a small limit cycle (a period-2 wobble of the gel force, 6e-6 relative, on the stage-1 geometry at 30
# cells across the gap) never meets simpleFoam's own test (running mean within 1x the tolerance of the
# current value) but meets the window test here (spread below 10x the tolerance); uncut, such runs went
# on to the level's cap (4000-6000 iterations) with the answer long settled. At a part's end a run is
# accepted only if, besides the window test, its window mean moved by less than 2x the tolerance since
# the window before (for a steady drift that is simpleFoam's own test); a run still drifting goes on from
# its fields in another part, judged with the earlier parts' history. Runs that settle on their own before
# the first boundary are unchanged (every run of the default coarse paper study: at most 770).
CHUNK_ITERATIONS = 1000
# A run that ends a part (or its cap) in a limit cycle wider than the window test allows is still accepted
# when its window mean has settled (moved by less than 2x the tolerance since the window before) and its
# spread is below this many times the tolerance: the gel is loaded with the window mean. Without this, a
# stage-1 flow on 36 cells across the gap with a gel-force spread of 1.1-1.8e-5 (tolerance 1e-6) went to
# the relaxed numerics in the middle of a coupling loop, and the other discretisation moved the loop's fixed
# point (docs/accuracy.md).
LIMIT_CYCLE_SPREAD = 100.0
_SLAB_THICKNESS = 1e-4  # m, z extent of the blockMesh slab (only the z = 0 face survives the extrusion)

# Iteration caps per level (SIMPLE iterations per attempt)
_MAX_ITERATIONS = {"coarse": 3000, "medium": 4000, "fine": 6000, "xfine": 8000}

# Numerical settings per attempt: the default, then more robust ones after a failure.
_ATTEMPTS: tuple[dict[str, Any], ...] = (
    {"name": "default"},
    {
        "name": "relaxed",
        "consistent": "no",
        "relaxU": 0.5,
        "relaxP": 0.3,
        "relaxTurb": 0.5,
        "gradScheme": "cellLimited Gauss linear 1",
        "snGradScheme": "limited corrected 0.5",
    },
    {
        "name": "upwind",
        "consistent": "no",
        "relaxU": 0.5,
        "relaxP": 0.2,
        "relaxTurb": 0.5,
        "divU": "bounded Gauss upwind",
        "divTurb": "bounded Gauss upwind",
        "gradScheme": "cellLimited Gauss linear 1",
        "snGradScheme": "limited corrected 0.5",
    },
)


@dataclass
class FlowResult:
    """Outcome of one steady fluid solve. Forces and flow rates are for the full 360-degree pipe.

    flow_rate_m3s: outlet volume flow rate; drag_n: axial (x) force of the fluid on the gel,
    pressure + viscous; pipe_force_n: axial force on the pipe wall; max_velocity_ms: max |U|;
    reynolds: gap Reynolds number of the solution, (Q / A_gap) * 2 gap / nu; model, model_reason:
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
    warm_started: bool = False
    attempts: list[dict] = field(default_factory=list)
    mesh: str = "blockMesh"  # how this solve's mesh was made: blockMesh, moveMesh, or blockMesh after a rejected move
    mesh_time_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """Scalars as plain data (for JSON/CSV)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("surface", "attempts")}
        d["case_dir"] = str(self.case_dir)
        d["log"] = str(self.log)
        return d


def choose_model(
    model: str, *, gap_m: float, pressure_drop_pa: float, density: float, viscosity: float
) -> tuple[str, str, float]:
    """Resolve ``model`` ('auto', 'laminar', 'kOmegaSST') to (model, reason, estimated gap Re)."""
    u_jet = math.sqrt(2.0 * abs(pressure_drop_pa) / density)
    re = u_jet * 2.0 * gap_m * density / viscosity
    basis = (
        f"Re_gap = sqrt(2 dp/rho) * 2 gap / nu = {u_jet:.3g} m/s * {2e3 * gap_m:.3g} mm / "
        f"{viscosity / density:.3g} m^2/s = {re:.0f}"
    )
    if model == "laminar":
        return "laminar", f"requested by the scene ({basis})", re
    if model == "kOmegaSST":
        return "kOmegaSST", f"requested by the scene ({basis})", re
    if model != "auto":
        raise SolverError(f"unknown flow model {model!r}; use 'auto', 'laminar' or 'kOmegaSST'")
    if re <= LAMINAR_RE_MAX:
        return "laminar", f"auto: {basis} <= {LAMINAR_RE_MAX:g}: creeping flow, steady laminar converges", re
    return (
        "kOmegaSST",
        f"auto: {basis} > {LAMINAR_RE_MAX:g}, steady laminar SIMPLE does not converge there "
        "(unsteady jet); steady RANS kOmegaSST models the time-averaged flow",
        re,
    )


class FluidSolver:
    """Steady incompressible flow in the pipe around the gel on an axisymmetric OpenFOAM wedge.

    Lengths in m, pressures in Pa (gauge), density kg/m^3, dynamic viscosity Pa s.
    ``inlet='total'`` prescribes the inlet total pressure (reservoir), ``'static'`` the static one.
    ``tolerance`` is the relative settling of the flow rate and the gel force that counts as
    converged (simpleFoam stops when the flow rate is within 1x that of its running mean; the
    result must then vary by less than 10x over the last SETTLE_WINDOW iterations); ``residual_tolerance``
    bounds the initial residuals of p, Ux and Ur. ``wedge_angle_deg``: opening of the wedge mesh.
    ``mesh_motion``: a warm solve on the same block topology regenerates the mesh with blockMesh
    ("regenerate") or moves the previous one with moveMesh ("moveMesh", cosim.foam.motion; a moved mesh
    outside the quality bounds there is regenerated).
    ``case_dir`` is created and marked as a cosim fluid case (``.cosim``, cosim.ownership) before the first
    solve empties it; an existing non-empty directory without that marker raises SceneError, untouched.
    """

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
        model: str = "auto",
        inlet: str = "total",
        level: str = "coarse",
        tolerance: float = 1e-6,
        timeout_s: float = 600,
        wedge_angle_deg: float = 2.0,
        progress: Callable[[str], None] | None = None,
        check_mesh: bool = True,
        max_iterations: int | None = None,
        residual_tolerance: float = 1e-3,
        max_attempts: int = len(_ATTEMPTS),
        processes: int = 1,
        mesh_motion: str = "regenerate",
    ):
        if level not in MESH_LEVELS:
            raise SolverError(f"unknown mesh level {level!r}; use one of {', '.join(MESH_LEVELS)}")
        if inlet not in ("total", "static"):
            raise SolverError(f"inlet must be 'total' or 'static', got {inlet!r}")
        if model not in ("auto", "laminar", "kOmegaSST"):
            raise SolverError(f"unknown flow model {model!r}; use 'auto', 'laminar' or 'kOmegaSST'")
        if mesh_motion not in ("regenerate", "moveMesh"):
            raise SolverError(f"mesh_motion must be 'regenerate' or 'moveMesh', got {mesh_motion!r}")
        if not 0 < wedge_angle_deg <= 10:
            raise SolverError(f"wedge angle must be in (0, 10] degrees, got {wedge_angle_deg!r}")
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
        self.level = level
        self.tolerance = float(tolerance)
        self.timeout_s = float(timeout_s)
        self.wedge_angle_deg = float(wedge_angle_deg)
        self.progress = progress
        self.check_mesh = check_mesh
        self.max_iterations = int(max_iterations or _MAX_ITERATIONS[level])
        self.residual_tolerance = float(residual_tolerance)
        self.max_attempts = max(1, min(int(max_attempts), len(_ATTEMPTS)))
        self._last: dict[str, Any] | None = None  # signature and time of the previous converged solve
        self._seed: Path | None = None  # fields of another case with the same block topology (warm start)
        self._numerics = 0  # index in _ATTEMPTS of the settings the last converged solve used
        self._run_end_time = self.max_iterations  # the endTime the last simpleFoam run was given
        if not 1 <= int(processes) <= 256:
            raise SolverError(f"processes must be in [1, 256], got {processes!r}")
        self.processes = int(processes)
        self.mesh_motion = mesh_motion

    # ----------------------------------------------------------------------------------------- API

    def solve(self, profile: np.ndarray | None, warm_start: bool = True) -> FlowResult:
        """Mesh around ``profile`` ((n, 2) x, r in m; None = empty pipe), run simpleFoam, read the loads."""
        t0 = time.perf_counter()
        level = MESH_LEVELS[self.level]
        prof = None if profile is None else normalise_profile(profile, self.pipe_radius)
        layout = block_layout(
            prof,
            pipe_radius=self.pipe_radius,
            upstream=self.upstream,
            downstream=self.downstream,
            level=level,
        )
        dp = self.inlet_pressure_pa - self.outlet_pressure_pa
        model, reason, _ = choose_model(
            self.model,
            gap_m=layout.gap_min,
            pressure_drop_pa=dp,
            density=self.density,
            viscosity=self.viscosity,
        )
        params = self._parameters(model, layout)
        # fields can be copied cell by cell when the block topology and the physics are unchanged
        signature = {
            "cells": layout.cells(),
            "empty": prof is None,
            "params": {k: v for k, v in params.items() if k not in ("settleFlowRate", "settleDrag")},
        }

        case = self.case_dir
        own_case(case)  # before anything in it is touched: refuses a directory cosim did not create
        stash = case / "_warm"
        warm = bool(warm_start and self._last is not None and self._last["signature"] == signature)
        if warm:
            self._stash_fields(case / self._last["time"], stash)
        elif warm_start and self._last is None and self._seed is not None:
            seed = self._seed_fields(signature)
            if seed is not None:
                self._stash_fields(seed[0], stash)
                warm = True
                self._numerics = seed[1]
        # a warm start keeps the numerics the previous solve needed: near closure the default settings
        # fail there every time, and each failed attempt costs a full run
        start_at = min(self._numerics, self.max_attempts - 1) if warm else 0
        old_mesh = case / "_mesh"
        shutil.rmtree(old_mesh, ignore_errors=True)
        move_from = None
        if (warm and self.mesh_motion == "moveMesh" and self._last is not None and prof is not None
                and self._last.get("profile") is not None and np.shape(self._last["profile"]) == prof.shape
                and (case / "constant" / "polyMesh").is_dir()):
            move_from = self._last["profile"]
            shutil.copytree(case / "constant" / "polyMesh", old_mesh)
        self._prepare(case, params, layout, _ATTEMPTS[start_at])
        t_mesh = time.perf_counter()
        mesh_kind = "blockMesh"
        if move_from is not None:
            self._say(f"moving the mesh ({layout.cells()} cells, level {self.level})")
            shutil.copytree(old_mesh, case / "constant" / "polyMesh")
            try:
                ok, why = move_mesh(case, move_from, prof, timeout_s=min(self.timeout_s, 300)).acceptable()
            except MeshError as exc:
                ok, why = False, str(exc).splitlines()[0]
            mesh_kind = "moveMesh" if ok else f"blockMesh (moved mesh rejected: {why})"
            if not ok:
                self._say(f"moved mesh rejected ({why}); regenerating it with blockMesh")
                shutil.rmtree(case / "constant" / "polyMesh")
        if not mesh_kind.startswith("moveMesh"):
            self._say(f"meshing ({layout.cells()} cells, level {self.level})")
            self._mesh(case)
        mesh_time = time.perf_counter() - t_mesh
        shutil.rmtree(old_mesh, ignore_errors=True)
        if warm:
            for f in stash.iterdir():
                shutil.copy2(f, case / "0" / f.name)
        self._last = None

        attempts: list[dict] = []
        result: FlowResult | None = None
        start_fields_warm = warm
        # each attempt: its settings, then up to two continuations with the same settings when a run
        # stopped early (simpleFoam's own settling test) but the window check here is not yet met
        first = True
        chosen = start_at
        index = start_at
        interrupted = False  # simpleFoam was killed from outside once: rerun the same settings, once
        while index < self.max_attempts:
            attempt = _ATTEMPTS[index]
            chosen = index
            redo = False
            cont = 0  # continuations after an early stop that the window check here did not accept
            part = 1  # runs of this attempt cut at a chunk boundary (see CHUNK_ITERATIONS)
            done = 0  # SIMPLE iterations of this attempt in the earlier parts
            cap = self._attempt_cap(attempt)
            next_part = False
            earlier = None  # the flow rate and gel force of the earlier parts
            while True:
                if next_part:
                    # the same run goes on from its fields, with simpleFoam's own stop (whose exact window, like
                    # the loads' average, must fill again first: at least SETTLE_WINDOW iterations)
                    self._reset_run(case, params, attempt, keep_fields=True,
                                    end_time=min(CHUNK_ITERATIONS, cap - done))
                elif not first:
                    # a continuation runs a fixed, short stretch with the same numerics and is judged over its
                    # last window: long runs near closure drift between the states of the RANS limit cycle
                    self._reset_run(case, params, attempt, keep_fields=start_fields_warm,
                                    settle_scale=1e-6 if cont else 1.0,
                                    end_time=min(cap, CONTINUATION_ITERATIONS * cap // self.max_iterations)
                                    if cont else None)
                first = False
                label = attempt["name"] + (f" (continued {cont})" if cont else "")
                label += f" (part {part})" if part > 1 else ""
                self._say(f"simpleFoam ({model}, {label}{', warm start' if start_fields_warm else ''})")
                try:
                    log = self._run_simplefoam(case)
                except SolverError as exc:
                    if "exit code -" not in str(exc):
                        raise  # a fatal error or a timeout, not a divergence
                    if not interrupted and any(f"exit code -{sig}" in str(exc) for sig in (9, 15)):
                        # SIGKILL/SIGTERM from outside is not a divergence: the same numerics again, from
                        # the template's fields (more robust numerics would also change the answer)
                        interrupted = redo = True
                        attempts.append({"converged": False, "sane": False, "settings": attempt["name"],
                                         "why": f"simpleFoam was stopped by a signal: {str(exc).splitlines()[0]}",
                                         **self._judge_partial(case)})
                        self._say("simpleFoam was stopped by a signal; rerunning it with the same settings")
                        start_fields_warm = False
                        break
                    # a crash (floating-point exception) is a diverged attempt: retry from a cold start
                    verdict = {
                        "converged": False,
                        "sane": False,
                        "why": f"simpleFoam crashed: {str(exc).splitlines()[0]}",
                    }
                    verdict.update(self._judge_partial(case))
                else:
                    verdict = self._judge(case, dp, earlier=earlier)
                verdict["settings"] = label
                # ended at a part boundary below the attempt's cap (not on simpleFoam's own test)
                its = int(verdict.get("iterations", 0))
                # (a continuation always runs to its end: if it is not accepted, the run goes on in parts too,
                # with the same numerics, instead of switching numerics in the middle of a coupling loop)
                ran_out = verdict["sane"] and its >= self._run_end_time  # to its part's end, or its cap
                boundary = ran_out and done + its < cap
                if boundary and not cont and verdict["converged"] and verdict["mean_change"] >= 2.0 * self.tolerance:
                    # settled in spread, but the window mean still moves more than simpleFoam's own test allows
                    verdict["converged"] = False
                    verdict["why"] = f"window mean still changing by {verdict['mean_change']:.2g}"
                if ran_out and not verdict["converged"] and verdict["limit_cycle"]:
                    # ran to its part's end (or its cap) in a limit cycle whose window mean has settled
                    verdict["converged"] = verdict["cycle_mean"] = True
                    verdict["why"] = (f"settled limit cycle: window mean steady to {verdict['mean_change']:.2g}, "
                                      f"spread {max(verdict['flow_rate_spread'], verdict['force_spread']):.2g}")
                    self._say(f"accepted a {verdict['why']}")
                attempts.append(verdict)
                if verdict["converged"]:
                    result = self._result(case, log, verdict, model, reason, layout, t0, warm, attempts)
                    result.mesh, result.mesh_time_s = mesh_kind, mesh_time
                    break
                # a sane but unfinished run is a good start for the next one; a diverged one is not
                start_fields_warm = verdict["sane"]
                next_part = boundary
                if next_part:  # go on from its fields with the same numerics, judged with its monitors
                    earlier = verdict["series"]
                    done += its
                    part += 1
                    continue
                earlier = None
                self._say(f"attempt '{label}' did not converge: {verdict['why']}")
                # within 1% over the window: worth a short continuation. (It was 0.1%: at a 1e-4 fluid
                # tolerance a stage-6 run that stopped at 0.12% switched to the relaxed numerics, ran 8000
                # iterations without converging, and ended on first-order upwind, 0.4% off in r_FSI.)
                nearly = (verdict["sane"] and verdict.get("stopped_early")
                          and max(verdict.get("flow_rate_spread", 1), verdict.get("force_spread", 1)) < 1e-2)
                cont += 1
                if not nearly or cont > 2:
                    break
            if result is not None:
                break
            if not redo:
                index += 1
        if result is None:
            last = attempts[-1]
            raise ConvergenceError(
                f"simpleFoam ({model}) did not converge in {case} after {len(attempts)} attempts "
                f"({', '.join(a['settings'] + ': ' + a['why'] for a in attempts)})",
                reached={k: v for k, v in last.items() if k != "series" and not isinstance(v, np.ndarray)},
                log=str(case / "log.simpleFoam"),
            )
        self._last = {
            "signature": signature,
            "time": _fmt_time(attempts[-1]["iterations"]),
            "flow_rate": result.flow_rate_m3s,
            "numerics": chosen,
            "profile": prof,
        }
        self._numerics = chosen
        shutil.rmtree(stash, ignore_errors=True)
        (case / "cosim-fluid-result.json").write_text(json.dumps(result.summary(), indent=2, default=str))
        (case / "cosim-fluid-warm.json").write_text(
            json.dumps({k: v for k, v in self._last.items() if k != "profile"}, default=str))
        return result

    def _run_simplefoam(self, case: Path) -> Path:
        """simpleFoam in serial, or decomposePar + mpirun -np N simpleFoam -parallel + reconstructPar."""
        if self.processes == 1:
            return run_app("simpleFoam", case=case, timeout_s=self.timeout_s)
        for old in case.glob("processor*"):
            shutil.rmtree(old)
        (case / "system" / "decomposeParDict").write_text(
            "FoamFile { version 2.0; format ascii; class dictionary; object decomposeParDict; }\n"
            f"numberOfSubdomains {self.processes};\n"
            # slabs along the pipe axis; Debian's build ships scotch only as a stub
            f"method simple;\nsimpleCoeffs {{ n ({self.processes} 1 1); delta 0.001; }}\n"
        )
        run_app("decomposePar", case=case, args=["-force"], timeout_s=self.timeout_s)
        # mpirun refuses root unless told; CI machines run as root. --oversubscribe: more ranks than cores is
        # allowed (slower, not wrong). run_app protects mpirun itself: it gets SIGKILL when cosim dies. The ranks
        # are mpirun's children, each in a process group of its own (Open MPI's launcher calls setpgid), so a
        # group kill does not reach them; mpirun forwards SIGTERM to them, and when mpirun dies even by SIGKILL
        # they lose their local daemon (mpirun hosts their PMIx server) and exit within about a second
        # (Open MPI 4.1.4 here; tests/test_no_orphans.py).
        mpi = ["--allow-run-as-root", "--oversubscribe", "-np", str(self.processes), "simpleFoam", "-parallel"]
        log = run_app("mpirun", case=case, args=mpi, log_name="log.simpleFoam", timeout_s=self.timeout_s,
                      env={"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                           "OMPI_MCA_btl_vader_single_copy_mechanism": "none"})
        run_app("reconstructPar", case=case, args=["-latestTime"], timeout_s=self.timeout_s)
        for old in case.glob("processor*"):
            shutil.rmtree(old)
        return log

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
            and other.get("empty") == signature["empty"]
            and all(other.get("params", {}).get(k) == signature["params"].get(k)
                    for k in ("simulationType", "RASModel", "nu", "pInlet", "pOutlet", "pInletType", "wedgeAngle"))
        )
        src = self._seed / str(info.get("time", ""))
        numerics = min(int(info.get("numerics", 0) or 0), self.max_attempts - 1)
        return (src, numerics) if same and src.is_dir() else None

    # ------------------------------------------------------------------------------------ helpers

    def _say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    def _parameters(self, model: str, layout) -> dict[str, Any]:
        """The values written into system/caseParameters (kinematic pressures)."""
        dp = self.inlet_pressure_pa - self.outlet_pressure_pa
        u_jet = math.sqrt(2 * abs(dp) / self.density)
        q_est = min(
            math.pi * self.pipe_radius**4 * abs(dp) / (8 * self.viscosity * (self.upstream + self.downstream)),
            0.4 * math.pi * (self.pipe_radius**2 - (self.pipe_radius - layout.gap_min) ** 2) * u_jet,
        ) * (self.wedge_angle_deg / 360.0)
        if self._last is not None:  # the previous solve's flow rate is a better scale
            q_est = self._last["flow_rate"] * (self.wedge_angle_deg / 360.0)
        # scale of the gel's pressure force on the wedge: the pressure drop on the gel's frontal area
        f_est = abs(dp) * math.pi * max(self.pipe_radius - layout.gap_min, 0.0) ** 2 * (self.wedge_angle_deg / 360.0)
        k0 = 1.5 * (0.05 * max(u_jet, 1e-3)) ** 2
        mixing = 0.1 * self.pipe_radius
        return {
            "nu": self.viscosity / self.density,
            "density": self.density,
            "pInlet": self.inlet_pressure_pa / self.density,
            "pOutlet": self.outlet_pressure_pa / self.density,
            "pInletType": "totalPressure" if self.inlet == "total" else "fixedValue",
            "simulationType": "laminar" if model == "laminar" else "RAS",
            "RASModel": "kOmegaSST",
            "kInit": k0,
            "omegaInit": math.sqrt(k0) / (0.09**0.25 * mixing),
            "turbIntensity": 0.05,
            "mixingLength": mixing,
            "wedgeAngle": self.wedge_angle_deg,
            "gelPatch": bool(layout.edges),
            "endTime": self.max_iterations,
            "writeInterval": self.max_iterations,
            "settleResidual": self.residual_tolerance,
            "settleFlowRate": 1.0 * self.tolerance * q_est,
            "settleDrag": max(self.tolerance * f_est * 2.0 / self.density, 1e-30),
            "settleWindow": SETTLE_WINDOW,
            "loadWindow": SETTLE_WINDOW,
        }

    def _write_parameters(self, case: Path, params: dict[str, Any], attempt: dict[str, Any],
                          end_time: int | None = None) -> None:
        numerics = {
            "consistent": "yes",
            "relaxU": 0.9,
            "relaxP": 1.0,
            "relaxTurb": 0.7,
            "divU": "bounded Gauss linearUpwind grad(U)",
            "divTurb": "bounded Gauss limitedLinear 1",
            "gradScheme": "Gauss linear",
            "nNonOrthCorr": 1,
            "snGradScheme": "corrected",
            "pRelTol": 0.05,
            "URelTol": 0.1,
        }
        numerics.update({k: v for k, v in attempt.items() if k != "name"})
        if end_time is None:
            end_time = min(self._attempt_cap(attempt), CHUNK_ITERATIONS)
        end = int(end_time)
        params = dict(params, endTime=end, writeInterval=end)
        self._run_end_time = end
        write_foam_dict(case / "system" / "caseParameters", {**params, **numerics})

    def _attempt_cap(self, attempt: dict[str, Any]) -> int:
        """SIMPLE iterations an attempt may take in all (the more robust numerics get twice the level's cap)."""
        return self.max_iterations * (1 if attempt.get("name") == "default" else 2)

    def _prepare(self, case: Path, params: dict[str, Any], layout, attempt: dict[str, Any] = _ATTEMPTS[0]) -> None:
        """Empty the case (but its marker, the warm-start stash and the old mesh) and fill it from the template.

        Only a case cosim made (marked) or an empty one is emptied; anything else raises SceneError untouched.
        """
        own_case(case)
        for child in case.iterdir():
            if child.name in KEEP_IN_CASE:
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        template = resources.files("foam_templates").joinpath(TEMPLATE)
        with resources.as_file(template) as src:
            for sub in ("0", "constant", "system"):
                shutil.copytree(Path(src) / sub, case / sub)
        self._write_parameters(case, params, attempt)
        write_block_geometry(layout, case / "system" / "blockGeometry", thickness=_SLAB_THICKNESS)
        config = {
            "solver": {
                k: (str(v) if isinstance(v, Path) else v)
                for k, v in vars(self).items()
                if not k.startswith("_") and k != "progress"
            },
            "caseParameters": params,
            "cells": layout.cells(),
            "gap_min_m": layout.gap_min,
        }
        (case / "cosim-fluid.json").write_text(json.dumps(config, indent=2))

    def _mesh(self, case: Path) -> None:
        t = min(self.timeout_s, 300)
        try:
            run_app("blockMesh", case=case, timeout_s=t)
            run_app("extrudeMesh", case=case, timeout_s=t)
        except SolverError as exc:
            raise MeshError(f"meshing failed in {case}: {exc}", log=exc.log) from None
        if self.check_mesh:
            check_mesh(case, timeout_s=t)

    def _stash_fields(self, src: Path, stash: Path) -> None:
        shutil.rmtree(stash, ignore_errors=True)
        stash.mkdir()
        for name in _FIELDS:
            if (src / name).is_file():
                shutil.copy2(src / name, stash / name)

    def _reset_run(
        self, case: Path, params: dict[str, Any], attempt: dict[str, Any], keep_fields: bool, settle_scale: float = 1.0,
        end_time: int | None = None,
    ) -> None:
        """Prepare a retry: new numerics; start from the last fields (if sane) or from the template's 0/."""
        times = _time_dirs(case)
        last = times[-1] if times else None
        if keep_fields and last is not None and last.name != "0":
            self._stash_fields(last, case / "_retry")
        else:
            shutil.rmtree(case / "_retry", ignore_errors=True)
        for t in times:
            shutil.rmtree(t)
        shutil.rmtree(case / "postProcessing", ignore_errors=True)
        template = resources.files("foam_templates").joinpath(TEMPLATE)
        with resources.as_file(template) as src:
            shutil.copytree(Path(src) / "0", case / "0")
        if (case / "_retry").is_dir():
            for f in (case / "_retry").iterdir():
                shutil.copy2(f, case / "0" / f.name)
            shutil.rmtree(case / "_retry")
        params = dict(params, settleFlowRate=params["settleFlowRate"] * settle_scale,
                      settleDrag=params["settleDrag"] * settle_scale)
        self._write_parameters(case, params, attempt, end_time=end_time)

    def _judge(self, case: Path, dp: float, earlier: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
        """Converged = residuals small, flow rate and gel force settled over a window, fields sane.

        ``earlier``: the flow rate and gel force of the earlier parts of the same run (a restart from their
        fields), judged together with this part's.
        """
        mon = Monitors.read(case)
        it = int(mon.iteration[-1])
        u_limit = 5.0 * math.sqrt(2 * abs(dp) / self.density)
        q_all, fx_all = mon.flow_rate, mon.gel_force[:, 0]
        if earlier is not None:
            q_all, fx_all = np.concatenate([earlier[0], q_all]), np.concatenate([earlier[1], fx_all])
        n = len(q_all)
        window = min(SETTLE_WINDOW, max(n // 2, 2))
        q = q_all[-window:]
        fx = fx_all[-window:]
        res = {k: float(mon.residuals[f"{k}_initial"][-1]) for k in ("p", "Ux", "Uy")}
        finite = bool(np.all(np.isfinite(mon.flow_rate)) and np.all(np.isfinite(mon.gel_force)))
        finite = finite and bool(np.isfinite(mon.u_max[-1]))
        u_max = float(mon.u_max[-1])
        sane = finite and u_max < u_limit and float(mon.flow_rate[-1]) > 0

        def spread(a: np.ndarray, scale: float) -> float:
            return float((a.max() - a.min()) / scale) if scale > 0 else math.inf

        q_spread = spread(q, abs(float(q.mean())))
        f_scale = max(
            abs(float(fx.mean())), 1e-3 * abs(dp) * math.pi * self.pipe_radius**2 * self.wedge_angle_deg / 360
        )
        f_spread = spread(fx, f_scale)
        if n >= 2 * window:  # change of the window mean against the window before
            mean_change = max(abs(float(q.mean() - q_all[-2 * window : -window].mean())) / abs(float(q.mean())),
                              abs(float(fx.mean() - fx_all[-2 * window : -window].mean())) / f_scale)
        else:
            mean_change = math.inf
        res_ok = max(res.values()) < self.residual_tolerance
        settle = max(10.0 * self.tolerance, 1e-12)
        settled = q_spread < settle and f_spread < settle
        stopped = it < self._run_end_time
        converged = sane and res_ok and settled
        # a wider wobble whose window mean has settled (accepted only at a part's end, see LIMIT_CYCLE_SPREAD)
        limit_cycle = (sane and res_ok and mean_change < 2.0 * self.tolerance
                       and max(q_spread, f_spread) < LIMIT_CYCLE_SPREAD * max(self.tolerance, 1e-12))
        why = []
        if not finite:
            why.append("NaN/inf in the monitors")
        elif u_max >= u_limit:
            why.append(f"max |U| = {u_max:.3g} m/s exceeds {u_limit:.3g} m/s = 5 sqrt(2 dp/rho): diverged")
        elif float(mon.flow_rate[-1]) <= 0:
            why.append(f"outlet flow rate {mon.flow_rate[-1]:.3g} m^3/s is not positive")
        if not res_ok:
            why.append(
                "residuals " + ", ".join(f"{k} {v:.2g}" for k, v in res.items()) + f" above {self.residual_tolerance:g}"
            )
        if not settled:
            why.append(
                f"flow rate / gel force still changing by {q_spread:.2g} / {f_spread:.2g} over {window} iterations"
            )
        return {
            "converged": converged,
            "sane": sane,
            "iterations": it,
            "stopped_early": stopped,
            "residuals": res,
            "flow_rate_spread": q_spread,
            "force_spread": f_spread,
            "mean_change": mean_change,
            "limit_cycle": limit_cycle,
            "series": (q_all, fx_all),
            "u_max": u_max,
            "why": "; ".join(why) or "ok",
            "monitors": mon,
        }

    def _judge_partial(self, case: Path) -> dict[str, Any]:
        """What a crashed run reached (iterations), for the error report."""
        try:
            mon = Monitors.read(case)
            return {"iterations": int(mon.iteration[-1]), "u_max": float(mon.u_max[-1])}
        except (SolverError, OSError, ValueError, IndexError):
            return {"iterations": 0}

    def _result(self, case, log, verdict, model, reason, layout, t0, warm, attempts) -> FlowResult:
        mon: Monitors = verdict["monitors"]
        scale = 360.0 / self.wedge_angle_deg
        it = verdict["iterations"]
        if layout.gap_min < self.pipe_radius and len(layout.edges) > 0:
            surface = read_gel_surface(case, time=it, density=self.density, wedge_angle_deg=self.wedge_angle_deg)
        else:
            surface = GelSurface.empty()
        # the last iteration's values; for a run accepted in a limit cycle the means over the loads' window
        w = SETTLE_WINDOW if verdict.get("cycle_mean") else 1

        def last(a: np.ndarray) -> float:
            return float(np.mean(a[-w:], axis=0))

        q = last(mon.flow_rate) * scale
        gap = layout.gap_min
        r_out = self.pipe_radius
        a_gap = math.pi * (r_out**2 - (r_out - gap) ** 2)
        reynolds = q / a_gap * 2 * gap * self.density / self.viscosity
        for a in attempts:
            a.pop("monitors", None)
            a.pop("series", None)
        return FlowResult(
            flow_rate_m3s=q,
            drag_n=last(mon.gel_force[:, 0]) * scale,
            drag_pressure_n=last(mon.gel_pressure_force[:, 0]) * scale,
            drag_viscous_n=last(mon.gel_viscous_force[:, 0]) * scale,
            pipe_force_n=last(mon.pipe_force[:, 0]) * scale,
            inlet_pressure_force_n=-last(mon.inlet_p_area) * self.density * scale,
            outlet_pressure_force_n=last(mon.outlet_p_area) * self.density * scale,
            max_velocity_ms=last(mon.u_max),
            reynolds=reynolds,
            model=model,
            model_reason=reason,
            cells=layout.cells(),
            iterations=sum(int(a.get("iterations", 0)) for a in attempts),  # over all attempts
            converged=True,
            wall_time_s=time.perf_counter() - t0,
            case_dir=case,
            log=Path(log),
            surface=surface,
            settings=verdict["settings"],
            warm_started=warm,
            attempts=attempts,
        )


def check_mesh(case: str | Path, *, timeout_s: float = 300) -> Path:
    """Run checkMesh; MeshError (with the failed checks) unless it reports 'Mesh OK.'."""
    case = Path(case)
    log = run_app("checkMesh", case=case, timeout_s=timeout_s)
    quality = mesh_quality(log)
    if not quality.ok:
        raise MeshError(f"checkMesh failed in {case}: {'; '.join(quality.failed) or log_tail(log, 5)}", log=str(log))
    return log


def patch_fluxes(result: FlowResult, density: float, wedge_angle_deg: float) -> dict:
    """Inlet/outlet pressure forces and momentum fluxes of a result's case (for the momentum balance)."""
    return read_patch_fluxes(result.case_dir, time=result.iterations, density=density, wedge_angle_deg=wedge_angle_deg)


def _fmt_time(iteration: int) -> str:
    return str(int(iteration))


def _time_dirs(case: Path) -> list[Path]:
    out = []
    for p in case.iterdir():
        if p.is_dir():
            try:
                out.append((float(p.name), p))
            except ValueError:
                continue
    return [p for _, p in sorted(out)]
