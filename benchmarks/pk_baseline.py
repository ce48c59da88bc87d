"""The rival a user would write instead of us (issue 17): assumed modes + Theodorsen + p-k.

    python benchmarks/pk_baseline.py [--quick]

A Rayleigh–Ritz model of a uniform, straight cantilever: exact clamped–free
bending modes W_i and torsion modes Θ_j as the basis, mass and stiffness by
Gauss–Legendre quadrature, Theodorsen's strip loads (the same physics as our
"unsteady" model on the imaginary axis: C(k) = D(ik)), and the classic p-k
iteration per tracked mode: at speed U the aerodynamic matrix Q(ik) =
Q_R + iQ_I is taken at the reduced frequency of the mode's current estimate,
k = ωb/U, its imaginary part as a damping (p/ω)Q_I, the quadratic eigenproblem
is solved, ω is replaced by Im p, and so on until ω stops changing.  The
flutter speed is bracketed on a speed sweep and refined by Brent's method on
Re p(U).  Written from the theory for this comparison; no library code of
foldwing is used by the baseline itself.

Where it applies: a single cantilever basis describes one uniform beam from
root to tip.  That is the Goland wing, and the duke wing at ψ = 0 only with its
hinge locked (k = ∞).  The real duke wing has a hinge spring (k = 0.55 N·m/rad:
the slope jumps at the hinge) and, at ψ ≠ 0, two non-collinear segments: no
single cantilever basis spans its modes.  The benchmark says so and shows
what the locked-hinge basis would predict for it.

The benchmark prints, per wing: the converged exact flutter speed (Brent on
Re η(U) of the exact determinant, Newton to 1e-14); our `flutter()` (4 modes)
and p-k on a ladder of modes and tolerances, both on the same speed grid
(p-k's sweep step is our ``du``), each with its error and time; the
cheapest p-k that reaches 1e-6 and the ratio of times; then, away from
flutter, p-k's damped roots against our exact loci.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig, eigh
from scipy.optimize import brentq
from scipy.special import hankel2

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from foldwing_core import flutter, loci, presets  # noqa: E402
from foldwing_core.solve import _still_air, refine  # noqa: E402


# --------------------------------------------------------------------------- the beam
@dataclass(frozen=True)
class Beam:
    """A uniform straight cantilever: span ``ell`` (m), per unit span m (kg/m),
    S_y (kg), I_y (kg·m) about the elastic axis, EI, GJ (N·m²); chord c (m),
    elastic axis at a·b aft of mid-chord (b = c/2), air density rho (kg/m³)."""
    ell: float
    m: float
    S_y: float
    I_y: float
    EI: float
    GJ: float
    c: float
    a: float
    rho: float

    @classmethod
    def from_wing(cls, wing) -> "Beam":
        """The cantilever of an unfolded wing with a locked hinge; ValueError otherwise."""
        if wing.psi != 0.0 or not math.isinf(wing.k):
            raise ValueError(f"a single cantilever basis needs psi = 0 and k = inf "
                             f"(got psi = {wing.psi:g} rad, k = {wing.k:g} N*m/rad)")
        return cls(wing.span, wing.m, wing.S_y, wing.I_y, wing.EI, wing.GJ,
                   wing.c, wing.a, wing.rho_inf)


def bending_roots(n: int) -> np.ndarray:
    """β_i ℓ, i = 1..n: the roots of 1 + cos x cosh x = 0 (clamped–free),
    solved as cos x + 1/cosh x = 0, which has the same roots and no overflow."""
    g = lambda x: math.cos(x) + 1.0 / math.cosh(x)             # noqa: E731
    return np.array([brentq(g, (i - 0.5) * math.pi - 0.5, (i - 0.5) * math.pi + 0.5,
                            xtol=1e-15, rtol=1e-15) for i in range(1, n + 1)])


def bending_modes(n: int, ell: float, y: np.ndarray):
    """W_i(y) and W_i''(y) (n, len(y)) of the clamped–free beam, unit-free.

    W = cosh βy − cos βy − σ(sinh βy − sin βy), written as
    ½(1−σ)e^{βy} + ½(1+σ)e^{−βy} − cos βy + σ sin βy with 1 − σ in a form
    without cancellation: the textbook form loses e^{βℓ} of its digits
    (half of them by the 8th mode)."""
    bl = bending_roots(n)[:, None]
    b = bl / ell
    e = np.exp(-bl)
    sh, s, co = 0.5 * (1 - e * e) / e, np.sin(bl), np.cos(bl)
    den = sh + s
    sigma = (0.5 * (1 + e * e) / e + co) / den
    one_minus = (s - co - e) / den                        # 1 − σ, exactly
    x = b * y[None, :]
    grow = 0.5 * one_minus * np.exp(x)                    # ≤ e^{β(y−ℓ)}: bounded
    decay = 0.5 * (1 + sigma) * np.exp(-x)
    W = grow + decay - np.cos(x) + sigma * np.sin(x)
    W2 = b * b * (grow + decay + np.cos(x) - sigma * np.sin(x))
    return W, W2


def torsion_modes(n: int, ell: float, y: np.ndarray):
    """Θ_j = sin γ_j y and Θ_j', γ_j = (2j−1)π/(2ℓ) (fixed–free)."""
    g = ((2 * np.arange(1, n + 1) - 1) * math.pi / (2 * ell))[:, None]
    return np.sin(g * y[None, :]), g * np.cos(g * y[None, :])


def theodorsen_C(k):
    """Theodorsen's C(k) = H1⁽²⁾(k) / (H1⁽²⁾(k) + i H0⁽²⁾(k)), k > 0."""
    h1 = hankel2(1, k)
    return h1 / (h1 + 1j * hankel2(0, k))


# --------------------------------------------------------------------------- the Ritz model
class AssumedModes:
    """Rayleigh–Ritz model with ``n_b`` bending and ``n_t`` torsion modes.

    Coordinates x = [q_1..q_nb, p_1..p_nt] with h = Σ W_i q_i (down), φ = Σ Θ_j p_j
    (nose up).  Equations of motion M ẍ + K x + A(η) x = 0, A the generalised
    strip loads: +∫W L on the bending rows, −∫Θ M_EA on the torsion rows.
    """

    def __init__(self, beam: Beam, n_b: int, n_t: int, n_gauss: int | None = None):
        self.beam, self.n_b, self.n_t = beam, n_b, n_t
        ng = n_gauss or 8 * max(n_b, n_t) + 24       # products of modes exactly, to round-off
        xg, wg = np.polynomial.legendre.leggauss(ng)
        y = 0.5 * beam.ell * (xg + 1.0)
        w = 0.5 * beam.ell * wg
        W, W2 = bending_modes(n_b, beam.ell, y)
        T, T1 = torsion_modes(n_t, beam.ell, y)
        self.Iww, self.Iwt, self.Itt = (W * w) @ W.T, (W * w) @ T.T, (T * w) @ T.T
        n = n_b + n_t
        self.M = np.zeros((n, n))
        self.M[:n_b, :n_b] = beam.m * self.Iww
        self.M[:n_b, n_b:] = beam.S_y * self.Iwt
        self.M[n_b:, :n_b] = beam.S_y * self.Iwt.T
        self.M[n_b:, n_b:] = beam.I_y * self.Itt
        self.K = np.zeros((n, n))
        self.K[:n_b, :n_b] = beam.EI * (W2 * w) @ W2.T
        self.K[n_b:, n_b:] = beam.GJ * (T1 * w) @ T1.T
        self.Minv = np.linalg.inv(self.M)

    def still_air(self) -> np.ndarray:
        """Still-air frequencies, rad/s (ascending): in air at U = 0 the loads are
        the apparent mass alone, A(iω) = −ω²M_a, so ω² are the eigenvalues of
        (K, M + M_a), where the p-k sweep starts (as the exact loci do)."""
        M_a = -self.aero(1.0, 0.0).real
        return np.sqrt(eigh(self.K, self.M + M_a, eigvals_only=True))

    def aero(self, omega: float, U: float) -> np.ndarray:
        """A(iω) (n, n) complex: the generalised Theodorsen loads of harmonic motion."""
        bm = self.beam
        b, a, rho = 0.5 * bm.c, bm.a, bm.rho
        s = 1j * omega
        C = theodorsen_C(omega * b / U) if U > 0 else 0.0
        # lift (up) and moment about the EA (nose up) per unit h (down) and α:
        # L = πρb²(ḧ + Uα̇ − baα̈) + 2πρUbC[ḣ + Uα + b(½−a)α̇]
        # M = πρb²[baḧ − Ub(½−a)α̇ − b²(⅛+a²)α̈] + 2πρUb²(a+½)C[ḣ + Uα + b(½−a)α̇]
        w_h, w_a = s, U + b * (0.5 - a) * s               # the ¾-chord downwash per h, α
        L_h = math.pi * rho * b * b * s * s + 2 * math.pi * rho * U * b * C * w_h
        L_a = math.pi * rho * b * b * (U * s - b * a * s * s) + 2 * math.pi * rho * U * b * C * w_a
        M_h = math.pi * rho * b ** 3 * a * s * s + 2 * math.pi * rho * U * b * b * (a + 0.5) * C * w_h
        M_a = (math.pi * rho * b * b * (-U * b * (0.5 - a) * s - b * b * (0.125 + a * a) * s * s)
               + 2 * math.pi * rho * U * b * b * (a + 0.5) * C * w_a)
        nb = self.n_b
        A = np.empty((nb + self.n_t,) * 2, complex)
        A[:nb, :nb] = L_h * self.Iww
        A[:nb, nb:] = L_a * self.Iwt
        A[nb:, :nb] = -M_h * self.Iwt.T
        A[nb:, nb:] = -M_a * self.Itt
        return A

    def pk_roots(self, omega: float, U: float) -> np.ndarray:
        """The roots p of det[p²M + (p/ω)A_I + K + A_R] = 0, A = A(iω): the p-k
        eigenproblem at the reduced frequency ωb/U, as a first-order system."""
        A = self.aero(omega, U)
        n = self.M.shape[0]
        Z = np.zeros((2 * n, 2 * n))
        Z[:n, n:] = np.eye(n)
        Z[n:, :n] = -self.Minv @ (self.K + A.real)
        Z[n:, n:] = -self.Minv @ A.imag / omega
        return eig(Z, right=False, check_finite=False)

    def pk_mode(self, U: float, p0: complex, tol: float, maxiter: int = 200) -> complex:
        """p-k iteration for the mode whose root is near ``p0`` (Im p0 > 0):
        ω ← Im p of the root nearest the last one, until |Δω| ≤ tol·ω."""
        p, omega = p0, p0.imag
        for _ in range(maxiter):
            roots = self.pk_roots(omega, U)
            roots = roots[roots.imag > 0]
            p = roots[np.argmin(np.abs(roots - p))]
            if abs(p.imag - omega) <= tol * omega:
                return p
            omega = p.imag
        raise RuntimeError(f"p-k did not converge at U = {U} m/s (omega = {omega})")

    def sweep(self, speeds, n_modes: int, tol: float) -> np.ndarray:
        """p-k roots (len(speeds), n_modes), each mode continued from still air."""
        p = 1j * self.still_air()[:n_modes]
        out = np.empty((len(speeds), n_modes), complex)
        for i, U in enumerate(speeds):
            p = np.array([self.pk_mode(U, pk, tol) for pk in p])
            out[i] = p
        return out

    def flutter(self, u_max: float, du: float, n_modes: int, tol: float):
        """(U_F, p at U_F): sweep every ``du``, then Brent on Re p(U) to tol·U."""
        speeds = np.arange(0.0, u_max + 0.5 * du, du)
        ps = self.sweep(speeds, n_modes, tol)
        hit = [(i, k) for i in range(1, len(speeds)) for k in range(n_modes)
               if ps[i - 1, k].real <= 0 < ps[i, k].real]
        if not hit:
            return math.nan, complex("nan")
        i, k = min(hit)
        start = ps[i - 1, k]
        f = lambda U: self.pk_mode(U, start, tol).real            # noqa: E731
        U = brentq(f, speeds[i - 1], speeds[i], xtol=tol * speeds[i], rtol=1e-15)
        return U, self.pk_mode(U, start, tol)


# --------------------------------------------------------------------------- exact reference
def exact_flutter(wing, u_max: float, n_modes: int = 4):
    """The converged exact flutter speed: our flutter point, then Brent on Re η(U)
    with Newton to 1e-14 at every speed, to 1e-13 in U."""
    res = flutter(wing, "unsteady", u_max=u_max, n_modes=n_modes, time_budget=math.inf)
    e0 = res.eta

    def re(U):
        return refine(wing, "unsteady", U, e0, tol=1e-14, maxiter=60).eta.real
    U0 = res.speed
    U = brentq(re, U0 * (1 - 1e-4), U0 * (1 + 1e-4), xtol=1e-13 * U0, rtol=1e-15)
    return U, refine(wing, "unsteady", U, e0, tol=1e-14).eta


def best_time(fn, repeat: int):
    """Best wall and CPU time of ``repeat`` runs (our still-air cache cleared
    before each) and the result.  On a loaded machine the CPU time of this
    single-threaded process is the steadier of the two."""
    wall, cpu, out = math.inf, math.inf, None
    for _ in range(repeat):
        _still_air.cache_clear()
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        cpu = min(cpu, time.process_time() - c)
        wall = min(wall, time.perf_counter() - t)
    return (wall, cpu), out


#: (bending modes, torsion modes, p-k tolerance), cheapest first
LADDER = [(2, 2, 1e-4), (2, 2, 1e-7), (3, 3, 1e-7), (4, 4, 1e-7), (4, 4, 1e-9),
          (6, 6, 1e-9), (8, 8, 1e-10)]


def compare(name: str, wing, u_max: float, du_pk: float, repeat: int, ladder=LADDER):
    """Print the flutter comparison for one wing.  Returns a dict: ``ours``
    (wall, CPU) s and ``err_ours``; ``pk`` (label, wall, CPU, error) of the
    cheapest p-k at ≤ 1e-6, or None; ``U_ref`` m/s.  The two times returned
    for the ratio are from alternated runs of ours and that p-k."""
    beam = Beam.from_wing(wing)
    U_ref, eta_ref = exact_flutter(wing, u_max)
    # ours on the p-k sweep's grid: both methods sample stability every du_pk
    # and refine the crossing (ours exactly, p-k by Brent on its Re p)
    (t_ours, c_ours), res = best_time(lambda: flutter(wing, "unsteady", u_max=u_max, n_modes=4,
                                                      du=du_pk), repeat)
    err_ours = abs(res.speed / U_ref - 1)
    print(f"\n{name}: exact flutter speed {U_ref:.10f} m/s at {eta_ref.imag / (2 * math.pi):.6f} Hz")
    print(f"   {'method':34} {'U_F [m/s]':>16} {'rel. error':>10} {'wall [ms]':>10} {'CPU [ms]':>9}")
    print(f"   {'ours: flutter(u_max=%g, du=%g)' % (u_max, du_pk):34} {res.speed:16.10f} "
          f"{err_ours:10.1e} {t_ours * 1e3:10.1f} {c_ours * 1e3:9.1f}")
    hit = None
    for nb, nt, tol in ladder:
        def run():
            model = AssumedModes(beam, nb, nt)
            return model.flutter(u_max, du_pk, min(4, nb + nt), tol)
        (t, c), (U, _) = best_time(run, repeat)
        err = abs(U / U_ref - 1)
        label = f"p-k {nb}+{nt} modes, tol {tol:.0e}"
        print(f"   {label:34} {U:16.10f} {err:10.1e} {t * 1e3:10.1f} {c * 1e3:9.1f}")
        if hit is None and err <= 1e-6:
            hit = (label, t, c, err, (nb, nt, tol))
    if hit:
        # the ratio itself measured side by side: this shared machine's speed
        # drifts by up to 2x between the rows above, so ours and that p-k are
        # timed alternately, 2·repeat + 1 times each, and the best of each taken
        nb, nt, tol = hit[4]
        model_runs = [lambda: flutter(wing, "unsteady", u_max=u_max, n_modes=4, du=du_pk),
                      lambda: AssumedModes(beam, nb, nt).flutter(u_max, du_pk,
                                                                 min(4, nb + nt), tol)]
        best = [(math.inf, math.inf), (math.inf, math.inf)]
        for _ in range(2 * repeat + 1):
            for j, run in enumerate(model_runs):
                (t, c), _ = best_time(run, 1)
                best[j] = (min(best[j][0], t), min(best[j][1], c))
        (t_ours, c_ours), (t_pk, c_pk) = best
        hit = (hit[0], t_pk, c_pk, hit[3])
        print(f"   at 1e-6: ours {err_ours:.0e}, {hit[0]} {hit[3]:.0e}: p-k / ours = "
              f"{t_pk / t_ours:.2f}x wall, {c_pk / c_ours:.2f}x CPU (alternated, best of "
              f"{2 * repeat + 1}: ours {t_ours * 1e3:.1f} ms, p-k {t_pk * 1e3:.1f} ms)")
    else:
        print("   p-k did not reach 1e-6 on this ladder")
    return dict(ours=(t_ours, c_ours), err_ours=err_ours, pk=hit, U_ref=U_ref)


def damped_roots(name: str, wing, U_F: float, n_modes: int = 4):
    """p-k (8+8 modes, converged in ω) against the exact loci below flutter.

    Both track the same still-air modes on the same speed grid (every 2.5 %
    of U_F), mode k against mode k; a p-k root more than 10 % away from the
    exact one, or on the same root as another tracked mode, is flagged."""
    beam = Beam.from_wing(wing)
    fracs = (0.25, 0.5, 0.75, 0.9)
    speeds = U_F * np.linspace(0.0, 0.9, 37)
    rows = [int(round(f / 0.025)) for f in fracs]
    exact = loci(wing, "unsteady", speeds, n_modes, time_budget=math.inf).eta
    pk = AssumedModes(beam, 8, 8).sweep(speeds, n_modes, 1e-12)
    print(f"\n{name}: p-k's damped roots against the exact loci (p-k 8+8 modes, converged)")
    print(f"   {'U/U_F':>6} {'mode':>4} {'exact eta [rad/s]':>24} {'zeta exact':>11} "
          f"{'zeta p-k':>10} {'d zeta':>9} {'freq err':>9}")
    worst = 0.0
    for fr, i in zip(fracs, rows):
        for k in range(n_modes):
            e, p = exact[i, k], pk[i, k]
            ze, zp = -e.real / abs(e), -p.real / abs(p)
            note = ""
            if any(abs(pk[i, j] - p) <= 1e-9 * abs(p) for j in range(n_modes) if j != k):
                note = "  p-k: two modes on one root"
            elif abs(p - e) > 0.1 * abs(e):
                note = "  p-k lost this mode"
            worst = max(worst, abs(zp - ze))
            print(f"   {fr:6.2f} {k:4d} {e.real:11.4f}{e.imag:+11.4f}i {ze:11.5f} {zp:10.5f} "
                  f"{zp - ze:+9.1e} {abs(p.imag / e.imag - 1):9.1e}{note}")
    print(f"   worst damping-ratio error {worst:.1e}: p-k takes the aerodynamics at Re p = 0 "
          "(k = Im p·b/U); it is exact only at the flutter point")
    return worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one timing run per method")
    args = ap.parse_args(argv)
    repeat = 1 if args.quick else 3
    print(f"p-k baseline, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    goland = presets.goland()
    out = {"goland": compare("Goland wing", goland, 160.0, 10.0, repeat)}
    damped_roots("Goland wing", goland, out["goland"]["U_ref"])
    locked = presets.duke(0.0, k=math.inf)
    print("\nduke wing, psi = 0: its hinge spring (k = 0.55 N*m/rad) lets the slope jump at the "
          "hinge, so no single cantilever basis spans its modes (nor at psi != 0, where the "
          "segments are not collinear).  Compared with its hinge locked (k = inf):")
    out["duke"] = compare("duke wing, psi = 0, hinge locked", locked, 60.0, 5.0, repeat)
    U_d = out["duke"]["U_ref"]
    damped_roots("duke wing, psi = 0, hinge locked", locked, U_d)
    real = flutter(presets.duke(0.0), "unsteady", u_max=60.0)
    print(f"\nduke wing as built (psi = 0, k = 0.55): exact {real.speed:.4f} m/s; "
          f"the locked-hinge p-k answer {U_d:.4f} m/s is off by {U_d / real.speed - 1:+.1%}")
    return out


if __name__ == "__main__":
    main()
