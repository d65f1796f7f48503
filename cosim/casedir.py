"""Resumable output directories: atomic writes, per-stage status files with input hashes.

Layout of an output directory::

    OUT/run.json              owner (scene name), resolved-scene digest, status
    OUT/scene.toml            the resolved scene (defaults filled in)
    OUT/results.json, .csv    the study's results (rewritten after every stage)
    OUT/stage-01-pH4.15/      one directory per stage
        status.json           {"key": <hash of the stage's inputs>, "status": "running" | "done", "results": {...}}
        solid_state.pkl       the gel state after the stage (continuation for the next stage)
        fluid-nofsi/, fluid-fsi/   OpenFOAM cases (only when the plan runs the flow)

A stage is reused by ``--resume`` only when its status is "done", its key matches the inputs of this run
and its files read back intact; anything else is rerun. Every file is written to a temporary name,
flushed, fsynced and renamed, so a killed run never leaves a half-written status or result.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .errors import CosimError, SceneError

__all__ = [
    "atomic_write_text",
    "atomic_write_bytes",
    "prepare_output",
    "stage_dir_name",
    "stage_key",
    "read_status",
    "write_status",
    "save_pickle",
    "load_pickle",
    "OutputWriteError",
]


class OutputWriteError(CosimError):
    """A result could not be written (full disk, permissions); earlier results are kept."""


def _read_umask() -> int:
    """The process umask, read without changing it (Linux /proc), else by the os.umask round trip.

    Read once, at import: the round trip sets the umask to 0 for a moment, for every thread of the process.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory, fsync, rename).

    The file gets the mode a plain ``open(path, "w")`` gives a new file, 0666 minus the umask, like the VTUs
    next to it (mkstemp alone makes 0600 files). A file rewritten gets that mode too, so results.json files
    that earlier versions left 0600 become readable again on the next write.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}; earlier results are kept") from exc


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def save_pickle(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def load_pickle(path: Path) -> Any:
    with open(path, "rb") as fh:
        return pickle.load(fh)


def stage_dir_name(index: int, pH: float) -> str:
    return f"stage-{index:02d}-pH{pH:.2f}"


def stage_key(*parts: Any) -> str:
    """Hash of a stage's inputs (resolved scene sections, pH, previous stage's key, code version)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def read_status(stage_dir: Path) -> dict | None:
    """The stage's status, or None when missing or unreadable (a truncated file counts as missing)."""
    try:
        data = json.loads((Path(stage_dir) / "status.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "key" in data and "status" in data else None


def write_status(stage_dir: Path, status: dict) -> None:
    atomic_write_text(Path(stage_dir) / "status.json", json.dumps(status, indent=2, allow_nan=False))


def prepare_output(out: Path, scene_name: str, scene_toml: str, *, fresh: bool) -> None:
    """Claim ``out`` for ``scene_name``: refuse a directory of another scene unless ``fresh``.

    Raises SceneError (bad input, exit 2) before anything is written when ``out`` belongs to another
    scene or is a non-empty directory the framework did not create.
    """
    out = Path(out)
    owner = out / "run.json"
    if out.exists() and not out.is_dir():
        raise SceneError("--out", f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        try:
            meta = json.loads(owner.read_text(encoding="utf-8"))
            name = meta.get("scene")
        except (OSError, ValueError, AttributeError):
            name = None
        if fresh:
            if name is None:
                raise SceneError(
                    "--out",
                    f"{out} is not empty and was not written by cosim; refusing to delete it even with --fresh",
                )
            shutil.rmtree(out)
        elif name is None:
            raise SceneError("--out", f"{out} is not empty and was not written by cosim; choose another --out")
        elif name != scene_name:
            raise SceneError(
                "--out",
                f"{out} belongs to scene '{name}', not '{scene_name}'; use --fresh to overwrite or another --out",
            )
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(owner, json.dumps({"scene": scene_name, "format": 1}, indent=2))
    atomic_write_text(out / "scene.toml", scene_toml)
