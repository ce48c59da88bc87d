"""The characteristic function compiled: log F, D and S at a batch of η (issue 17).

The same arithmetic as the numpy path of :mod:`foldwing_core.boundary`
(γ's, :func:`~foldwing_core.spatial._cubic_roots`, eigenvectors, end states,
R·S, Eq. M30), written per point for numba: the numpy path spends ~1 ms per
call on the fixed cost of ~150 numpy calls, for a handful of η, where the
arithmetic is a few microseconds per point.  The tests compare the two to
1e-12 (tests/core/test_kernel.py).

numba is imported on first use, not with the package (its import alone is
~0.5 s), and is optional: without it, or with ``FOLDWING_KERNEL=numpy`` in the
environment, :func:`available` is False and the numpy path runs.  The compiled
code is cached on disk (numba's ``cache=True``), so only the first process
after an install pays the compile.
"""
from __future__ import annotations

import functools
import math
import os

import numpy as np

__all__ = ["available", "evaluate", "sparse"]


@functools.lru_cache(maxsize=1)
def _compiled():
    """The compiled batch function, or None (no numba, or FOLDWING_KERNEL=numpy)."""
    if os.environ.get("FOLDWING_KERNEL", "").strip().lower() == "numpy":
        return None
    try:
        import numba
    except ImportError:
        return None
    return _build(numba)


def available() -> bool:
    """True if the compiled kernel is in use (numba importable and not switched off)."""
    return _compiled() is not None


def sparse(R: np.ndarray):
    """(rows, cols, vals): the nonzero entries of the (14, 24) stacked
    functionals as flat arrays (a row has at most 3 of 24 nonzeros)."""
    rows, cols = np.nonzero(R)
    return rows.astype(np.int64), cols.astype(np.int64), np.ascontiguousarray(R[rows, cols])


def evaluate(G, theo, eta, R_sparse, l1, l2, gap_min):
    """log F (nan where the basis is confluent: the caller falls back), D
    (N, 12, 12) and S (N, 24, 12) at ``eta`` (1-D complex).

    ``G`` (4, 5): γ_i = G[i] @ [1, η, η², D, Dη]; ``theo`` the Theodorsen
    values D at ``eta`` (zeros for a model without); ``R_sparse`` the
    :func:`sparse` form of the (14, 24) stacked functionals (rows 12, 13 are
    the η² parts of BC9, BC10);
    ``l1``, ``l2`` the segment lengths over the span; ``gap_min`` the
    confluence gap of :data:`~foldwing_core.boundary.CONFLUENCE_GAP`.
    """
    rows, cols, vals = R_sparse
    return _compiled()(np.ascontiguousarray(G, dtype=np.float64),
                       np.ascontiguousarray(theo, dtype=np.complex128),
                       np.ascontiguousarray(eta, dtype=np.complex128),
                       rows, cols, vals, float(l1), float(l2), float(gap_min))


def _build(numba):
    njit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
    W = np.exp(2j * np.pi / 3 * np.array([0.0, 1.0, -1.0]))
    W0, W1, W2 = complex(W[0]), complex(W[1]), complex(W[2])
    THIRD = 1.0 / 3.0
    LOG64 = math.log(64.0)

    @njit
    def cubic(a2, a1, a0, x):
        """x[0..2] = the roots of x³ + a2 x² + a1 x + a0 (spatial._cubic_roots, per point)."""
        Q = (3 * a1 - a2 * a2) / 9
        R = (9 * a2 * a1 - 27 * a0 - 2 * a2 * a2 * a2) / 54
        sq = np.sqrt(Q * Q * Q + R * R)
        Rp = R + sq
        Rm = R - sq
        S = (Rp if abs(Rp) >= abs(Rm) else Rm) ** THIRD
        T = -Q / S if S != 0 else 0j
        best = 0j
        for w, wc in ((W0, W0.conjugate()), (W1, W1.conjugate()), (W2, W2.conjugate())):
            c = S * w + T * wc - a2 / 3
            if abs(c) > abs(best) or best == 0:
                best = c
        x1 = best
        c = -a0 / x1 if x1 != 0 else 0j
        b = a2 + x1
        d = np.sqrt(b * b - 4 * c)
        bp = b + d
        bm = b - d
        q = -0.5 * (bp if abs(bp) >= abs(bm) else bm)
        x[0] = x1
        x[1] = q
        x[2] = c / q if q != 0 else 0j
        for k in range(3):
            xk = x[k]
            p = ((xk + a2) * xk + a1) * xk + a0
            dp = (3 * xk + 2 * a2) * xk + a1
            if dp != 0:
                y = xk - p / dp
                if np.isfinite(y.real) and np.isfinite(y.imag):
                    if abs(((y + a2) * y + a1) * y + a0) < abs(p):
                        x[k] = y

    @njit
    def point(g1, g2, g3, g4, eta, l1, l2, rows, cols, vals, gap_min, lh, lam, A, B, S, D):
        """One η: the spatial solution, S (24, 12), D (12, 12); returns log F or nan."""
        cubic(-g3, g2, g1 * g4 - g2 * g3, lh)
        for k in range(3):
            lam[k] = np.sqrt(lh[k])
            x = lh[k]
            ba = x - g3
            ab = g2 + x * x
            alh = abs(x)
            ra = max(abs(g4), abs(ba)) / (abs(g4) + alh + abs(g3))
            rb = max(abs(ab), abs(g1)) / (abs(g2) + alh * alh + abs(g1))
            if ra >= rb:
                a, b = g4, ba
                big = a if abs(g4) >= abs(ba) else b
            else:
                a, b = ab, -g1
                big = a if abs(ab) >= abs(g1) else b
            A[k] = a / big
            B[k] = b / big
        S[:, :] = 0
        for seg in range(2):
            ell = l1 if seg == 0 else l2
            r = 12 * seg
            c = 6 * seg
            for k in range(3):
                lk = lam[k]
                decay = np.exp(-ell * lk)
                w0 = B[k]
                w1 = lk * w0
                w2 = w1 * lk
                w3 = w2 * lk
                w4 = A[k]
                w5 = lk * w4
                wp = (w0, w1, w2, w3, w4, w5)
                for i in range(6):
                    sgn = 1.0 if i % 2 == 0 else -1.0
                    S[r + i, c + k] = wp[i] * decay
                    S[r + i, c + 3 + k] = wp[i] * sgn
                    S[r + 6 + i, c + k] = wp[i]
                    S[r + 6 + i, c + 3 + k] = wp[i] * sgn * decay
        D[:, :] = 0
        e2 = eta * eta
        for n in range(rows.size):
            i = rows[n]
            j = cols[n]
            v = vals[n]
            if i >= 12:                  # the η² parts of BC9, BC10
                v = v * e2
                i = i - 4
            for col in range(12):
                D[i, col] += v * S[j, col]
        # log det D by LU with partial pivoting (as LAPACK's getrf)
        M = D.copy()
        logabs = 0.0
        ph = 1.0 + 0j
        for k in range(12):
            p = k                        # the pivot by |Re| + |Im|, as LAPACK's izamax
            amax = abs(M[k, k].real) + abs(M[k, k].imag)
            for i in range(k + 1, 12):
                a = abs(M[i, k].real) + abs(M[i, k].imag)
                if a > amax:
                    amax = a
                    p = i
            if amax == 0:                # det D = 0: not finite, as in the numpy path
                return complex(np.nan, np.nan)
            if p != k:
                for col in range(12):
                    t = M[k, col]
                    M[k, col] = M[p, col]
                    M[p, col] = t
                ph = -ph
            piv = M[k, k]
            apiv = abs(piv)
            logabs += math.log(apiv)
            ph *= piv / apiv
            for i in range(k + 1, 12):
                f = M[i, k] / piv
                if f != 0:
                    for col in range(k + 1, 12):
                        M[i, col] -= f * M[k, col]
        ph = ph / abs(ph)
        diff0 = lh[2] - lh[1]            # λ̂_prev - λ̂_next for k = 0, 1, 2
        diff1 = lh[0] - lh[2]
        diff2 = lh[1] - lh[0]
        det_e = (A[0] * B[1] * B[2] * diff0 + A[1] * B[2] * B[0] * diff1
                 + A[2] * B[0] * B[1] * diff2)
        a0, a1, a2 = abs(lh[0]), abs(lh[1]), abs(lh[2])
        scale = max(a0, a1, a2)
        gap = min(min(abs(diff0), abs(diff1), abs(diff2)), min(a0, a1, a2)) / scale
        out = (logabs + np.log(ph) + (lam[0] + lam[1] + lam[2]) - LOG64
               - np.log(lh[0] * lh[1] * lh[2]) - 4.0 * np.log(det_e))
        if not (gap >= gap_min and np.isfinite(out.real) and np.isfinite(out.imag)):
            return complex(np.nan, np.nan)
        return out

    @njit
    def batch(G, theo, eta, rows, cols, vals, l1, l2, gap_min):
        n = eta.size
        out = np.empty(n, np.complex128)
        Ds = np.empty((n, 12, 12), np.complex128)
        Ss = np.empty((n, 24, 12), np.complex128)
        lh = np.empty(3, np.complex128)
        lam = np.empty(3, np.complex128)
        A = np.empty(3, np.complex128)
        B = np.empty(3, np.complex128)
        for m in range(n):
            e = eta[m]
            d = theo[m]
            g = np.empty(4, np.complex128)
            for i in range(4):
                g[i] = G[i, 0] + G[i, 1] * e + G[i, 2] * (e * e) + G[i, 3] * d + G[i, 4] * (d * e)
            out[m] = point(g[0], g[1], g[2], g[3], e, l1, l2, rows, cols, vals, gap_min,
                           lh, lam, A, B, Ss[m], Ds[m])
        return out, Ds, Ss

    return batch
