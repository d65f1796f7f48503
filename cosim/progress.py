"""Progress reporting: a tqdm bar over stages on a terminal, plain timestamped lines otherwise."""

from __future__ import annotations

import math
import shutil
import sys
import time
from typing import TextIO

__all__ = ["Reporter"]


class Reporter:
    """Reports stages, coupling iterations and solver milestones to stderr."""

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False, verbose: bool = False,
                 bar: bool | None = None):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.tty = self.stream.isatty() if bar is None else bar
        self.use_bar = self.tty and not quiet
        self._bar = None
        self._t0 = time.monotonic()
        self._status_shown = False  # a transient status line is on the terminal (cleared by the next line)
        self._last_status = -math.inf
        #: when not on a terminal, a status line is printed at most this often (CI logs stay short)
        self.status_every_s = 30.0

    def start(self, total: int, label: str) -> None:
        if self.use_bar:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="stage", file=self.stream, leave=True)
        else:
            self.line(f"{label}: {total} stage(s)")

    def line(self, text: str) -> None:
        if self.quiet:
            return
        self._clear_status()
        stamp = f"[{time.monotonic() - self._t0:7.1f}s]"
        if self._bar is not None:
            self._bar.write(f"{stamp} {text}", file=self.stream)
        else:
            print(f"{stamp} {text}", file=self.stream, flush=True)

    def status(self, text: str) -> None:
        """Live progress of a long step (a running solver): on a terminal it replaces the previous status (the
        stage bar's postfix, or a line rewritten in place); otherwise a plain line at most every
        ``status_every_s`` seconds."""
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=True)
        elif self.tty:
            width = shutil.get_terminal_size((120, 24)).columns - 1
            self.stream.write("\r\033[K" + text[:width])
            self.stream.flush()
            self._status_shown = True
        elif time.monotonic() - self._last_status >= self.status_every_s:
            self._last_status = time.monotonic()
            self.line(text)

    def _clear_status(self) -> None:
        if self._status_shown:
            self.stream.write("\r\033[K")
            self._status_shown = False

    def detail(self, text: str) -> None:
        """A line shown only with --verbose (every solver run, the settling judge's verdicts)."""
        if self.verbose:
            self.line(text)

    def advance(self, text: str = "") -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text)
            self._bar.update(1)
        elif text:
            self.line(text)

    def close(self) -> None:
        self._clear_status()
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __call__(self, text: str) -> None:
        self.line(text)
