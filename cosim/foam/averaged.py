"""The time-averaged fluid: a transient pimpleFoam run on the steady driver's case and mesh, averaged in time.

The gel responds in hours, the flow's unsteadiness in milliseconds, so the gel feels the time-averaged load
(docs/fluid.md). ``AveragedFluidSolver`` is ``FluidSolver`` (same template, mesh, warm starts, Allrun) with
its steady settling replaced by a transient run in parts (cosim.foam.window): pimpleFoam with an adjustable
time step (maxCo), each part restarted from the last one's fields, until the averaging window is judged
converged. The gel's surface pressure and shear are averaged by OpenFOAM's fieldAverage over each part (the
template's loadAverage with base time and no window), and the window's surface load is the time-weighted mean
of its parts'; the drag and flow rate are the window means of the monitors' series. Each coupling iteration
continues the transient flow on the moved mesh (a warm start from the previous solve's fields).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..averaging import WindowMean, step_weights
from ..errors import ConvergenceError, SolverError
from ..hydraulics import full_pipe_factor, jet_speed
from .case import time_dirs
from .results import GelSurface, Monitors, execution_time
from .run import run_app
from .settling import LADDER
from .solver import FlowResult, FluidSolver
from .window import Averaging, WindowVerdict, flow_through_time, judge

__all__ = ["AveragedFluidSolver", "Averaging", "mean_surface"]

#: Samples per flow-through time at least (pimpleFoam's maxDeltaT), so that every batch of the window holds
#: enough of them even where the Courant number allows a longer step (a slow laminar flow).
SAMPLES_PER_FLOW_THROUGH = 100
_TIME = re.compile(rb"^Time = (\S+)$", re.M)


def mean_surface(parts: list[tuple[float, GelSurface]]) -> GelSurface:
    """The time-weighted mean of per-part surface averages (duration s, surface) on one mesh."""
    if not parts or parts[-1][1].n_faces == 0:
        return GelSurface.empty()
    w = np.array([d for d, _ in parts], dtype=float)
    first = parts[-1][1]
    for _, s in parts:
        if s.n_faces != first.n_faces or not np.allclose(s.theta, first.theta, rtol=0, atol=1e-12):
            raise SolverError("the gel surface changed between the parts of one time-averaged solve")
    p = sum(wi * s.pressure_pa for wi, (_, s) in zip(w, parts, strict=True)) / w.sum()
    tau = sum(wi * s.shear_pa for wi, (_, s) in zip(w, parts, strict=True)) / w.sum()
    return replace(first, pressure_pa=p, shear_pa=tau)


class AveragedFluidSolver(FluidSolver):
    """A time-averaged transient flow (pimpleFoam) around the gel; FluidSolver's arguments plus ``averaging``
    (cosim.foam.window.Averaging: the window's tolerance, maxCo, start-up and window lengths). Serial only;
    mesh_motion "regenerate" or "moveMesh". Its FlowResult carries ``regime = "time-averaged"``, the window's
    length and the standard errors; its ``tolerance`` is the one asked for, which the steady settling test
    means and which does not apply here (the average's accuracy is the window's standard error)."""

    transient = True

    def __init__(self, case_dir: str | Path, *, averaging: Averaging | None = None, **kwargs: Any):
        super().__init__(case_dir, **kwargs)
        if self.mesh_motion == "live":
            raise SolverError("fluid.mesh_motion = 'live' holds a steady simpleFoam; the time-averaged regime "
                              "runs with 'regenerate' or 'moveMesh'")
        if self.processes != 1:
            raise SolverError(f"the time-averaged regime runs in serial, got processes = {self.processes}")
        self._averaging = averaging or Averaging()
        self._continued = False  # whether this solve continues a transient flow of this driver's
        self._verdict: WindowVerdict | None = None  # the last part's verdict (status line)

    @property
    def averaging(self) -> Averaging:
        """The window's policy (tolerance, maxCo, start-up and window lengths)."""
        return self._averaging

    def _config(self, params: dict[str, Any], layout) -> dict[str, Any]:
        """FluidSolver's resolved configuration with the averaging policy (cosim-fluid.json)."""
        return {**super()._config(params, layout), "averaging": asdict(self._averaging)}

    def _stash_warm_start(self, signature: dict[str, Any], warm_start: bool) -> bool:
        """FluidSolver's warm start; also notes whether it continues this driver's own transient flow."""
        own = warm_start and self._last is not None and self._last["signature"] == signature
        warm = super()._stash_warm_start(signature, warm_start)
        self._continued = warm and own
        return warm

    def _parameters(self, model: str, layout) -> dict[str, Any]:
        """FluidSolver's parameters with the transient controls (pimpleFoam, Euler, maxCo, time-weighted means);
        its own stop (runTimeControl) off: cosim ends every part at its endTime."""
        return {**super()._parameters(model, layout), "application": "pimpleFoam", "ddtScheme": "Euler",
                "adjustTimeStep": "yes", "maxCo": self.averaging.max_courant, "writeControl": "adjustableRunTime",
                "loadBase": "time", "loadWindowType": "none", "settleResidual": -1.0}

    def _part(self, params: dict[str, Any], ft: float) -> tuple[dict[str, Any], float]:
        """A part's parameters and endTime (s) at flow-through time ``ft`` s: its first time step (then maxCo
        adjusts it; from a flow field pimpleFoam shortens it to maxCo at once) and the longest one allowed."""
        steps = {"deltaT": float(f"{1e-3 * ft:.3g}"), "maxDeltaT": float(f"{ft / SAMPLES_PER_FLOW_THROUGH:.3g}")}
        return {**params, **steps}, _round(self.averaging.part_flow_throughs * ft)

    def _flow_through(self, flow_rate_m3s: float) -> float:
        """The pipe's flow-through time at a flow rate (m^3/s, 360 deg), s."""
        return flow_through_time(flow_rate_m3s, pipe_radius=self.pipe_radius, length=self.upstream + self.downstream)

    def _settle(self, params, layout, model: str, reason: str, t0: float, warm: bool, rung: int
                ) -> tuple[FlowResult, int]:
        """Run pimpleFoam part by part until the window is converged (cosim.foam.window.judge)."""
        pol, scale, cap = self.averaging, full_pipe_factor(self.wedge_angle_deg), self._cap(0)
        ft = self._flow_through(params["settleFlowRate"] / self.tolerance * scale)
        part, length = self._part(params, ft)
        self._case.write_parameters(part, LADDER[0], cap, end_time=length)
        t_all, series, ends, surfaces, attempts = [], [], [], [], []
        offset, kind = 0.0, "continuing the transient flow" if self._continued else "warm start" if warm else "cold"
        self._say(f"pimpleFoam ({model}, time-averaged, maxCo {pol.max_courant:g}, {kind})")
        while True:
            t_run = time.perf_counter()
            log = self._run_pimple()
            mon = Monitors.read(self.case_dir, density=self.density)
            self._check_sane(mon, log)
            last = time_dirs(self.case_dir)[-1]
            end = offset + float(last.name)
            t_all.append(mon.iteration + offset)
            series.append(mon)
            ends.append(end)
            surfaces.append((end - offset, self._surface(layout, float(last.name))))
            attempts.append({"settings": "time-averaged", "iterations": len(mon.iteration), "simulated_s": end - offset,
                             "execution_time_s": execution_time(log), "solver_wall_s": time.perf_counter() - t_run})
            ft = self._flow_through(float(np.mean(mon.flow_rate)) * scale)
            t = np.concatenate(t_all)
            signals = {"drag": np.concatenate([m.gel_force[:, 0] for m in series]) * scale,
                       "flow_rate": np.concatenate([m.flow_rate for m in series]) * scale}
            if self._empty:  # no gel, no drag to judge
                signals.pop("drag")
            v = self._verdict = judge(t, signals, ends, flow_through_s=ft, policy=pol, warm=self._continued)
            attempts[-1].update(why=v.reason, converged=v.outcome == "accept")
            self._say(f"pimpleFoam part {len(ends)}: {v.line()}")
            if v.outcome == "accept":
                break
            if v.outcome == "give_up":
                raise ConvergenceError(
                    f"pimpleFoam ({model}): the averaging window did not converge in {v.simulated_s:.4g} s simulated "
                    f"({pol.max_flow_throughs:g} flow-through times) in {self.case_dir}: {v.reason}; try a larger "
                    "[fluid] average_tolerance", reached={"simulated_s": v.simulated_s}, log=str(log))
            offset = end
            part, length = self._part(params, ft)
            self._case.restart(part, LADDER[0], cap, keep_fields=True, end_time=length)
        return self._result_of(v, t, series, surfaces, ends, model, reason, layout, t0, warm, attempts, log), 0

    def _run_pimple(self) -> Path:
        """One part: pimpleFoam from the case's 0/ to its endTime, within the solver's timeout."""
        self._case.record("pimpleFoam > log.pimpleFoam 2>&1")
        watch = self._watch_transient if self.status is not None else None
        return run_app("pimpleFoam", case=self.case_dir, timeout_s=self.timeout_s, watch=watch)

    def _watch_transient(self, log: Path) -> None:
        """One status line of a running part: its simulated time and the last part's window and errors."""
        with open(log, "rb") as fh:
            fh.seek(0, 2)
            fh.seek(max(0, fh.tell() - 8192))
            found = _TIME.findall(fh.read())
        if found:
            shown = f"; last part: {self._verdict.line()}" if self._verdict is not None else ""
            self.status(f"pimpleFoam part at {float(found[-1]):.4g} s{shown}")

    def _check_sane(self, mon: Monitors, log: Path) -> None:
        """ConvergenceError for a diverged part (non-finite monitors, or |U| above 5 jet speeds)."""
        limit = 5.0 * jet_speed(self._dp(), self.density)
        u = float(np.max(mon.u_max)) if len(mon.u_max) else math.nan
        if not (np.all(np.isfinite(mon.flow_rate)) and np.all(np.isfinite(mon.gel_force)) and u < limit):
            raise ConvergenceError(f"pimpleFoam diverged in {self.case_dir}: max |U| {u:.3g} m/s (limit {limit:.3g}); "
                                   "try a smaller max Courant number", reached={"u_max": u}, log=str(log))

    def _surface(self, layout, at: float) -> GelSurface:
        """The part's mean gel surface load (fieldAverage over the part), empty for the empty pipe."""
        return self._read_surface(layout, at)

    def _result_of(self, v: WindowVerdict, t, series: list[Monitors], surfaces, ends, model, reason, layout, t0,
                   warm, attempts, log) -> FlowResult:
        """The window's loads as a FlowResult (360 deg)."""
        scale = full_pipe_factor(self.wedge_angle_deg)
        inside = [(d, s) for (d, s), e in zip(surfaces, ends, strict=True) if e > v.start_s]
        surface = mean_surface(inside)
        w = step_weights(t)[v.start:]

        def mean(name: str) -> float:
            x = np.concatenate([getattr(m, name) for m in series])[v.start:]
            return float((w * x).sum() / w.sum())

        q = v.means["flow_rate"]
        drag = v.means.get("drag", WindowMean(0.0, 0.0, v.start_s, q.length_s, q.batches, 0.0))
        fp = surface.axial_force()[0] if surface.n_faces else 0.0
        last = series[-1]
        return FlowResult(
            flow_rate_m3s=q.mean, drag_n=drag.mean, drag_pressure_n=fp, drag_viscous_n=drag.mean - fp,
            pipe_force_n=float(last.pipe_force[-1, 0]) * scale if len(last.pipe_force) else math.nan,
            inlet_pressure_force_n=-mean("inlet_p_area") * self.density * scale,
            outlet_pressure_force_n=mean("outlet_p_area") * self.density * scale,
            max_velocity_ms=float(np.concatenate([m.u_max for m in series])[v.start:].max()),
            reynolds=self._gap_reynolds(q.mean, layout),
            model=model, model_reason=reason, cells=layout.cells(),
            iterations=sum(a["iterations"] for a in attempts), converged=True,
            wall_time_s=time.perf_counter() - t0, case_dir=self.case_dir, log=Path(log), surface=surface,
            settings=f"time-averaged (maxCo {self.averaging.max_courant:g})", tolerance=self.tolerance,
            warm_started=warm, attempts=attempts,
            execution_time_s=sum(a["execution_time_s"] for a in attempts),
            solver_wall_s=sum(a["solver_wall_s"] for a in attempts),
            regime="time-averaged", window_s=v.window_s, simulated_s=v.simulated_s,
            drag_stderr_n=drag.stderr, flow_rate_stderr_m3s=q.stderr,
        )

    def _remember(self, signature: dict[str, Any], result: FlowResult, rung: int, prof,
                  time_dir: int | str | None = None) -> None:
        """FluidSolver's record of the solve, at the last part's time directory (simulated s)."""
        super()._remember(signature, result, rung, prof, time_dir=time_dirs(self.case_dir)[-1].name)


def _round(seconds: float) -> float:
    """A part's length to 3 significant digits (a time directory name that reads back exactly)."""
    return float(f"{seconds:.3g}")
