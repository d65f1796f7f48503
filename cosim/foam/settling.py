"""When a steady fluid run counts as settled, and what to do when it does not: the settling policy as data.

``measure`` turns a run's monitors into a ``Window`` (what the run did: spreads, drift, sanity, residuals);
``judge`` turns a window and the run's place in the ladder (``Progress``) into a frozen ``Verdict`` naming
its outcome. The driver (cosim.foam.solver) only acts on the outcome::

    while (v := judge(run(), progress, ...)).outcome != "accept": ...

No OpenFOAM here: everything is testable on synthetic monitors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from ..hydraulics import jet_speed, wedge_fraction
from .results import Monitors

__all__ = [
    "SETTLE_WINDOW",
    "CONTINUATION_ITERATIONS",
    "CHUNK_ITERATIONS",
    "LIMIT_CYCLE_SPREAD",
    "NEARLY_SETTLED",
    "MAX_CONTINUATIONS",
    "Numerics",
    "LADDER",
    "Window",
    "Progress",
    "Verdict",
    "Outcome",
    "measure",
    "judge",
    "crashed",
    "next_progress",
]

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
# A run that stopped early within this spread over its window is worth a short continuation with the same
# numerics. (It was 0.1%: at a 1e-4 fluid tolerance a stage-6 run that stopped at 0.12% switched to the
# relaxed numerics, ran 8000 iterations without converging, and ended on first-order upwind, 0.4% off in r_FSI.)
NEARLY_SETTLED = 1e-2
MAX_CONTINUATIONS = 2


@dataclass(frozen=True)
class Numerics:
    """One rung of the ladder: its name, its caseParameters entries that differ from the template's
    defaults, and how many times the level's iteration cap it may take in all."""

    name: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    cap_factor: int = 1


# The default numerics (the template's), then more robust ones after a failure.
LADDER: tuple[Numerics, ...] = (
    Numerics("default"),
    Numerics("relaxed", {
        "consistent": "no", "relaxU": 0.5, "relaxP": 0.3, "relaxTurb": 0.5,
        "gradScheme": "cellLimited Gauss linear 1", "snGradScheme": "limited corrected 0.5",
    }, cap_factor=2),
    Numerics("upwind", {
        "consistent": "no", "relaxU": 0.5, "relaxP": 0.2, "relaxTurb": 0.5,
        "divU": "bounded Gauss upwind", "divTurb": "bounded Gauss upwind",
        "gradScheme": "cellLimited Gauss linear 1", "snGradScheme": "limited corrected 0.5",
    }, cap_factor=2),
)


@dataclass(frozen=True)
class Window:
    """What one run's monitors say over its last window (measured, not yet decided on).

    Spreads are (max - min) / scale over the window; ``mean_change`` is the change of the window mean
    against the window before (inf when the history is shorter than two windows); ``settled`` is the
    window test (sane, residuals below their bound, spreads below 10x the tolerance).
    """

    sane: bool
    settled: bool
    iterations: int
    stopped_early: bool
    residuals: Mapping[str, float]
    flow_rate_spread: float
    force_spread: float
    mean_change: float
    limit_cycle: bool
    u_max: float
    why: str
    series: tuple[np.ndarray, np.ndarray] | None = None
    monitors: Monitors | None = None


Outcome = Literal["accept", "continue", "next_part", "escalate", "rerun"]


@dataclass(frozen=True)
class Progress:
    """Where a run stands: its rung of the ladder, continuations and parts so far, and the iterations of
    its earlier parts; ``end_time`` is the endTime the run was given, ``cap`` its rung's iteration cap."""

    rung: int = 0
    continuation: int = 0
    part: int = 1
    done: int = 0
    end_time: int = 0
    cap: int = 0
    interrupted: bool = False

    @property
    def label(self) -> str:
        text = LADDER[self.rung].name + (f" (continued {self.continuation})" if self.continuation else "")
        return text + (f" (part {self.part})" if self.part > 1 else "")


@dataclass(frozen=True)
class Verdict:
    """The decision on one run: its outcome and why; ``window`` is what was measured (None for a crash)."""

    outcome: Outcome
    reason: str
    label: str
    window: Window | None = None
    cycle_mean: bool = False  # accepted as a settled limit cycle: report the loads' window means
    crashed: bool = False
    reached: Mapping[str, Any] = field(default_factory=dict)  # what a crashed run reached (iterations, u_max)

    def record(self) -> dict[str, Any]:
        """The run as plain data for the attempt history (FlowResult.attempts, errors)."""
        w = self.window
        if w is None:
            return {"converged": False, "sane": False, "why": self.reason, "settings": self.label, **self.reached}
        return {
            "converged": self.outcome == "accept", "sane": w.sane, "iterations": w.iterations,
            "stopped_early": w.stopped_early, "residuals": dict(w.residuals),
            "flow_rate_spread": w.flow_rate_spread, "force_spread": w.force_spread, "mean_change": w.mean_change,
            "limit_cycle": w.limit_cycle, "u_max": w.u_max, "why": self.reason, "settings": self.label,
            **({"cycle_mean": True} if self.cycle_mean else {}),
        }


def measure(mon: Monitors, *, earlier: tuple[np.ndarray, np.ndarray] | None, dp: float, density: float,
            pipe_radius: float, wedge_angle_deg: float, tolerance: float, residual_tolerance: float,
            end_time: int, radial: bool = True) -> Window:
    """The window test on a run's monitors: residuals small, flow rate and gel force settled, fields sane.

    ``earlier``: the flow rate and gel force of the earlier parts of the same run (a restart from their
    fields), judged together with this part's. ``radial``: whether the flow has a radial velocity to settle
    (a gel on the axis); in the empty pipe it vanishes, and the normalised residual of a field that is zero
    is round-off over round-off (0.01-0.03 in a settled Hagen-Poiseuille flow), so Ur is not judged there.
    """
    it = int(mon.iteration[-1])
    u_limit = 5.0 * jet_speed(dp, density)
    q_all, fx_all = mon.flow_rate, mon.gel_force[:, 0]
    if earlier is not None:
        q_all, fx_all = np.concatenate([earlier[0], q_all]), np.concatenate([earlier[1], fx_all])
    n = len(q_all)
    window = min(SETTLE_WINDOW, max(n // 2, 2))
    q, fx = q_all[-window:], fx_all[-window:]
    res = {k: float(mon.residuals[f"{k}_initial"][-1]) for k in ("p", "Ux", "Uy")}
    finite = bool(np.all(np.isfinite(mon.flow_rate)) and np.all(np.isfinite(mon.gel_force)))
    finite = finite and bool(np.isfinite(mon.u_max[-1]))
    u_max = float(mon.u_max[-1])
    sane = finite and u_max < u_limit and float(mon.flow_rate[-1]) > 0

    def spread(a: np.ndarray, scale: float) -> float:
        return float((a.max() - a.min()) / scale) if scale > 0 else math.inf

    q_spread = spread(q, abs(float(q.mean())))
    f_scale = max(abs(float(fx.mean())), 1e-3 * abs(dp) * math.pi * pipe_radius**2 * wedge_fraction(wedge_angle_deg))
    f_spread = spread(fx, f_scale)
    if n >= 2 * window:  # change of the window mean against the window before
        mean_change = max(abs(float(q.mean() - q_all[-2 * window: -window].mean())) / abs(float(q.mean())),
                          abs(float(fx.mean() - fx_all[-2 * window: -window].mean())) / f_scale)
    else:
        mean_change = math.inf
    res_ok = max(v for k, v in res.items() if radial or k != "Uy") < residual_tolerance
    settle = max(10.0 * tolerance, 1e-12)
    settled = q_spread < settle and f_spread < settle
    # a wider wobble whose window mean has settled (accepted only at a part's end, see LIMIT_CYCLE_SPREAD)
    limit_cycle = (sane and res_ok and mean_change < 2.0 * tolerance
                   and max(q_spread, f_spread) < LIMIT_CYCLE_SPREAD * max(tolerance, 1e-12))
    why = []
    if not finite:
        why.append("NaN/inf in the monitors")
    elif u_max >= u_limit:
        why.append(f"max |U| = {u_max:.3g} m/s exceeds {u_limit:.3g} m/s = 5 sqrt(2 dp/rho): diverged")
    elif float(mon.flow_rate[-1]) <= 0:
        why.append(f"outlet flow rate {mon.flow_rate[-1]:.3g} m^3/s is not positive")
    if not res_ok:
        why.append("residuals " + ", ".join(f"{k} {v:.2g}" for k, v in res.items() if radial or k != "Uy")
                   + f" above {residual_tolerance:g}")
    if not settled:
        why.append(f"flow rate / gel force still changing by {q_spread:.2g} / {f_spread:.2g} over {window} iterations")
    return Window(sane=sane, settled=sane and res_ok and settled, iterations=it, stopped_early=it < end_time,
                  residuals=res, flow_rate_spread=q_spread, force_spread=f_spread, mean_change=mean_change,
                  limit_cycle=limit_cycle, u_max=u_max, why="; ".join(why) or "ok", series=(q_all, fx_all),
                  monitors=mon)


def judge(w: Window, p: Progress, *, tolerance: float) -> Verdict:
    """Decide on a finished run: accept it, continue it, go on in another part, or escalate the numerics."""
    ran_out = w.sane and w.iterations >= p.end_time  # to its part's end, or its cap
    boundary = ran_out and p.done + w.iterations < p.cap  # a part boundary below the rung's cap
    accept, reason, cycle = w.settled, w.why, False
    if boundary and not p.continuation and accept and w.mean_change >= 2.0 * tolerance:
        # settled in spread, but the window mean still moves more than simpleFoam's own test allows
        accept, reason = False, f"window mean still changing by {w.mean_change:.2g}"
    if ran_out and not accept and w.limit_cycle:
        # ran to its part's end (or its cap) in a limit cycle whose window mean has settled
        accept, cycle = True, True
        reason = (f"settled limit cycle: window mean steady to {w.mean_change:.2g}, "
                  f"spread {max(w.flow_rate_spread, w.force_spread):.2g}")
    if accept:
        return Verdict("accept", reason, p.label, w, cycle_mean=cycle)
    if boundary:  # go on from its fields with the same numerics, judged with its monitors
        return Verdict("next_part", reason, p.label, w)
    # (a continuation always runs to its end: if it is not accepted, the run goes on in parts too, with the
    # same numerics, instead of switching numerics in the middle of a coupling loop)
    nearly = w.sane and w.stopped_early and max(w.flow_rate_spread, w.force_spread) < NEARLY_SETTLED
    if nearly and p.continuation < MAX_CONTINUATIONS:
        return Verdict("continue", reason, p.label, w)
    return Verdict("escalate", reason, p.label, w)


def crashed(signal: int | None, message: str, p: Progress, reached: Mapping[str, Any]) -> Verdict:
    """A run that ended with a signal: stopped from outside (SIGKILL/SIGTERM, the first time) means the same
    numerics again from the template's fields; a crash (a floating-point exception) is a diverged run."""
    if signal in (9, 15) and not p.interrupted:
        return Verdict("rerun", f"simpleFoam was stopped by a signal: {message}", LADDER[p.rung].name,
                       crashed=True, reached=reached)
    return Verdict("escalate", f"simpleFoam crashed: {message}", p.label, crashed=True, reached=reached)


def next_progress(v: Verdict, p: Progress) -> Progress:
    """The progress of the run that follows ``v`` (outcomes other than accept)."""
    if v.outcome == "next_part":
        return replace(p, part=p.part + 1, done=p.done + v.window.iterations)  # a continuation stays one
    if v.outcome == "continue":
        return replace(p, continuation=p.continuation + 1)
    if v.outcome == "rerun":
        return replace(p, continuation=0, part=1, done=0, interrupted=True)
    return replace(p, rung=p.rung + 1, continuation=0, part=1, done=0)
