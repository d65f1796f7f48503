"""Progress reporting: a tqdm bar over stages on a terminal, plain timestamped lines otherwise."""

from __future__ import annotations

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
        self.use_bar = (self.stream.isatty() if bar is None else bar) and not quiet
        self._bar = None
        self._t0 = time.monotonic()

    def start(self, total: int, label: str) -> None:
        if self.use_bar:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="stage", file=self.stream, leave=True)
        else:
            self.line(f"{label}: {total} stage(s)")

    def line(self, text: str) -> None:
        if self.quiet:
            return
        stamp = f"[{time.monotonic() - self._t0:7.1f}s]"
        if self._bar is not None:
            self._bar.write(f"{stamp} {text}", file=self.stream)
        else:
            print(f"{stamp} {text}", file=self.stream, flush=True)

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
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __call__(self, text: str) -> None:
        self.line(text)
