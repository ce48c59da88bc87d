"""Exact flutter sensitivities (foldwing_core.sensitivity) against independent references:
central differences of flutter() and divergence_speed(), and two exact scaling laws of
the equations of motion that involve no difference at all."""
import math

import pytest

from foldwing_core import divergence_speed, flutter, presets
from foldwing_core.flutter import RTOL
from foldwing_core.sensitivity import flutter_sensitivity

U_MAX, N = 60.0, 4


def _fd(wing, aero, name, rel):
    """Central difference of flutter()'s U_F and f in ``name`` with step rel·value."""
    x = getattr(wing, name)
    h = rel * x
    up, um = (flutter(wing.replace(**{name: x + s * h}), aero, u_max=U_MAX, n_modes=N,
                      first_only=True) for s in (1, -1))
    return ((up.flutter_speed - um.flutter_speed) / (2 * h),
            (up.frequency - um.frequency) / (2 * h), up.flutter_speed)


@pytest.mark.parametrize("aero,params", [("unsteady", ("k", "psi", "EI")),
                                         ("quasi_steady", ("GJ", "S_y")),
                                         ("steady", ("k", "psi", "m"))])
def test_derivatives_match_central_differences_of_flutter(aero, params):
    """The IFT derivative against central differences D(h) of flutter() at h = 1e-2 and
    2e-2 of the value.  D(h) has two errors: truncation c·h², estimated from the pair as
    |D(h) − D(2h)|/3, and the noise of U_F itself, which flutter() locates to RTOL
    (1e-6) relative: ≤ 2·RTOL·U_F/(2h).  The exact derivative must lie within twice
    their sum of D(h) — and the Richardson value (4D(h) − D(2h))/3 must be closer than
    D(h), which shows the difference converges onto it (and not onto something 1e-4 away).
    Steady: the derivative of a coalescence onset (Eq. S2)."""
    wing = presets.duke(0.5, k=0.55)
    s = flutter_sensitivity(wing, aero, params, u_max=U_MAX, n_modes=N)
    assert s.kind == ("coalescence" if aero == "steady" else "crossing")
    assert s.note == ""
    for p in params:
        d1, f1, U = _fd(wing, aero, p, 1e-2)
        d2, f2, _ = _fd(wing, aero, p, 2e-2)
        h = 1e-2 * getattr(wing, p)
        for exact, a, b, noise in ((s.dspeed[p], d1, d2, 2 * RTOL * U / (2 * h)),
                                   (s.dfrequency[p], f1, f2, None)):
            if noise is None:       # f at the onset is as good as U there: f·RTOL-ish
                noise = 2 * RTOL * max(abs(s.frequency), 1.0) / (2 * h)
            trunc = abs(a - b) / 3
            assert abs(exact - a) <= 2 * (trunc + noise), (p, exact, a, b)
            rich = (4 * a - b) / 3
            assert abs(exact - rich) <= abs(exact - a) + 2 * noise, (p, exact, a, rich)


def test_polished_point_is_the_flutter_point():
    """Newton polishes flutter()'s point (known to RTOL) without leaving it."""
    wing = presets.duke(0.5)
    s = flutter_sensitivity(wing, "unsteady", ["k"], u_max=U_MAX, n_modes=N)
    r = s.result
    assert s.speed == pytest.approx(r.flutter_speed, rel=2 * RTOL)
    assert s.frequency == pytest.approx(r.frequency, rel=1e-5)
    assert s.mode == r.mode == 1


@pytest.mark.parametrize("aero", ["unsteady", "quasi_steady", "steady"])
def test_exact_scaling_laws(aero):
    """Two exact invariances of the equations of motion (and of all three aero models,
    whose loads depend on ρ, U and η only through ρU², ρUη, ρη² and η/U):

    * masses, stiffnesses and ρ∞ all times λ: nothing changes, so by Euler's theorem
      Σ p·∂U_F/∂p = 0 over p ∈ {m, S_y, I_y, EI, GJ, k, ρ∞}, and the same for ω_F;
    * stiffnesses times λ²: time runs λ times faster, η and U scale by λ, so
      Σ p·∂U_F/∂p = U_F/2 and Σ p·∂ω_F/∂p = ω_F/2 over p ∈ {EI, GJ, k}.

    The sums cancel terms of size |p·∂U/∂p| ~ 1–20 m/s to the accuracy of the
    derivatives (~1e-9 relative, module docstring; measured 1e-12 for the unsteady and
    steady models, 7e-10 for the quasi-steady): held to 1e-8 of U_F."""
    wing = presets.duke(0.5)
    mass = ("m", "S_y", "I_y", "EI", "GJ", "k", "rho_inf")
    s = flutter_sensitivity(wing, aero, mass, u_max=U_MAX, n_modes=N)
    terms_u = [getattr(wing, p) * s.dspeed[p] for p in mass]
    terms_f = [getattr(wing, p) * s.dfrequency[p] for p in mass]
    assert max(map(abs, terms_u)) > 1.0
    assert abs(sum(terms_u)) < 1e-8 * s.speed
    assert abs(sum(terms_f)) < 1e-8 * s.frequency
    stiff = ("EI", "GJ", "k")
    assert sum(getattr(wing, p) * s.dspeed[p] for p in stiff) == pytest.approx(
        s.speed / 2, rel=1e-8)
    assert sum(getattr(wing, p) * s.dfrequency[p] for p in stiff) == pytest.approx(
        s.frequency / 2, rel=1e-8)


def test_steady_coalescence_in_air_density_closed_form():
    """The steady loads depend on ρ∞ and U only through ρ∞U²: at a coalescence
    dU_F/dρ∞ = −U_F/(2ρ∞) and dω_F/dρ∞ = 0 exactly."""
    wing = presets.duke(0.5)
    s = flutter_sensitivity(wing, "steady", ["rho_inf"], u_max=U_MAX, n_modes=N)
    assert s.dspeed["rho_inf"] == pytest.approx(-s.speed / (2 * wing.rho_inf), rel=1e-8)
    assert abs(s.dfrequency["rho_inf"]) < 1e-8 * s.frequency


def test_divergence_derivative_matches_central_difference():
    """dU_D/dp = −F_p/F_U at η = 0 against a central difference of divergence_speed(),
    which is refined to 1e-12: with h = 1e-3 of the value the noise is ≲ 1e-9 and the
    truncation ~h² ≈ 1e-6 relative: held to 1e-5."""
    wing = presets.duke(0.5)
    s = flutter_sensitivity(wing, "unsteady", ["GJ", "psi", "rho_inf"], u_max=U_MAX, n_modes=N)
    assert math.isfinite(s.divergence_speed)
    for p in s.params:
        x = getattr(wing, p)
        h = 1e-3 * x
        fd = (divergence_speed(wing.replace(**{p: x + h}), U_MAX)
              - divergence_speed(wing.replace(**{p: x - h}), U_MAX)) / (2 * h)
        assert s.ddivergence[p] == pytest.approx(fd, rel=1e-5), p


def test_at_a_bound_of_the_fold_angle():
    """At ψ = 0 the stencil is one-sided; F depends on ψ through cos ψ and sin²ψ only,
    both even, so dU_F/dψ = 0 there exactly (to the one-sided stencil's error)."""
    s = flutter_sensitivity(presets.duke(0.0), "unsteady", ["psi"], u_max=U_MAX, n_modes=N)
    assert abs(s.dspeed["psi"]) < 1e-6 * s.speed
    # and away from 0 the one-sided stencil agrees with the central one
    fwd = flutter_sensitivity(presets.duke(1e-3), "unsteady", ["psi"], u_max=U_MAX, n_modes=N)
    d, _, _ = _fd(presets.duke(1e-3), "unsteady", "psi", 0.5)
    assert fwd.dspeed["psi"] == pytest.approx(d, rel=1e-2, abs=1e-3)


def test_refusals_name_the_reason():
    with pytest.raises(ValueError, match="k = inf"):
        flutter_sensitivity(presets.duke(0.5, k=math.inf), "unsteady", ["k"])
    with pytest.raises(ValueError, match="not a Wing field"):
        flutter_sensitivity(presets.duke(0.5), "unsteady", ["hinge"])
    # no flutter below u_max: nan derivatives and the reason
    s = flutter_sensitivity(presets.duke(0.5), "unsteady", ["EI"], u_max=10.0, n_modes=N)
    assert s.kind == "none" and math.isnan(s.dspeed["EI"]) and "no flutter" in s.note
