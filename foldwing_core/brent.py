"""Brent's method for a bracketed real root (Brent, *Algorithms for Minimization
without Derivatives*, 1973, ch. 4).

The solver needs only this one routine of ``scipy.optimize``, and importing
that package costs more than the rest of the library's import together (its
``__init__`` loads linprog, shgo, sparse and fft): a command-line call spends
most of its time there.  Same calling convention as ``scipy.optimize.brentq``
(a ``ValueError`` when f(a), f(b) do not bracket a root); the tests compare it
with scipy's.
"""
from __future__ import annotations

import math

__all__ = ["brentq"]

_EPS = 2.220446049250313e-16


def brentq(f, a: float, b: float, xtol: float = 2e-12, rtol: float = 4 * _EPS,
           maxiter: int = 100, fa: float | None = None, fb: float | None = None) -> float:
    """A root of the continuous f in [a, b], f(a)·f(b) ≤ 0, to |Δx| ≤ xtol + rtol·|x|.

    ``fa``, ``fb``: f(a) and f(b) if the caller has them already (a scan's
    bracket), so that they are not evaluated again; the same iterations follow.

    Each iteration keeps a bracket [b, c] with the best estimate b, and takes
    inverse quadratic interpolation through the last three points (the secant
    with two) when its step stays well inside the bracket and shrinks fast
    enough; otherwise bisection.  So it never does worse than bisection and
    converges superlinearly on smooth f.
    """
    fa = f(a) if fa is None else fa
    fb = f(b) if fb is None else fb
    if fa == 0:
        return a
    if fb == 0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError("f(a) and f(b) must have different signs")
    c, fc = a, fa
    d = e = b - a
    for _ in range(maxiter):
        if (fb > 0) == (fc > 0):           # keep the root between b and c
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):              # b is the best estimate so far
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 2 * _EPS * abs(b) + 0.5 * (xtol + rtol * abs(b))
        m = 0.5 * (c - b)
        if abs(m) <= tol or fb == 0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:                     # two points: secant
                p, q = 2 * m * s, 1 - s
            else:                          # three: inverse quadratic interpolation
                q, r = fa / fc, fb / fc
                p = s * (2 * m * q * (q - r) - (b - a) * (r - 1))
                q = (q - 1) * (r - 1) * (s - 1)
            if p > 0:
                q = -q
            else:
                p = -p
            # accept the step only inside 3/4 of the bracket and if it shrinks
            # faster than the step before last (else bisect)
            if 2 * p < min(3 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else math.copysign(tol, m)
        fb = f(b)
    raise RuntimeError(f"brentq: no convergence in {maxiter} iterations "
                       f"(bracket [{min(b, c):.17g}, {max(b, c):.17g}])")
