"""The command line explains itself: help on every option, an example per command, exit codes, versions,
and the README's command table agrees with the parser."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from cosim import __version__
from cosim.cli import build_parser, main

README = Path(__file__).resolve().parents[1] / "README.md"


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


COMMANDS = _subparsers(build_parser())


def test_version_names_cosim_openfoam_and_scikit_fem(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"cosim {__version__} (OpenFOAM ") and "scikit-fem" in out


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_has_help_and_every_command_an_example(name):
    sp = COMMANDS[name]
    for action in sp._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        assert action.help and len(action.help) > 10, (name, action.option_strings or action.dest)
    text = sp.format_help()
    assert "example:" in text and f"cosim {name}" in text.split("example:")[1]
    assert "exit codes:" in text
    for flag in ("--quiet", "--verbose"):
        assert flag in text, (name, flag)


def test_top_level_help_lists_the_exit_codes():
    text = build_parser().format_help()
    for code in ("0 ", "2 ", "3 ", "4 "):
        assert f"  {code}" in text


@pytest.mark.parametrize("name", [n for n in sorted(COMMANDS) if n not in ("sweep", "report", "doctor")])
def test_the_scene_is_given_the_same_way_to_every_command(name):
    positional = [a for a in COMMANDS[name]._actions if not a.option_strings]
    assert [a.dest for a in positional] == ["scene"]


def _readme_rows() -> dict[str, str]:
    text = README.read_text(encoding="utf-8")
    table = text.split("## Commands", 1)[1].split("\n\n", 2)[1]
    rows = {}
    for line in table.splitlines():
        m = re.match(r"\| `cosim (\w+)([^`]*)` \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def test_the_readme_command_table_matches_the_parser():
    rows = _readme_rows()
    assert set(rows) == set(COMMANDS)
    for name, usage in rows.items():
        known = {s for a in COMMANDS[name]._actions for s in a.option_strings}
        for flag in re.findall(r"--[a-z][a-z-]*", usage):
            assert flag in known, (name, flag)
