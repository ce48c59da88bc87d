"""Flutter and divergence against literature, closed forms and the FE model."""
import math

import fe_reference as fe
import numpy as np
import pytest
from helpers import fe_args

from foldwing_core import divergence_speed, flutter, flutter_boundary, presets


@pytest.fixture(scope="module")
def goland():
    return flutter(presets.goland(), "unsteady", u_max=160.0, n_modes=4, du=4.0)


def test_goland_flutter_against_literature(goland):
    """Goland & Luke (1948): 137.2 m/s, 70.7 rad/s (Goland's density 1.2256);
    Liska & Dowell (2009) Sec. III.C: 138.0 m/s; exact strip-theory solutions
    ≈ 137.0 m/s, 70.0 rad/s at ρ∞ = 1.225 (as quoted in issue #2)."""
    r = goland
    assert r.kind == "flutter" and r.converged and r.mode == 1
    assert r.speed == pytest.approx(137.0, rel=5e-4)          # 136.950 m/s
    assert r.frequency * 2 * math.pi == pytest.approx(70.0, rel=5e-4)
    assert r.speed == pytest.approx(137.2, rel=3e-3)
    assert r.speed == pytest.approx(138.0, rel=1e-2)
    assert abs(r.eta.real) < 1e-7 * abs(r.eta)                # neutral at the flutter speed


def test_goland_flutter_against_finite_elements(goland):
    mats = fe.fe_matrices(**fe_args(presets.goland()), n_elem=12)
    eta0 = goland.loci.eta[-1]
    U_fe, eta_fe = fe.fe_flutter("unsteady", mats, goland.loci.eta[30], 160.0, dU=4.0, U0=120.0)
    assert U_fe == pytest.approx(goland.speed, rel=1e-6)
    assert eta_fe.imag == pytest.approx(goland.eta.imag, rel=1e-6)
    assert len(eta0) == 4


def test_torsional_divergence_closed_form():
    """Unswept straight wing (ψ = 0, rigid hinge): at η = 0 torsion decouples,
    q_D = GJ π² / (4 L² · c(1/4 + a/2) · 2π c)  (Bisplinghoff et al., §8-2)."""
    w = presets.goland()
    e_c = w.c * (0.25 + w.a / 2)
    q = w.GJ * math.pi ** 2 / (4 * w.span ** 2 * e_c * 2 * math.pi * w.c)
    U_D = math.sqrt(2 * q / w.rho_inf)
    assert divergence_speed(w, 2 * U_D) == pytest.approx(U_D, rel=1e-10)


# FE flutter speeds (n_elem = 16) of the duke wing, for the second method
@pytest.mark.parametrize("aero,deg", [("steady", 30), ("quasi_steady", 0), ("unsteady", 0),
                                      ("unsteady", 30), ("unsteady", 60), ("unsteady", 90)])
def test_duke_flutter_against_finite_elements(aero, deg):
    wing = presets.duke(math.radians(deg))
    r = flutter(wing, aero, u_max=60.0, n_modes=6, du=1.0)
    assert r.kind == "flutter"
    mats = fe.fe_matrices(**fe_args(wing), n_elem=16)
    k = r.mode
    U0 = max(1.0, math.floor(r.speed) - 1.0)
    i0 = int(np.searchsorted(r.loci.speeds, U0))
    U_fe, eta_fe = fe.fe_flutter(aero, mats, r.loci.eta[i0], 60.0, dU=1.0, U0=U0)
    # FE at n = 16 is within ~1e-6 of the continuum in eigenvalues; the speed
    # inherits it (steady: through the coalescence condition)
    assert U_fe == pytest.approx(r.speed, rel=2e-5)
    assert abs(eta_fe.imag - r.eta.imag) < 1e-4 * abs(r.eta)
    assert k is not None


def test_section_IV_findings():
    """Liska & Dowell Sec. IV: quasi-steady is the most conservative; the
    unsteady flutter speed is not monotonic in ψ (a minimum at an interior ψ)."""
    psi = np.radians([0, 30, 60, 90])
    b = {aero: flutter_boundary(presets.duke(), aero, psi, u_max=60.0, du=1.0)
         for aero in ("steady", "quasi_steady", "unsteady")}
    assert np.all(b["quasi_steady"].speed < b["unsteady"].speed)
    assert np.all(b["quasi_steady"].speed < b["steady"].speed)
    u = b["unsteady"].speed
    assert u[1] < u[0] and u[2] < u[1] and u[3] > u[2]             # 29.3, 24.8, 21.1, 44.9
    assert u[3] > u[0]                # "past a critical fold angle ... beyond a zero fold angle"
    assert len(b["unsteady"].mode_changes) >= 1                     # mode 1 → mode 3 at 90°


def test_quasi_steady_mode_unstable_from_zero_at_90_degrees():
    """At ψ = 90° the first torsion (12.8 Hz) lies below the bending mode it couples
    with (19.9 Hz); without pitch-rate damping the quasi-steady model makes it
    unstable from U = 0+ (model.md §3.2), so it is reported apart from flutter."""
    r = flutter(presets.duke(math.pi / 2), "quasi_steady", u_max=20.0, du=0.5)
    assert r.unstable_from_zero == [1]
    iv = [iv for iv in r.intervals if iv.mode == 1][0]
    assert iv.onset == 0.0 and 6.0 < iv.end < 7.0
    assert r.speed > iv.end


def test_continuity_in_fold_angle_and_hinge_stiffness():
    base = flutter(presets.duke(0.5), "unsteady", u_max=60.0, du=1.0)
    near = flutter(presets.duke(0.5 + 1e-4), "unsteady", u_max=60.0, du=1.0)
    assert abs(near.speed - base.speed) < 1e-2
    stiff = flutter(presets.duke(0.5, k=1e7), "unsteady", u_max=60.0, du=1.0)
    rigid = flutter(presets.duke(0.5, k=math.inf), "unsteady", u_max=60.0, du=1.0)
    assert stiff.speed == pytest.approx(rigid.speed, rel=1e-5)


def test_every_unstable_interval_has_onset_and_end():
    r = flutter(presets.duke(0.0), "steady", u_max=60.0, du=1.0)
    first = r.intervals[0]
    assert first.onset == pytest.approx(r.speed) and 19.0 < first.end < 20.5
    assert r.speed == pytest.approx(15.3143, abs=1e-3)
    # every crossing refined: the mode is neutral at both ends
    assert all(iv.end is None or iv.end > iv.onset for iv in r.intervals)


@pytest.mark.parametrize("aero", ["steady", "quasi_steady", "unsteady"])
def test_first_only_gives_the_same_flutter_point(aero):
    """Stopping the loci at the first onset (what the Fig. 7 sweep uses)
    changes nothing in the flutter point, and tracks less.  ψ = 90° covers the
    quasi-steady mode unstable from 0+, which must not stop the tracking."""
    for psi in (0.0, 0.9, math.pi / 2):
        full = flutter(presets.duke(psi), aero, u_max=60.0, du=1.0)
        first = flutter(presets.duke(psi), aero, u_max=60.0, du=1.0, first_only=True)
        assert (first.kind, first.mode) == (full.kind, full.mode)
        assert first.speed == full.speed and first.frequency == full.frequency
        assert first.divergence_speed == full.divergence_speed
        assert first.unstable_from_zero == full.unstable_from_zero
        assert len(first.loci.speeds) <= len(full.loci.speeds)
        if full.kind == "flutter":
            assert first.loci.speeds[-1] < full.speed + 1.0 + 1e-9


def test_steady_coalescence_is_a_double_root_on_the_axis():
    """The steady onset is where two imaginary-axis roots meet: F and dF/dω
    vanish together there (checked on the real function F(iω) by differences)."""
    from foldwing_core.boundary import characteristic
    r = flutter(presets.duke(0.0), "steady", u_max=20.0, du=1.0)
    w = r.eta.imag
    assert abs(r.eta.real) <= 1e-6 * w
    d = 1e-3 * w
    f = characteristic(presets.duke(0.0), "steady", 1j * np.array([w - d, w, w + d]), r.speed)
    g = np.cos(f.imag) * np.exp(f.real - f.real.max())
    # a double root: g(w ± d) ≈ g''d²/2 on both sides with the same sign, g(w) ≈ 0
    assert g[0] * g[2] > 0
    assert abs(g[1]) < 1e-4 * abs(g[0])


def test_a_real_root_is_not_taken_for_a_coalescing_pair():
    """Steady, ψ = 45°, past divergence: the pair that coalesced at 31.63 m/s
    comes down to the real axis as two real roots s > 0 (a real pair ±η each);
    the smaller passes s = 0 at the divergence speed and goes back to the
    imaginary axis, the larger stays (static divergence).  So mode 1's
    interval ends exactly at the divergence speed, no interval starts between
    it and the next coalescence (49.55 m/s), and the six tracked roots are the
    FE eigenvalues (n = 16), each its own root.  (Before the steady model was
    tracked in s = η², modes 0 and 1 sat on one root, 24.19j, at 38–39 m/s
    and reported a spurious static onset at 39.0 m/s, which this test used to
    expect.)"""
    w = presets.duke(math.radians(45))
    r = flutter(w, "steady", u_max=60.0, du=1.0)
    assert r.converged
    assert r.speed == pytest.approx(31.6302, abs=1e-4)
    assert [(iv.mode, iv.end is None) for iv in r.intervals] == [
        (0, True), (1, False), (2, True), (3, True)]
    assert r.intervals[1].end == pytest.approx(r.divergence_speed, rel=1e-12)
    assert r.intervals[2].onset == pytest.approx(49.5481, abs=1e-4)
    mats = fe.fe_matrices(**fe_args(w), n_elem=16)
    for U in (38.0, 39.0, 40.0):
        eta = r.loci.eta[int(np.searchsorted(r.loci.speeds, U))]
        assert eta[0].real > 0 and eta[0].imag == pytest.approx(0, abs=1e-9 * abs(eta[0]))
        e_fe = fe.fe_eigenvalues("steady", U, eta, mats=mats)
        assert np.all(np.abs(e_fe ** 2 - eta ** 2) <= 2e-5 * np.abs(eta) ** 2)
        assert len({round(abs(e) ** 2, 3) for e in eta}) == 6


def _slow_or_failing(args):
    """Stand-in for one fold angle: the first fails at once, the others are slow."""
    import time as _t
    from foldwing_core import SolverTimeout
    if args[2] == 0.0:
        raise SolverTimeout("flutter() exceeded its time budget of 1 s (time_budget = 1; ...)")
    _t.sleep(3.0)


def test_a_sweep_stops_at_its_first_error(monkeypatch):
    """With a process pool, the first failing angle ends the sweep at once:
    the angles not yet started are cancelled, not waited for (~9 s here)."""
    import time
    import foldwing_core.fold_sweep as fold_sweep
    from foldwing_core import SolverTimeout
    monkeypatch.setattr(fold_sweep, "_one", _slow_or_failing)     # forked workers inherit it
    t0 = time.monotonic()
    with pytest.raises(SolverTimeout):
        flutter_boundary(presets.duke(), "unsteady", [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2],
                         processes=2)
    assert time.monotonic() - t0 < 2.5


def test_a_cancelled_sweep_leaves_no_pool_thread_for_the_exit_hook():
    """Sweep.cancel terminates its workers and waits for the pool's manager
    thread: concurrent.futures' exit hook writes, unlocked, to that thread's
    wake-up pipe, which the thread closes as it ends (a Ctrl-C at the node's
    build printed EBADF from the hook).  Cancelled mid-run: the workers and the
    thread are gone when cancel() returns."""
    from foldwing_core.fold_sweep import Sweep
    import time
    sw = Sweep(presets.duke(), "unsteady", np.radians(np.arange(0.0, 90.0, 2.0)), u_max=60.0,
               processes=2, mp_context="spawn")
    procs = list(sw._pool._processes.values())
    manager = sw._pool._executor_manager_thread
    t_end = time.monotonic() + 60
    while sw.done == 0 and time.monotonic() < t_end:     # the workers are computing
        time.sleep(0.02)
    assert 0 < sw.done < sw.total
    sw.cancel()
    assert not manager.is_alive()
    assert not any(p.is_alive() for p in procs)
