"""Scene files: one study described in TOML, validated once at the edge into frozen dataclasses.

Every field has a default; the defaults are the paper's valve. Lengths in the file are in mm,
pressures in Pa. ``Scene.to_dict()`` gives the resolved scene (defaults filled in), which the runner
writes into every output directory.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import SceneError

__all__ = [
    "Scene",
    "Geometry",
    "Gel",
    "Fluid",
    "Stages",
    "Effects",
    "Coupling",
    "MeshSettings",
    "MESH_LEVELS",
    "load_scene",
    "parse_scene",
    "default_scene",
    "scene_to_toml",
]

MESH_LEVELS = ("coarse", "medium", "fine", "xfine")


@dataclass(frozen=True)
class Geometry:
    """Device geometry in mm: rigid core, gel coat (reference state) and rigid pipe."""

    core_radius_mm: float = 0.25
    gel_radius_mm: float = 1.0
    pipe_radius_mm: float = 1.7
    upstream_mm: float = 6.0
    downstream_mm: float = 15.0


@dataclass(frozen=True)
class Gel:
    """pH-sensitive gel parameters (physics.md section 2); stresses scale with kT/v."""

    Nv: float = 1e-3
    chi: float = 0.1
    f: float = 0.05
    pKa: float = 4.3
    salt_vc: float = 6.02e-5
    kT_over_v_pa: float = 4e7
    reference_pH: float = 2.0
    core: str = "bonded"


@dataclass(frozen=True)
class Fluid:
    """Water in the pipe; pressures are gauge, the inlet one total (reservoir) or static."""

    inlet_pressure_pa: float = 2000.0
    outlet_pressure_pa: float = 0.0
    density: float = 1000.0
    viscosity_pa_s: float = 1e-3
    model: str = "auto"
    inlet: str = "total"
    processes: int = 1
    timeout_s: float = 1800.0
    #: How a coupling iteration's mesh follows the gel: "regenerate" (blockMesh again, same topology) or
    #: "moveMesh" (displacementLaplacian motion of the previous mesh, regenerated when its quality drops).
    mesh_motion: str = "regenerate"


@dataclass(frozen=True)
class Stages:
    """The pH stages of the study, run in order (each continues from the previous one)."""

    pH: tuple[float, ...] = (4.15, 4.55, 4.80, 5.05, 5.30, 5.60)


@dataclass(frozen=True)
class Effects:
    """Which physics the scene asks for; the planner runs only these."""

    swelling: bool = True
    flow: bool = True
    fsi: str = "two-way"
    pressure_reference: str = "outlet"
    wall_shear: bool = False
    contact: bool = True


@dataclass(frozen=True)
class Coupling:
    """Fixed-point coupling settings: acceleration, relaxation, tolerance, iteration cap."""

    acceleration: str = "iqn-ils"
    relaxation: float = 0.5
    tolerance: float = 1e-4
    max_iterations: int = 30
    reuse_stages: int = 1
    #: IQN-ILS's first step when it has no columns yet: x1 = x0 + first_step (x~0 - x0). 1 takes the
    #: gel's own answer to the first load, which is an equilibrium shape (contact included).
    first_step: float = 1.0
    #: Start each stage's coupling from the previous stage's FSI displacement, scaled by the ratio of the
    #: no-FSI drags (false: from the unloaded swollen shape, whose flow is already solved). Off by default:
    #: over the six paper stages it saves 7 of 41 coupling iterations but its first flow solve is a full
    #: one, and it costs 16% more SIMPLE iterations for the same wall time (docs/coupling.md).
    predictor: bool = False
    #: Solve the early coupling iterations' flow loosely (inexact Newton, coupling.InexactFluid): to 5e-4
    #: times the previous interface residual, between 1e-4 and the final fluid tolerance (1e-2 times the
    #: coupling tolerance, at least 1e-6). A converged iterate always has a flow settled to the final one.
    inexact_fluid: bool = True


@dataclass(frozen=True)
class MeshSettings:
    """Mesh refinement level, shared by the gel and the fluid unless overridden."""

    level: str = "medium"
    fluid_level: str = ""
    solid_level: str = ""

    @property
    def fluid(self) -> str:
        return self.fluid_level or self.level

    @property
    def solid(self) -> str:
        return self.solid_level or self.level


@dataclass(frozen=True)
class Scene:
    """A validated, resolved study."""

    name: str = "paper-valve"
    geometry: Geometry = field(default_factory=Geometry)
    gel: Gel = field(default_factory=Gel)
    fluid: Fluid = field(default_factory=Fluid)
    stages: Stages = field(default_factory=Stages)
    effects: Effects = field(default_factory=Effects)
    coupling: Coupling = field(default_factory=Coupling)
    mesh: MeshSettings = field(default_factory=MeshSettings)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as plain data (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def digest(self) -> str:
        """A stable hash of the resolved scene."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    def replace(self, section: str, **changes: Any) -> Scene:
        """A copy with some fields of one section changed, validated again."""
        data = self.to_dict()
        data[section].update(changes)
        return parse_scene(data)


_SECTIONS: dict[str, type] = {
    "geometry": Geometry,
    "gel": Gel,
    "fluid": Fluid,
    "stages": Stages,
    "effects": Effects,
    "coupling": Coupling,
    "mesh": MeshSettings,
}

_CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("gel", "core"): ("bonded", "none"),
    ("fluid", "model"): ("auto", "laminar", "kOmegaSST"),
    ("fluid", "inlet"): ("total", "static"),
    ("fluid", "mesh_motion"): ("regenerate", "moveMesh"),
    ("effects", "fsi"): ("none", "one-way", "two-way", "auto"),
    ("effects", "pressure_reference"): ("outlet", "mean", "drained"),
    ("coupling", "acceleration"): ("constant", "aitken", "iqn-ils", "iqn-imvj"),
    ("mesh", "level"): MESH_LEVELS,
    ("mesh", "fluid_level"): ("",) + MESH_LEVELS,
    ("mesh", "solid_level"): ("",) + MESH_LEVELS,
}

# (section, key): (lower, upper, lower_inclusive, upper_inclusive)
_RANGES: dict[tuple[str, str], tuple[float, float, bool, bool]] = {
    ("geometry", "core_radius_mm"): (0.0, math.inf, False, False),
    ("geometry", "gel_radius_mm"): (0.0, math.inf, False, False),
    ("geometry", "pipe_radius_mm"): (0.0, math.inf, False, False),
    ("geometry", "upstream_mm"): (0.0, math.inf, False, False),
    ("geometry", "downstream_mm"): (0.0, math.inf, False, False),
    ("gel", "Nv"): (0.0, math.inf, False, False),
    ("gel", "chi"): (-math.inf, 1.5, False, True),
    ("gel", "f"): (0.0, 1.0, True, True),
    ("gel", "pKa"): (0.0, 14.0, True, True),
    ("gel", "salt_vc"): (0.0, 1.0, False, False),
    ("gel", "kT_over_v_pa"): (0.0, math.inf, False, False),
    ("gel", "reference_pH"): (0.0, 14.0, True, True),
    ("fluid", "inlet_pressure_pa"): (-1e7, 1e7, True, True),
    ("fluid", "outlet_pressure_pa"): (-1e7, 1e7, True, True),
    ("fluid", "density"): (0.0, math.inf, False, False),
    ("fluid", "viscosity_pa_s"): (0.0, math.inf, False, False),
    ("fluid", "processes"): (1, 256, True, True),
    ("fluid", "timeout_s"): (0.0, 1e6, False, True),
    ("coupling", "relaxation"): (0.0, 1.0, False, True),
    ("coupling", "first_step"): (0.0, 1.0, False, True),
    ("coupling", "tolerance"): (0.0, 1.0, False, False),
    ("coupling", "max_iterations"): (1, 10000, True, True),
    ("coupling", "reuse_stages"): (0, 100, True, True),
}


def _suggest(word: str, options: list[str]) -> str:
    close = difflib.get_close_matches(word, options, n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; allowed: {', '.join(options)}"


def _check_number(where: str, value: Any, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "an integer" if want_int else "a number"
        raise SceneError(where, f"expected {kind}, got {type(value).__name__} {value!r}")
    if want_int and not isinstance(value, int):
        if not float(value).is_integer():
            raise SceneError(where, f"expected an integer, got {value!r}")
        value = int(value)
    if not math.isfinite(value):
        raise SceneError(where, f"must be finite, got {value!r}")
    return value if want_int else float(value)


def _check_range(section: str, key: str, value: float) -> None:
    bounds = _RANGES.get((section, key))
    if bounds is None:
        return
    lo, hi, lo_inc, hi_inc = bounds
    ok_lo = value >= lo if lo_inc else value > lo
    ok_hi = value <= hi if hi_inc else value < hi
    if not (ok_lo and ok_hi):
        left = "[" if lo_inc else "("
        right = "]" if hi_inc else ")"
        raise SceneError(f"{section}.{key}", f"{value!r} is outside {left}{lo:g}, {hi:g}{right}")


def _parse_section(section: str, cls: type, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise SceneError(section, f"expected a table [{section}], got {type(raw).__name__}")
    known = {f.name: f for f in fields(cls)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        where = f"{section}.{key}"
        if key not in known:
            raise SceneError(where, f"unknown key '{key}' in [{section}]" + _suggest(key, list(known)))
        default = getattr(cls(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise SceneError(where, f"expected true or false, got {value!r}")
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise SceneError(where, f"expected a string, got {type(value).__name__} {value!r}")
            choices = _CHOICES.get((section, key))
            if choices is not None and value not in choices:
                shown = [c for c in choices if c]
                raise SceneError(where, f"'{value}' is not allowed" + _suggest(value, shown))
        elif isinstance(default, tuple):
            if not isinstance(value, list | tuple) or len(value) == 0:
                raise SceneError(where, f"expected a non-empty list of numbers, got {value!r}")
            items = [_check_number(f"{where}[{i}]", v, False) for i, v in enumerate(value)]
            for i, v in enumerate(items):
                if not 0.0 <= v <= 14.0:
                    raise SceneError(f"{where}[{i}]", f"pH {v!r} is outside [0, 14]")
            value = tuple(items)
        elif isinstance(default, int | float):
            value = _check_number(where, value, isinstance(default, int))
            _check_range(section, key, value)
        values[key] = value
    return cls(**values)


def parse_scene(data: dict[str, Any]) -> Scene:
    """Validate raw scene data (as read from TOML) into a Scene; raises SceneError naming the field."""
    if not isinstance(data, dict):
        raise SceneError("scene", "expected a table of sections")
    known = ["name", *_SECTIONS]
    parts: dict[str, Any] = {}
    for key, value in data.items():
        if key == "name":
            if not isinstance(value, str) or not value.strip():
                raise SceneError("name", f"expected a non-empty string, got {value!r}")
            if any(c in value for c in "/\\\0"):
                raise SceneError("name", f"must not contain path separators, got {value!r}")
            parts["name"] = value
        elif key in _SECTIONS:
            parts[key] = _parse_section(key, _SECTIONS[key], value)
        else:
            raise SceneError(key, f"unknown section '{key}'" + _suggest(key, known))
    scene = Scene(**parts)
    _check_consistency(scene)
    return scene


def _check_consistency(scene: Scene) -> None:
    g = scene.geometry
    if scene.gel.core == "bonded" and not g.core_radius_mm < g.gel_radius_mm:
        raise SceneError(
            "geometry.core_radius_mm",
            f"core radius {g.core_radius_mm} mm must be smaller than gel radius {g.gel_radius_mm} mm",
        )
    if not g.gel_radius_mm < g.pipe_radius_mm:
        raise SceneError(
            "geometry.gel_radius_mm",
            f"gel radius {g.gel_radius_mm} mm must be smaller than pipe radius {g.pipe_radius_mm} mm",
        )
    if scene.effects.flow and not scene.fluid.inlet_pressure_pa > scene.fluid.outlet_pressure_pa:
        raise SceneError(
            "fluid.inlet_pressure_pa",
            f"inlet pressure {scene.fluid.inlet_pressure_pa} Pa must exceed outlet pressure "
            f"{scene.fluid.outlet_pressure_pa} Pa for flow in +x",
        )
    if scene.effects.fsi != "none" and not scene.effects.flow:
        raise SceneError("effects.fsi", f"fsi = '{scene.effects.fsi}' needs flow = true")
    if not scene.effects.swelling and scene.effects.fsi != "none":
        raise SceneError("effects.fsi", f"fsi = '{scene.effects.fsi}' needs swelling = true (a gel to deform)")


def load_scene(path: str | Path | None = None) -> Scene:
    """Read and validate a scene file; ``None`` gives the embedded paper scene."""
    if path is None:
        return default_scene()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError("scene", f"file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError("scene", f"cannot read {p}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("scene", f"{p} is not valid TOML: {exc}") from None
    return parse_scene(data)


def default_scene() -> Scene:
    """The paper's valve, from the scene file embedded in the package."""
    text = resources.files("cosim.scenes").joinpath("paper-valve.toml").read_text(encoding="utf-8")
    return parse_scene(tomllib.loads(text))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def scene_to_toml(scene: Scene) -> str:
    """The resolved scene as a TOML file that ``load_scene`` reads back to the same Scene."""
    data = scene.to_dict()
    lines = [f"name = {_toml_value(data['name'])}", ""]
    for section in _SECTIONS:
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in data[section].items()]
        lines.append("")
    return "\n".join(lines)
