"""Finding OpenFOAM and running its applications: the one subprocess helper of the fluid side."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import FoamNotFoundError, SolverError

__all__ = ["FoamInstall", "find_openfoam", "run_app", "log_tail"]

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
        """The environment every OpenFOAM application needs (WM_PROJECT_DIR set, apps on PATH)."""
        env = dict(os.environ)
        env["WM_PROJECT_DIR"] = str(self.project_dir)
        env["PATH"] = f"{self.bin_dir}{os.pathsep}{env.get('PATH', '')}"
        # one job at a time on a shared machine: no hidden threading in MPI/BLAS helpers
        env.setdefault("OMP_NUM_THREADS", "1")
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


_CACHE: dict[str, FoamInstall] = {}


def find_openfoam() -> FoamInstall:
    """Locate OpenFOAM: ``$WM_PROJECT_DIR`` if set, else the Debian layout; FoamNotFoundError otherwise."""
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


def run_app(
    app: str,
    *,
    case: str | Path,
    args: Sequence[str] = (),
    log_name: str | None = None,
    timeout_s: float,
    env: Mapping[str, str] | None = None,
) -> Path:
    """Run an OpenFOAM application in ``case`` (cwd), logging to ``case/log.<app>``; return the log path.

    Raises SolverError (with the log path and its tail) on a non-zero exit or after ``timeout_s``
    seconds, in which case the whole process group is killed.
    """
    install = find_openfoam()
    case = Path(case)
    log = case / (log_name or f"log.{app}")
    cmd = [app, *map(str, args)]
    with open(log, "w", encoding="utf-8") as out:
        proc = subprocess.Popen(
            cmd,
            cwd=case,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**install.env(env), "PWD": str(case.resolve())},
            start_new_session=True,
        )
        try:
            rc = proc.wait(timeout=timeout_s)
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
