"""Strip-theory aerodynamics in the Laplace domain (docs/model.md §3).

For a section with twist A and plunge B (h positive down) varying as e^{ηt},
the lift L (up) and moment M (nose up, about the elastic axis) per unit span are

    L = L_A(η) A + L_B(η) B,        M = M_A(η) A + M_B(η) B.

This module returns the four coefficients for each model; `spatial` turns them
into the γ's of Eq. 19.  Everything is vectorised over arrays of η (rad/s).
"""
from __future__ import annotations

import numpy as np
from scipy.special import kve

from .params import short

__all__ = ["MODELS", "check_model", "theodorsen", "load_coefficients", "load_polynomials"]

MODELS = ("steady", "quasi_steady", "unsteady")


def check_model(aero: str) -> str:
    """Return ``aero`` if it names a model, else raise ValueError listing them."""
    if not isinstance(aero, str) or aero not in MODELS:
        raise ValueError(f"aero = {short(aero)} is unknown; allowed: {', '.join(MODELS)}")
    return aero


_ORDERS = np.array([[0.0], [1.0]])


def theodorsen(eta_bar) -> np.ndarray:
    """Generalised Theodorsen function D(η̄) = K1/(K0 + K1) (Eq. 7).

    Uses exponentially scaled Bessel functions (the factor e^{η̄} cancels), so
    it neither under- nor overflows for |η̄| → ∞, where D → 1/2.  D(0) = 1 is the
    limit η̄ → 0 (K1 ~ 1/η̄ dominates).  On the branch cut (η̄ real < 0) the value
    returned is the limit from the upper half-plane (scipy's principal branch);
    the solver works in Im η ≥ 0 and never relies on the cut.
    """
    z = np.asarray(eta_bar, dtype=complex)
    r = np.abs(z)
    if z.ndim == 1 and r.size and 0 < r.min() and r.max() <= 1e8:
        # the solver's case (all finite, none 0 or huge): one Bessel call for both orders
        k = kve(_ORDERS, z)
        return k[1] / (k[0] + k[1])
    out = np.ones_like(z)
    # |η̄| > 1e8 (U∞ → 0, or η̄ overflowed to inf): the asymptotic series
    # K0/K1 = 1 - 1/(2z) + O(z⁻²) gives D = 1/2 + 1/(8z) to round-off.
    big = ~np.isfinite(z) | (np.abs(z) > 1e8)
    with np.errstate(invalid="ignore", divide="ignore"):
        out[big] = 0.5 + np.where(np.isfinite(z[big]), 0.125 / z[big], 0.0)
    mid = (z != 0) & ~big
    k0 = kve(0, z[mid])
    k1 = kve(1, z[mid])
    out[mid] = k1 / (k0 + k1)
    return out


def load_coefficients(aero: str, eta, U: float, c: float, a: float, rho: float):
    """(L_A, L_B, M_A, M_B) of the model ``aero`` at η (rad/s), U∞ (m/s).

    Units: L_A N/m per rad, L_B N/m per m, M_A N·m/m per rad, M_B N·m/m per m.

    * steady (Eqs. 5, 6 — Eq. 6 corrected by a factor π, model.md §3.1):
      L = πρcU²α, M = ½πρc²U²(½+a)α.
    * quasi-steady (Appendix B's definition): α → α + ḣ/U in the steady loads.
    * unsteady (Eqs. 9, 10) with C replaced by D(ηc/2U), including the
      non-circulatory (apparent-mass) terms.
    """
    check_model(aero)
    eta = np.asarray(eta, dtype=complex)
    zero = np.zeros_like(eta)
    q_l = np.pi * rho * c * U            # πρcU
    q_m = 0.5 * np.pi * rho * c * c * U * (0.5 + a)    # ½πρc²U(½+a)
    if aero == "steady":
        return zero + q_l * U, zero, zero + q_m * U, zero
    if aero == "quasi_steady":
        return zero + q_l * U, q_l * eta, zero + q_m * U, q_m * eta
    # unsteady: w_3/4 = ḣ + Uα + (c/2)(½-a)α̇ is the downwash the circulation sees
    with np.errstate(over="ignore", invalid="ignore"):      # U → 0: η̄ → ∞ is handled
        D = theodorsen(eta * c / (2.0 * U)) if U > 0 else np.full_like(eta, 0.5)
    e2 = eta * eta
    circ_A = U + 0.5 * c * (0.5 - a) * eta        # coefficient of A in w_3/4
    L_A = -np.pi / 8 * rho * c ** 3 * a * e2 + np.pi / 4 * rho * c * c * U * eta \
        + q_l * D * circ_A
    L_B = np.pi / 4 * rho * c * c * e2 + q_l * D * eta
    M_A = -np.pi / 16 * rho * c ** 4 * (0.125 + a * a) * e2 \
        - np.pi / 8 * rho * c ** 3 * U * (0.5 - a) * eta + q_m * D * circ_A
    M_B = np.pi / 8 * rho * c ** 3 * a * e2 + q_m * D * eta
    return L_A, L_B, M_A, M_B


def load_polynomials(aero: str, U: float, c: float, a: float, rho: float) -> np.ndarray:
    """P (4, 5) real: the loads of :func:`load_coefficients` as
    [L_A, L_B, M_A, M_B] = P @ [1, η, η², D, Dη] (D = D(ηc/2U), unsteady only;
    its columns are 0 for the other models).  The same coefficients, term by
    term, so that the solver evaluates the γ's with one matrix product."""
    check_model(aero)
    P = np.zeros((4, 5))
    q_l = np.pi * rho * c * U
    q_m = 0.5 * np.pi * rho * c * c * U * (0.5 + a)
    if aero in ("steady", "quasi_steady"):
        P[0, 0], P[2, 0] = q_l * U, q_m * U
        if aero == "quasi_steady":
            P[1, 1], P[3, 1] = q_l, q_m
        return P
    if U == 0:                           # every term with D carries a factor U
        q_l = q_m = 0.0
    circ = 0.5 * c * (0.5 - a)           # w_3/4 = U·A + circ·η·A + η·B
    P[0] = [0.0, np.pi / 4 * rho * c * c * U, -np.pi / 8 * rho * c ** 3 * a, q_l * U, q_l * circ]
    P[1] = [0.0, 0.0, np.pi / 4 * rho * c * c, 0.0, q_l]
    P[2] = [0.0, -np.pi / 8 * rho * c ** 3 * U * (0.5 - a),
            -np.pi / 16 * rho * c ** 4 * (0.125 + a * a), q_m * U, q_m * circ]
    P[3] = [0.0, 0.0, np.pi / 8 * rho * c ** 3 * a, 0.0, q_m]
    return P
