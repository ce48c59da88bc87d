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
def functionals(S, e2, rows, cols, vals, D):
    """D = R(η) S (boundary._apply) from the sparse stacked functionals; ``e2`` = η²."""
    D[:, :] = 0
    for n in range(rows.size):
        i = rows[n]
        j = cols[n]
        v = vals[n]
        if i >= 12:                  # the η² parts of BC9, BC10
            v = v * e2
            i = i - 4
        for col in range(12):
            D[i, col] += v * S[j, col]


@njit
def lu_log_det(D):
    """(log|det D|, its phase, True) by LU with partial pivoting (as LAPACK's
    getrf); ok False if a pivot column is 0 (det D = 0)."""
    M = D.copy()
    n = M.shape[0]
    logabs = 0.0
    ph = 1.0 + 0j
    for k in range(n):
        p = k                        # the pivot by |Re| + |Im|, as LAPACK's izamax
        amax = abs(M[k, k].real) + abs(M[k, k].imag)
        for i in range(k + 1, n):
            a = abs(M[i, k].real) + abs(M[i, k].imag)
            if a > amax:
                amax = a
                p = i
        if amax == 0:
            return 0.0, ph, False
        if p != k:
            for col in range(n):
                t = M[k, col]
                M[k, col] = M[p, col]
                M[p, col] = t
            ph = -ph
        piv = M[k, k]
        apiv = abs(piv)
        logabs += math.log(apiv)
        ph *= piv / apiv
        for i in range(k + 1, n):
            f = M[i, k] / piv
            if f != 0:
                for col in range(k + 1, n):
                    M[i, col] -= f * M[k, col]
    return logabs, ph / abs(ph), True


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
        if big == 0:                 # a zero eigenvector: no basis (numpy: nan, fallback)
            return complex(np.nan, np.nan)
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
    functionals(S, eta * eta, rows, cols, vals, D)
    logabs, ph, ok = lu_log_det(D)
    if not ok:                       # det D = 0: not finite, as in the numpy path
        return complex(np.nan, np.nan)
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
def fill(G, theo, eta, rows, cols, vals, l1, l2, gap_min, out, Ds, Ss):
    """log F, D, S at every η into ``out``, ``Ds``, ``Ss`` (the first eta.size)."""
    lh = np.empty(3, np.complex128)
    lam = np.empty(3, np.complex128)
    A = np.empty(3, np.complex128)
    B = np.empty(3, np.complex128)
    g = np.empty(4, np.complex128)
    for m in range(eta.size):
        e = eta[m]
        d = theo[m]
        for i in range(4):
            g[i] = G[i, 0] + G[i, 1] * e + G[i, 2] * (e * e) + G[i, 3] * d + G[i, 4] * (d * e)
        out[m] = point(g[0], g[1], g[2], g[3], e, l1, l2, rows, cols, vals, gap_min,
                       lh, lam, A, B, Ss[m], Ds[m])


_BATCH = ("Tuple((complex128[::1], complex128[:, :, ::1], complex128[:, :, ::1]))"
          "(float64[:, ::1], complex128[::1], complex128[::1], int64[::1], int64[::1],"
          " float64[::1], float64, float64, float64)")


# one signature, compiled (or loaded from the disk cache) when first used
@numba.njit(_BATCH, cache=True, nogil=True, error_model="numpy")
def batch(G, theo, eta, rows, cols, vals, l1, l2, gap_min):
    n = eta.size
    out = np.empty(n, np.complex128)
    Ds = np.empty((n, 12, 12), np.complex128)
    Ss = np.empty((n, 24, 12), np.complex128)
    fill(G, theo, eta, rows, cols, vals, l1, l2, gap_min, out, Ds, Ss)
    return out, Ds, Ss


#: Padé(13) coefficients and its θ13 (Higham 2005, scipy's expm): ‖A‖₁ ≤ θ13
#: gives expm to unit round-off
_B13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
        129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
        40840800.0, 960960.0, 16380.0, 182.0, 1.0)
THETA13 = 5.371920351148152


@njit
def _mm(A, B):
    """A @ B for small square matrices, as loops: BLAS's call overhead is
    most of a 6×6 product's cost."""
    n = A.shape[0]
    C = np.zeros((n, n), np.complex128)
    for i in range(n):
        for k in range(n):
            a = A[i, k]
            if a != 0:
                for j in range(n):
                    C[i, j] += a * B[k, j]
    return C


@njit
def expm(A):
    """expm of a small complex matrix: scaling and squaring with Padé(13)
    (the algorithm of scipy's expm at its largest degree, which it uses for
    ‖A‖₁ > 2.1; for smaller norms Padé(13) is as accurate, at a few more
    products)."""
    n = A.shape[0]
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(A[i, j])
        norm = max(norm, col)
    s = 0
    if norm > THETA13:
        s = int(math.ceil(math.log2(norm / THETA13)))
    X = A * (0.5 ** s)
    eye = np.eye(n).astype(np.complex128)
    b = _B13
    X2 = _mm(X, X)
    X4 = _mm(X2, X2)
    X6 = _mm(X4, X2)
    U = _mm(X, _mm(X6, b[13] * X6 + b[11] * X4 + b[9] * X2)
            + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
    V = (_mm(X6, b[12] * X6 + b[10] * X4 + b[8] * X2)
         + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * eye)
    R = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        R = _mm(R, R)
    return R


@njit
def transfer_point(g1, g2, g3, g4, eta, l1, l2, rows, cols, vals, S, D):
    """log F at one η from the transfer matrix (boundary.characteristic_tm,
    model.md M31): basis-free, the fallback where the exponential basis is
    confluent.  ``S`` (24, 12) and ``D`` (12, 12) are scratch."""
    K = np.zeros((6, 6), np.complex128)
    K[0, 1] = K[1, 2] = K[2, 3] = K[4, 5] = 1.0
    K[3, 0] = -g2
    K[3, 4] = -g1
    K[5, 0] = g4
    K[5, 4] = g3
    S[:, :] = 0
    for i in range(6):
        S[i, i] = 1.0                # the basis is the initial state
        S[12 + i, 6 + i] = 1.0
    E1 = expm(K * l1)
    E2 = expm(K * l2)
    S[6:12, 0:6] = E1
    S[18:24, 6:12] = E2
    functionals(S, eta * eta, rows, cols, vals, D)
    logabs, ph, ok = lu_log_det(D)
    if not ok:                       # an exact root: log F = -inf
        return complex(-np.inf, 0.0)
    return logabs + np.log(ph)


@njit
def transfer_fill(G, theo, eta, rows, cols, vals, l1, l2, out):
    """log F by the transfer matrix at every η into ``out``."""
    S = np.empty((24, 12), np.complex128)
    D = np.empty((12, 12), np.complex128)
    for m in range(eta.size):
        e = eta[m]
        d = theo[m]
        g = np.empty(4, np.complex128)
        for i in range(4):
            g[i] = G[i, 0] + G[i, 1] * e + G[i, 2] * (e * e) + G[i, 3] * d + G[i, 4] * (d * e)
        out[m] = transfer_point(g[0], g[1], g[2], g[3], e, l1, l2, rows, cols, vals, S, D)


_TRANSFER = ("complex128[::1](float64[:, ::1], complex128[::1], complex128[::1], int64[::1],"
             " int64[::1], float64[::1], float64, float64)")


@numba.njit(_TRANSFER, cache=True, nogil=True, error_model="numpy")
def transfer(G, theo, eta, rows, cols, vals, l1, l2):
    out = np.empty(eta.size, np.complex128)
    transfer_fill(G, theo, eta, rows, cols, vals, l1, l2, out)
    return out


#: the Python side of the compiled Newton's callback, by call key: the
#: Theodorsen function of η for the wing, model and speed of that call
CALLBACKS = {}


def _theodorsen(key, eta):
    return np.ascontiguousarray(CALLBACKS[key](eta), dtype=np.complex128)


@numba.njit(cache=True, error_model="numpy")     # object mode inside: no nogil
def _theodorsen_cb(key, eta):
    with numba.objmode(out="complex128[::1]"):
        out = _theodorsen(key, eta)
    return out


@njit
def _finite(z):
    return np.isfinite(z.real) and np.isfinite(z.imag)


_NEWTON = ("Tuple((complex128[::1], boolean[::1], int64[::1], float64[::1],"
           " complex128[:, :, ::1], complex128[:, :, ::1]))"
           "(float64[:, ::1], boolean, int64, complex128[::1], float64, int64, float64,"
           " boolean, float64, int64[::1], int64[::1], float64[::1], float64, float64, float64)")


@numba.njit(_NEWTON, cache=True, error_model="numpy")   # callbacks: no nogil
def newton(G, theo_on, key, eta0, tol, maxiter, atol, squared, floor,
           rows, cols, vals, l1, l2, gap_min):
    """:func:`foldwing_core.solve.newton`, step for step, compiled: the same
    lock-step iterations (one Theodorsen call per iteration, through the
    callbacks of ``key``), the same step rules, the same outputs."""
    n = eta0.size
    eta = eta0.copy()
    conv = np.zeros(n, np.bool_)
    iters = np.full(n, maxiter, np.int64)
    last = np.full(n, np.inf)
    D_last = np.zeros((n, 12, 12), np.complex128)
    S_last = np.zeros((n, 24, 12), np.complex128)
    step_prev = np.zeros(n, np.complex128)
    multiple = np.zeros(n, np.bool_)     # a step was ever doubled: near a multiple root
    capped = np.zeros(n, np.bool_)       # the last step was cut to |η|/2
    active = np.arange(n)
    na = n
    f = np.empty(3 * n, np.complex128)
    Ds = np.empty((3 * n, 12, 12), np.complex128)
    Ss = np.empty((3 * n, 24, 12), np.complex128)
    for it in range(1, maxiter + 1):
        m = na
        pts = np.empty(3 * m, np.complex128)
        h = np.empty(m)
        scale = np.empty(m)
        for j in range(m):
            e = eta[active[j]]
            scale[j] = max(abs(e), floor)
            h[j] = 1e-7 * scale[j]
            pts[j] = e
            pts[m + j] = e + h[j]
            pts[2 * m + j] = e - h[j]
        if squared:
            pts = np.sqrt(pts)
        theo = _theodorsen_cb(key, pts) if theo_on else np.zeros(3 * m, np.complex128)
        fill(G, theo, pts, rows, cols, vals, l1, l2, gap_min, f, Ds, Ss)
        nbad = 0
        for j in range(3 * m):
            if np.isnan(f[j].real) or np.isnan(f[j].imag):
                nbad += 1
        if nbad:                         # confluent basis: the transfer matrix
            where = np.empty(nbad, np.int64)
            q = 0
            for j in range(3 * m):
                if np.isnan(f[j].real) or np.isnan(f[j].imag):
                    where[q] = j
                    q += 1
            fb = np.empty(nbad, np.complex128)
            transfer_fill(G, theo[where], pts[where], rows, cols, vals, l1, l2, fb)
            for q in range(nbad):
                f[where[q]] = fb[q]
        keep = 0
        for j in range(m):
            k = active[j]
            ref = f[j].real
            F0 = np.exp(f[j] - ref)
            dF = (np.exp(f[m + j] - ref) - np.exp(f[2 * m + j] - ref)) / (2 * h[j])
            # F' = 0 (F flat to round-off, or both points underflowed) is a bad
            # step, as numpy's inf/nan is; numba raises on a complex 0 division
            bad = dF == 0 or not _finite(dF)
            step = 0j if bad else -F0 / dF
            bad = bad or not _finite(step)
            if bad:
                step = 0j
            sp = step_prev[k]
            a_step = abs(step)
            ratio = a_step / abs(sp)     # nan or inf where sp = 0: no rate yet
            double = (ratio > 0.4) and (ratio < 0.6) and (abs(np.angle(step / sp)) < 0.2)
            near_multiple = multiple[k] or double
            multiple[k] = near_multiple
            quad = ((ratio < 0.1) and (a_step <= 1e-4 * scale[j]) and not near_multiple
                    and not capped[k])
            err_after = ratio * ratio * a_step if quad else np.inf
            if double:
                step *= 2.0              # multiplicity-2 acceleration
                a_step = abs(step)
            big = a_step > 0.5 * scale[j]
            if big:
                step *= 0.5 * scale[j] / a_step
                a_step = abs(step)
            capped[k] = big
            e = eta[k] + step
            eta[k] = e
            step_prev[k] = step
            lim = max(tol * abs(e), atol)
            done = ((a_step <= lim) or (err_after <= 1e-3 * lim)) and not bad
            D_last[k] = Ds[j]
            S_last[k] = Ss[j]
            if done:
                conv[k] = True
            if done or bad:
                iters[k] = it
                last[k] = np.inf if bad else a_step
            else:
                active[keep] = k
                keep += 1
        na = keep
        if na == 0:
            break
    for j in range(na):
        last[active[j]] = abs(step_prev[active[j]])
    return eta, conv, iters, last, D_last, S_last
