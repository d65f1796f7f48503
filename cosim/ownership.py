"""What cosim may touch on disk: directories it created carry a marker, and only those are ever emptied.

Every directory the framework creates for a user (a run's ``--out``, a flow case's ``--case``, a sweep's
or an accuracy study's output) gets the marker file ``.cosim`` written first. ``claim`` refuses an
existing non-empty directory without it, ``--fresh`` empties only a marked directory reached without a
symlink, and never the current directory, one of its parents, the home directory or ``/``. ``OutputLock``
keeps a second process out of a directory while a run writes it (``fcntl.flock``, released by the kernel
when the holder dies, so a stale lock never blocks).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path

from .casedir import OutputWriteError, atomic_write_text
from .errors import SceneError

__all__ = [
    "MARKER",
    "OutputLock",
    "check_output_path",
    "claim",
    "is_owned",
    "mark",
    "owner_kind",
    "remove_entry",
]

MARKER = ".cosim"
_LOCK = ".cosim.lock"
# Characters an OpenFOAM case path cannot hold (its dictionaries and #include/#calc parse them) or a shell
# script of the case would need quoted: whitespace, quotes, ';', '#', '$', and control characters.
_FORBIDDEN = set(" \t\n\r\v\f'\"`;#$\\{}")


def owner_kind(path: Path) -> str | None:
    """The kind recorded in ``path``'s marker ("run", "fluid-case", ...), or None when it carries none.

    Run directories of earlier versions (a ``run.json`` naming a scene, no marker) count as kind "run".
    """
    path = Path(path)
    for name, key in ((MARKER, "kind"), ("run.json", "scene")):
        f = path / name
        if f.is_symlink() or not f.is_file():
            continue
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and isinstance(data.get(key), str):
            return data[key] if name == MARKER else "run"
    return None


def is_owned(path: Path, kind: str | None = None) -> bool:
    """True when ``path`` is a real directory (no symlink) marked by cosim (of ``kind`` when given)."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    found = owner_kind(path)
    return found is not None and (kind is None or found == kind)


def mark(path: Path, kind: str) -> None:
    """Write the marker of ``kind`` into the existing directory ``path`` (kept if it is already there).

    For a directory cosim has just created or found empty without ``claim`` (no lock is taken): the
    fluid cases a run makes inside its own output directory. OutputWriteError when it cannot be written.
    """
    _write_marker(Path(path), kind, {})


def _protected() -> list[Path]:
    """Directories never emptied: the current one and its parents, the home directory, the root."""
    cwd = Path.cwd().resolve()
    out = [cwd, *cwd.parents, Path("/")]
    home = os.environ.get("HOME")
    if home:
        out.append(Path(home).resolve())
    return out


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        p = p.parent
    return p


def check_output_path(path: Path, field: str, *, foam: bool = True) -> Path:
    """Check up front that ``path`` can hold an output directory; return it made absolute.

    Raises SceneError naming ``field`` and the reason (exit 2) before anything is written: a character
    OpenFOAM cannot take (when the directory will hold OpenFOAM cases, ``foam``; control characters always),
    a dangling symlink, a component that is a file, a place that is not writable.
    """
    path = Path(os.path.abspath(path))
    _check_length(path, field)
    bad = sorted({c for c in str(path) if (foam and c in _FORBIDDEN) or not c.isprintable()})
    if bad:
        shown = ", ".join(repr(c) for c in bad)
        raise SceneError(field, f"{_short(path)} contains {shown}; OpenFOAM case paths cannot hold "
                                "whitespace, quotes, ';', '#', '$', braces or control characters")
    if path.is_symlink() and not path.exists():
        raise SceneError(field, f"{_short(path)} is a dangling symlink (to {os.readlink(path)})")
    base = _nearest_existing(path)
    if not base.is_dir():
        where = "is" if base == path else f"lies under {_short(base)}, which is"
        raise SceneError(field, f"{_short(path)} {where} not a directory")
    real = base.resolve()
    if real == Path("/proc") or Path("/proc") in real.parents or real == Path("/sys") or Path("/sys") in real.parents:
        raise SceneError(field, f"{_short(path)} is inside a kernel file system ({real})")
    try:
        if os.statvfs(base).f_flag & os.ST_RDONLY:
            raise SceneError(field, f"{_short(path)} is on a read-only file system")
    except OSError:
        pass
    if not os.access(base, os.W_OK | os.X_OK):
        raise SceneError(field, f"{_short(path)} is not writable ({_short(base)}: permission denied)")
    try:  # root passes os.access everywhere: a real probe, a file of our own, removed at once
        fd, probe = tempfile.mkstemp(prefix=".cosim-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SceneError(field, f"{_short(path)} is not writable ({_short(base)}: {exc.strerror or exc})") from None
    return path


#: Longest output path, bytes: PATH_MAX (4096 on Linux, with its NUL) less room for the files cosim writes
#: inside it (stage directories, OpenFOAM cases and their logs).
MAX_PATH_BYTES = 4095 - 256
#: Longest path component, bytes (NAME_MAX of Linux file systems).
MAX_NAME_BYTES = 255


def _check_length(path: Path, field: str) -> None:
    """SceneError when ``path`` or one of its components is longer than the file system takes (ENAMETOOLONG),
    before anything is looked up or created."""
    size = len(os.fsencode(str(path)))
    if size > MAX_PATH_BYTES:
        raise SceneError(field, f"{_short(path)} is {size} bytes long; an output path may have at most "
                                f"{MAX_PATH_BYTES} (the system's limit is 4095, less room for the files inside)")
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > MAX_NAME_BYTES:
            raise SceneError(field, f"{_short(path)} has a component of {size} bytes ({_short(Path(part), 60)}); "
                                    f"a file name may have at most {MAX_NAME_BYTES}")


def claim(path: Path, kind: str, *, fresh: bool = False, field: str = "--out", meta: dict | None = None,
          foam: bool = True) -> OutputLock:
    """Take ``path`` as a directory of ``kind`` for this process; return its lock, held (release it when done).

    An existing directory is accepted when it is empty or carries a marker of the same kind; with
    ``fresh`` a marked directory is emptied first (under the lock). Everything else raises SceneError
    (exit 2) with nothing touched: a non-empty directory without the marker, one of another kind,
    ``fresh`` through a symlink or on a protected directory (the current one, a parent of it, home, ``/``),
    a directory another process holds.
    """
    path = check_output_path(path, field, foam=foam)
    existed = path.exists()
    if not existed:
        try:
            path.mkdir(parents=True)
        except FileExistsError:  # another process made it meanwhile: judged below, under the lock
            existed = True
        except OSError as exc:
            raise _output_error(exc, path) from None
    # the checks run under the lock (an flock writes nothing), so a second process never judges a directory
    # that the first is still filling; refused, nothing in it was touched
    lock = OutputLock(path, field).acquire(note=False)
    try:
        if existed:
            _check_claimable(path, kind, fresh, field)
        lock.note_pid()
        if fresh and owner_kind(path) is not None:
            _empty_marked(path, field)
        _write_marker(path, kind, meta or {})
    except BaseException:
        lock.release()
        raise
    return lock


def _check_claimable(path: Path, kind: str, fresh: bool, field: str) -> None:
    """SceneError unless the existing ``path`` is empty or marked as ``kind`` (and, for ``fresh``, deletable)."""
    found = owner_kind(path)
    empty = not any(c.name != _LOCK for c in path.iterdir())
    if not empty and found is None:
        raise SceneError(field, f"{_short(path)} is not empty and was not created by cosim; nothing was "
                                "touched (choose a new or empty directory)")
    if found is not None and found != kind:
        raise SceneError(field, f"{_short(path)} is a cosim {found} directory, not a {kind} directory")
    if fresh and not empty:
        _check_deletable(path, field)


def _check_deletable(path: Path, field: str) -> None:
    if path.is_symlink():
        raise SceneError(field, f"{_short(path)} is a symlink (to {os.readlink(path)}); --fresh deletes only a "
                                "directory given by its own path")
    if path.resolve() in _protected():
        raise SceneError(field, f"refusing to delete {_short(path)}: it is the current directory, one of its "
                                "parents, the home directory or /")
    if not is_owned(path):
        raise SceneError(field, f"{_short(path)} is not a cosim directory; --fresh deletes nothing else")


def _empty_marked(path: Path, field: str) -> None:
    _check_deletable(path, field)
    for child in path.iterdir():
        if child.name == _LOCK:
            continue
        try:
            remove_entry(child)
        except OSError as exc:
            raise _output_error(exc, child) from None


def remove_entry(path: Path) -> None:
    """Delete one entry of a directory cosim owns: a real directory with its tree, anything else (a file, a
    symlink, even one to a directory) by unlinking it, so a user's link is never followed into a delete."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _write_marker(path: Path, kind: str, meta: dict) -> None:
    from . import __version__

    f = path / MARKER
    if is_owned(path, kind) and f.is_file():
        return
    data = {"kind": kind, "created_by": f"cosim {__version__}", **meta}
    # atomically: a second process looking in meanwhile must never read a half-written marker (it would take
    # the directory for someone else's)
    atomic_write_text(f, json.dumps(data, indent=2) + "\n")


class OutputLock:
    """An exclusive lock on an output directory for one process (``with OutputLock(out, field): ...``).

    The directory itself is locked (``flock`` on its descriptor), so emptying it with ``--fresh`` keeps
    the lock; the holder's pid is written to ``.cosim.lock`` for the message a second process prints.
    """

    def __init__(self, path: Path, field: str = "--out"):
        self.path = Path(path)
        self.field = field
        self._fd: int | None = None
        self._noted = False  # .cosim.lock written by this lock (only then is it removed on release)

    def acquire(self, *, note: bool = True) -> OutputLock:
        """Take the lock (SceneError naming the holder when another process has it); ``note``: also write
        this process's pid into ``.cosim.lock`` (``note_pid`` does it later)."""
        fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise
            raise SceneError(self.field, f"{_short(self.path)} is in use by pid {self._holder()}; wait for "
                                         "that run to end or choose another directory") from None
        self._fd = fd
        if note:
            self.note_pid()
        return self

    def note_pid(self) -> None:
        """This process's pid in ``.cosim.lock``, for the message a second process prints."""
        try:
            (self.path / _LOCK).write_text(f"{os.getpid()}\n", encoding="utf-8")
            self._noted = True
        except OSError:
            pass  # the lock holds without the pid note

    def _holder(self) -> str:
        try:
            return (self.path / _LOCK).read_text(encoding="utf-8").strip() or "?"
        except OSError:
            return "?"

    def release(self) -> None:
        if self._fd is None:
            return
        if self._noted:
            try:
                (self.path / _LOCK).unlink(missing_ok=True)
            except OSError:
                pass
            self._noted = False
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __del__(self) -> None:  # a lock dropped without release() must not outlive its owner object
        try:
            self.release()
        except Exception:
            pass

    def __enter__(self) -> OutputLock:
        return self.acquire() if self._fd is None else self

    def __exit__(self, *exc) -> None:
        self.release()


def _output_error(exc: OSError, path: Path) -> OutputWriteError:
    return OutputWriteError(f"cannot write {path}: {exc.strerror or exc}")


def _short(path: Path, limit: int = 200) -> str:
    """``path`` for a message: on one line (control characters escaped), cut to ``limit`` characters."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(path))
    return text if len(text) <= limit else text[: limit - 3] + "..."
