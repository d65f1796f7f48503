"""Test tiers: unit (no OpenFOAM), integration and end-to-end (real OpenFOAM, marked ``foam``).

Tests marked ``foam`` skip on a machine without OpenFOAM, but fail when COSIM_REQUIRE_OPENFOAM=1
(as in CI), so a missing install can never turn CI green.
"""

from __future__ import annotations

import os
import shutil

import pytest


def _openfoam_available() -> bool:
    return shutil.which("simpleFoam") is not None and shutil.which("blockMesh") is not None


def pytest_runtest_setup(item):
    if "foam" not in item.keywords or _openfoam_available():
        return
    if os.environ.get("COSIM_REQUIRE_OPENFOAM") == "1":
        pytest.fail("OpenFOAM is required (COSIM_REQUIRE_OPENFOAM=1) but simpleFoam/blockMesh are not on PATH")
    pytest.skip("OpenFOAM not installed (apt-get install -y openfoam)")


@pytest.fixture(scope="session")
def exchange_library():
    """cosim's built OpenFOAM function object (cosim.foam.native): held serial runs and live runs need it.
    Skips where it is not built, and fails then under COSIM_REQUIRE_OPENFOAM=1 (scripts/install.sh builds it)."""
    from cosim.foam import native

    lib = native.find_library()
    if lib is None:
        if os.environ.get("COSIM_REQUIRE_OPENFOAM") == "1":
            pytest.fail("cosim's function object is not built (scripts/install.sh builds it)")
        pytest.skip("cosim's function object is not built")
    return lib
