"""Live progress: the status of a running simpleFoam read from its log, shown in place on a terminal and as
throttled plain lines elsewhere (CI logs)."""

from __future__ import annotations

import io

from cosim.foam.results import log_progress
from cosim.progress import Reporter

LOG = """Time = 11

smoothSolver:  Solving for Ux, Initial residual = 0.0125, Final residual = 3.3e-04, No Iterations 2
smoothSolver:  Solving for Uy, Initial residual = 0.031, Final residual = 9.1e-04, No Iterations 2
GAMG:  Solving for p, Initial residual = 0.2, Final residual = 0.009, No Iterations 4
GAMG:  Solving for p, Initial residual = 0.05, Final residual = 0.002, No Iterations 4

Time = 12

smoothSolver:  Solving for Ux, Initial residual = 0.0111, Final residual = 3.1e-04, No Iterations 2
GAMG:  Solving for p, Initial residual = 0.17, Final residual = 0.008, No Iterations 4
GAMG:  Solving for p, Initial residual = 0.04, Final residual = 0.001, No Iterations 4
"""


def test_log_progress_reads_the_last_iteration_and_its_first_residuals(tmp_path):
    log = tmp_path / "log.simpleFoam"
    log.write_text("header\n" * 5000 + LOG)  # only the tail is read
    it, res = log_progress(log)
    assert it == 12
    assert res == {"Ux": 0.0111, "p": 0.17}  # the first p solve of the iteration, not the corrector's
    log.write_text("Create time\n")
    assert log_progress(log) == (0, {})


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_status_is_rewritten_in_place_on_a_terminal_and_cleared_by_the_next_line():
    out = _Tty()
    rep = Reporter(out)
    rep.status("iteration 1")
    rep.status("iteration 2")
    rep.line("done")
    text = out.getvalue()
    assert text.count("\r\033[K") == 3 and "iteration 2" in text
    assert text.rstrip().endswith("done")


def test_status_off_a_terminal_is_a_plain_line_at_most_every_30_s(monkeypatch):
    out = io.StringIO()
    rep = Reporter(out)
    clock = [1000.0]
    monkeypatch.setattr("cosim.progress.time.monotonic", lambda: clock[0])
    for k in range(10):
        rep.status(f"iteration {k}")
        clock[0] += 5.0
    lines = out.getvalue().splitlines()
    assert [ln.split("] ")[1] for ln in lines] == ["iteration 0", "iteration 6"]
    assert "\r" not in out.getvalue()
    quiet = io.StringIO()
    Reporter(quiet, quiet=True).status("x")
    assert quiet.getvalue() == ""


def test_verbose_adds_detail_lines_and_quiet_removes_them():
    for verbose, quiet, shown in ((True, False, True), (False, False, False), (True, True, False)):
        out = io.StringIO()
        Reporter(out, verbose=verbose, quiet=quiet).detail("judge: default: accept")
        assert ("judge: default: accept" in out.getvalue()) is shown
