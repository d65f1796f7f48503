"""A simpleFoam that stays running between the flow solves of a coupling loop, its mesh moved in place.

A coupling loop's flow solves differ only in the gel's shape, and on a fixed block topology the mesh of
each shape has the same points in the same order (cosim.foam.mesh). Instead of a new simpleFoam for every
iterate (a case written, a process started, its fields read and written again), one simpleFoam runs on:
cosim meshes the next shape with blockMesh and extrudeMesh in a scratch case and the running solver moves
its mesh to those points (``fvMesh::movePoints``), keeping its flow fields as the warm start.

cosim talks to the run through the function object ``cosimExchange`` (cosim/foam/native_src/cosimExchange.C,
built by ``cosim.foam.native``). Every ``HOLD_EVERY`` iterations, and after every write cosim asked for,
the run holds at the start of the next iteration until cosim answers that iteration: go on, write the next
iteration, move the mesh, or end. cosim judges the monitors at the holds only, so where a solve ends is
fixed by the monitors, not by when cosim looks: a live run is repeatable.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import numpy as np

from ..errors import SolverError
from .run import _kill_group, log_tail, start_app

__all__ = ["HOLD_EVERY", "LIVE_EXCHANGE", "REPLIES", "LiveRun", "exchange_entry", "write_points"]

#: iterations between two holds: the judge looks every HOLD_EVERY iterations (half a settling window)
HOLD_EVERY = 10
#: seconds the run waits for an answer at a hold before it ends with an error (cosim died or hung)
REPLY_TIMEOUT_S = 120.0
#: how often cosim looks for a hold: first after _POLL_S, then 1.5 times later each time up to _POLL_MAX_S. A hold
#: comes every HOLD_EVERY iterations (0.1-0.5 s on the medium mesh), so the wait costs at most 5 ms a hold
#: where a fixed 0.5 ms poll kept a Python process busy beside simpleFoam (3-5 s of CPU in a 20 s solve).
_POLL_S, _POLL_MAX_S = 0.0005, 0.005
#: the case's system/<this>: the exchange's ``functions`` entry, which the template's controlDict includes if present
LIVE_EXCHANGE = "liveExchange"
#: where a live case keeps cosim's replies (relative to the case), for its Allrun to replay the run
REPLIES = "Allrun.d/live/replies"


def exchange_entry(library: Path, directory: str = "_live", *, replies: str | None = None) -> dict:
    """The ``functions`` entry of the exchange function object (system/LIVE_EXCHANGE); ``replies``: a file of
    the replies cosim gave (relative to the case), which the run then gives itself (a replay by hand)."""
    entry = {"type": "cosimExchange", "libs": (f'"{library}"',), "directory": f'"{directory}"',
             "holdEvery": HOLD_EVERY, "timeout": REPLY_TIMEOUT_S}
    if replies is not None:
        entry["replies"] = f'"{replies}"'
    return entry


def write_points(points: np.ndarray, path: Path) -> Path:
    """All mesh points as the plain OpenFOAM list the exchange reads (full precision), written atomically."""
    tmp = path.with_name(path.name + ".tmp")
    body = "\n".join(f"({x:.17g} {y:.17g} {z:.17g})" for x, y, z in np.asarray(points, dtype=float))
    tmp.write_text(f"{len(points)}\n(\n{body}\n)\n")
    os.replace(tmp, path)
    return path


class LiveRun:
    """One running simpleFoam in ``case`` with the exchange function object (its files in ``case/_live``).

    ``hold()`` waits for the run to hold and returns the iteration it holds at; ``answer(text)`` answers
    that hold, and every answer but ``go`` is also appended to ``replies`` ("<iteration> <answer>" lines), from
    which the exchange can replay the run without cosim. A run that exits or stops answering raises
    SolverError naming its log.
    """

    def __init__(self, case: Path, *, timeout_s: float, directory: str = "_live", replies: Path | None = None):
        self.case = Path(case)
        self.replies = replies
        self.dir = self.case / directory
        self.log = self.case / "log.simpleFoam"
        self.timeout_s = float(timeout_s)
        self.at: int | None = None  # the iteration the run holds at (None: running)
        self._announced: tuple[int, int] | None = None  # the hold file answered last (inode, mtime)
        self._proc: subprocess.Popen | None = None
        self._log_file = None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> None:
        self.dir.mkdir(exist_ok=True)
        for old in self.dir.glob("hold*"):
            old.unlink()
        for old in self.dir.glob("reply*"):
            old.unlink()
        self._log_file = open(self.log, "w", encoding="utf-8")
        self._proc = start_app(["simpleFoam"], case=self.case, out=self._log_file)
        self.at, self._announced = None, None

    def hold(self) -> int:
        """Wait until the run holds at a new iteration; that iteration."""
        i = self.next_hold(time.monotonic() + self.timeout_s)
        if i is None:
            raise self._failed("ended before it held")
        return i

    def next_hold(self, deadline: float, *, what: str = "did not hold") -> int | None:
        """Wait until the run holds at a new iteration (that iteration) or exits (None; ``returncode`` says
        how). Past ``deadline`` (``time.monotonic()``) the run is killed and SolverError names ``what``."""
        path = self.dir / "hold"
        delay = _POLL_S
        while True:
            try:
                st = os.stat(path)
                i = int(path.read_text())
            except (OSError, ValueError):
                i = None
            # a new announcement is a new file (the exchange renames it into place), also for the iteration
            # held before: at its end a run executes its function objects once more at its last iteration
            if i is not None and (st.st_ino, st.st_mtime_ns) != self._announced \
                    and not (self.dir / f"reply.{i}").exists():
                self.at, self._announced = i, (st.st_ino, st.st_mtime_ns)
                return i
            if self._proc is None or self._proc.poll() is not None:
                self.at = None
                return None
            if time.monotonic() > deadline:
                self.kill()
                raise SolverError(f"the simpleFoam in {self.case} {what} within {self.timeout_s:g} s",
                                  log=str(self.log), tail=log_tail(self.log))
            time.sleep(delay)
            delay = min(1.5 * delay, _POLL_MAX_S)

    @property
    def returncode(self) -> int | None:
        """The run's exit status once it has exited (None while it runs or before it started)."""
        return None if self._proc is None else self._proc.poll()

    def answer(self, text: str) -> None:
        """Answer the hold the run is at (``go``, ``write``, ``move <file>``, ``end``)."""
        if self.at is None:
            raise RuntimeError("the live run does not hold")
        if self.replies is not None and text != "go":
            with open(self.replies, "a", encoding="utf-8") as fh:
                fh.write(f"{self.at} {text}\n")
        tmp = self.dir / f"reply.{self.at}.tmp"
        tmp.write_text(text + "\n")
        os.replace(tmp, self.dir / f"reply.{self.at}")

    def end(self) -> None:
        """End the run at its hold (it writes the next iteration and exits); kill it if it does not."""
        if not self.running:
            self._close()
            return
        try:
            if self.at is not None:
                self.answer("end")
                self._proc.wait(timeout=max(30.0, self.timeout_s))
        except subprocess.TimeoutExpired:
            pass
        finally:
            self.kill()

    def kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            _kill_group(self._proc)
        self._close()

    def _close(self) -> None:
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        self.at = None

    def _failed(self, what: str) -> SolverError:
        rc = None if self._proc is None else self._proc.poll()
        self._close()
        return SolverError(f"the live simpleFoam in {self.case} {what} (exit code {rc})", log=str(self.log),
                           tail=log_tail(self.log), returncode=rc)
