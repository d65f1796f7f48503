"""The tests' view of processes (Linux /proc): which applications a test started, and whether they ended.

Only processes whose working directory lies inside a test's own directory are ever listed, so a test can
signal them without touching anything else on the machine.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def our_processes(name: str, root: Path) -> list[int]:
    """PIDs of processes called ``name`` whose working directory is inside ``root``."""
    root = root.resolve()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv0 = (entry / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            cwd = Path(os.readlink(entry / "cwd"))
        except OSError:
            continue
        if Path(argv0).name == name and (cwd == root or root in cwd.parents):
            pids.append(int(entry.name))
    return pids


def alive(pid: int) -> bool:
    """True while ``pid`` exists and has not exited (a zombie waiting for its reaper counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def still_alive(pids: list[int], timeout_s: float) -> list[int]:
    """The ``pids`` still alive after waiting up to ``timeout_s`` seconds for them to end."""
    deadline = time.monotonic() + timeout_s
    while (left := [p for p in pids if alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left
