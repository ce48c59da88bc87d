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

import numpy as np
from scipy.linalg import expm

from .aero import load_coefficients
from .params import Wing

__all__ = ["gammas", "spatial_roots", "end_state_matrix", "state_matrix", "transfer"]


def gammas(wing: Wing, aero: str, eta, U: float):
    """Non-dimensional γ1..γ4 (model.md Eq. M19) as arrays shaped like ``eta``."""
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


_W3 = np.exp(2j * np.pi / 3)


def _cubic_roots(a2, a1, a0):
    """The three roots (N, 3) of x³ + a2 x² + a1 x + a0, vectorised.

    Cardano gives the root of largest modulus accurately; the other two come
    from the deflated quadratic with the product -a0/x1 (Vieta, no
    cancellation) and one Newton step on the cubic polishes all three (kept
    only where it lowers the residual: near a double root it may not).  For
    large batches this is ~10x cheaper than companion-matrix eigenvalues, with
    smaller residuals (tests/test_exact_solution.py).
    """
    Q = (3 * a1 - a2 * a2) / 9
    R = (9 * a2 * a1 - 27 * a0 - 2 * a2 ** 3) / 54
    sq = np.sqrt(Q ** 3 + R * R)
    W = np.where(np.abs(R + sq) >= np.abs(R - sq), R + sq, R - sq)
    S = W ** (1 / 3)
    with np.errstate(all="ignore"):
        T = np.where(S != 0, -Q / S, 0)
        x = np.stack([S + T, _W3 * S + T / _W3, S / _W3 + _W3 * T], -1) - (a2 / 3)[:, None]
        x1 = np.take_along_axis(x, np.abs(x).argmax(-1)[:, None], -1)[:, 0]
        c = np.where(x1 != 0, -a0 / x1, 0)             # product of the other two
        b = a2 + x1                                     # minus their sum
        d = np.sqrt(b * b - 4 * c)
        q = np.where(np.abs(b + d) >= np.abs(b - d), -(b + d) / 2, -(b - d) / 2)
        x = np.stack([x1, q, np.where(q != 0, c / q, 0)], -1)
        A2, A1, A0 = a2[:, None], a1[:, None], a0[:, None]

        def poly(x):
            return ((x + A2) * x + A1) * x + A0
        p = poly(x)
        dp = (3 * x + 2 * A2) * x + A1
        step = np.where(dp != 0, p / dp, 0)
        polished = x - np.where(np.isfinite(step), step, 0)
        # near a double root p' ≈ 0 and the step can throw a root far away:
        # keep the polish only where it lowers the residual
        return np.where(np.abs(poly(polished)) < np.abs(p), polished, x)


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
    g1, g2, g3, g4 = (np.atleast_1d(np.asarray(g, dtype=complex))[:, None]
                      for g in (g1, g2, g3, g4))
    lam_hat = _cubic_roots(-g3[:, 0], g2[:, 0], (g1 * g4 - g2 * g3)[:, 0])
    lam = np.sqrt(lam_hat)               # principal branch: Re ≥ 0
    aa, ba = g4 + 0 * lam_hat, lam_hat - g3      # row [γ4, λ̂-γ3]
    ab, bb = g2 + lam_hat ** 2, -g1 + 0 * lam_hat   # row [γ2+λ̂², -γ1]
    ra = np.maximum(np.abs(aa), np.abs(ba)) / (np.abs(g4) + np.abs(lam_hat) + np.abs(g3))
    rb = np.maximum(np.abs(ab), np.abs(bb)) / (np.abs(g2) + np.abs(lam_hat) ** 2 + np.abs(g1))
    use_a = ra >= rb
    A, B = np.where(use_a, aa, ab), np.where(use_a, ba, bb)
    big = np.where(np.abs(A) >= np.abs(B), A, B)
    with np.errstate(all="ignore"):
        return lam_hat, lam, np.stack([A / big, B / big], axis=-1)


#: d/dy* of e^{-λy*} flips the sign of the odd derivatives in [h, h', h'', h''', φ, φ']
_ODD = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])[None, :, None]


def end_state_matrix(lam, vec, ell1: float, ell2: float) -> np.ndarray:
    """S (N, 24, 12): the end states s1(0), s1(ℓ1*), s2(0), s2(ℓ2*) (rows, 6
    each) of the 12 scaled basis functions (columns, 6 per segment).

    Columns 0–2 of a segment are v_k e^{λ*_k (y*-ℓ*)}, columns 3–5 are
    v_k e^{-λ*_k y*} (Re λ* ≥ 0), so every entry is bounded by the eigenvector
    entries: nothing overflows however stiff the wing (model.md §4.3).
    The off-diagonal blocks (one segment's states in the other's columns) are 0.
    """
    A, B = vec[..., 0][:, None, :], vec[..., 1][:, None, :]
    mu = lam[:, None, :]
    mu2 = mu * mu
    wp = np.concatenate([B, mu * B, mu2 * B, mu2 * mu * B, A, mu * A], axis=1)   # (N, 6, 3)
    wm = wp * _ODD
    S = np.zeros((lam.shape[0], 24, 12), dtype=complex)
    for seg, ell in ((0, ell1), (1, ell2)):
        decay = np.exp(-lam * ell)[:, None, :]          # |.| ≤ 1
        r, c = 12 * seg, 6 * seg
        S[:, r:r + 6, c:c + 3] = wp * decay              # at y* = 0
        S[:, r:r + 6, c + 3:c + 6] = wm
        S[:, r + 6:r + 12, c:c + 3] = wp                 # at y* = ℓ*
        S[:, r + 6:r + 12, c + 3:c + 6] = wm * decay
    return S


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
