"""Scene files: defaults, round trip, validation with messages that name the field."""

from __future__ import annotations

import tomllib

import pytest

from cosim.errors import SceneError
from cosim.scene import Scene, default_scene, load_scene, parse_scene, scene_to_toml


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
