"""The flow model and the inlet turbulence as stated choices (``[fluid] model``, ``inlet_turbulence_intensity``,
``inlet_viscosity_ratio``): what reaches the case's files. Unit tier (the case is written, never meshed or run).

``tests/data/default_case/`` holds ``system/caseParameters`` and every ``0/`` file of the default scene's case
(the gel at its reference radius, and the empty pipe) as the case writer wrote them before these choices
existed; the default cases must stay byte for byte what they were. Regenerate them only for a change that
means to alter the default case.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.bridge import fluid_solver, mm
from cosim.foam import FluidSolver, sphere_profile
from cosim.scene import Scene, default_scene

DATA = Path(__file__).parent / "data" / "default_case"


class UnmeshedSolver(FluidSolver):
    """The fluid driver with a mesher that does nothing: ``prepare_case`` writes the case and stops."""

    def mesh_case(self, case: Path) -> None:
        pass


def _written_case(scene: Scene, case: Path, *, model: str, gel: bool = True) -> Path:
    """The case directory the driver of ``scene`` writes for ``model`` (no OpenFOAM run)."""
    fs = fluid_solver(scene, case, model=model)
    fs.__class__ = UnmeshedSolver
    return fs.prepare_case(sphere_profile(mm(scene.geometry.gel_radius_mm)) if gel else None)


@pytest.mark.parametrize("name, model, gel", [("kOmegaSST", "kOmegaSST", True), ("laminar", "laminar", True),
                                              ("auto", "auto", True), ("kOmegaSST-empty", "kOmegaSST", False)])
def test_the_default_cases_are_written_as_before(name, model, gel, tmp_path):
    case = _written_case(default_scene(), tmp_path / name, model=model, gel=gel)
    ref = DATA / name
    assert (case / "system" / "caseParameters").read_bytes() == (ref / "caseParameters").read_bytes()
    assert sorted(p.name for p in (case / "0").iterdir()) == sorted(p.name for p in (ref / "0").iterdir())
    for f in (ref / "0").iterdir():
        assert (case / "0" / f.name).read_bytes() == f.read_bytes(), f.name
        assert (case / "0.orig" / f.name).read_bytes() == f.read_bytes(), f.name
