"""The commands the README and the docs show exist as written: examples that cannot rot.

Every `cosim ...` command (inline or in a shell block) names a real subcommand and only options that its
``--help`` lists; every `python scripts/X.py ...` names a script that exists and options its ``--help``
lists. Only what the commands are is checked here, not what they compute (the tests of each part do that).
"""

from __future__ import annotations

import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

from cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_INLINE = re.compile(r"`((?:\.venv/bin/)?(?:cosim|python) [^`]+)`")
_FENCE = re.compile(r"```(?:bash|sh|console)?\n(.*?)```", re.S)


def _commands() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        lines = [m.group(1) for m in _INLINE.finditer(text)]
        for block in _FENCE.findall(text):
            lines += [ln.strip() for ln in block.splitlines()]
        for line in lines:
            for part in re.split(r"&&|\|\||;|\|(?= )", line):
                cmd = part.strip()
                cmd = re.sub(r"^(?:[A-Z_]+=\S+\s+)+", "", cmd)  # environment assignments
                cmd = re.sub(r"^\.venv/bin/", "", cmd)
                if re.match(r"(cosim|python) ", cmd) and (cmd.startswith("cosim ") or "scripts/" in cmd
                                                          or "tests/stokes_reference.py" in cmd):
                    found.append((doc.name, cmd))
    return sorted(set(found))


COMMANDS = _commands()


def _options(cmd: str) -> list[str]:
    return sorted({o.split("=", 1)[0] for o in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*(?:=\S+)?", cmd)})


@cache
def _cosim_help(sub: str) -> str:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        main([sub, "--help"] if sub else ["--help"])
    return buf.getvalue()


@cache
def _script_help(script: str) -> str:
    done = subprocess.run([sys.executable, str(ROOT / script), "--help"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert done.returncode == 0, f"{script} --help failed: {done.stderr[-500:]}"
    return done.stdout


def test_the_docs_show_commands():
    assert sum(c.startswith("cosim ") for _, c in COMMANDS) >= 10
    assert sum("scripts/" in c for _, c in COMMANDS) >= 10


@pytest.mark.parametrize("doc, cmd", [c for c in COMMANDS if c[1].startswith("cosim ")])
def test_cosim_commands_exist_with_their_options(doc, cmd):
    words = cmd.split()
    sub = words[1] if len(words) > 1 and not words[1].startswith("-") else ""
    help_text = _cosim_help(sub)
    for opt in _options(cmd):
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", help_text), f"{doc}: `{cmd}`: no {opt}"


@pytest.mark.parametrize("doc, cmd", [c for c in COMMANDS if c[1].startswith("python ")])
def test_script_commands_exist_with_their_options(doc, cmd):
    script = next(w for w in cmd.split()[1:] if w.endswith(".py"))
    assert (ROOT / script).is_file(), f"{doc}: `{cmd}`: {script} does not exist"
    help_text = _script_help(script) if _options(cmd) else ""
    for opt in _options(cmd):
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", help_text), f"{doc}: `{cmd}`: no {opt}"
