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

__all__ = ["gammas", "spatial_roots", "basis_states", "state_matrix", "transfer"]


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
    n = g1.shape[0]
    comp = np.zeros((n, 3, 3), dtype=complex)
    comp[:, 0, 0] = g3
    comp[:, 0, 1] = -g2
    comp[:, 0, 2] = g2 * g3 - g1 * g4
    comp[:, 1, 0] = 1.0
    comp[:, 2, 1] = 1.0
    lam_hat = np.linalg.eigvals(comp)
    lam = np.sqrt(lam_hat)               # principal branch: Re ≥ 0
    G1, G2, G3, G4 = (g[:, None] for g in (g1, g2, g3, g4))
    va = np.stack([np.broadcast_to(G4, lam_hat.shape), lam_hat - G3], axis=-1)
    vb = np.stack([G2 + lam_hat ** 2, np.broadcast_to(-G1, lam_hat.shape)], axis=-1)
    ra = np.abs(va).max(-1) / (np.abs(G4) + np.abs(lam_hat) + np.abs(G3))
    rb = np.abs(vb).max(-1) / (np.abs(G2) + np.abs(lam_hat) ** 2 + np.abs(G1))
    vec = np.where((ra >= rb)[..., None], va, vb)
    big = np.take_along_axis(vec, np.abs(vec).argmax(-1)[..., None], -1)
    return lam_hat, lam, vec / big


def _states(lam, vec, sign):
    """Scaled state [h, h', h'', h''', φ, φ'] of v·e^{±λ*y*} at its reference point."""
    mu = sign * lam
    A, B = vec[..., 0], vec[..., 1]
    return np.stack([B, mu * B, mu ** 2 * B, mu ** 3 * B, A, mu * A], axis=-2)


def basis_states(lam, vec, ell: float):
    """States at y* = 0 and y* = ℓ* of the six scaled basis functions of a segment.

    Columns 0–2 are v_k e^{λ*_k (y*-ℓ*)}, columns 3–5 are v_k e^{-λ*_k y*}
    (Re λ* ≥ 0), so every entry is bounded by the eigenvector entries: nothing
    overflows however stiff the wing (model.md §4.3).

    Returns S0, Sl : (N, 6, 6) complex.
    """
    decay = np.exp(-lam * ell)[:, None, :]         # |.| ≤ 1
    wp = _states(lam, vec, +1.0)                     # (N, 6, 3)
    wm = _states(lam, vec, -1.0)
    S0 = np.concatenate([wp * decay, wm], axis=-1)
    Sl = np.concatenate([wp, wm * decay], axis=-1)
    return S0, Sl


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
