"""The grid envelope (foldwing_core.envelope), without ROS: the speed-grid and flutter
rules it shares with flutter(), its nodes against the core, its interpolation against
exact values and the linear-interpolation error bound, the measured error bound."""
import math

import numpy as np
import pytest

from foldwing_core import (Interval, build_envelope, eigenvalues, envelope_key, flutter, loci,
                           presets)
from foldwing_core.envelope import measure_error
from foldwing_core.flutter import flutter_intervals, speed_grid
from foldwing_core import envelope as E

GRID = E.Grid(15.0, 50.0, 0.5, 4)


@pytest.fixture(scope="module")
def env():
    return build_envelope(presets.duke(), "unsteady", GRID, processes=2)


# --------------------------------------------------------------------------- rules
def test_speed_grid_counts_steps_without_rounding_noise():
    """2.1/0.3 is 7.000000000000001 in floating point: the grid is 8 speeds 0.3 m/s
    apart (the core used to make 9, 0.2625 m/s apart, and the ROS envelope 8)."""
    g = speed_grid(2.1, 0.3)
    assert len(g) == 8
    np.testing.assert_allclose(np.diff(g), 0.3, rtol=1e-12)
    assert g[0] == 0.0 and g[-1] == 2.1
    assert len(speed_grid(2.0, 0.3)) == 8                     # ⌈6.67⌉ = 7 steps
    assert len(speed_grid(60.0, 0.5)) == 121
    # everywhere: steps of at most du, and no fewer steps would do
    rng = np.random.default_rng(3)
    cases = [(0.1 * a, 0.1 * b) for a in range(1, 60) for b in range(1, a + 1)]
    cases += [tuple(sorted(rng.uniform(0.01, 100, 2))[::-1]) for _ in range(300)]
    for u_max, du in cases:
        g = speed_grid(u_max, du)
        n = len(g) - 1
        assert g[-1] == u_max and np.diff(g).max() <= du * (1 + 1e-9), (u_max, du)
        assert n == 1 or u_max / (n - 1) > du * (1 + 1e-9), (u_max, du)


def test_flutter_and_the_envelope_use_the_one_speed_grid():
    """flutter() tracks on speed_grid, and the envelope's speeds are its Grid's."""
    r = flutter(presets.duke(), "unsteady", u_max=2.1, n_modes=2, du=0.3)
    np.testing.assert_array_equal(r.loci.speeds, speed_grid(2.1, 0.3))
    g = E.Grid(45.0, 2.1, 0.3, 2)
    np.testing.assert_array_equal(build_envelope(presets.duke(), "unsteady", g).speeds,
                                  g.speeds)


def test_which_unstable_interval_is_flutter():
    """An oscillatory onset is flutter; a real root (frequency 0) is divergence, a mode
    unstable from U = 0+ is neither; the order given is kept."""
    ivs = [Interval(0, 0.0, 5.0, 3.0), Interval(1, 10.0, None, 0.0),
           Interval(2, 12.0, 20.0, 4.0), Interval(3, 0.0, None, 2.0)]
    assert flutter_intervals(ivs, [0]) == [ivs[2], ivs[3]]
    assert flutter_intervals(ivs, [0, 3]) == [ivs[2]]
    assert flutter_intervals(ivs[:2], [0]) == []


def test_flutter_interval_of_a_result(env):
    """FlutterResult.flutter_interval is the interval the envelope's flutter columns use."""
    r = flutter(presets.duke(float(env.psi[2])), "unsteady", u_max=50.0, n_modes=4, du=0.5)
    iv = r.flutter_interval
    assert r.kind == "flutter" and iv.onset == r.flutter_speed and iv.mode == r.mode
    assert env.flutter_mode[2] == iv.mode
    assert env.flutter_frequency[2] == pytest.approx(r.frequency, rel=1e-12)


def test_envelope_key_names_what_was_computed(env):
    key, doc = envelope_key(presets.duke(), "unsteady", GRID)
    assert key == env.key and doc["core_version"] and doc["core_source"]
    assert doc["format"] == E.FORMAT == 2
    assert envelope_key(presets.duke(), "steady", GRID)[0] != key
    assert envelope_key(presets.duke(k=10.0), "unsteady", GRID)[0] != key
    assert envelope_key(presets.duke(), "unsteady", E.Grid(10.0, 50.0, 0.5, 4))[0] != key


# --------------------------------------------------------------------------- values
def test_envelope_nodes_are_the_core(env):
    """At grid nodes the envelope is the core: flutter() speeds and tracked loci."""
    for i in (0, 2, 4):
        psi = float(env.psi[i])
        r = flutter(presets.duke(psi), "unsteady", u_max=50.0, n_modes=4, du=0.5)
        assert env.flutter_speed[i] == pytest.approx(r.flutter_speed, rel=1e-12)
        assert env.flutter_at(psi).flutter_speed == pytest.approx(r.flutter_speed, rel=1e-12)
        lc = loci(presets.duke(psi), "unsteady", env.speeds, 4)
        zeta, freq, eta = env.modes_at(psi, 20.0)
        k = int(np.searchsorted(env.speeds, 20.0))
        np.testing.assert_allclose(eta, lc.eta[k], rtol=1e-12)
        np.testing.assert_allclose(zeta, lc.damping_ratio[k], rtol=1e-10, atol=1e-15)


def test_interpolation_in_speed_within_the_linear_bound(env):
    """At a node ψ, ζ between two grid speeds is linear: its error against the exact ζ
    at the cell centre is h²/8·ζ'' (h = 0.5 m/s), with ζ'' from exact loci on a 100×
    finer grid over the cell.  The error is at most that bound and close to it."""
    psi = float(env.psi[2])
    a = int(np.searchsorted(env.speeds, 20.0))
    ua, ub = float(env.speeds[a]), float(env.speeds[a + 1])
    h = ub - ua
    fine = np.linspace(ua, ub, 101)
    z = loci(presets.duke(psi), "unsteady", fine, 4).damping_ratio          # (101, 4)
    d2 = np.abs(np.diff(z, 2, axis=0)).max(axis=0) / (h / 100) ** 2
    zeta, _, _ = env.modes_at(psi, 0.5 * (ua + ub))
    err = np.abs(zeta - z[50])
    bound = h * h / 8 * d2
    assert np.all(err <= 1.02 * bound + 1e-12), (err, bound)
    assert np.all(err >= 0.5 * bound - 1e-12), (err, bound)   # the bound is the error


def test_envelope_between_nodes_within_bound(env):
    """Off-grid: interpolated ζ and U_crit within the bounds measured for this
    (coarse, 15°) grid; the exact refinement equals the core's global search."""
    psi, U = math.radians(37.0), 17.3
    wing = presets.duke(psi)
    ex = E.exact_state(env, psi, U)
    assert ex.converged and ex.method == "newton"
    ref = eigenvalues(wing, "unsteady", U, n=4)
    for e in ex.eta:
        assert np.min(np.abs(ref - e)) <= 1e-8 * abs(e)
    zeta, _, _ = env.modes_at(psi, U)
    assert abs(zeta.min() - ex.zeta.min()) < 0.015
    crit = env.flutter_at(psi)
    exf = E.exact_flutter(env, psi)
    assert crit.speed <= exf.critical_speed + 0.5


def test_exact_state_falls_back_to_tracking(env):
    """Guesses from which Newton lands two modes on one root (mode 1's guess put next to
    mode 0's) are refused: the state is tracked from still air instead, and equals the
    loci's and the Newton refinement from the true guesses."""
    psi, U = math.radians(37.0), 17.3
    eta = env.eta.copy()
    eta[:, :, 1] = eta[:, :, 0] * (1 + 1e-3)
    far = E.Envelope(key="merged", doc=env.doc, psi=env.psi, speeds=env.speeds, eta=eta,
                     flutter_speed=env.flutter_speed, flutter_frequency=env.flutter_frequency,
                     flutter_mode=env.flutter_mode, divergence_speed=env.divergence_speed,
                     converged=env.converged)
    ex = E.exact_state(far, psi, U)
    assert ex.method == "loci" and ex.converged
    lc = loci(presets.duke(psi), "unsteady", speed_grid(U, GRID.du), 4)
    np.testing.assert_allclose(ex.eta, lc.eta[-1], rtol=1e-12)
    np.testing.assert_allclose(ex.eta, E.exact_state(env, psi, U).eta, rtol=1e-8)


def test_measured_error_bound(env):
    """measure_error against the exact core at every cell centre: the bounds docs/ros.md
    gives for this grid (ζ_min ≤ 0.015, U_crit at most 0.5 m/s on the unsafe side), and
    its U_crit error at one centre equals an independent flutter() there."""
    m = measure_error(env)
    assert m["psi_points"] == len(env.psi) - 1 and m["points"] > 100
    assert m["dzeta_min_stable"] <= 0.015 and m["dU_high"] <= 0.5
    mid = 0.5 * float(env.psi[2] + env.psi[3])
    r = flutter(presets.duke(mid), "unsteady", u_max=50.0, n_modes=4, du=0.5)
    crit = min(x for x in (r.flutter_speed, r.divergence_speed) if math.isfinite(x))
    d = env.flutter_at(mid).speed - crit
    one = measure_error(env, psi_cells=[2])
    assert (one["dU_high"] if d > 0 else -one["dU_low"]) == pytest.approx(d, abs=1e-12)
    assert max(m["dU_low"], m["dU_high"]) >= abs(d)


def test_damping_at_is_the_least_of_modes_at(env):
    """The per-input damping margin (plain Python) is modes_at's least ζ and its mode,
    bit for bit, inside and outside the grid (clamped), and NaN where modes_at has one."""
    rng = np.random.default_rng(7)
    pts = list(zip(rng.uniform(-0.2, env.psi[-1] + 0.2, 400), rng.uniform(-5, env.u_max + 5, 400)))
    pts += [(float(p), float(u)) for p in env.psi for u in (0.0, 20.0, env.u_max)]
    for psi, U in pts:
        zeta, _, _ = env.modes_at(psi, U, with_eta=False)
        k = int(np.argmin(zeta))
        assert env.damping_at(psi, U) == (float(zeta[k]), k)
    eta = env.eta.copy()
    eta[1, 10, 2] = np.nan
    bad = E.Envelope(key="nan", doc=env.doc, psi=env.psi, speeds=env.speeds, eta=eta,
                     flutter_speed=env.flutter_speed, flutter_frequency=env.flutter_frequency,
                     flutter_mode=env.flutter_mode, divergence_speed=env.divergence_speed,
                     converged=env.converged)
    z, k = bad.damping_at(float(env.psi[1]), float(env.speeds[10]))
    zeta, _, _ = bad.modes_at(float(env.psi[1]), float(env.speeds[10]), with_eta=False)
    assert math.isnan(z) and k == int(np.argmin(zeta)) == 2


def test_exact_state_least_damping_is_computed_once(env):
    """ExactState.zeta_min (read at every input near the refined state) is its least ζ,
    survives the pipe from the child (pickle) and is NaN without modes."""
    import pickle
    ex = E.exact_state(env, math.radians(37.0), 17.3)
    assert ex.zeta_min == float(ex.zeta.min())
    assert pickle.loads(pickle.dumps(ex)).zeta_min == ex.zeta_min
    assert math.isnan(E.ExactState(0.0, 0.0, np.zeros(0, complex), False, "newton", 0.0).zeta_min)


def test_build_in_this_process_equals_the_pool(env):
    """One process or a pool: the same envelope, bit for bit."""
    g = E.Grid(45.0, 20.0, 1.0, 2)
    a = build_envelope(presets.duke(), "unsteady", g, processes=1)
    b = build_envelope(presets.duke(), "unsteady", g, processes=2)
    assert a.key == b.key
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)
