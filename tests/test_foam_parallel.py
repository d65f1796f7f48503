"""OpenFOAM in parallel: decomposePar + mpirun -np 2 simpleFoam -parallel matches the serial solve."""

from __future__ import annotations

import pytest

from cosim.foam import FluidSolver, sphere_profile

pytestmark = pytest.mark.foam


def _solver(case, processes):
    return FluidSolver(case, pipe_radius=1.7e-3, upstream=6e-3, downstream=15e-3, level="coarse",
                       tolerance=1e-5, processes=processes)


def test_two_processes_match_serial(tmp_path):
    prof = sphere_profile(1.1e-3)
    serial = _solver(tmp_path / "serial", 1).solve(prof)
    parallel = _solver(tmp_path / "parallel", 2).solve(prof)
    assert serial.converged and parallel.converged
    assert (tmp_path / "parallel" / "log.decomposePar").exists()
    assert "-parallel" in (tmp_path / "parallel" / "log.simpleFoam").read_text()[:5000]
    # a different domain decomposition changes the linear-solver path, not the discrete problem: the
    # results agree to the steady solver's settling tolerance (1e-5 relative, 10x for the window test)
    for key in ("flow_rate_m3s", "drag_n", "max_velocity_ms"):
        assert getattr(parallel, key) == pytest.approx(getattr(serial, key), rel=5e-4), key
