"""The compiled kernel (numba): imported by :mod:`foldwing_core.kernel` on first
use only, so that ``import foldwing_core`` does not pay numba's import.

Module-level functions, not closures: numba's disk cache keys a closure by
its captured values, which differ in every process (a cache miss each time).
"""
import math

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True, error_model="numpy")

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


# one signature, compiled (or loaded from the disk cache) when first used
@numba.njit("Tuple((complex128[::1], complex128[:, :, ::1], complex128[:, :, ::1]))"
            "(float64[:, ::1], complex128[::1], complex128[::1], int64[::1], int64[::1],"
            " float64[::1], float64, float64, float64)", cache=True, nogil=True)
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
