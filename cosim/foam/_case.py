"""Which case directories the fluid driver may empty: those it created, marked with ``cosim.ownership``.

FluidSolver empties its case before every solve (all but the warm-start stash). A directory handed to it
that is not empty and carries no marker (a user's folder given as ``--case``, a typo) is refused with
nothing touched; a case it creates, or finds empty, gets the marker of kind ``fluid-case`` first.
"""

from __future__ import annotations

import json
from pathlib import Path

from .. import ownership
from ..errors import SceneError

#: The ownership kind of a fluid case (``cosim flow --case`` claims its directory with it).
CASE_KIND = "fluid-case"
# Never deleted when a case is emptied: the ownership marker and lock, the warm-start stash, the previous mesh.
KEEP = frozenset({ownership.MARKER, ".cosim.lock", "_warm", "_mesh"})


def _legacy_case(case: Path) -> bool:
    """A case written by FluidSolver before cases were marked: its ``cosim-fluid.json`` reads back."""
    f = case / "cosim-fluid.json"
    if f.is_symlink() or not f.is_file():
        return False
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and isinstance(data.get("solver"), dict) and "caseParameters" in data


def check_owned(case: Path, doing: str) -> None:
    """Raise SceneError (naming ``case``) unless ``case`` is a fluid case cosim made, or is empty.

    ``doing`` says what was refused ("empty", "move the mesh of"), for the message.
    """
    case = Path(case)
    kind = ownership.owner_kind(case)
    if kind == CASE_KIND:
        return
    if kind is not None:
        raise SceneError(str(case), f"is a cosim {kind} directory, not a fluid case; refusing to {doing} it")
    if any(c.name != ".cosim.lock" for c in case.iterdir()) and not _legacy_case(case):
        raise SceneError(str(case), f"is not empty and was not created by cosim; refusing to {doing} it "
                                    "(nothing was touched; give a new or empty case directory)")


def own_case(case: Path) -> None:
    """Create ``case`` if needed and mark it as a fluid case; SceneError when it is someone else's."""
    case = Path(case)
    if case.exists() and not case.is_dir():
        raise SceneError(str(case), "exists and is not a directory")
    case.mkdir(parents=True, exist_ok=True)
    check_owned(case, "empty")
    ownership.mark(case, CASE_KIND)
