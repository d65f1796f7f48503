"""The flow model and the inlet turbulence as stated choices (``[fluid] model``, ``inlet_turbulence_intensity``,
``inlet_viscosity_ratio``): what reaches the case's files. Unit tier (the case is written, never meshed or run).

``tests/data/default_case/`` holds ``system/caseParameters`` and every ``0/`` file of the paper scene's case
(the gel at its reference radius, and the empty pipe) as the case writer wrote them before these choices
existed, at the inlet intensity of that time (5%; the default is 1% since the 3D reference's study): those
cases must stay byte for byte what they were. Regenerate them only for a change that means to alter the
written case.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cosim.bridge import fluid_solver, mm
from cosim.foam import FluidSolver, sphere_profile
from cosim.hydraulics import transition_onset_reynolds
from cosim.scene import Scene, default_scene

DATA = Path(__file__).parent / "data" / "default_case"


class UnmeshedSolver(FluidSolver):
    """The fluid driver with a mesher that does nothing: ``prepare_case`` writes the case and stops."""

    def mesh_case(self, case: Path) -> None:
        pass


def _written_case(scene: Scene, case: Path, *, model: str, gel: bool = True) -> Path:
    """The case directory the driver of ``scene`` writes for ``model`` (no OpenFOAM run)."""
    fs = fluid_solver(scene, case, model=model)
    fs.__class__ = UnmeshedSolver
    return fs.prepare_case(sphere_profile(mm(scene.geometry.gel_radius_mm)) if gel else None)


@pytest.mark.parametrize("name, model, gel", [("kOmegaSST", "kOmegaSST", True), ("laminar", "laminar", True),
                                              ("kOmegaSST-empty", "kOmegaSST", False)])
def test_the_cases_are_written_as_before(name, model, gel, tmp_path):
    case = _written_case(_gel_scene(inlet_turbulence_intensity=0.05), tmp_path / name, model=model, gel=gel)
    ref = DATA / name
    assert (case / "system" / "caseParameters").read_bytes() == (ref / "caseParameters").read_bytes()
    assert sorted(p.name for p in (case / "0").iterdir()) == sorted(p.name for p in (ref / "0").iterdir())
    for f in (ref / "0").iterdir():
        assert (case / "0" / f.name).read_bytes() == f.read_bytes(), f.name
        assert (case / "0.orig" / f.name).read_bytes() == f.read_bytes(), f.name


def test_auto_writes_the_transition_models_case_at_the_quiet_default_inlet(tmp_path):
    """The default scene's "auto" flow at 2000 Pa is kOmegaSSTLM at the default 1% intensity: the case it writes is
    byte for byte the one an explicit kOmegaSSTLM writes, and its inlet k is (1/5)^2 of the 5% case's."""
    auto = _written_case(default_scene(), tmp_path / "auto", model="auto")
    lm = _written_case(_gel_scene(model="kOmegaSSTLM", inlet_turbulence_intensity=0.01), tmp_path / "lm",
                       model="kOmegaSSTLM")
    for rel in ["system/caseParameters"] + [f"0/{p.name}" for p in (lm / "0").iterdir()]:
        assert (auto / rel).read_bytes() == (lm / rel).read_bytes(), rel
    five = _parameters(DATA / "kOmegaSST" / "caseParameters")
    assert float(_parameters(auto)["kInit"]) == pytest.approx(float(five["kInit"]) / 25, rel=1e-12)


def _parameters(case: Path) -> dict[str, str]:
    """The entries of a written caseParameters (key -> value text); ``case`` a case directory or the file."""
    lines = (case if case.is_file() else case / "system" / "caseParameters").read_text().splitlines()
    return dict(line.rstrip(";").split(None, 1) for line in lines if line.endswith(";") and not line[0].isspace())


def _gel_scene(**fluid) -> Scene:
    return default_scene().replace("fluid", **fluid)


def test_the_transition_model_gets_its_fields_and_inlet_reynolds_number(tmp_path):
    case = _written_case(_gel_scene(inlet_turbulence_intensity=0.05), tmp_path / "lm", model="kOmegaSSTLM")
    params = _parameters(case)
    assert params["simulationType"] == "RAS" and params["RASModel"] == "kOmegaSSTLM"
    assert float(params["ReThetatInlet"]) == pytest.approx(transition_onset_reynolds(0.05)) == pytest.approx(122.03,
                                                                                                           abs=0.01)
    ref = DATA / "kOmegaSST"
    for directory in ("0", "0.orig"):
        names = sorted(p.name for p in (case / directory).iterdir())
        assert names == sorted([p.name for p in (ref / "0").iterdir()] + ["ReThetat", "gammaInt"])
        for f in (ref / "0").iterdir():  # the kOmegaSST fields are the same files
            assert (case / directory / f.name).read_bytes() == f.read_bytes()
    assert "$ReThetatInlet" in (case / "0" / "ReThetat").read_text()
    # only the entries a kOmegaSSTLM run reads differ from the kOmegaSST case of the same scene
    sst = _parameters(_written_case(_gel_scene(inlet_turbulence_intensity=0.05), tmp_path / "sst", model="kOmegaSST"))
    assert {k for k in params.keys() | sst.keys() if params.get(k) != sst.get(k)} == {"RASModel", "ReThetatInlet"}


def test_the_model_fields_are_warm_start_fields_only_where_the_case_has_them(tmp_path):
    from cosim.foam.case import case_fields

    lm = _parameters(_written_case(_gel_scene(), tmp_path / "lm", model="kOmegaSSTLM"))
    sst = _parameters(_written_case(_gel_scene(), tmp_path / "sst", model="kOmegaSST"))
    lam = _parameters(_written_case(_gel_scene(), tmp_path / "lam", model="laminar"))
    assert case_fields(sst) == case_fields(lam) == ("U", "p", "k", "omega", "nut", "phi")
    assert case_fields(lm) == ("U", "p", "k", "omega", "nut", "phi", "ReThetat", "gammaInt")


def test_a_restart_keeps_the_transition_fields_of_the_last_run(tmp_path):
    """A restart from the last run's fields (FoamCase.restart) copies ReThetat and gammaInt too, by hand as well."""
    from cosim.foam import FoamCase
    from cosim.foam.settling import LADDER

    case = _written_case(_gel_scene(), tmp_path / "lm", model="kOmegaSSTLM")
    last = case / "100"
    last.mkdir()
    for name in ("U", "p", "k", "omega", "nut", "phi", "ReThetat", "gammaInt"):
        (last / name).write_text(f"{name} of iteration 100\n")
    params = json.loads((case / "cosim-fluid.json").read_text())["caseParameters"]  # as the driver wrote them
    foam_case = FoamCase(case)
    foam_case.restart(params, LADDER[0], 1000, keep_fields=True)
    for name in ("ReThetat", "gammaInt", "omega"):
        assert (case / "0" / name).read_text() == f"{name} of iteration 100\n"
    assert any("for f in U p k omega nut phi ReThetat gammaInt;" in step for step in foam_case.steps)
    # a fresh start takes the case's own initial fields
    foam_case.restart(params, LADDER[0], 1000, keep_fields=False)
    assert (case / "0" / "ReThetat").read_bytes() == (case / "0.orig" / "ReThetat").read_bytes()


def test_the_inlet_intensity_reaches_k_omega_and_the_transition_inlet(tmp_path):
    base = _parameters(_written_case(_gel_scene(inlet_turbulence_intensity=0.05), tmp_path / "base",
                                     model="kOmegaSST"))
    for intensity in (0.01, 0.1):
        case = _written_case(_gel_scene(inlet_turbulence_intensity=intensity), tmp_path / f"i{intensity}",
                             model="kOmegaSSTLM")
        params = _parameters(case)
        assert float(params["turbIntensity"]) == intensity
        scale = (intensity / 0.05) ** 2  # k = 3/2 (I U)^2; omega = sqrt(k) / (C_mu^1/4 l)
        assert float(params["kInit"]) == pytest.approx(scale * float(base["kInit"]), rel=1e-12)
        assert float(params["omegaInit"]) == pytest.approx(scale**0.5 * float(base["omegaInit"]), rel=1e-12)
        assert params["mixingLength"] == base["mixingLength"]
        assert float(params["ReThetatInlet"]) == pytest.approx(transition_onset_reynolds(intensity))
        # the template reads them: the inlet k from the intensity, the omega from the mixing length
        assert "intensity       $turbIntensity;" in (case / "0" / "k").read_text()
        assert (case / "0" / "omega").read_bytes() == (DATA / "kOmegaSST" / "0" / "omega").read_bytes()


def test_the_inlet_viscosity_ratio_fixes_the_inlet_omega(tmp_path):
    case = _written_case(_gel_scene(inlet_viscosity_ratio=100.0), tmp_path / "ratio", model="kOmegaSST")
    params = _parameters(case)
    nu = float(params["nu"])
    assert float(params["inletViscosityRatio"]) == 100.0
    assert float(params["omegaInit"]) == pytest.approx(float(params["kInit"]) / (100.0 * nu), rel=1e-12)
    omega = (case / "0" / "omega").read_text()
    inlet = omega[omega.index("    inlet\n"):omega.index("    outlet\n")]
    assert "fixedValue" in inlet and "uniform $omegaInit" in inlet and "MixingLength" not in inlet
    assert (case / "0.orig" / "omega").read_text() == omega
    for f in (DATA / "kOmegaSST" / "0").iterdir():  # the other fields are the template's
        if f.name != "omega":
            assert (case / "0" / f.name).read_bytes() == f.read_bytes()
    # and with the transition model too
    lm = _written_case(_gel_scene(inlet_viscosity_ratio=1.0), tmp_path / "lm", model="kOmegaSSTLM")
    assert {"ReThetat", "gammaInt", "omega"} <= {p.name for p in (lm / "0").iterdir()}
    assert (lm / "0" / "omega").read_text() == omega


def test_the_solver_refuses_inlet_turbulence_out_of_range(tmp_path):
    from cosim.errors import SolverError

    common = dict(pipe_radius=1.7e-3, upstream=6e-3, downstream=15e-3)
    for bad, words in (({"inlet_turbulence_intensity": 0.0}, "intensity must be in"),
                       ({"inlet_turbulence_intensity": 1.0}, "intensity must be in"),
                       ({"inlet_viscosity_ratio": 0.0}, "viscosity ratio must be"),
                       ({"inlet_viscosity_ratio": -1.0}, "viscosity ratio must be"),
                       ({"model": "kOmegaSSTLX"}, "unknown flow model")):
        with pytest.raises(SolverError, match=words):
            FluidSolver(tmp_path / "c", **common, **bad)
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("intensity, expected", [(0.001, 1136.53), (0.01, 584.30), (0.013, 407.38), (0.05, 122.03),
                                                 (0.1, 73.53), (0.99, 20.0)])
def test_the_transition_onset_correlation(intensity, expected):
    """Langtry & Menter's Re_theta_t(Tu) at zero pressure gradient, by hand from its two branches (limit 20)."""
    assert transition_onset_reynolds(intensity) == pytest.approx(expected, abs=0.01)


def test_the_transition_model_is_chosen_only_when_asked():
    from cosim.hydraulics import choose_model

    args = dict(gap_m=0.5e-3, pressure_drop_pa=2000.0, density=1000.0, viscosity=1e-3)
    assert choose_model("kOmegaSSTLM", **args)[0] == "kOmegaSSTLM"
    assert choose_model("auto", **args)[0] == "kOmegaSSTLM"
    assert choose_model("auto", **dict(args, pressure_drop_pa=1e-4))[0] == "laminar"


def test_the_plan_and_the_stage_results_name_the_transition_model():
    from cosim.plan import make_plan

    plan = make_plan(_gel_scene(model="kOmegaSSTLM"))
    assert {s.flow_model for s in plan.stages} == {"kOmegaSSTLM"}
    assert {s.flow_model for s in make_plan(default_scene()).stages} == {"kOmegaSSTLM"}


@pytest.mark.foam
def test_the_transition_model_converges_beside_kOmegaSST_on_the_stage1_sphere(tmp_path):
    """Integration tier: the coarse stage-1 flow (1.1 mm sphere, 2000 Pa total inlet, 5% inlet intensity), cold,
    with kOmegaSSTLM converges and its flow rate is within 10% of kOmegaSST's. Settled to 1e-4, which is plenty for
    a 10% band. Measured: 1.1503e-5 against 1.1452e-5 m^3/s, +0.45% (224 and 196 SIMPLE iterations, 21 s for the
    test on the 2-core machine); settled to 1e-6, scripts/inlet_turbulence.py gives +0.46%."""
    common = dict(pipe_radius=1.7e-3, upstream=6e-3, downstream=15e-3, level="coarse", tolerance=1e-4)
    prof = sphere_profile(1.1e-3)
    sst = FluidSolver(tmp_path / "sst", model="kOmegaSST", **common).solve(prof, warm_start=False)
    lm = FluidSolver(tmp_path / "lm", model="kOmegaSSTLM", **common).solve(prof, warm_start=False)
    assert lm.converged and lm.model == "kOmegaSSTLM"
    assert {"ReThetat", "gammaInt"} <= {p.name for p in (tmp_path / "lm" / "0").iterdir()}
    assert lm.flow_rate_m3s == pytest.approx(sst.flow_rate_m3s, rel=0.10)
