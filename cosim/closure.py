"""The pH at which the valve closes: without FSI by bisection on the gel alone, with FSI by extrapolation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .bridge import gel_solver, mm
from .errors import CosimError
from .progress import Reporter
from .scene import Scene
from .stage import StageResult

__all__ = ["closure_estimate", "closure_no_fsi", "closure_summary"]


def closure_estimate(pH: Sequence[float], radius_mm: Sequence[float | None], pipe_radius_mm: float) -> float | None:
    """pH where the effective radius would reach the pipe, extrapolating the gap of the last two stages linearly.

    The paper extrapolates FAR -> 1 from its last stages (about pH 6.18 with FSI); this is the same kind of
    estimate, and only that: the real closure needs the coupled solve up to the wall (for the gel alone
    ``closure_no_fsi`` finds it by bisection). Returns the pH of the first closed stage if one is closed,
    None when the gap does not narrow or fewer than two stages have a radius.
    """
    pts = [(p, r) for p, r in zip(pH, radius_mm, strict=True) if r is not None]
    for p, r in pts:
        if r >= pipe_radius_mm:
            return float(p)
    if len(pts) < 2:
        return None
    (p1, r1), (p2, r2) = pts[-2:]
    g1, g2 = pipe_radius_mm - r1, pipe_radius_mm - r2
    if not g2 < g1 or p2 == p1:
        return None
    return float(p2 + g2 * (p2 - p1) / (g1 - g2))


def closure_no_fsi(scene: Scene, state: Any, start_pH: float, tol: float = 1e-3) -> float | None:
    """The pH (to ``tol``) where the unloaded gel's effective radius reaches the pipe, searching upwards from
    ``start_pH`` in steps of 0.25 and bisecting; ``state``: a gel state to continue from (None: the reference).
    None when the gel stays clear of the wall up to pH 14."""
    pipe = mm(scene.geometry.pipe_radius_mm)
    gel = gel_solver(scene, contact=False)
    if state is not None:
        gel.set_state(state)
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


def closure_summary(scene: Scene, results: Sequence[StageResult], state: Any, reporter: Reporter) -> dict:
    """The ``closure`` entry of results.json: both estimates, the first closed stage and the methods."""
    from solid import GelConvergenceError

    pipe_mm = scene.geometry.pipe_radius_mm
    pH = [r.pH for r in results]
    info: dict[str, Any] = {
        "pH_fsi_extrapolated": closure_estimate(pH, [r.radius_fsi_mm for r in results], pipe_mm),
        "pH_no_fsi_extrapolated": closure_estimate(pH, [r.radius_no_fsi_mm for r in results], pipe_mm),
        "method_fsi": "linear extrapolation of the FSI gap over the last two stages (an estimate, as in the paper)",
    }
    closed = [r.pH for r in results if r.valve_closed]
    info["first_closed_stage_pH"] = closed[0] if closed else None
    try:
        info["pH_no_fsi"] = closure_no_fsi(scene, state, results[-1].pH)
        info["method_no_fsi"] = "bisection on pH with the gel solver alone (no contact) for r_eff = pipe radius"
        if info["pH_no_fsi"] is None:  # a stiff or salty gel may never reach the wall
            info["method_no_fsi"] += "; the gel does not reach the wall up to pH 14"
            reporter.line("the valve does not close without FSI up to pH 14")
        else:
            reporter.line(f"valve closes without FSI at pH {info['pH_no_fsi']:.3f}")
    except (CosimError, GelConvergenceError) as exc:
        info["pH_no_fsi"] = None
        info["method_no_fsi"] = f"not found: {exc}"
    return info
