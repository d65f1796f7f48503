"""Packaging: one version, typed packages, and every OpenFOAM template file shipped as package data."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from importlib import metadata, resources
from importlib.resources.abc import Traversable
from pathlib import Path

import pytest

import cosim

ROOT = Path(__file__).resolve().parents[1]


def _files(node: Traversable, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for child in node.iterdir():
        if child.name == "__pycache__":
            continue
        name = prefix + child.name
        out |= _files(child, name + "/") if child.is_dir() else {name}
    return out


def _template_files_on_disk() -> set[str]:
    base = ROOT / "foam_templates"
    return {p.relative_to(base).as_posix() for p in base.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def test_version_comes_from_the_installed_metadata():
    try:
        expected = metadata.version("hydrogel-cosim")
    except metadata.PackageNotFoundError:
        expected = "0+unknown"
    assert cosim.__version__ == expected


@pytest.mark.parametrize("package", ["cosim", "solid"])
def test_packages_are_marked_typed(package):
    assert resources.files(package).joinpath("py.typed").is_file()


def test_every_template_file_is_reachable_through_importlib_resources():
    on_disk = _template_files_on_disk()
    assert "simpleFoam_wedge/system/caseParameters" in on_disk and "simpleFoam_wedge/0/U" in on_disk
    assert _files(resources.files("foam_templates")) == on_disk
    for name in on_disk:
        shipped = resources.files("foam_templates").joinpath(name).read_bytes()
        assert shipped == (ROOT / "foam_templates" / name).read_bytes()


@pytest.mark.slow
def test_a_built_wheel_ships_every_template_file_without_setuptools_warnings(tmp_path):
    """Builds the wheel from a copy of the sources (pip, isolated build environment) and lists it."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("cosim", "solid", "foam_templates"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-v", str(src), "-w", str(tmp_path)],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = proc.stdout + proc.stderr
    assert "BuildBackendWarning" not in log and "Package would be ignored" not in log
    (wheel,) = tmp_path.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {n.removeprefix("foam_templates/") for n in names if n.startswith("foam_templates/")}
    assert shipped == _template_files_on_disk()
    assert {"cosim/py.typed", "solid/py.typed", "cosim/scenes/paper-valve.toml"} <= names
