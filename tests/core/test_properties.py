"""Property-based checks of the core over random wings (hypothesis)."""
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from foldwing_core import (SolverTimeout, Wing, eigenvalues, flutter, flutter_boundary, loci,
                           natural_frequencies, presets)
from foldwing_core.solve import residual

#: budget for each random case, s, and the overrun allowed past it: one solver
#: iteration (~1 ms) plus a scheduling hiccup on a loaded 2-core machine
BUDGET, OVERRUN = 20.0, 2.0

BASE = presets.duke()

wings = st.builds(
    lambda fm, fs, fi, fe, fg, fk, psi, r1, a: BASE.replace(
        m=BASE.m * fm, S_y=BASE.S_y * fs, I_y=BASE.I_y * fi, EI=BASE.EI * fe, GJ=BASE.GJ * fg,
        k=BASE.k * fk, psi=psi, l1=0.27 * r1, l2=0.27 * (1 - r1), a=a),
    st.floats(0.5, 2.0), st.floats(-1.0, 3.0), st.floats(0.7, 2.0), st.floats(0.3, 3.0),
    st.floats(0.3, 3.0), st.floats(0.1, 100.0), st.floats(0.0, math.pi / 2),
    st.floats(0.2, 0.8), st.floats(-0.5, 0.5))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wing=wings, aero=st.sampled_from(["steady", "quasi_steady", "unsteady"]),
       speed=st.floats(0.0, 20.0))
def test_roots_have_small_residual_and_conjugates(wing, aero, speed):
    """Never hangs, and never needs the budget (a SolverTimeout fails it)."""
    t0 = time.monotonic()
    try:
        eta = eigenvalues(wing, aero, speed, 3, time_budget=BUDGET)
    finally:
        assert time.monotonic() - t0 < BUDGET + OVERRUN
    assert np.all(eta.imag >= 0) and np.all(np.isfinite(eta))
    assert residual(wing, aero, speed, eta).max() < 1e-8
    off_cut = (eta.imag > 0) | (eta.real > 0)     # the unsteady model's cut is η < 0
    assert residual(wing, aero, speed, eta[off_cut].conj()).max() < 1e-8


@settings(max_examples=10, deadline=None)
@given(wing=wings)
def test_still_air_frequencies_positive_and_sorted(wing):
    f = natural_frequencies(wing, 4)
    assert np.all(f > 0) and np.all(np.diff(f) > 0)
    e = eigenvalues(wing, "steady", 0.0, 4)
    assert np.allclose(e.imag / (2 * math.pi), f, rtol=1e-9)


FIELDS = ["c", "l1", "l2", "m", "I_y", "EI", "GJ", "k"]


@settings(max_examples=40, deadline=None)
@given(field=st.sampled_from(FIELDS + ["psi", "a", "rho_inf", "S_y"]),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3)))
def test_invalid_wings_raise_value_error_naming_the_field(field, value):
    try:
        w = BASE.replace(**{field: value})
    except ValueError as exc:
        msg = str(exc)
        # m and I_y also bound S_y: a tiny m may be reported as S_y out of range
        coupled = field in ("m", "I_y") and msg.startswith("S_y = ") and f"{field} = " in msg
        assert msg.startswith(f"{field} = ") or coupled
        return
    # accepted: then it must really be valid
    assert isinstance(w, Wing)
    x = getattr(w, field)
    assert (math.isfinite(x) or (field == "k" and x == math.inf))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wing=wings, aero=st.sampled_from(["steady", "quasi_steady", "unsteady"]))
def test_flutter_search_never_hangs(wing, aero):
    t0 = time.monotonic()
    try:
        r = flutter(wing, aero, u_max=40.0, du=2.0, time_budget=BUDGET)
    except SolverTimeout as exc:           # allowed: the clear error instead of a hang
        assert str(exc).startswith("flutter() exceeded its time budget of 20 s")
    else:
        assert r.kind in ("flutter", "divergence", "none")
    assert time.monotonic() - t0 < BUDGET + OVERRUN


@pytest.mark.parametrize("call", [
    lambda b: eigenvalues(presets.duke(0.5), "unsteady", 20.0, 6, time_budget=b),
    lambda b: natural_frequencies(presets.goland(), 6, time_budget=b),
    lambda b: loci(presets.duke(0.5), "unsteady", np.linspace(0, 40, 81), 6, time_budget=b),
    lambda b: flutter(presets.duke(0.5), "steady", u_max=60.0, time_budget=b),
    lambda b: flutter_boundary(presets.duke(), "unsteady", [0.0, 0.5], time_budget=b),
])
def test_time_budget_stops_the_call_with_a_clear_error(call):
    """A budget far below the call's cost stops it within ~one iteration,
    naming the call and the parameter (nested calls, e.g. the tracker's
    global reseed, must not swallow it)."""
    from foldwing_core.solve import _still_air
    _still_air.cache_clear()                 # a cached answer would need no time
    t0 = time.monotonic()
    with pytest.raises(SolverTimeout, match=r"\(\) exceeded its time budget of 0\.002 s \(time_budget"):
        call(0.002)
    assert time.monotonic() - t0 < 2.0          # and promptly


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "soon", None])
def test_invalid_time_budget_is_a_value_error_naming_it(bad):
    if bad is None:             # None means the default budget: accepted
        assert len(eigenvalues(presets.duke(), "steady", 0.0, 2, time_budget=None)) == 2
        return
    with pytest.raises(ValueError, match=r"^time_budget = .* allowed range \(0, inf\] s"):
        eigenvalues(presets.duke(), "steady", 0.0, 2, time_budget=bad)


def test_an_outer_budget_is_not_capped_by_inner_calls(monkeypatch):
    """flutter() calls loci(), which may call eigenvalues(): without budgets of
    their own they run under the outer one, not under DEFAULT."""
    import foldwing_core.budget as budget
    # a budget far below the call's cost (~10 ms since the compiled kernel)
    monkeypatch.setattr(budget, "DEFAULT", 0.001)
    r = flutter(presets.duke(0.5), "unsteady", u_max=30.0, du=0.25, time_budget=math.inf)
    assert r.kind == "flutter"
    with pytest.raises(SolverTimeout, match=r"^flutter\(\) exceeded its time budget of 0\.001 s"):
        flutter(presets.duke(0.5), "unsteady", u_max=30.0, du=0.25)
