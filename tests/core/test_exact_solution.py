"""The exact solution: characteristic function, closed forms, and the FE second method."""
import math

import fe_reference as fe
import numpy as np
import pytest
from helpers import fe_args

from foldwing_core import Wing, eigenvalues, natural_frequencies, presets
from foldwing_core.boundary import boundary_matrix, characteristic, characteristic_tm
from foldwing_core.spatial import gammas, spatial_roots

UNIFORM = Wing(c=0.1, l1=0.4, l2=0.6, m=2.0, S_y=0.0, I_y=0.01, EI=100.0, GJ=50.0,
               k=math.inf, psi=0.0)


def _same_log(a, b, tol):
    """log F values equal modulo 2πi."""
    d = np.asarray(a) - np.asarray(b)
    return np.all(np.abs(d.real) < tol) and np.all(np.abs(np.angle(np.exp(1j * d.imag))) < tol)


def test_uniform_cantilever_closed_form():
    """ψ = 0, k = ∞, S_y = 0: a uniform cantilever of length ℓ1 + ℓ2.

    Bending ω = (βL)² √(EI/m)/L², βL the roots of 1 + cos βL cosh βL = 0;
    torsion ω = (2n-1)π/(2L) √(GJ/I_y) (Blevins, Formulas for Natural Frequency).
    """
    from scipy.optimize import brentq
    bl = [brentq(lambda x: 1 + math.cos(x) * math.cosh(x), a, b)
          for a, b in ((1.5, 2.5), (4.5, 5.0), (7.5, 8.0))]
    assert bl[0] == pytest.approx(1.87510407, abs=1e-8)
    L = UNIFORM.span
    bend = [x ** 2 / L ** 2 * math.sqrt(100.0 / 2.0) for x in bl]
    tors = [(2 * n - 1) * math.pi / (2 * L) * math.sqrt(50.0 / 0.01) for n in (1, 2, 3)]
    expect = np.sort(bend + tors) / (2 * math.pi)
    got = natural_frequencies(UNIFORM, 6)
    assert np.allclose(got, expect, rtol=1e-8, atol=0)


def test_hinge_position_is_irrelevant_for_a_rigid_unfolded_wing():
    f1 = natural_frequencies(presets.goland(), 4)
    f2 = natural_frequencies(presets.goland(l1=1.0, l2=5.096), 4)
    assert np.allclose(f1, f2, rtol=1e-10)


@pytest.mark.parametrize("aero", ["steady", "quasi_steady", "unsteady"])
@pytest.mark.parametrize("wing", [presets.duke(0.6), presets.goland(), presets.duke(1.4, k=50.0)])
def test_exponential_basis_equals_transfer_matrix(wing, aero):
    """F from the scaled exponential basis (Eq. M30) equals det of the boundary
    conditions on initial states via expm (Eq. M31): two independent routes."""
    rng = np.random.default_rng(1)
    w1 = natural_frequencies(wing, 1)[0] * 2 * math.pi
    eta = w1 * (rng.uniform(-1.0, 0.3, 8) + 1j * rng.uniform(0.05, 4.0, 8))
    assert _same_log(characteristic(wing, aero, eta, 25.0),
                     characteristic_tm(wing, aero, eta, 25.0), 1e-8)


def test_spatial_eigenpairs_solve_eq19():
    wing = presets.duke(0.5)
    eta = np.array([3 + 140j, -20 + 40j, 1 + 900j])
    g1, g2, g3, g4 = gammas(wing, "unsteady", eta, 20.0)
    lam_hat, lam, vec = spatial_roots(g1, g2, g3, g4)
    for i in range(3):
        for k in range(3):
            x, (A, B) = lam_hat[i, k], vec[i, k]
            M = np.array([[g1[i], g2[i] + x ** 2], [g3[i] - x, g4[i]]])
            assert np.abs(M @ [A, B]).max() < 1e-11 * np.abs(M).max()
            assert lam[i, k].real >= 0 and lam[i, k] ** 2 == pytest.approx(x, rel=1e-13)


def _discriminant(wing, aero, eta, U):
    g1, g2, g3, g4 = gammas(wing, aero, np.atleast_1d(eta), U)
    b, c, d = -g3, g2, g1 * g4 - g2 * g3
    return 18 * b * c * d - 4 * b ** 3 * d + b * b * c * c - 4 * c ** 3 - 27 * d * d


def _confluence(wing, aero, U, eta):
    """A zero of the cubic's discriminant in η near ``eta``, by Newton, and the
    smallest gap between its λ̂'s relative to the largest."""
    for _ in range(60):
        h = 1e-7 * abs(eta)
        d0, dp = _discriminant(wing, aero, np.array([eta, eta + h]), U)
        eta -= d0 / ((dp - d0) / h)
    lam_hat = spatial_roots(*gammas(wing, aero, np.array([eta]), U))[0][0]
    gaps = [abs(lam_hat[i] - lam_hat[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    return eta, min(gaps) / np.abs(lam_hat).max()


def test_confluent_spatial_roots_are_not_spurious_eigenvalues():
    """Where two λ̂ coincide (the paper's 'defective' case) the columns of D
    become dependent, so det D vanishes although η is no eigenvalue; F does not."""
    wing, aero, U = presets.duke(0.5), "quasi_steady", 15.0
    eta, gap = _confluence(wing, aero, U, 30.0 + 60.0j)
    assert gap < 1e-6                                                   # confluent
    D, _ = boundary_matrix(wing, aero, np.array([eta]), U)
    s = np.linalg.svd(D[0], compute_uv=False)
    assert s[-1] / s[0] < 1e-5                                          # det D ≈ 0 ...
    ring = eta + 1e-3 * abs(eta) * np.exp(2j * np.pi * np.arange(8) / 8)
    F_ring = characteristic(wing, aero, ring, U)
    F_c = characteristic(wing, aero, np.array([eta]), U)[0]
    assert abs(F_ring.real - F_c.real).max() < 0.05                    # ... F is regular
    assert _same_log(F_c, characteristic_tm(wing, aero, np.array([eta]), U)[0], 1e-6)
    assert all(abs(e - eta) > 1e-2 * abs(eta) for e in eigenvalues(wing, aero, U, 8))


@pytest.mark.parametrize("deg", [0, 30, 60, 90])
def test_still_air_frequencies_against_finite_elements(deg):
    """Duke wing, finite hinge k = 0.55 N·m/rad: FE (Hermite bending, cubic
    torsion) converges to the exact frequencies as h⁴; the Richardson
    extrapolation of n = 16, 32 lands 10x closer than n = 32 itself."""
    wing = presets.duke(math.radians(deg))
    exact = natural_frequencies(wing, 6)
    e = {n: fe.fe_natural_frequencies(**fe_args(wing), n_elem=n) for n in (8, 16, 32)}
    err = {n: np.abs(e[n] / exact - 1) for n in e}
    assert np.all(err[16] < err[8] / 8) and np.all(err[32] < err[16] / 8)
    assert err[32].max() < 3e-7
    rich = (16 * e[32] - e[16]) / 15
    assert np.all(np.abs(rich / exact - 1) < np.maximum(0.1 * err[32], 1e-11))


@pytest.mark.parametrize("aero", ["steady", "quasi_steady", "unsteady"])
def test_aeroelastic_eigenvalues_against_finite_elements(aero):
    """ψ = 30°, U = 20 m/s: the complex eigenvalues of the FE model with the same
    strip theory converge to ours (relative error ≤ 2e-8 at n = 32)."""
    wing = presets.duke(math.radians(30))
    ex = eigenvalues(wing, aero, 20.0, 4)
    err = [np.abs(fe.fe_eigenvalues(aero, 20.0, ex, **fe_args(wing), n_elem=n) / ex - 1).max()
           for n in (8, 16, 32)]
    assert err[1] < err[0] / 8 and err[2] < err[1] / 8 and err[2] < 2e-8


def test_conjugate_symmetry_of_F():
    wing = presets.duke(0.7)
    eta = np.array([3 + 100j, -40 + 10j, 5 + 700j])
    for aero in ("steady", "quasi_steady", "unsteady"):
        assert _same_log(characteristic(wing, aero, eta.conj(), 22.0),
                         characteristic(wing, aero, eta, 22.0).conj(), 1e-9)


def test_closed_form_cubic_against_companion_eigenvalues():
    """The closed-form spatial roots (Cardano + deflation + one Newton step)
    against LAPACK's companion-matrix eigenvalues, over coefficients spanning
    twelve decades: the same roots, with residuals no larger than LAPACK's.
    (The plain Cardano formula fails this: it loses all digits of the small
    root when the roots' moduli differ by ~1e6.)"""
    from foldwing_core.spatial import _cubic_roots
    rng = np.random.default_rng(7)
    n = 20000
    g1, g2, g3, g4 = ((rng.normal(size=n) + 1j * rng.normal(size=n)) * 10 ** rng.uniform(-6, 6, n)
                      for _ in range(4))
    a2, a1, a0 = -g3, g2, g1 * g4 - g2 * g3
    ours = _cubic_roots(a2, a1, a0)
    comp = np.zeros((n, 3, 3), complex)
    comp[:, 0] = np.stack([-a2, -a1, -a0], -1)
    comp[:, 1, 0] = comp[:, 2, 1] = 1.0
    ref = np.linalg.eigvals(comp)

    def rel_residual(x):
        A2, A1, A0 = a2[:, None], a1[:, None], a0[:, None]
        p = ((x + A2) * x + A1) * x + A0
        size = np.abs(x) ** 3 + np.abs(A2 * x * x) + np.abs(A1 * x) + np.abs(A0)
        return np.abs(p) / size
    assert rel_residual(ours).max() <= max(rel_residual(ref).max(), 1e-13)
    # every LAPACK root has a partner among ours, to the conditioning of the root
    dist = np.abs(ref[:, :, None] - ours[:, None, :]).min(-1)
    assert np.quantile(dist / np.abs(ref), 0.999) < 1e-12
    assert (dist / np.abs(ref).max(-1, keepdims=True)).max() < 1e-12


@pytest.mark.parametrize("aero, eta0", [("quasi_steady", -277.72 + 2391.56j),
                                        ("unsteady", 286.99 + 2409.91j)])
def test_f_is_right_next_to_a_genuine_confluence(aero, eta0):
    """At a double λ̂ away from η = 0 (found by Newton on the discriminant),
    within round-off of it, where the cubic's Newton polish meets p' ≈ 0:
    the exponential basis (or its fallback) must still give the transfer
    matrix's F.  (Found by review: an unguarded polish threw a double root
    O(1) away, past the gap test, and F was wrong in every digit.)"""
    wing, U = presets.duke(0.5), 15.0
    eta, gap = _confluence(wing, aero, U, eta0)
    assert gap < 1e-5 and abs(eta) > 1e3                                # confluent, not η = 0
    rng = np.random.default_rng(3)
    ring = eta * (1 + 10 ** rng.uniform(-17, -13, 200) * np.exp(2j * np.pi * rng.uniform(size=200)))
    assert _same_log(characteristic(wing, aero, ring, U), characteristic_tm(wing, aero, ring, U), 1e-6)


def test_static_transfer_is_expm_of_the_state_matrix():
    """spatial.static_transfer (closed form at η = 0) against scipy's expm of
    K* (γ2 = γ4 = 0) over |γ3 y²| from 1e-8 to ~1e3 on both sides of the
    series/closed-form switch at 1, oscillatory and growing torsion: to
    1e-15·max(1, ‖K* y‖₁) of the largest entry, the round-off of expm's
    scaling and squaring, which squares more often the larger the norm
    (seen: ≤ 5.6e-16·‖K* y‖₁)."""
    from scipy.linalg import expm
    from foldwing_core.spatial import state_matrix, static_transfer
    rng = np.random.default_rng(3)
    g1 = rng.normal(size=200) * 10 ** rng.uniform(-3, 3, 200) + 0j
    g3 = rng.choice([-1.0, 1.0], 200) * 10 ** rng.uniform(-8, 3, 200) * np.exp(
        1j * rng.uniform(-0.2, 0.2, 200))
    g3[:8] = [1.0, -1.0, 1.0 + 1e-12, -1.0 - 1e-12, 0.999999, -1.000001, 0.0, 1e-300]
    ys = [0.25, 0.75, 1.0]
    T = static_transfer(g1, g3, ys)
    for m, y in enumerate(ys):
        K = state_matrix(g1, 0 * g1, g3, 0 * g1) * y
        E = expm(K)
        err = np.abs(T[:, m] - E).max(axis=(1, 2)) / np.abs(E).max(axis=(1, 2))
        assert (err < 1e-15 * np.maximum(1.0, np.abs(K).sum(axis=1).max(axis=1))).all()


def test_numpy_expm_is_scipys():
    """spatial.expm (batched Padé(13), the numpy path's transfer matrices, which
    no longer import scipy.linalg) against scipy's expm on random complex 6×6
    matrices with ‖A‖₁ from ~0.07 to ~400 (no scaling up to θ13 = 5.37, up to 7
    squarings beyond): to 1e-15·max(1, ‖A‖₁) of the largest entry, the
    round-off of scaling and squaring (seen: ≤ 2.5e-16·‖A‖₁).  A matrix that is
    not finite gives nan (and leaves the others alone); the zero matrix, I to 1 ulp."""
    from scipy.linalg import expm
    from foldwing_core.spatial import expm as np_expm
    rng = np.random.default_rng(7)
    A = (rng.normal(size=(600, 6, 6)) + 1j * rng.normal(size=(600, 6, 6))) * np.repeat(
        10 ** np.linspace(-2, 1.5, 6), 100)[:, None, None]
    norm = np.abs(A).sum(axis=1).max(axis=1)
    assert norm.min() < 0.5 and norm.max() > 300
    E, R = np_expm(A), expm(A)
    err = np.abs(E - R).max(axis=(1, 2)) / np.abs(R).max(axis=(1, 2))
    assert (err < 1e-15 * np.maximum(1.0, norm)).all(), err.max()
    A[3, 2, 1] = np.nan
    E2 = np_expm(A[:5])
    assert np.isnan(E2[3]).all() and np.array_equal(E2[[0, 1, 2, 4]], E[[0, 1, 2, 4]])
    assert np.abs(np_expm(np.zeros((2, 6, 6))) - np.eye(6)).max() <= 2.3e-16


def test_numpy_path_imports_no_scipy_linalg():
    """The numpy path (the CLI's one-case commands, kernel.numpy_path) runs a
    flutter search whose still-air scan meets confluent points (the transfer
    matrix fallback) without importing scipy.linalg (~0.3 s of a CLI run)."""
    import subprocess
    import sys
    code = ("import sys, math\n"
            "from foldwing_core import kernel, flutter, presets, spatial\n"
            "calls = []\n"
            "f = spatial.transfer\n"
            "spatial.transfer = lambda *a: calls.append(1) or f(*a)\n"
            "with kernel.numpy_path():\n"
            "    r = flutter(presets.duke(math.radians(30)), 'unsteady', u_max=30.0, n_modes=3)\n"
            "print(r.kind, len(calls) > 0, 'scipy.linalg' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == ["flutter", "True", "False"], out


def test_static_characteristic_is_the_transfer_matrix_at_eta_zero():
    """log F(0; U) from the closed form against characteristic_tm at η = 0 (the
    form it replaces in the divergence search) on the presets and random
    wings, to 1e-12 (the transfer matrix's own digits); the same sign of
    cos Im log F (what the divergence scan reads) at every speed; one speed
    alone bit-identical to the same speed within an array."""
    from foldwing_core.boundary import static_characteristic
    from helpers import random_wings
    us = np.linspace(0.0, 400.0, 81)
    for wing in [presets.goland(), presets.duke(0.0), presets.duke(1.2),
                 presets.duke(math.pi / 2), *random_wings(3, 4)]:
        a = static_characteristic(wing, us)
        b = characteristic_tm(wing, "steady", 0.0, us)
        assert np.abs(np.expm1(a - b)).max() < 1e-12
        assert np.array_equal(np.sign(np.cos(a.imag)), np.sign(np.cos(b.imag)))
        assert np.array_equal(np.array([static_characteristic(wing, u)[0] for u in us[::8]]),
                              a[::8])
