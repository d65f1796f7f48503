"""The linear analysis of the coupling operator (cosim.coupling_analysis) on affine models with known spectra."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.coupling import IQNILS, ConstantRelaxation
from cosim.coupling_analysis import AffineCoupling, converged_at, minimal_residual_iterates, replay


def _absolute(m, iterates):
    return [float(np.linalg.norm(m.H(x) - x)) for x in iterates]


def _model(eigenvalues, n=8, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, n))
    J = P @ np.diag(eigenvalues) @ np.linalg.inv(P)
    xs = rng.normal(size=n)
    return AffineCoupling(J=J, h0=xs.copy(), xs=xs, ref=xs + rng.normal(size=n), g=rng.normal(size=n), f0=10.0)


def test_a_fixed_point_step_contracts_by_the_eigenvalue():
    """One eigenvalue 0.3 (the rest 0): plain fixed-point iteration reduces the residual by exactly 0.3."""
    m = _model([0.3] + [0.0] * 7)
    its = replay(m, ConstantRelaxation(1.0), tol=1e-12, max_iterations=6)
    res = _absolute(m, its)
    # after the first step only the 0.3 mode is left
    assert res[3] / res[2] == pytest.approx(0.3, rel=1e-9) and res[4] / res[3] == pytest.approx(0.3, rel=1e-9)


def test_minimal_residual_terminates_after_as_many_steps_as_distinct_eigenvalues():
    """Krylov termination: with 3 distinct eigenvalues the minimal-residual iterate x_3 is the fixed point."""
    m = _model([0.4, 0.4, -0.2, -0.2, 0.1, 0.1, 0.1, 0.1])
    its = minimal_residual_iterates(m, 5)
    res = _absolute(m, its)
    assert res[2] > 1e-6 * res[0] and res[3] < 1e-10 * res[0]
    # the minimal residual never increases and is never above IQN-ILS's in the same Krylov space
    assert all(b <= a * (1 + 1e-9) for a, b in zip(res, res[1:], strict=False))
    iqn = _absolute(m, replay(m, IQNILS(1.0), tol=1e-13, max_iterations=5))
    assert all(mr <= q * (1 + 1e-9) + 1e-12 * res[0] for mr, q in zip(res[1:], iqn[1:], strict=False))
    # IQN-ILS terminates one step later: its first step is a blind fixed-point step
    assert iqn[3] > 1e-6 * res[0] and iqn[4] < 1e-10 * res[0]


def test_converged_at_needs_both_tests():
    assert converged_at([(1.0, np.inf), (5e-5, 2e-4), (5e-5, 5e-5)], 1e-4) == 3
    assert converged_at([(1.0, np.inf), (2e-4, 1e-6)], 1e-4) is None
