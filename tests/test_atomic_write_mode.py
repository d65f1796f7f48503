"""Files written atomically get the mode a plain open() gives (0666 minus the umask), not mkstemp's 0600."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import cosim
from cosim.casedir import atomic_write_bytes, atomic_write_text

REPO = Path(cosim.__file__).resolve().parents[1]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_atomic_write_matches_a_plain_open(tmp_path):
    plain = tmp_path / "plain.vtu"
    plain.write_bytes(b"vtu")
    atomic_write_text(tmp_path / "results.json", "{}")
    assert _mode(tmp_path / "results.json") == _mode(plain)
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_rewritten_file_gets_the_same_mode(tmp_path):
    f = tmp_path / "status.json"
    f.write_text("old")
    f.chmod(0o600)  # as versions that wrote with mkstemp alone left it
    atomic_write_bytes(f, b"new")
    plain = tmp_path / "plain"
    plain.write_text("")
    assert f.read_bytes() == b"new" and _mode(f) == _mode(plain)


DRIVER = """
import json, os, sys
os.umask(int(sys.argv[2], 8))
from cosim.casedir import atomic_write_text
atomic_write_text(os.path.join(sys.argv[1], "results.json"), "{}")
with open(os.path.join(sys.argv[1], "plain"), "w"):
    pass
print(json.dumps(oct(os.umask(0))))
"""


def test_the_umask_of_the_process_is_honoured_and_left_alone(tmp_path):
    """Under umask 027 the result is 0640 like a plain file, and reading the umask did not change it."""
    for umask, expected in (("027", 0o640), ("022", 0o644), ("077", 0o600)):
        d = tmp_path / umask
        d.mkdir()
        out = subprocess.run([sys.executable, "-c", DRIVER, str(d), umask], capture_output=True, text=True,
                             env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=60, check=True).stdout
        assert json.loads(out) == oct(int(umask, 8))
        assert _mode(d / "results.json") == _mode(d / "plain") == expected
