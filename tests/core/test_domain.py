"""The solver over its domain (issue 15): default calls finish, converge, and
give the same result for any u_max that covers it; no RuntimeWarning reaches
the caller (every test runs with warnings as errors).  The fast subset of
benchmarks/bench_domain.py, which sweeps ψ = 0…90° for every model and wing."""
import math

import fe_reference as fe
import numpy as np
import pytest
from helpers import fe_args, random_wings

from foldwing_core import flutter, loci, presets
from foldwing_core.boundary import characteristic_tm

pytestmark = pytest.mark.filterwarnings("error")

#: s per call here; every call takes < 5 s (bench_domain).  Before issue 15 the
#: steady calls below ran into the default 120 s budget (SolverTimeout).
#: Crossings are refined to 1e-6 relative in U (brentq xtol 1e-8 of U): results
#: on two speed grids (two u_max) agree to 1e-7.  Every call runs under the
#: default time budget (120 s); main ran into it with the steady calls below.


def _sign_f0(wing, U):
    """Sign of F(0; U), the static characteristic function (model.md §7)."""
    return np.sign(np.cos(characteristic_tm(wing, "steady", 0.0, U)[0].imag))


def _same_below(a, b, u):
    """Intervals of results ``a`` and ``b`` that start below ``u``, to 1e-7."""
    ia = [(iv.mode, iv.onset) for iv in a.intervals if iv.onset < u]
    ib = [(iv.mode, iv.onset) for iv in b.intervals if iv.onset < u]
    return len(ia) == len(ib) and all(m == n and x == pytest.approx(y, rel=1e-7)
                                      for (m, x), (n, y) in zip(ia, ib))


@pytest.mark.parametrize("deg", [20, 25])
def test_steady_past_divergence_finishes_and_is_the_same_for_any_u_max(deg):
    """The undamped steady model past divergence (main: SolverTimeout at 120 s).
    The first instability is the coalescence found with u_max = 60, and the
    interval that ends where a real root s passes η = 0 ends exactly at a zero
    of F(0; U)."""
    w = presets.duke(math.radians(deg))
    r = flutter(w, "steady")
    r60 = flutter(w, "steady", u_max=60.0)
    assert r.converged and r60.converged
    assert (r.kind, r.mode) == (r60.kind, r60.mode) == ("flutter", 0)
    assert r.speed == pytest.approx(r60.speed, rel=1e-7)
    assert r.frequency == pytest.approx(r60.frequency, rel=1e-7)
    assert _same_below(r, r60, 60.0)
    ends = [iv.end for iv in r.intervals if iv.end is not None]
    assert any(e == pytest.approx(r.divergence_speed, rel=1e-12) for e in ends)
    U_D = r.divergence_speed
    assert _sign_f0(w, U_D * (1 - 1e-9)) != _sign_f0(w, U_D * (1 + 1e-9))


def test_steady_loci_past_divergence_match_finite_elements():
    """Tracked in s = η², each of the 6 modes is its own root past divergence:
    the s are distinct (main put two modes on one s, the pair ±η of one root,
    and lost another), and each η² is an eigenvalue of the independent FE model
    (n = 16 elements: ~1e-5 relative in the eigenvalues)."""
    w = presets.duke(math.radians(20))
    lc = loci(w, "steady", np.linspace(0.0, 100.0, 101), 6)
    assert lc.converged.all()
    mats = fe.fe_matrices(**fe_args(w), n_elem=16)
    for U in (40.0, 70.0, 95.0):
        eta = lc.eta[int(np.searchsorted(lc.speeds, U))]
        s = eta ** 2
        gaps = np.abs(s[:, None] - s[None, :]) + np.eye(6) * 1e300
        assert gaps.min() > 1e-3 * np.abs(s).min()
        e_fe = fe.fe_eigenvalues("steady", U, eta, mats=mats)
        assert np.all(np.abs(e_fe ** 2 - s) <= 5e-5 * np.abs(s))


@pytest.mark.parametrize("deg", [63, 64, 67, 80, 85, 90])
def test_unsteady_defaults_converge_with_the_flutter_point_of_u_max_60(deg):
    """main: converged=False here with the default u_max = 100 (modes swapped
    across the real axis, a real root lost into the branch cut at η = 0)."""
    w = presets.duke(math.radians(deg))
    r = flutter(w, "unsteady")
    r60 = flutter(w, "unsteady", u_max=60.0)
    assert r.converged and r60.converged, r.flag
    assert (r.kind, r.mode) == (r60.kind, r60.mode)
    assert r.speed == pytest.approx(r60.speed, rel=1e-7)
    assert _same_below(r, r60, 59.0)


@pytest.mark.parametrize("deg,u_max", [(67, 100.0), (80, 90.0)])
def test_unsteady_tracked_as_with_fine_steps(deg, u_max):
    """The loci on the default grid (step u_max/100) equal those tracked with
    a step 4x finer, mode by mode at every common speed, and so do the
    unstable intervals.  main lost the flutter mode where its complex pair
    touches the real axis: at 67° it swapped with the conjugate of mode 1 near
    76 m/s; at 80° it jumped at 81 m/s.  At 80° the real flutter root meets
    at 84.1 m/s the real root born at η = 0 at the divergence speed (F(0; U)
    changes sign there), not the one born at 83.4 m/s."""
    w = presets.duke(math.radians(deg))
    r = flutter(w, "unsteady", u_max=u_max)
    fine = flutter(w, "unsteady", u_max=u_max, du=u_max / 400)
    assert r.converged and fine.converged
    assert np.allclose(fine.loci.eta[::4], r.loci.eta, rtol=1e-8, atol=0)
    assert len(r.intervals) == len(fine.intervals)
    for a, b in zip(r.intervals, fine.intervals):
        assert a.mode == b.mode and a.onset == pytest.approx(b.onset, rel=1e-7)
        assert (a.end is None) == (b.end is None)
        if a.end is not None:
            assert a.end == pytest.approx(b.end, rel=1e-7)


@pytest.mark.parametrize("aero", ["steady", "quasi_steady", "unsteady"])
def test_random_wings_converge(aero):
    """Two seeded random wings at ψ = 45° and 90° (the benchmark runs many more)."""
    for w in random_wings(15, 2):
        for deg in (45, 90):
            wing = w.replace(psi=math.radians(deg))
            r = flutter(wing, aero)
            assert r.converged, (w, deg, r.flag)
            if r.speed < 55.0:
                r60 = flutter(wing, aero, u_max=60.0)
                assert (r.kind, r.speed) == (r60.kind, pytest.approx(r60.speed, rel=1e-7))


def test_quasi_steady_onset_below_the_first_grid_speed_is_flutter_for_any_u_max():
    """Duke, ψ = 80°, quasi-steady: mode 1 goes unstable at 1.2407 m/s (a
    shallow crossing: Re η ~ 1e-9 |η| there).  With u_max = 200 the first grid
    speed, 2 m/s, is past it; main then called the mode unstable from U = 0+
    and reported flutter at 12.92 m/s.  Now the mode is tested at 1e-3 of the
    first grid speed, and the crossing is refined from there (Brent on Re η):
    every u_max gives the flutter point of a 0.05 m/s grid.  (Since the full
    domain benchmark: tested at a speed set by the wing, not by the grid.)"""
    w = presets.duke(math.radians(80))
    fine = flutter(w, "quasi_steady", u_max=10.0, du=0.05)
    assert fine.kind == "flutter" and fine.speed == pytest.approx(1.2407371, rel=1e-6)
    for u_max in (60.0, 200.0):
        r = flutter(w, "quasi_steady", u_max=u_max)
        assert r.converged and r.unstable_from_zero == [] and r.mode == fine.mode
        assert r.speed == pytest.approx(fine.speed, rel=1e-7)


def test_unstable_from_zero_does_not_depend_on_the_grid():
    """Goland, ψ = 0°, quasi-steady: mode 5 grows from U = 0+ at first order,
    Re η/|η| = 5.8e-7·U (m/s).  The old test at 1e-3 of the first grid speed
    called it unstable from zero with u_max = 200 (2 m/s grid) but, with
    u_max = 60, "flutter" at 0.0017 m/s, where 5.8e-7·U crosses the NEUTRAL
    band (1e-9): an edge of a tolerance, not an onset.  bench_domain found 43
    such cases.  Now the sign of Re η at a speed set by the wing decides."""
    w = presets.goland()
    rs = {u: flutter(w, "quasi_steady", u_max=u) for u in (60.0, 100.0, 200.0)}
    assert all(r.unstable_from_zero == [5] and r.converged for r in rs.values())
    assert rs[60.0].kind == "none"
    assert rs[100.0].speed == pytest.approx(79.6072372, rel=1e-7)
    assert rs[200.0].speed == pytest.approx(rs[100.0].speed, rel=1e-8)


def test_steady_coalescence_with_a_mode_above_the_tracked_ones():
    """A random wing at ψ = 55°, steady: the highest tracked mode (6th,
    1122 rad/s) coalesces with the 7th, which is not tracked.  The refinement
    looked for the pair's extremum of F(iω) midway to the nearest *tracked*
    neighbour (~400 rad/s) and found another one: U_F 30.74 / 30.53 / 31.05 m/s
    for u_max 60 / 100 / 200 (36 such cases in bench_domain).  Now it starts
    at the frequency where the pair has met, at the other end of the step."""
    w = random_wings(15, 4)[2].replace(psi=math.radians(55))
    rs = [flutter(w, "steady", u_max=u) for u in (60.0, 100.0, 200.0)]
    assert all(r.kind == "flutter" and r.mode == 5 and r.converged for r in rs)
    assert rs[0].frequency == pytest.approx(179.2450567, rel=1e-8)
    for r in rs:
        assert r.speed == pytest.approx(30.7396617, rel=1e-8)


@pytest.mark.parametrize("case", ["tangle", "runaway"])
def test_a_tangle_of_roots_past_the_critical_speed_finishes_converged(case):
    """Two random wings past their critical speed, where the tracker needs
    global searches (bench_domain's slowest and only unconverged calls).
    tangle: ψ = 89°, quasi-steady, u_max = 200: near 121 m/s a complex pair
    lands on the real axis beside a real root; main crept through it at steps
    of h_max/2¹² and ran into the 120 s budget.  runaway: ψ = 47°, steady,
    u_max = 100: past divergence a repair gave a mode a root at |η| ~ 1e6
    rad/s, 43.9 s and converged False.  Now a repair takes no root farther
    than the mode's neighbours, and repairs are capped (RESEEDS_MAX per step,
    RESEEDS_TOTAL per tracker): both take about a second, converged, with the
    critical speed of u_max = 60."""
    wing, deg, aero, u_max = {"tangle": (3, 89, "quasi_steady", 200.0),
                              "runaway": (2, 47, "steady", 100.0)}[case]
    w = random_wings(15, 4)[wing].replace(psi=math.radians(deg))
    ref = flutter(w, aero, u_max=60.0)
    r = flutter(w, aero, u_max=u_max, time_budget=30.0)
    assert ref.converged and r.converged, r.flag
    assert r.kind == ref.kind and r.speed == pytest.approx(ref.speed, rel=1e-7)


def test_a_step_that_reaches_a_grid_speed_lands_on_it():
    """Speeds that are not sums of binary fractions (0, 3.2, 6.4, … m/s): U + h
    fell a few ulps short of the grid speed, the tracker took a step of
    ~1e-14 m/s to reach it and then doubled back up from there: 197 steps
    for 50 intervals on Goland (299 on the duke wing).  Now one step per
    interval, and the same roots as on a 8x finer grid."""
    for wing, u_max in ((presets.goland(), 160.0), (presets.duke(0.0, k=math.inf), 60.0)):
        lc = loci(wing, "unsteady", np.linspace(0.0, u_max, 51), 4)
        assert lc.converged.all() and lc.steps <= 50 + 2 * lc.halvings, (lc.steps, lc.halvings)
        fine = loci(wing, "unsteady", np.linspace(0.0, u_max, 401), 4)
        assert np.allclose(fine.eta[::8], lc.eta, rtol=1e-9, atol=0)


def test_no_parabola_through_points_too_close_for_the_step():
    """Random wing 2 at ψ = 69°, quasi-steady, u_max 200 (bench_domain): a step
    cut to land on 58 m/s left accepted points at 56.9995, 57.9995 and 58; the
    parabola through them put mode 3 (a real root near 45 rad/s, about to
    meet another and leave the axis as an unstable pair) at -1122 rad/s at
    60, and the restart took the real root -494.6 there: a spurious end of
    its unstable interval, and the crossing refined on it unconverged.  Now
    the predictor falls back to the secant for a step over 4x the points'
    spacing: as on a 4x finer grid."""
    from helpers import random_wings
    w = random_wings(15, 4)[2].replace(psi=math.radians(69))
    r = flutter(w, "quasi_steady", u_max=200.0)
    fine = flutter(w, "quasi_steady", u_max=200.0, du=0.5)
    assert r.converged and fine.converged
    assert [(iv.mode, iv.end is None) for iv in r.intervals] == \
        [(iv.mode, iv.end is None) for iv in fine.intervals]
    for a, b in zip(r.intervals, fine.intervals):
        assert a.onset == pytest.approx(b.onset, rel=1e-7)
