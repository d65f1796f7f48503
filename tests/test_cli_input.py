"""Bad input on the command line: exit code 2, one line naming the field, no traceback, nothing written.

Includes a property-based fuzz of scene files: every generated scene is invalid by construction
(wrong type, out-of-range value, unknown key, disallowed word, or broken TOML).
"""

from __future__ import annotations

import json
import string
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cosim.cli import main
from cosim.scene import Scene, scene_to_toml

DEFAULTS = Scene().to_dict()
NUMERIC_POSITIVE = [
    ("geometry", "core_radius_mm"), ("geometry", "gel_radius_mm"), ("geometry", "pipe_radius_mm"),
    ("geometry", "upstream_mm"), ("geometry", "downstream_mm"), ("gel", "Nv"), ("gel", "salt_vc"),
    ("gel", "kT_over_v_pa"), ("fluid", "density"), ("fluid", "viscosity_pa_s"), ("coupling", "tolerance"),
]
WORDS = [("gel", "core"), ("fluid", "model"), ("fluid", "inlet"), ("effects", "fsi"),
         ("effects", "pressure_reference"), ("coupling", "acceleration"), ("mesh", "level")]
BOOLS = [("effects", "swelling"), ("effects", "flow"), ("effects", "wall_shear"), ("effects", "contact")]


def _run(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def _assert_clean_input_error(code, err, field, out: Path):
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert field in lines[0], (field, lines[0])
    assert not out.exists()


def _toml_literal(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):  # a TOML basic string: quote, backslash and control characters escaped
        return '"' + "".join(
            "\\" + c if c in '"\\' else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in v
        ) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    return repr(v)


def _scene_text(section, key, value):
    data = json.loads(json.dumps(DEFAULTS))
    data[section][key] = value
    lines = [f"name = {json.dumps(data['name'])}"]
    for sec, table in data.items():
        if sec == "name":
            continue
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_literal(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


not_a_number = st.one_of(st.text(max_size=8), st.booleans(), st.lists(st.integers(), max_size=2))
bad_mutation = st.one_of(
    st.tuples(st.sampled_from(NUMERIC_POSITIVE), not_a_number),
    st.tuples(st.sampled_from(NUMERIC_POSITIVE), st.floats(max_value=0.0, allow_nan=False, allow_infinity=False)),
    st.tuples(st.sampled_from(WORDS), st.text(alphabet=string.ascii_letters + "-", min_size=1, max_size=10)
              .filter(lambda w: w not in {"bonded", "none", "auto", "laminar", "kOmegaSST", "total", "static",
                                          "one-way", "two-way", "outlet", "mean", "drained", "constant", "aitken",
                                          "iqn-ils",
                                          "coarse", "medium", "fine", "xfine"})),
    st.tuples(st.sampled_from(BOOLS), st.one_of(st.integers(), st.text(max_size=5), st.floats(allow_nan=False))),
    st.tuples(st.just(("stages", "pH")),
              st.lists(st.floats(min_value=14.001, max_value=1e6), min_size=1, max_size=3)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=bad_mutation)
@example(mutation=(("geometry", "core_radius_mm"), "a\x7f\U0001f600"))  # a DEL and an astral character
def test_fuzzed_bad_scene_files_exit_2_and_write_nothing(mutation, tmp_path_factory, capsys):
    (section, key), value = mutation
    d = tmp_path_factory.mktemp("fuzz")
    scene = d / "scene.toml"
    scene.write_text(_scene_text(section, key, value))
    out = d / "out"
    code, err = _run(["run", str(scene), "--out", str(out), "--quiet"], capsys)
    _assert_clean_input_error(code, err, f"{section}.{key}", out)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.text(alphabet=string.ascii_lowercase + "_", min_size=1, max_size=12),
       section=st.sampled_from(list(DEFAULTS)[1:]))
def test_fuzzed_unknown_keys_exit_2(key, section, tmp_path_factory, capsys):
    if key in DEFAULTS[section]:
        return
    d = tmp_path_factory.mktemp("keys")
    scene = d / "scene.toml"
    scene.write_text(scene_to_toml(Scene()).replace(f"[{section}]\n", f"[{section}]\n{key} = 1\n", 1))
    out = d / "out"
    code, err = _run(["run", str(scene), "--out", str(out), "--quiet"], capsys)
    _assert_clean_input_error(code, err, f"{section}.{key}", out)
    assert "unknown key" in err


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=40))
@example(text="\r")  # valid TOML once read back: must be skipped, not run
@example(text="x = \x7f")
def test_fuzzed_broken_toml_exit_2(text, tmp_path_factory, capsys):
    try:
        # the file is read back with universal newlines: a lone "\r" becomes "\n" (so "\r" alone is an
        # empty, valid scene, which would start the default run)
        tomllib.loads(text.replace("\r\n", "\n").replace("\r", "\n"))
        return  # valid TOML by chance: covered by the other fuzzers
    except tomllib.TOMLDecodeError:
        pass
    d = tmp_path_factory.mktemp("toml")
    scene = d / "scene.toml"
    scene.write_text(text)
    out = d / "out"
    code, err = _run(["run", str(scene), "--out", str(out), "--quiet"], capsys)
    _assert_clean_input_error(code, err, "scene", out)


@pytest.mark.parametrize(
    "argv, field",
    [
        (["run", "--mesh", "ultra"], "--mesh"),
        (["swell", "--ph", "abc"], "--ph"),
        (["swell", "--ph", "15"], "--ph[0]"),
        (["swell", "--ph", "nan"], "--ph"),
        (["flow", "--gel-radius-mm", "2.0"], "--gel-radius-mm"),
        (["flow", "--inlet-pa", "-3"], "--inlet-pa"),
        (["run", "--bogus"], "--bogus"),
        (["plan", "missing-scene.toml"], "file not found"),
    ],
)
def test_bad_arguments_exit_2(argv, field, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, err = _run(argv, capsys)
    _assert_clean_input_error(code, err, field, tmp_path / "runs")


def test_inconsistent_geometry_from_file(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('[geometry]\ncore_radius_mm = 1.5\n')
    out = tmp_path / "out"
    code, err = _run(["run", str(scene), "--out", str(out)], capsys)
    _assert_clean_input_error(code, err, "geometry.core_radius_mm", out)
