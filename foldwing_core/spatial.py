"""The spatial solution of one segment for a given η (docs/model.md §4).

Lengths are scaled by the total span L = ℓ1 + ℓ2 (y* = y/L), so the
non-dimensional spatial eigenvalues λ* = λL are O(1)–O(10) for any wing and
the boundary matrix is well scaled.  In y* the homogeneous equations (13)–(16)
read (Eq. 19 with starred γ's, model.md Eq. M19)

    h'''' + γ1 φ + γ2 h = 0,        φ'' = γ3 φ + γ4 h,

with γ1 = L⁴(S_y η² + L_A)/EI, γ2 = L⁴(m η² + L_B)/EI,
     γ3 = L²(I_y η² − M_A)/GJ, γ4 = L²(S_y η² − M_B)/GJ.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .aero import check_model, load_coefficients, load_polynomials, theodorsen
from .params import Wing

__all__ = ["gammas", "gammas_direct", "spatial_roots", "end_state_matrix", "end_states_t",
           "state_matrix", "transfer", "static_transfer"]


def gammas(wing: Wing, aero: str, eta, U: float):
    """Non-dimensional γ1..γ4 (model.md Eq. M19) as arrays shaped like ``eta``.

    Evaluated as one product of a (4, 5) coefficient matrix with
    [1, η, η², D, Dη] (the fixed cost per call matters to the solver, not the
    arithmetic); :func:`gammas_direct` is the term-by-term form, through
    :func:`~foldwing_core.aero.load_coefficients`, that the tests compare with.
    ``U`` may be an array for the steady model (broadcast against ``eta``).
    """
    model = check_model(aero)
    if np.ndim(U):
        return gammas_direct(wing, model, eta, U)
    eta = np.asarray(eta, dtype=complex)
    G = gamma_polynomials(wing, model, float(U))
    e = eta.ravel()
    if model.theodorsen and U > 0:
        with np.errstate(over="ignore", invalid="ignore"):     # U → 0: η̄ → ∞ is handled
            D = theodorsen(e * (wing.c / (2.0 * U)))
        g = G @ np.array([np.ones_like(e), e, e * e, D, D * e])
    else:
        g = G[:, :3] @ np.array([np.ones_like(e), e, e * e])
    return tuple(g.reshape((4,) + eta.shape))


def gamma_polynomials(wing: Wing, aero, U: float) -> np.ndarray:
    """G (4, 5): γ_i = G[i] @ [1, η, η², D, Dη] (Eq. M19 with the loads of aero.py).

    Each entry of G is a monomial in U∞ for the built-in models (a load ∝ 1, U∞
    or U∞²): G is G(1)·U^d entrywise, from the degrees d found once per wing and
    model (:func:`_gamma_monomials`), ~2 µs where the loads' formulas took ~20 µs
    at each new speed, i.e. at each continuation step.  A model whose entries
    are not monomials gets :func:`_gamma_at` itself."""
    mono = _gamma_monomials(wing, aero)
    if mono is None:
        return _gamma_at(wing, aero, U)
    G1, deg = mono
    G = G1 * np.array([1.0, U, U * U])[deg]
    G.flags.writeable = False
    return G


@functools.lru_cache(maxsize=64)
def _gamma_monomials(wing: Wing, aero):
    """(G at U∞ = 1, the degree 0, 1 or 2 in U∞ of each entry), or None if an
    entry is not a monomial.  Doubling U∞ multiplies a monomial's every factor
    of U∞ by 2 exactly, so G(2)/G(1) is exactly 1, 2 or 4 for it."""
    G1, G2 = _gamma_at(wing, aero, 1.0), _gamma_at(wing, aero, 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(G1 != 0, G2 / G1, 1.0)
    deg = np.select([ratio == 1.0, ratio == 2.0, ratio == 4.0], [0, 1, 2], -1)
    if (deg < 0).any() or ((G1 == 0) & (G2 != 0)).any():
        return None
    return G1, deg


@functools.lru_cache(maxsize=64)
def _gamma_at(wing: Wing, aero, U: float) -> np.ndarray:
    """G at one U∞ from the load polynomials of aero.py, term by term."""
    P = load_polynomials(aero, U, wing.c, wing.a, wing.rho_inf)
    L2 = wing.span ** 2
    G = np.empty((4, 5))
    G[0] = P[0] * (L2 * L2 / wing.EI)
    G[1] = P[1] * (L2 * L2 / wing.EI)
    G[2] = -P[2] * (L2 / wing.GJ)
    G[3] = -P[3] * (L2 / wing.GJ)
    G[0, 2] += L2 * L2 * wing.S_y / wing.EI
    G[1, 2] += L2 * L2 * wing.m / wing.EI
    G[2, 2] += L2 * wing.I_y / wing.GJ
    G[3, 2] += L2 * wing.S_y / wing.GJ
    G.flags.writeable = False
    return G


def gammas_direct(wing: Wing, aero: str, eta, U):
    """γ1..γ4 term by term from the load coefficients (the reference form of
    :func:`gammas`; also the one for an array of speeds)."""
    eta = np.asarray(eta, dtype=complex)
    L_A, L_B, M_A, M_B = load_coefficients(aero, eta, U, wing.c, wing.a, wing.rho_inf)
    e2 = eta * eta
    L2 = wing.span ** 2
    L4 = L2 * L2
    g1 = L4 * (wing.S_y * e2 + L_A) / wing.EI
    g2 = L4 * (wing.m * e2 + L_B) / wing.EI
    g3 = L2 * (wing.I_y * e2 - M_A) / wing.GJ
    g4 = L2 * (wing.S_y * e2 - M_B) / wing.GJ
    return g1, g2, g3, g4


#: the cube roots of unity, 1, ω, ω̄ (1/ω = ω̄)
_W3 = np.exp(2j * np.pi / 3 * np.array([0.0, 1.0, -1.0]))


def _cubic_roots(a2, a1, a0):
    """The three roots (N, 3) of x³ + a2 x² + a1 x + a0, vectorised.

    Cardano gives the root of largest modulus accurately; the other two come
    from the deflated quadratic with the product -a0/x1 (Vieta, no
    cancellation) and one Newton step on the cubic polishes all three (kept
    only where it lowers the residual: near a double root it may not).  For
    large batches this is ~10x cheaper than companion-matrix eigenvalues, with
    smaller residuals (tests/core/test_exact_solution.py).

    Written for few numpy calls: the solver calls it with a handful of η at
    a time, where each call's fixed cost is what counts.  Degenerate cubics
    (a triple root, or roots at 0, where a division is 0/0) are redone by
    :func:`_cubic_roots_guarded`.
    """
    n = a2.shape[0]
    with np.errstate(all="ignore"):
        Q = (3 * a1 - a2 * a2) / 9
        R = (9 * a2 * a1 - 27 * a0 - 2 * a2 ** 3) / 54
        sq = np.sqrt(Q ** 3 + R * R)
        Rp, Rm = R + sq, R - sq
        S = np.where(np.abs(Rp) >= np.abs(Rm), Rp, Rm) ** (1 / 3)
        # S + T, ωS + ω̄T, ω̄S + ωT (T = -Q/S): keep the one of largest modulus
        x = S[:, None] * _W3 - (Q / S)[:, None] * _W3.conj() - (a2 / 3)[:, None]
        x1 = x.ravel()[np.abs(x).argmax(1) + _OFFSET3[:n]] if n <= _OFFSET3.size else \
            np.take_along_axis(x, np.abs(x).argmax(1)[:, None], 1)[:, 0]
        c = -a0 / x1                                    # product of the other two
        b = a2 + x1                                     # minus their sum
        d = np.sqrt(b * b - 4 * c)
        bp, bm = b + d, b - d
        q = -0.5 * np.where(np.abs(bp) >= np.abs(bm), bp, bm)
        x = np.array([x1, q, c / q]).T
        if not np.isfinite(x).all():
            return _cubic_roots_guarded(a2, a1, a0)
        A2, A1, A0 = a2[:, None], a1[:, None], a0[:, None]
        p = ((x + A2) * x + A1) * x + A0
        polished = x - p / ((3 * x + 2 * A2) * x + A1)
        # near a double root p' ≈ 0 and the step can throw a root far away:
        # keep the polish only where it lowers the residual (nan: it does not)
        return np.where(np.abs(((polished + A2) * polished + A1) * polished + A0) < np.abs(p),
                        polished, x)


_OFFSET3 = 3 * np.arange(4096)


def _cubic_roots_guarded(a2, a1, a0):
    """:func:`_cubic_roots` with every division guarded (a zero divisor gives
    the root 0), for degenerate cubics: at λ̂ = 0 (η = 0, say) the basis is
    degenerate and F comes from the transfer matrix, but mode shapes and
    signatures still get finite (if meaningless) columns, not nan."""
    with np.errstate(all="ignore"):
        Q = (3 * a1 - a2 * a2) / 9
        R = (9 * a2 * a1 - 27 * a0 - 2 * a2 ** 3) / 54
        sq = np.sqrt(Q ** 3 + R * R)
        S = np.where(np.abs(R + sq) >= np.abs(R - sq), R + sq, R - sq) ** (1 / 3)
        T = np.where(S != 0, -Q / S, 0)
        x = S[:, None] * _W3 + T[:, None] * _W3.conj() - (a2 / 3)[:, None]
        x1 = np.take_along_axis(x, np.abs(x).argmax(1)[:, None], 1)[:, 0]
        c = np.where(x1 != 0, -a0 / x1, 0)
        b = a2 + x1
        d = np.sqrt(b * b - 4 * c)
        q = -0.5 * np.where(np.abs(b + d) >= np.abs(b - d), b + d, b - d)
        x = np.stack([x1, q, np.where(q != 0, c / q, 0)], -1)
        A2, A1, A0 = a2[:, None], a1[:, None], a0[:, None]
        p = ((x + A2) * x + A1) * x + A0
        step = p / ((3 * x + 2 * A2) * x + A1)
        polished = x - np.where(np.isfinite(step), step, 0)
        return np.where(np.abs(((polished + A2) * polished + A1) * polished + A0) < np.abs(p),
                        polished, x)


def spatial_roots(g1, g2, g3, g4):
    """Roots λ̂*_k of det M(λ̂) = 0 and their eigenvectors (model.md Eq. M20).

    det M = -(λ̂³ - γ3 λ̂² + γ2 λ̂ + γ1γ4 - γ2γ3).  For each root the null vector
    [A, B] is taken from the better-conditioned row of M, [γ4, λ̂-γ3] or
    [γ2+λ̂², -γ1], and scaled so its larger component is 1 (an analytic scaling;
    the characteristic function does not depend on it anyway).

    Returns
    -------
    lam_hat : (N, 3) complex
    lam : (N, 3) complex, λ* = sqrt(λ̂*) with Re λ* ≥ 0
    vec : (N, 3, 2) complex, [A, B] per root
    """
    g1, g2, g3, g4 = (np.atleast_1d(np.asarray(g, dtype=complex)) for g in (g1, g2, g3, g4))
    lam_hat = _cubic_roots(-g3, g2, g1 * g4 - g2 * g3)
    lam = np.sqrt(lam_hat)               # principal branch: Re ≥ 0
    g1, g2, g3, g4 = g1[:, None], g2[:, None], g3[:, None], g4[:, None]
    vec = np.empty(lam_hat.shape + (2,), complex)
    with np.errstate(all="ignore"):
        ba = lam_hat - g3                # row [γ4, λ̂-γ3]
        ab = g2 + lam_hat * lam_hat      # row [γ2+λ̂², -γ1]
        abs_lh, abs_g4, abs_ba, abs_ab, abs_g1 = (np.abs(v) for v in (lam_hat, g4, ba, ab, g1))
        ra = np.maximum(abs_g4, abs_ba) / (abs_g4 + abs_lh + np.abs(g3))
        rb = np.maximum(abs_ab, abs_g1) / (np.abs(g2) + abs_lh * abs_lh + abs_g1)
        use_a = ra >= rb
        A = np.where(use_a, g4, ab)
        B = np.where(use_a, ba, -g1)
        big = np.where(np.where(use_a, abs_g4 >= abs_ba, abs_ab >= abs_g1), A, B)
        vec[..., 0], vec[..., 1] = A / big, B / big
    return lam_hat, lam, vec


#: d/dy* of e^{-λy*} flips the sign of the odd derivatives in [h, h', h'', h''', φ, φ']
_ODD = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])[:, None, None]


def end_states_t(lam, vec, ell1: float, ell2: float) -> np.ndarray:
    """The end states of :func:`end_state_matrix` laid out (24, N, 12), so that
    R·S for all N points is a single matrix product (the solver's layout)."""
    A, B = vec[..., 0], vec[..., 1]
    muB = lam * B
    mu2B = muB * lam
    wp = np.array([B, muB, mu2B, mu2B * lam, A, lam * A])     # (6, N, 3)
    wm = wp * _ODD
    S = np.zeros((24, lam.shape[0], 12), dtype=complex)
    for seg, ell in ((0, ell1), (1, ell2)):
        decay = np.exp(-ell * lam)                          # |.| ≤ 1
        r, c = 12 * seg, 6 * seg
        S[r:r + 6, :, c:c + 3] = wp * decay                 # at y* = 0
        S[r:r + 6, :, c + 3:c + 6] = wm
        S[r + 6:r + 12, :, c:c + 3] = wp                    # at y* = ℓ*
        S[r + 6:r + 12, :, c + 3:c + 6] = wm * decay
    return S


def end_state_matrix(lam, vec, ell1: float, ell2: float) -> np.ndarray:
    """S (N, 24, 12): the end states s1(0), s1(ℓ1*), s2(0), s2(ℓ2*) (rows, 6
    each) of the 12 scaled basis functions (columns, 6 per segment).

    Columns 0–2 of a segment are v_k e^{λ*_k (y*-ℓ*)}, columns 3–5 are
    v_k e^{-λ*_k y*} (Re λ* ≥ 0), so every entry is bounded by the eigenvector
    entries: nothing overflows however stiff the wing (model.md §4.3).
    The off-diagonal blocks (one segment's states in the other's columns) are 0.
    (A view of :func:`end_states_t`.)
    """
    return end_states_t(lam, vec, ell1, ell2).transpose(1, 0, 2)


def state_matrix(g1, g2, g3, g4):
    """K* of the first-order system s' = K* s, s = [h, h', h'', h''', φ, φ'] (Eq. M19)."""
    g1 = np.atleast_1d(g1)
    n = g1.shape[0]
    K = np.zeros((n, 6, 6), dtype=complex)
    K[:, 0, 1] = K[:, 1, 2] = K[:, 2, 3] = K[:, 4, 5] = 1.0
    K[:, 3, 0] = -np.atleast_1d(g2)
    K[:, 3, 4] = -g1
    K[:, 5, 0] = np.atleast_1d(g4)
    K[:, 5, 4] = np.atleast_1d(g3)
    return K


def transfer(K, y: float):
    """Transfer matrix expm(K* y*) (N, 6, 6): state at y* from state at 0."""
    return expm(K * y)


#: Padé(13) of expm (Higham 2005, as scipy's expm at its largest degree): the
#: coefficients b_0..b_13, and the 1-norm up to which it needs no scaling
PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
          129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
          40840800.0, 960960.0, 16380.0, 182.0, 1.0)
THETA13 = 5.371920351148152


def expm(A) -> np.ndarray:
    """expm of each matrix of ``A`` (N, n, n): scaling and squaring with Padé(13),
    the steps of the compiled :func:`foldwing_core.jit.expm`, batched in numpy.
    Not scipy's: scipy.linalg costs ~0.3 s to import (a third of a CLI run), for
    the fallback's few confluent points.  A matrix that is not finite gives nan."""
    A = np.asarray(A, dtype=complex)
    n = A.shape[-1]
    out = np.full(A.shape, complex("nan"))
    ok = np.isfinite(A).all(axis=(-2, -1))
    if not ok.any():
        return out
    X = A[ok]
    norm = np.abs(X).sum(axis=-2).max(axis=-1)            # ‖A‖₁ of each
    with np.errstate(divide="ignore"):
        s = np.where(norm > THETA13, np.ceil(np.log2(norm / THETA13)), 0.0).astype(int)
    X = X * (0.5 ** s)[:, None, None]
    b, eye = PADE13, np.eye(n)
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2)
             + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
    V = (X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2)
         + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * eye)
    R = np.linalg.solve(V - U, V + U)
    for k in range(int(s.max())):
        sq = s > k                        # each squared back as often as it was scaled
        R[sq] = R[sq] @ R[sq]
    out[ok] = R
    return out


#: the series of c_4 and c_5, rows j = 0..8: 1/(2j+4)!, 1/(2j+5)!; 1/k!, k < 4
#: (shared with the compiled F(0; U), jit.stumpff)
STUMPFF45 = np.array([[1.0 / math.factorial(2 * j + k) for k in (4, 5)] for j in range(9)])
INV_FACT = np.array([1.0 / math.factorial(k) for k in range(4)])
#: the bending chain of expm: y^(j-i)/(j-i)! = y^_CHAIN_POW[i, j] · _CHAIN[i, j]
_CHAIN_POW = np.subtract.outer(np.arange(4), np.arange(4)).T.clip(0)
_CHAIN = np.triu(1.0 / np.vectorize(math.factorial)(_CHAIN_POW))


def _stumpff(x):
    """c_k(x) = Σ_j x^j/(2j+k)!, k = 0..5 (c_0 = cosh √x, c_1 = sinh √x/√x) as a
    (N, 6) array for a complex array ``x``: c_4, c_5 by their series where
    |x| ≤ 1 (9 terms: the next is < 1/22! ~ 1e-21) and upwards by
    c_k = 1/k! + x c_{k+2}, which adds without cancellation; elsewhere from
    cosh and sinh downwards by c_{k+2} = (c_k - 1/k!)/x, which loses at most
    a factor ~12/|x| ≤ 12 (c_4 = (c_2 - 1/2)/x, c_2 - 1/2 ≈ x/24)."""
    x = np.atleast_1d(np.asarray(x, dtype=complex))
    small = np.abs(x) <= 1.0
    xs = np.where(small, x, 0.0)[:, None]
    c = np.empty((x.size, 6), dtype=complex)
    c45 = STUMPFF45[-1] + 0j * xs
    for coef in STUMPFF45[-2::-1]:      # Horner, elementwise: the same bits for any N
        c45 = c45 * xs + coef
    c[:, 4:] = c45
    c[:, 2:4] = INV_FACT[2:] + xs * c45
    c[:, 0:2] = 1.0 + xs * c[:, 2:4]
    if not small.all():
        xl = x[~small]
        r = np.sqrt(xl)
        big = np.empty((xl.size, 6), dtype=complex)
        big[:, 0], big[:, 1] = np.cosh(r), np.sinh(r) / r
        for k in range(4):
            big[:, k + 2] = (big[:, k] - INV_FACT[k]) / xl
        c[~small] = big
    return c


def static_transfer(g1, g3, y):
    """expm(K* y*) (N, M, 6, 6) at η = 0 for every y* in ``y`` (M,), in closed
    form for the steady loads there (γ2 = γ4 = 0): φ'' = γ3 φ and h'''' = -γ1 φ,
    so the torsion block is [[c0, y c1], [γ3 y c1, c0]] and the bending states
    are the chain of integrals of φ, ∫₀^y s^n c_n(γ3 s²) ds = y^(n+1) c_(n+1)(γ3 y²),
    with c_k the Stumpff functions of x = γ3 y² (model.md §4.5).  Exact and
    cheap: the divergence scan evaluates it at ~120 speeds per flutter call."""
    g1 = np.atleast_1d(np.asarray(g1, dtype=complex))[:, None]
    g3 = np.broadcast_to(np.asarray(g3, dtype=complex).reshape(-1, 1), g1.shape)
    y = np.asarray(y, dtype=float)
    shape = np.broadcast_shapes(g1.shape, y.shape)
    yc = y[:, None] ** np.arange(6) * _stumpff((g3 * y * y).ravel()).reshape(shape + (6,))
    T = np.zeros(shape + (6, 6), dtype=complex)
    T[..., :4, :4] = y[:, None, None] ** _CHAIN_POW * _CHAIN
    T[..., 4, 4] = T[..., 5, 5] = yc[..., 0]
    T[..., 4, 5] = yc[..., 1]
    T[..., 5, 4] = g3 * yc[..., 1]
    # h^(i), i = 0..3, from φ(0) and φ'(0): -γ1 y^(4-i) c_(4-i), -γ1 y^(5-i) c_(5-i)
    T[..., :4, 4] = -g1[..., None] * yc[..., 4:0:-1]
    T[..., :4, 5] = -g1[..., None] * yc[..., 5:1:-1]
    return T
