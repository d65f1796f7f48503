"""Finding OpenFOAM and running its applications: the one subprocess helper of the fluid side."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import FoamNotFoundError, SolverError

__all__ = ["FoamInstall", "find_openfoam", "forget_openfoam", "run_app", "start_app", "log_tail", "MALLOC_TUNABLES"]

# Debian/Ubuntu package layout (apt-get install openfoam): etc/ lives here.
_DEBIAN_PROJECT_DIR = Path("/usr/share/openfoam")
_REQUIRED_APPS = ("blockMesh", "extrudeMesh", "checkMesh", "simpleFoam")


@dataclass(frozen=True)
class FoamInstall:
    """A usable OpenFOAM installation: project directory (WM_PROJECT_DIR), version, application folder."""

    project_dir: Path
    version: str
    bin_dir: Path

    def env(self, extra: Mapping[str, str] | None = None) -> dict[str, str]:
        """The environment every OpenFOAM application needs (WM_PROJECT_DIR set, apps on PATH), with glibc's
        allocator kept from returning memory to the kernel (``MALLOC_TUNABLES``) unless the caller set it."""
        env = dict(os.environ)
        env["WM_PROJECT_DIR"] = str(self.project_dir)
        env["PATH"] = f"{self.bin_dir}{os.pathsep}{env.get('PATH', '')}"
        # one job at a time on a shared machine: no hidden threading in MPI/BLAS helpers
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("GLIBC_TUNABLES", MALLOC_TUNABLES)
        if extra:
            env.update(extra)
        return env


def _version_of(project_dir: Path) -> str:
    """Read the version from etc/bashrc (``WM_PROJECT_VERSION=v1912``) or the folder name."""
    bashrc = project_dir / "etc" / "bashrc"
    try:
        m = re.search(r"WM_PROJECT_VERSION=(\S+)", bashrc.read_text(errors="replace"))
        if m:
            return m.group(1).strip("'\"")
    except OSError:
        pass
    m = re.search(r"v?\d{3,4}", project_dir.name)
    return m.group(0) if m else "unknown"


#: glibc's allocator for OpenFOAM's processes. By default every temporary field above 128 kB (a tensor field of
#: the medium wedge's 3744 cells is 270 kB) is a fresh mmap, unmapped when freed, so each SIMPLE iteration
#: faults in and zeroes its temporaries again: 0.8 s of system time in 100 medium iterations, 15-25% of the
#: wall time. With a fixed high mmap threshold they come from the heap and are reused; the answers are the
#: same bit for bit (the written fields compared with diff), the applications' peak memory a few MB higher.
MALLOC_TUNABLES = ("glibc.malloc.mmap_threshold=268435456:glibc.malloc.trim_threshold=536870912:"
                   "glibc.malloc.top_pad=67108864")

_CACHE: dict[str, FoamInstall] = {}


def forget_openfoam() -> None:
    """Forget the installs ``find_openfoam`` found, so that the next call looks again (PATH or
    WM_PROJECT_DIR changed)."""
    _CACHE.clear()


def find_openfoam() -> FoamInstall:
    """Locate OpenFOAM: ``$WM_PROJECT_DIR`` if set, else the Debian layout; FoamNotFoundError otherwise.
    The answer is cached per ``$WM_PROJECT_DIR`` (``forget_openfoam`` clears it)."""
    env_dir = os.environ.get("WM_PROJECT_DIR")
    key = env_dir or ""
    if key in _CACHE:
        return _CACHE[key]
    candidates = [Path(env_dir)] if env_dir else [_DEBIAN_PROJECT_DIR]
    project_dir = next((c for c in candidates if (c / "etc" / "controlDict").is_file()), None)
    if project_dir is None:
        where = f"WM_PROJECT_DIR={env_dir}" if env_dir else str(_DEBIAN_PROJECT_DIR)
        raise FoamNotFoundError(f"no OpenFOAM etc/controlDict under {where}")
    missing = [app for app in _REQUIRED_APPS if shutil.which(app) is None]
    if missing:
        raise FoamNotFoundError(f"applications not on PATH: {', '.join(missing)}")
    bin_dir = Path(shutil.which("simpleFoam") or "").resolve().parent
    install = FoamInstall(project_dir=project_dir, version=_version_of(project_dir), bin_dir=bin_dir)
    _CACHE[key] = install
    return install


def log_tail(path: str | Path, lines: int = 25) -> str:
    """The last ``lines`` lines of a log file ('' if it does not exist)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.rstrip().splitlines()[-lines:])


# prctl(2) option: the signal the kernel sends a process when the thread that forked it exits.
_PR_SET_PDEATHSIG = 1


def _load_prctl():
    """libc's prctl, resolved once in the parent (the child after fork only calls it), or None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        # the C library already loaded into this process (find_library would start /sbin/ldconfig)
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()


def _die_with_parent(parent_pid: int):
    """A ``preexec_fn`` that makes the child (an OpenFOAM application, or mpirun) get SIGKILL when cosim dies.

    Without it, SIGKILL of cosim left simpleFoam running (it has its own session, so it is reparented to
    init) and a ``--resume`` then had two writers in the case. Runs in the child between fork and exec,
    and survives the exec. If cosim already died after the fork, the child's parent is no longer
    ``parent_pid`` and it stops before the exec. Returns None where prctl is not available (not Linux).
    """
    if _PRCTL is None:
        return None

    def preexec() -> None:
        if _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != parent_pid:
            os._exit(255)

    return preexec


def run_app(
    app: str,
    *,
    case: str | Path,
    args: Sequence[str] = (),
    log_name: str | None = None,
    timeout_s: float,
    env: Mapping[str, str] | None = None,
    watch: Callable[[Path], object] | None = None,
    watch_every_s: float = 1.0,
) -> Path:
    """Run an OpenFOAM application in ``case`` (cwd), logging to ``case/log.<app>``; return the log path.

    Raises SolverError (with the log path and its tail) on a non-zero exit or after ``timeout_s``
    seconds, in which case the whole process group is killed. ``watch(log)`` is called about every
    ``watch_every_s`` seconds while the application runs, for live progress only: what it returns is ignored,
    so nothing a run computes depends on when it is called (an exception in it is ignored too).

    The application runs in a session of its own (so a timeout or Ctrl-C kills its whole group, mpirun's
    ranks included) and gets SIGKILL when cosim dies, SIGKILL of cosim included (Linux PR_SET_PDEATHSIG).
    The kernel sends that signal when the *thread* that started the child exits, not the process: the
    child is started and waited for in this one call, so the calling thread outlives it whenever cosim
    itself does. For ``mpirun`` this protects the mpirun process; its ranks are mpirun's children (see
    ``FluidSolver._run_simplefoam``).
    """
    case = Path(case)
    log = case / (log_name or f"log.{app}")
    cmd = [app, *map(str, args)]
    with open(log, "w", encoding="utf-8") as out:
        proc = start_app(cmd, case=case, out=out, env=env)
        try:
            rc = _wait(proc, timeout_s, log, watch, watch_every_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            raise SolverError(
                f"{app} timed out after {timeout_s:g} s in {case}", log=str(log), tail=log_tail(log)
            ) from None
        except BaseException:
            _kill_group(proc)
            raise
    if rc != 0:
        raise SolverError(f"{' '.join(cmd)} failed with exit code {rc} in {case}", log=str(log), tail=log_tail(log),
                          returncode=rc)
    return log


def start_app(cmd: Sequence[str], *, case: Path, out, env: Mapping[str, str] | None = None) -> subprocess.Popen:
    """Start an OpenFOAM command in ``case`` with its output to the open file ``out``: in a session of its own,
    with SIGKILL when cosim dies (``run_app``'s notes; a live run, cosim.foam.live, keeps it running)."""
    return subprocess.Popen(
        list(cmd),
        cwd=case,
        stdout=out,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env={**find_openfoam().env(env), "PWD": str(Path(case).resolve())},
        start_new_session=True,
        preexec_fn=_die_with_parent(os.getpid()),
    )


def _wait(proc: subprocess.Popen, timeout_s: float, log: Path, watch, every: float) -> int:
    """The exit status of ``proc``, calling ``watch(log)`` every ``every`` seconds meanwhile;
    TimeoutExpired (the group signalled already) after ``timeout_s``.

    The calling thread blocks in waitpid, so the status is seen the moment the application exits
    (``Popen.wait(timeout)`` polls with sleeps of up to 50 ms: about 25 ms lost per application, four
    applications per coupling iteration). A guard thread enforces the timeout (SIGTERM to the group,
    SIGKILL 5 s later) and calls ``watch``.
    """
    done, expired = threading.Event(), threading.Event()
    deadline = time.monotonic() + timeout_s

    def guard() -> None:
        while True:
            left = deadline - time.monotonic()
            if done.wait(max(0.0, min(every, left) if watch is not None else left)):
                return
            if time.monotonic() >= deadline:
                expired.set()
                for sig in (signal.SIGTERM, signal.SIGKILL):
                    try:
                        os.killpg(proc.pid, sig)
                    except ProcessLookupError:
                        return
                    if done.wait(5.0):
                        return
                return
            try:
                watch(log)
            except Exception:  # progress display never costs the run
                pass

    thread = threading.Thread(target=guard, name=f"cosim-guard-{proc.pid}", daemon=True)
    thread.start()
    try:
        rc = proc.wait()
    finally:
        done.set()
        thread.join()
    if expired.is_set():
        raise subprocess.TimeoutExpired(proc.args, timeout_s)
    return rc


def _kill_group(proc: subprocess.Popen) -> None:
    """Terminate the process group of ``proc`` (SIGTERM, then SIGKILL) and reap it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=5)
            return
        except subprocess.TimeoutExpired:
            continue
