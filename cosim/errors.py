"""The exception family of the framework: every failure says what failed and where to look."""

from __future__ import annotations

import copyreg

__all__ = ["show", "CosimError", "SceneError", "MeshError", "ConvergenceError", "SolverError", "FoamNotFoundError"]


def show(value: object, limit: int = 200) -> str:
    """``repr(value)`` cut to ``limit`` characters, for messages that echo user input (50 MB stay one line)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 20]}... ({len(text)} characters)"


class CosimError(Exception):
    """Base class of all errors raised by the framework; ``log``: the solver log that tells more, if any.

    Every subclass crosses a process boundary intact (a sweep's worker, a Dask task): pickle rebuilds it
    from its message and attributes, not by calling its ``__init__`` again with the one message (which
    takes other arguments: the pool broke on a SceneError).
    """

    log: str | None = None

    def __reduce__(self):
        return copyreg.__newobj__, (type(self), *self.args), dict(self.__dict__)


class SceneError(CosimError, ValueError):
    """Bad input: a scene field or command-line argument. The message names the field."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


class MeshError(CosimError):
    """A mesh could not be built or failed its quality checks."""

    def __init__(self, message: str, log: str | None = None):
        self.log = log
        super().__init__(message + (f" (log: {log})" if log else ""))


class ConvergenceError(CosimError):
    """An iterative solver did not converge; carries the state it reached."""

    def __init__(self, message: str, *, reached: dict | None = None, log: str | None = None):
        self.reached = reached or {}
        self.log = log
        super().__init__(message + (f" (log: {log})" if log else ""))


class SolverError(CosimError):
    """An external solver (OpenFOAM application) failed, crashed or timed out."""

    def __init__(self, message: str, *, log: str | None = None, tail: str = "", returncode: int | None = None):
        self.log = log
        self.tail = tail
        #: the application's exit status (None: it did not exit on its own, e.g. a timeout)
        self.returncode = returncode
        #: the signal that ended it (a negative return code), else None
        self.signal = -returncode if returncode is not None and returncode < 0 else None
        text = message
        if log:
            text += f" (log: {log})"
        if tail:
            text += "\n--- last lines of the log ---\n" + tail
        super().__init__(text)


class FoamNotFoundError(SolverError):
    """OpenFOAM is not installed or not usable on this machine."""

    INSTALL = "sudo apt-get update && sudo apt-get install -y openfoam"

    def __init__(self, detail: str):
        super().__init__(f"OpenFOAM not usable: {detail}. Install it with: {self.INSTALL}")
