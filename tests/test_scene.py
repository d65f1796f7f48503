"""Scene files: defaults, round trip, validation with messages that name the field."""

from __future__ import annotations

import tomllib

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from cosim.errors import SceneError
from cosim.scene import NAME_PATTERN, Scene, default_scene, load_scene, parse_scene, scene_to_toml


def test_embedded_scene_is_the_paper_valve():
    s = default_scene()
    assert s == Scene()  # the embedded file and the dataclass defaults agree
    assert s.stages.pH == (4.15, 4.55, 4.80, 5.05, 5.30, 5.60)
    assert (s.geometry.core_radius_mm, s.geometry.gel_radius_mm, s.geometry.pipe_radius_mm) == (0.25, 1.0, 1.7)
    assert s.fluid.inlet_pressure_pa == 2000.0 and s.gel.Nv == 1e-3


def test_resolved_scene_round_trips_through_toml(tmp_path):
    s = parse_scene({"name": "x", "effects": {"flow": False, "fsi": "none"}, "stages": {"pH": [3, 5.5]}})
    path = tmp_path / "s.toml"
    path.write_text(scene_to_toml(s))
    assert load_scene(path) == s
    assert s.digest() == load_scene(path).digest()


def test_the_inlet_turbulence_is_part_of_the_resolved_scene(tmp_path):
    """Defaults 1% (cosim.hydraulics.INLET_TURBULENCE_INTENSITY) and no viscosity ratio (left out: TOML has no
    null); a set value is kept, round trips and
    changes the digest (hence every stage key built from the resolved scene)."""
    s = default_scene()
    assert s.fluid.inlet_turbulence_intensity == 0.01 and s.fluid.inlet_viscosity_ratio is None
    assert s.to_dict()["fluid"]["inlet_turbulence_intensity"] == 0.01
    assert "inlet_viscosity_ratio" not in s.to_dict()["fluid"]
    digests = {s.digest()}
    for changes in ({"inlet_turbulence_intensity": 0.1}, {"inlet_viscosity_ratio": 10.0}, {"model": "kOmegaSSTLM"}):
        t = s.replace("fluid", **changes)
        assert all(t.to_dict()["fluid"][k] == v for k, v in changes.items())
        path = tmp_path / "t.toml"
        path.write_text(scene_to_toml(t))
        assert load_scene(path) == t
        digests.add(t.digest())
    assert len(digests) == 4
    assert s.replace("fluid", inlet_viscosity_ratio=10.0).replace("fluid", inlet_viscosity_ratio=None) == s


@pytest.mark.parametrize(
    "data, field, words",
    [
        ({"effects": {"swelign": True}}, "effects.swelign", "did you mean 'swelling'"),
        ({"geometry": {"gel_radius_mm": "big"}}, "geometry.gel_radius_mm", "expected a number"),
        ({"geometry": {"gel_radius_mm": -1.0}}, "geometry.gel_radius_mm", "outside"),
        ({"geometry": {"core_radius_mm": 1.2}}, "geometry.core_radius_mm", "smaller than gel radius"),
        ({"geometry": {"gel_radius_mm": 2.0}}, "geometry.gel_radius_mm", "smaller than pipe radius"),
        ({"stages": {"pH": [4.0, 15.0]}}, "stages.pH[1]", "outside [0, 14]"),
        ({"stages": {"pH": []}}, "stages.pH", "non-empty"),
        ({"effects": {"fsi": "twoway"}}, "effects.fsi", "did you mean 'two-way'"),
        ({"effects": {"flow": 1}}, "effects.flow", "true or false"),
        ({"coupling": {"max_iterations": 2.5}}, "coupling.max_iterations", "integer"),
        ({"coupling": {"relaxation": 0.0}}, "coupling.relaxation", "outside"),
        ({"gel": {"Nv": 0.0}}, "gel.Nv", "outside"),
        ({"gel": {"salt_vc": -1e-5}}, "gel.salt_vc", "outside"),
        ({"fluid": {"inlet_pressure_pa": -5.0}}, "fluid.inlet_pressure_pa", "must exceed outlet"),
        ({"fluid": {"model": "turbulent"}}, "fluid.model", "not allowed"),
        ({"fluid": {"model": "kOmegaSSTLX"}}, "fluid.model", "did you mean 'kOmegaSSTLM'"),
        ({"fluid": {"inlet_turbulence_intensity": 0.0}}, "fluid.inlet_turbulence_intensity", "outside (0, 1)"),
        ({"fluid": {"inlet_turbulence_intensity": 1.0}}, "fluid.inlet_turbulence_intensity", "outside (0, 1)"),
        ({"fluid": {"inlet_viscosity_ratio": 0.0}}, "fluid.inlet_viscosity_ratio", "outside (0, inf)"),
        ({"fluid": {"inlet_viscosity_ratio": "10"}}, "fluid.inlet_viscosity_ratio", "expected a number"),
        ({"fluid": {"inlet_viscosity_ratio": 1e-300, "viscosity_pa_s": 1e-10}}, "fluid.inlet_viscosity_ratio",
         "cannot hold"),
        ({"mesh": {"level": "ultra"}}, "mesh.level", "not allowed"),
        ({"meshh": {}}, "meshh", "did you mean 'mesh'"),
        ({"effects": {"flow": False}}, "effects.fsi", "needs flow"),
        ({"name": ""}, "name", "1-64 letters"),
        ({"gel": 3}, "gel", "expected a table"),
    ],
)
def test_invalid_fields_are_named(data, field, words):
    with pytest.raises(SceneError) as info:
        parse_scene(data)
    assert info.value.field == field
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_broken_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[geometry\ngel_radius_mm = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(p)
    with pytest.raises(SceneError, match="file not found"):
        load_scene(tmp_path / "missing.toml")


def test_replace_validates_again():
    s = default_scene()
    assert s.replace("mesh", level="coarse").mesh.level == "coarse"
    with pytest.raises(SceneError, match="mesh.level"):
        s.replace("mesh", level="nope")


def test_scene_toml_is_valid_toml():
    tomllib.loads(scene_to_toml(default_scene()))


# --- scene_to_toml round trips (tomli-w) -----------------------------------------------------------

# Any text tomllib accepts in a string: every Unicode scalar value (hypothesis' text() leaves out the
# surrogates, which no TOML file can hold), control characters, DEL and astral characters included.
any_name = st.text(max_size=30)


@settings(max_examples=300, deadline=None)
@given(name=any_name)
@example(name="\x7f")
@example(name="\x00\x1f\r\n\t\b\f")
@example(name="\U0001f600\U0010ffff")
@example(name='"""\\\'\'\'')
@example(name="\u2028\u2029\ufeff")
def test_any_name_round_trips_through_the_toml_writer(name):
    s = Scene(name=name)  # built directly: the writer must not depend on what parse_scene accepts
    text = scene_to_toml(s)
    assert tomllib.loads(text) == s.to_dict()
    # as load_scene reads a file: utf-8, universal newlines
    assert tomllib.loads(text.encode("utf-8").decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")) == s.to_dict()


def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False, exclude_min=True)


@st.composite
def valid_scenes(draw) -> Scene:
    """Scenes that parse_scene accepts, with values over their whole ranges (subnormal, huge, -0.0)."""
    core = draw(_finite(0.0, 1e3))
    gel = draw(_finite(core, 1e6).filter(lambda g: g > core))
    pipe = draw(_finite(gel, 1e300).filter(lambda p: p > gel))
    swelling, flow = draw(st.booleans()), draw(st.booleans())
    fsi = draw(st.sampled_from(["none", "one-way", "two-way", "auto"] if swelling and flow else ["none"]))
    level = st.sampled_from(["coarse", "medium", "fine", "xfine"])
    data = {
        "name": draw(st.from_regex(NAME_PATTERN, fullmatch=True)),
        "geometry": {"core_radius_mm": core, "gel_radius_mm": gel, "pipe_radius_mm": pipe,
                     "upstream_mm": draw(_finite(0.0, 1e9)), "downstream_mm": draw(_finite(0.0, 1e9))},
        "gel": {"Nv": draw(_finite(0.0, 1.0)), "chi": draw(st.floats(0.0, 0.5, exclude_max=True)),
                "f": draw(st.floats(0.0, 1.0)),
                "pKa": draw(st.floats(0.0, 14.0)), "core": draw(st.sampled_from(["bonded", "none"]))},
        "fluid": {"inlet_pressure_pa": draw(st.floats(0.0, 1e7)), "outlet_pressure_pa": draw(st.floats(-1e7, -0.0)),
                  "model": draw(st.sampled_from(["auto", "laminar", "kOmegaSST", "kOmegaSSTLM"])),
                  "processes": draw(st.integers(1, 256)), "timeout_s": draw(_finite(0.0, 1e6)),
                  "inlet_turbulence_intensity": draw(st.floats(0.0, 1.0, exclude_min=True, exclude_max=True)),
                  **draw(st.one_of(st.just({}), st.fixed_dictionaries({"inlet_viscosity_ratio": _finite(0.0, 1e6)})))},
        "stages": {"pH": draw(st.lists(st.floats(0.0, 14.0), min_size=1, max_size=8))},
        "effects": {"swelling": swelling, "flow": flow, "fsi": fsi,
                    "pressure_reference": draw(st.sampled_from(["outlet", "mean", "drained"])),
                    "wall_shear": draw(st.booleans()), "contact": draw(st.booleans())},
        "coupling": {"relaxation": draw(_finite(0.0, 1.0)), "tolerance": draw(_finite(0.0, 0.5)),
                     "max_iterations": draw(st.integers(1, 10000)), "reuse_stages": draw(st.integers(0, 100)),
                     "inexact_fluid": draw(st.booleans())},
        "mesh": {"level": draw(level), "fluid_level": draw(st.one_of(st.just(""), level))},
    }
    try:
        return parse_scene(data)
    except SceneError:  # a combination the cross-checks refuse (e.g. the name rules): not a valid scene
        assume(False)
        raise


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(scene=valid_scenes())
def test_full_scenes_round_trip_through_toml(scene, tmp_path_factory):
    text = scene_to_toml(scene)
    assert tomllib.loads(text) == scene.to_dict()  # bit-exact floats, ints stay ints
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    path.write_text(text, encoding="utf-8")
    assert load_scene(path) == scene
    assert load_scene(path).digest() == scene.digest()
