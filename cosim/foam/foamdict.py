"""A small serializer from Python data to OpenFOAM dictionary syntax.

Python never writes whole dictionaries by string formatting: the templates hold the dictionaries,
and Python writes data (parameters, or the geometry lists a blockMeshDict ``#include``s) through
this one function, so quoting and number formatting live in a single place.

Mapping of values: ``dict`` -> sub-dictionary, ``list``/``tuple`` -> ``( ... )``, ``Words`` -> an
unparenthesised run of tokens (e.g. ``hex (0 1 2 3 4 5 6 7) (10 10 1) simpleGrading (1 1 1)``),
``bool`` -> ``true``/``false``, ``float`` -> shortest round-trip repr, ``str`` -> the word itself.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["Words", "format_value", "write_foam_dict"]

_HEADER = """\
/*--------------------------------*- C++ -*----------------------------------*\\
  Written by cosim.foam (data, not a template: edit the template or the generator instead)
\\*---------------------------------------------------------------------------*/
FoamFile
{{
    version     2.0;
    format      ascii;
    class       dictionary;
    object      {name};
}}
"""


class Words(tuple):
    """A sequence of tokens written one after another, without enclosing parentheses."""


def format_value(value: Any, indent: int = 0) -> str:
    """One value in OpenFOAM syntax (numbers at full double precision)."""
    pad = " " * indent
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    if isinstance(value, Words):
        return " ".join(format_value(v, indent) for v in value).replace(" \n", "\n")
    if isinstance(value, Mapping):
        inner = "".join(_entry(k, v, indent + 4) for k, v in value.items())
        return "\n" + pad + "{\n" + inner + pad + "}"
    if isinstance(value, Sequence):
        items = [format_value(v, indent + 4) for v in value]
        if all(not isinstance(v, Mapping | Words) and "\n" not in s for v, s in zip(value, items, strict=True)):
            flat = "(" + " ".join(items) + ")"
            if len(flat) <= 100:
                return flat
        body = "".join(pad + "    " + s.lstrip("\n") + "\n" for s in items)
        return "\n" + pad + "(\n" + body + pad + ")"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} into an OpenFOAM dictionary")


def _entry(key: str, value: Any, indent: int) -> str:
    pad = " " * indent
    if isinstance(value, Mapping):
        return pad + key + format_value(value, indent) + "\n"
    text = format_value(value, indent)
    if text.startswith("\n"):
        return pad + key + text + ";\n"
    return pad + f"{key:<15} " + text + ";\n"


def write_foam_dict(path: str | Path, entries: Mapping[str, Any], *, header: bool = True) -> Path:
    """Write ``entries`` as an OpenFOAM dictionary file (with a FoamFile header unless told not to)."""
    path = Path(path)
    text = _HEADER.format(name=path.name) if header else ""
    text += "\n" + "".join(_entry(k, v, 0) for k, v in entries.items())
    path.write_text(text, encoding="utf-8")
    return path
