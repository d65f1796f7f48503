"""Richardson extrapolation used by the accuracy-versus-cost study."""

from __future__ import annotations

import pytest

from cosim.accuracy import richardson


@pytest.mark.parametrize("order", [1.0, 2.0, 3.3])
def test_richardson_recovers_exact_value_and_order(order):
    h = [0.1, 0.066, 0.045]  # non-constant refinement ratio, as for the fluid levels
    f = [2.0 + 0.7 * x**order for x in h]
    ext, p = richardson(f, h)
    assert p == pytest.approx(order, rel=1e-6)
    assert ext == pytest.approx(2.0, abs=1e-9)


def test_richardson_refuses_non_monotone_data():
    assert richardson([1.0, 1.1, 1.05], [0.1, 0.05, 0.025]) == (None, None)
