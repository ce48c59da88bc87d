"""The solver's own Brent method against scipy's, on smooth and awkward brackets."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq as scipy_brentq

from foldwing_core.brent import brentq

CASES = [
    (lambda x: math.cos(x) - x, 0.0, 1.0),
    (lambda x: x ** 3 - 2 * x - 5, 2.0, 3.0),                 # Wallis
    (lambda x: math.exp(x) - 1e-8, -30.0, 5.0),
    (lambda x: (x - 1.0) ** 3, 0.0, 3.0),                     # a triple root: slow for secants
    (lambda x: math.atan(1e6 * (x - 0.3)), 0.0, 1.0),         # nearly a step
    (lambda x: 1.0 if x > 0.7 else -1.0, 0.0, 1.0),           # a step: bisection only
    (lambda x: math.cos(1 + x) * math.exp(-x), 0.0, 2.0),
]


@pytest.mark.parametrize("f, a, b", CASES)
@pytest.mark.parametrize("xtol, rtol", [(1e-12, 1e-15), (1e-6, 1e-12), (1e-14, 8.9e-16)])
def test_brent_matches_scipy_to_the_tolerance(f, a, b, xtol, rtol):
    # the triple root takes 126 evaluations at xtol 1e-12 (scipy's too): maxiter 300
    ours = brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=300)
    ref = scipy_brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=300)
    assert a <= ours <= b
    assert abs(ours - ref) <= 2 * (xtol + rtol * abs(ref)) + 4e-16 * abs(ref)


def test_brent_converges_superlinearly_on_a_smooth_root():
    calls = []

    def f(x):
        calls.append(x)
        return math.sin(x) - 0.5
    x = brentq(f, 0.0, 1.5, xtol=1e-15, rtol=1e-15)
    assert x == pytest.approx(math.pi / 6, abs=2e-15)
    assert len(calls) <= 12                 # bisection alone would need ~50


def test_brent_refuses_a_non_bracket_and_takes_an_endpoint_root():
    with pytest.raises(ValueError, match="different signs"):
        brentq(lambda x: x * x + 1, -1.0, 1.0)
    assert brentq(lambda x: x - 2.0, 2.0, 5.0) == 2.0
    assert brentq(lambda x: np.float64(x) - 5.0, 2.0, 5.0) == 5.0
