"""The effect planner decides which solvers run, and says why."""

from __future__ import annotations

from cosim.plan import make_plan
from cosim.scene import default_scene, parse_scene


def test_swelling_only_plans_the_gel_alone():
    plan = make_plan(parse_scene({"effects": {"flow": False, "fsi": "none"}}))
    assert not plan.needs_openfoam
    assert all(s.solvers == ("gel",) and s.flow_model is None and s.fsi == "none" for s in plan.stages)
    assert all(any("no OpenFOAM" in r for r in s.reasons) for s in plan.stages)


def test_paper_scene_plan():
    plan = make_plan(default_scene())
    assert plan.needs_openfoam
    assert [s.pH for s in plan.stages] == [4.15, 4.55, 4.80, 5.05, 5.30, 5.60]
    for s in plan.stages:
        assert s.solvers == ("gel", "openfoam") and s.fsi == "two-way"
        assert s.flow_model == "kOmegaSSTLM" and s.reynolds_estimate > 100
    assert all(s.contact for s in plan.stages)  # the flow's load can carry the gel to the wall at any stage
    rigid = make_plan(parse_scene({"effects": {"fsi": "none"}}))
    assert rigid.stages[-1].contact and not rigid.stages[0].contact  # without a load: only near the wall
    d = plan.to_dict()
    assert d["needs_openfoam"] and len(d["stages"]) == 6


def test_auto_fsi_follows_the_load_to_stiffness_ratio():
    soft = make_plan(parse_scene({"effects": {"fsi": "auto"}}))
    assert all(s.fsi == "two-way" and s.strain_estimate > 1e-2 for s in soft.stages)
    weak = make_plan(parse_scene({"effects": {"fsi": "auto"}, "fluid": {"inlet_pressure_pa": 0.5}}))
    assert all(s.fsi == "none" for s in weak.stages)
    assert all(any("dp/G" in r for r in s.reasons) for s in weak.stages)
    mid = make_plan(parse_scene({"effects": {"fsi": "auto"}, "fluid": {"inlet_pressure_pa": 50.0}}))
    assert all(s.fsi == "one-way" for s in mid.stages)


def test_auto_model_is_laminar_only_for_creeping_flow():
    creeping = make_plan(parse_scene({"fluid": {"inlet_pressure_pa": 1e-4}, "effects": {"fsi": "none"}}))
    assert all(s.flow_model == "laminar" for s in creeping.stages)
    chosen = make_plan(parse_scene({"fluid": {"model": "laminar"}}))
    assert all(s.flow_model == "laminar" and any("requested" in r for r in s.reasons) for s in chosen.stages)


def test_rigid_gel_without_swelling():
    plan = make_plan(parse_scene({"effects": {"swelling": False, "fsi": "none"}}))
    assert all(s.solvers == ("openfoam",) for s in plan.stages)
    assert all(s.estimated_radius_mm == 1.0 for s in plan.stages)


def test_the_plan_says_why_a_flow_runs_time_averaged():
    """A time-averaged scene's plan states the rule (maxCo, start-up, tolerance, window); the steady default adds
    no line (its plans read as before)."""
    avg = make_plan(parse_scene({"fluid": {"regime": "time-averaged", "average_tolerance": 0.005}}))
    for s in avg.stages:
        line = next(r for r in s.reasons if r.startswith("flow regime time-averaged"))
        assert "maxCo 1" in line and "MSER" in line and "below 0.005" in line and "flow-through times" in line
    assert not any("flow regime" in r for s in make_plan(default_scene()).stages for r in s.reasons)


def test_the_plan_states_the_flow_models_error_against_the_3d_reference():
    """Each flow stage's reasons say what its model is known to cost in accuracy: the band the committed study
    measured (cosim.budget.model_band), or that the model was not compared (laminar steady has no answer)."""
    from cosim.budget import model_band
    from cosim.plan import model_error_reason

    plan = make_plan(default_scene())
    for s in plan.stages:
        line = next(r for r in s.reasons if r.startswith("model error"))
        band = model_band(s.flow_model, "steady", intensity=default_scene().fluid.inlet_turbulence_intensity)
        assert f"FAR within {100 * band['far']:.2g} points" in line
    assert "has not been compared" in model_error_reason("laminar", "steady")
