"""Every stage ends with a classified outcome (cosim.stage): open, closed, no_steady_state, failed.

The real gel solver (coarse) with analytic fake fluids (no OpenFOAM): a uniform gauge pressure on the gel,
transferred with the paper's "outlet" reference (a traction) or drained. At pH 7 the unloaded gel touches
the wall (1.7 mm): the closed valve's load either keeps it there (drained: only the pressure difference
acts) or squeezes it off (outlet: 2000 Pa of compression), and an open valve's suction may pull it back on.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fake_fluids import UniformFluid

from cosim.runner import run_scene
from cosim.scene import parse_scene

PIPE_MM = 1.7


def _scene(name: str, pH: list[float], **sections) -> dict:
    return {"name": name, "mesh": {"level": "coarse"}, "stages": {"pH": pH}, **sections}


class _Pressing(UniformFluid):
    p = 2000.0


class _Sucking(UniformFluid):
    p = -3000.0


def _factory(cls):
    return lambda scene, case_dir, **kwargs: cls()


def _run(tmp_path, name, cls, **effects):
    out = tmp_path / name
    outcome = run_scene(parse_scene(_scene(name, [7.0], effects=effects)), out, fluid_factory=_factory(cls))
    assert outcome.error is None, outcome.error
    res = json.loads((out / "results.json").read_text())
    csv_header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert "outcome" in csv_header and "outcome_detail" in csv_header
    (st,) = res["stages"]
    return st, out / "stage-01-pH7.00"


def test_open_when_the_closed_valves_load_pushes_the_gel_off_and_the_flow_keeps_it_off(tmp_path):
    st, _ = _run(tmp_path, "open", _Pressing, pressure_reference="outlet")
    assert st["valve_closed_no_fsi"] and st["converged"]
    assert st["outcome"] == "open" and st["radius_fsi_mm"] < PIPE_MM - 0.05


def test_closed_when_the_blocked_valves_load_keeps_the_gel_on_the_wall(tmp_path):
    """Drained: a uniform pressure is only a shift of the solvent's potential; the blocked valve's load (the
    difference across the contact) leaves the gel on the wall: a consistent closed state."""
    st, _ = _run(tmp_path, "closed", _Pressing, pressure_reference="drained")
    assert st["outcome"] == "closed" and st["valve_closed"] and st["converged"]
    assert st["radius_fsi_mm"] == pytest.approx(PIPE_MM, abs=1e-3)
    assert st["flow_rate_fsi_m3s"] == 0.0 and st["far"] == 1.0


def test_no_steady_state_when_the_open_load_closes_and_the_closed_load_opens(tmp_path):
    """Outlet transfer: the closed valve's 2000 Pa squeeze the gel off the wall; the open valve's 3000 Pa of
    suction inflate it back onto it. Neither state holds: the valve chatters, and the stage says so with
    both half-states on disk."""
    st, sdir = _run(tmp_path, "chatter", _Sucking, pressure_reference="outlet")
    assert st["outcome"] == "no_steady_state", st
    assert not st["converged"] and not st["valve_closed"]
    assert st["radius_fsi_mm"] is None and st["far"] is None
    evidence = json.loads((sdir / "outcome.json").read_text())
    assert evidence["outcome"] == "no_steady_state" and evidence["reason"] == st["outcome_detail"]
    halves = [evidence[k] for k in ("open_half", "closed_half") if isinstance(evidence.get(k), str | dict)]
    assert len(halves) == 2
    for half in halves:  # the two half-states: one on the wall, one off it
        path = half if isinstance(half, str) else half["gel"]
        assert (sdir / path).is_file(), path


def test_a_gel_without_equilibrium_under_the_flow_is_no_steady_state_not_an_error(tmp_path):
    """The soft gel (Nv = 2.5e-4) under 20 kPa of uniform suction with the paper's transfer: the load passes a
    limit point (an inflating shell). The stage ends in physics: closed (on the wall, held by the closed
    valve's load) or no steady state, never a solver error, and the evidence names the limit point."""

    class _Strong(UniformFluid):
        p = -20000.0

    out = tmp_path / "soft"
    scene = _scene("soft", [4.15], gel={"Nv": 2.5e-4}, effects={"pressure_reference": "outlet"})
    outcome = run_scene(parse_scene(scene), out, fluid_factory=_factory(_Strong))
    assert outcome.error is None, outcome.error
    (st,) = json.loads((out / "results.json").read_text())["stages"]
    assert st["outcome"] in ("closed", "no_steady_state"), st
    evidence = json.loads((out / "stage-01-pH4.15" / "outcome.json").read_text())
    half = evidence["open_half"]
    assert 0.0 < half["limit_load_factor"] < 1.0
    assert any(lp["kind"] == "maximum" for lp in half["limit_points"])


# ------------------------------------------------------------------------------------------------------
# the closure pH with FSI: coupled stages stepping and bisecting in pH (cosim.closure.closure_fsi)
def _closure_run(tmp_path, name, cls, first_pH=6.0, **effects):
    out = tmp_path / name
    scene = _scene(name, [first_pH], effects=effects, closure={"fsi": True, "step_pH": 0.25, "tolerance_pH": 0.01,
                                                          "reopen": True})
    outcome = run_scene(parse_scene(scene), out, fluid_factory=_factory(cls))
    assert outcome.error is None, outcome.error
    closure = json.loads((out / "results.json").read_text())["closure"]
    probes = json.loads((out / "closure-fsi" / "probes.json").read_text())
    return closure, probes


def test_with_a_load_free_flow_the_coupled_closure_is_the_gel_alones(tmp_path):
    """A flow that puts no load on the gel: the coupled valve closes where the unloaded gel's gap falls below
    the stages' closure gap, so the coupled search must bracket the gel-alone bisection for that gap
    (closure_no_fsi, to 1e-3), below the pH where it touches the wall."""
    closure, probes = _closure_run(tmp_path, "null", UniformFluid, pressure_reference="drained")
    lo, hi = closure["pH_fsi_bracket"]
    assert hi - lo <= 0.01 + 1e-9
    assert lo - 1e-3 <= closure["pH_no_fsi_blocked"] <= hi + 1e-3
    assert closure["pH_no_fsi_blocked"] < closure["pH_no_fsi"]
    assert closure["fsi_closing_outcome"] in ("closed", "no_steady_state")
    assert all(p["outcome"] == "open" for p in probes if p["direction"] == "closing" and p["pH"] <= lo)
    # every probe is a stage directory with its own results
    assert all((tmp_path / "null" / "closure-fsi" / p["directory"] / "profile_no_fsi.csv").is_file() for p in probes)


def test_suction_closes_the_coupled_valve_at_a_lower_pH_than_the_gel_alone(tmp_path):
    """300 Pa of suction on the open valve's gel (the paper's transfer, a traction) inflates it towards the
    wall: the coupled valve stops being open at a lower pH than the unloaded gel's gap closes."""

    class _Suction(UniformFluid):
        p = -300.0

    closure, probes = _closure_run(tmp_path, "suction", _Suction, first_pH=5.6, pressure_reference="outlet")
    assert closure["pH_fsi"] is not None and closure["pH_no_fsi"] is not None
    assert closure["pH_fsi"] < closure["pH_no_fsi_blocked"] - 0.02, closure
    assert closure["hysteresis_pH"] is None or closure["hysteresis_pH"] >= -0.01


def test_drift_is_told_from_slow_convergence():
    """The evidence of a coupling loop without a fixed point: the residual does not halve over 8 iterations
    while the displacement keeps growing; a loop converging (residual falling) is never called that."""
    from cosim.coupling import drift

    def history(res, disp):
        pairs = enumerate(zip(res, disp, strict=True))
        return [{"iteration": i + 1, "residual": r, "max_displacement": d} for i, (r, d) in pairs]

    creeping = history([5e-2 * 0.95**k for k in range(10)], [1.2e-3 + 4e-5 * k for k in range(10)])
    assert drift(creeping) is not None and "no fixed point" in drift(creeping)
    converging = history([5e-2 * 0.7**k for k in range(10)], [1.2e-3 + 4e-5 * (1 - 0.7**k) for k in range(10)])
    assert drift(converging) is None
    oscillating = history([3e-2] * 10, [1.2e-3 + (4e-5 if k % 2 else 0.0) for k in range(10)])
    assert drift(oscillating) is None
    assert drift(creeping[:5]) is None  # too few iterations to tell


def test_a_gel_pushed_beyond_two_radii_is_a_runaway():
    """The coupled iterate's bound is the gel solver's own (solid.continuation.RUNAWAY_RADII gel radii)."""
    from cosim.stage import runaway
    from solid.continuation import RUNAWAY_RADII

    bound = RUNAWAY_RADII * 1.2e-3
    assert runaway({"iteration": 3, "max_displacement": 0.99 * bound}, 1.2e-3) is None
    assert "2 gel radii" in runaway({"iteration": 3, "max_displacement": 1.01 * bound}, 1.2e-3)


def test_a_probe_that_fails_stops_the_search_not_the_run(tmp_path):
    """A solver failure in a closure probe is not evidence of closure: the search stops there and says so;
    the stages' results stay complete and the run has no error."""
    from cosim.errors import SolverError

    class _Fragile(UniformFluid):
        def solve(self, profile, warm_start=True, *, tolerance=None):
            if float(np.max(profile[:, 1])) > 1.665e-3:
                raise SolverError("test: simpleFoam crashed", log="/case/log.simpleFoam")
            return super().solve(profile, warm_start, tolerance=tolerance)

    out = tmp_path / "fragile"
    scene = _scene("fragile", [6.0], closure={"fsi": True})
    outcome = run_scene(parse_scene(scene), out, fluid_factory=_factory(_Fragile))
    assert outcome.error is None, outcome.error
    res = json.loads((out / "results.json").read_text())
    assert res["complete"] and res["stages"][0]["outcome"] == "open"
    closure = res["closure"]
    assert closure["pH_fsi"] is None and "stopped" in closure["fsi_search_note"]
    assert "simpleFoam crashed" in closure["fsi_search_note"]
    assert closure["probes_fsi"][-1]["outcome"] == "failed"


def test_a_swelling_only_gel_on_the_wall_is_closed_in_every_field(tmp_path):
    """f = 1.0 swells the gel onto the wall (1.7 mm) without flow: outcome "closed" and both closed flags
    agree (the flags used to stay false). A stage below the wall is open in every field too."""
    scene = parse_scene(_scene("f1", [2.0, 4.15], gel={"f": 1.0}, effects={"flow": False, "fsi": "none"}))
    outcome = run_scene(scene, tmp_path / "out")
    assert outcome.error is None, outcome.error
    low, high = json.loads((tmp_path / "out" / "results.json").read_text())["stages"]
    assert high["radius_no_fsi_mm"] >= PIPE_MM * 0.99  # on the wall (the contact bounds it)
    assert high["outcome"] == "closed" and high["valve_closed"] and high["valve_closed_no_fsi"]
    assert low["radius_no_fsi_mm"] < PIPE_MM * 0.99
    assert low["outcome"] == "open" and not low["valve_closed"] and not low["valve_closed_no_fsi"]


@pytest.mark.parametrize("outcome, closed_no_fsi, closed_fsi", [
    (None, True, False), (None, False, False), ("failed", False, True), ("no_steady_state", True, True),
    ("closed", False, True), ("open", True, False)])
def test_valve_closed_holds_exactly_when_the_outcome_is_closed(outcome, closed_no_fsi, closed_fsi):
    from cosim.stage import StageResult

    res = StageResult(stage=1, pH=5.0, outcome=outcome, valve_closed_no_fsi=closed_no_fsi, valve_closed=closed_fsi)
    res.settle_outcome()
    assert res.outcome == (outcome or ("closed" if closed_no_fsi else "open"))
    assert res.valve_closed == (res.outcome == "closed")


def test_a_gel_whose_path_crosses_the_full_load_only_on_unstable_branches_has_no_steady_state(tmp_path,
                                                                                                 monkeypatch):
    """The gel solver's arc-length path passes the full load only on unstable branches (past a bifurcation,
    up to twice the load): no stable equilibrium on the followed path is physics, so the stage ends in
    no_steady_state with the path's end in outcome.json, not in failed. A Newton failure stays a failure."""
    from cosim.participants import no_equilibrium
    from solid import GelConvergenceError, GelShellSolver
    from solid.continuation import path_end

    end = path_end(2.5, 1e-4, 1e-3)
    real = GelShellSolver.solve

    def solve(self, pH, load=None, **kwargs):
        if load is None:  # the unloaded swelling of step 1 as it is
            return real(self, pH, load=load, **kwargs)
        raise GelConvergenceError(f"gel solver: no stable equilibrium found: the arc-length path {end}",
                                  reached_pH=pH, target_pH=pH, residual=1.0, reason=end)

    monkeypatch.setattr(GelShellSolver, "solve", solve)
    out = tmp_path / "unstable"
    outcome = run_scene(parse_scene(_scene("unstable", [5.0], effects={"pressure_reference": "drained"})), out,
                        fluid_factory=_factory(_Pressing))
    assert outcome.error is None, outcome.error
    (st,) = json.loads((out / "results.json").read_text())["stages"]
    assert st["outcome"] == "no_steady_state" and "only on unstable branches" in st["outcome_detail"]
    evidence = json.loads((out / "stage-01-pH5.00" / "outcome.json").read_text())
    assert evidence["outcome"] == "no_steady_state" and evidence["open_half"]["path_end"] == end
    newton = GelConvergenceError("gel solver: Newton did not converge", reached_pH=5.0, target_pH=5.0,
                                 residual=1.0, reason="Newton did not converge")
    assert not no_equilibrium(newton)
