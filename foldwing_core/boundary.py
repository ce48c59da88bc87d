"""The 12 boundary conditions and the 12×12 boundary matrix (docs/model.md §5).

Each condition is a linear functional of the four end states
s1(0), s1(ℓ1), s2(0), s2(ℓ2), s = [h, h', h'', h''', φ, φ'] in y* = y/L, with
the outboard state written in the *absolute* variables
ĥ2 = h2 + h1(ℓ1)cosψ, φ̂2 = φ2 + φ1(ℓ1)cosψ (which carry the particular
solution of Eq. 20 for free, model.md §4.2).  :func:`functionals` returns
these as a (N, 12, 24) array R = R0 + η² R2; the boundary matrix of any basis
is R applied to the basis' end states, (N, 24, 12).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from . import kernel, spatial
from .aero import check_model
from .params import Wing

__all__ = ["functionals", "boundary_matrix", "characteristic", "characteristic_tm",
           "characteristic_and_basis", "static_characteristic", "CONFLUENCE_GAP"]

# state components
H, H1, H2, H3, P, P1 = range(6)
# column blocks of R
IN0, INL, OUT0, OUTL = 0, 6, 12, 18

#: Relative gap between spatial roots λ̂* below which the exponential basis is
#: abandoned for the transfer matrix (model.md §4.4): the basis columns of two
#: nearly equal roots are nearly parallel and the ratio in Eq. M30 loses
#: about 2·log10(1/gap) digits; with 1e-3 at most ~6 of 16 are lost.
CONFLUENCE_GAP = 1e-3


@functools.lru_cache(maxsize=256)
def _functionals(wing: Wing):
    """(R0, R2), each (12, 24) real: BC rows 1–12 of model.md Table M2 are
    R0 + η² R2 applied to the 24 end-state components."""
    L = wing.span
    cs, s2 = math.cos(wing.psi), math.sin(wing.psi) ** 2
    R0 = np.zeros((12, 24))
    R2 = np.zeros((12, 24))
    R0[0, IN0 + H] = 1.0                                  # BC1  h1(0) = 0
    R0[1, IN0 + H1] = 1.0                                 # BC2  h1'(0) = 0
    R0[2, IN0 + P] = 1.0                                  # BC3  φ1(0) = 0
    R0[3, OUT0 + H], R0[3, INL + H] = 1.0, -cs            # BC4  h2(0) = 0
    R0[4, OUT0 + P], R0[4, INL + P] = 1.0, -cs            # BC5  φ2(0) = 0
    R0[5, OUTL + H2] = 1.0                                # BC6  h2''(ℓ2) = 0
    R0[6, OUTL + H3] = 1.0                                # BC7  h2'''(ℓ2) = 0
    R0[7, OUTL + P1] = 1.0                                # BC8  φ2'(ℓ2) = 0
    # BC9 (× L/GJ): twist moment at the hinge with the folded outboard inertia, Eq. M15
    l2 = wing.l2
    R0[8, INL + P1], R0[8, OUT0 + P1] = 1.0, -cs
    R2[8, INL + P] = L * s2 * (wing.m * l2 ** 3 / 3 + wing.I_y * l2) / wing.GJ
    R2[8, INL + H] = L * s2 * wing.S_y * l2 / wing.GJ
    # BC10 (× L³/EI): shear at the hinge, Eq. M16 (the print has φ2 for φ1 here)
    R0[9, OUT0 + H3], R0[9, INL + H3] = cs, -1.0
    R2[9, INL + H] = L ** 3 * s2 * wing.m * l2 / wing.EI
    R2[9, INL + P] = L ** 3 * s2 * wing.S_y * l2 / wing.EI
    # BC11 (× L/k): hinge spring, Eq. M13; k = inf gives slope continuity
    flex = 0.0 if math.isinf(wing.k) else wing.EI / (wing.k * L)
    scale = 1.0 / max(1.0, flex)         # keep the row O(1) for a soft hinge
    R0[10, OUT0 + H1], R0[10, INL + H1] = scale, -scale
    R0[10, INL + H2] = -flex * scale
    # BC12 (× L²): bending moment continuity, Eq. M14 (the print swaps 0 and ℓ1)
    R0[11, INL + H2], R0[11, OUT0 + H2] = 1.0, -1.0
    for R in (R0, R2):
        R.flags.writeable = False        # shared by every call through the cache
    return R0, R2


def functionals(wing: Wing, eta) -> np.ndarray:
    """R (N, 12, 24): BC rows 1–12 of model.md Table M2 as functionals of end states."""
    e2 = np.atleast_1d(np.asarray(eta, dtype=complex)) ** 2
    R0, R2 = _functionals(wing)
    return R0 + e2[:, None, None] * R2


def _apply(wing: Wing, eta, S):
    """D = R(η) S for end states S (N, 24, 12); only BC9 and BC10 depend on η."""
    R0, R2 = _functionals(wing)
    D = R0 @ S
    D[:, 8:10] += (eta * eta)[:, None, None] * (R2[8:10] @ S)
    return D


@functools.lru_cache(maxsize=256)
def _stacked_functionals(wing: Wing) -> np.ndarray:
    """(14, 24) real: R0 over R2's two η-dependent rows (BC9, BC10), so that
    R0·S and R2·S come from one matrix product."""
    R0, R2 = _functionals(wing)
    R = np.vstack([R0, R2[8:10]])
    R.flags.writeable = False
    return R


@functools.lru_cache(maxsize=256)
def sparse_functionals(wing: Wing):
    """:func:`_stacked_functionals` as the kernel's sparse triplets."""
    return kernel.sparse(_stacked_functionals(wing))


def kernel_args(wing: Wing, aero: str, U: float):
    """What the compiled kernel needs of (wing, model, U∞): (G, the Theodorsen
    scale c/(2U∞) of η̄ = ηc/(2U∞) or None for a model without, then the
    functionals' sparse triplets, ℓ1/L, ℓ2/L and CONFLUENCE_GAP as one tuple)."""
    model = check_model(aero)
    factor = wing.c / (2.0 * U) if model.theodorsen and U > 0 else None
    L = wing.span
    return (spatial.gamma_polynomials(wing, model, float(U)), factor,
            (sparse_functionals(wing), wing.l1 / L, wing.l2 / L, CONFLUENCE_GAP))


def _compiled(wing: Wing, aero: str, eta, U: float, fallback: bool = False,
              basis: bool = True):
    """(log F, D, S) from the compiled kernel (foldwing_core/kernel.py): the
    numpy path's arithmetic, per point; log F is nan where the basis is
    confluent, or with ``fallback`` the compiled transfer matrix's there;
    D and S not kept without ``basis``."""
    G, factor, rest = kernel_args(wing, aero, U)
    return kernel.evaluate(G, factor, eta, *rest, fallback=fallback, basis=basis)


def _spatial(wing: Wing, aero: str, eta, U: float):
    """D (N, 12, 12) and the parts of :func:`boundary_matrix` at ``eta`` (1-D).

    The end states are built in the layout (24, N, 12) and their real and
    imaginary parts (R is real) go through one real matrix product: the
    solver calls this with a few η at a time, where the number of numpy calls,
    not the arithmetic, is the cost.  D and S are (transposed) views.
    """
    g = spatial.gammas(wing, aero, eta, U)
    lam_hat, lam, vec = spatial.spatial_roots(*g)
    L = wing.span
    St = spatial.end_states_t(lam, vec, wing.l1 / L, wing.l2 / L)
    n = eta.shape[0]
    M = (_stacked_functionals(wing) @ St.reshape(24, -1).view(np.float64)).view(complex)
    M = M.reshape(14, n, 12)
    D = M[:12]
    D[8:10] += (eta * eta)[:, None] * M[12:]
    parts = dict(gammas=g, lam_hat=lam_hat, lam=lam, vec=vec, S=St.transpose(1, 0, 2))
    return D.transpose(1, 0, 2), parts


def boundary_matrix(wing: Wing, aero: str, eta, U: float):
    """The scaled 12×12 boundary matrix D(η) in the exponential basis (Appendix C).

    Returns (D, parts) with D (N, 12, 12) and parts a dict of the spatial
    solution (gammas, lam_hat, lam, vec, and S, the (N, 24, 12) end states of
    the basis) needed for mode shapes.  Columns 0–5 are inboard (roots
    k = 0..2 growing toward the hinge, then decaying from the root), 6–11
    outboard likewise.
    """
    return _spatial(wing, aero, np.atleast_1d(np.asarray(eta, dtype=complex)), U)


#: the cyclic successor and predecessor of root k = 0, 1, 2
_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])


def characteristic_tm(wing: Wing, aero: str, eta, U) -> np.ndarray:
    """log F(η) from the transfer matrix (model.md Eq. M31): F = det[R0 + Rℓ·expm(K*ℓ*)].

    Exact and basis-free, valid at confluent or zero λ̂ (η = 0 included),
    but it loses digits like e^{2|Re λ*|ℓ*} for stiff, high-frequency states;
    hence it is the fallback, not the main path.  For the steady model ``U``
    may be an array broadcast against ``eta`` (the static problem over speeds).
    """
    eta = np.atleast_1d(np.asarray(eta, dtype=complex))
    # term by term, for a scalar U as for an array: the static scan over an
    # array of speeds and its refinement at one speed must see the same F,
    # to the last bit, or a scan point that is itself a root has two signs
    g = np.broadcast_arrays(*spatial.gammas_direct(wing, aero, eta, U))
    K = spatial.state_matrix(*g)
    L = wing.span
    return _transfer_log_f(wing, eta, spatial.transfer(K, wing.l1 / L),
                           spatial.transfer(K, wing.l2 / L))


def static_characteristic(wing: Wing, U) -> np.ndarray:
    """log F(0; U) at each speed of ``U`` (m/s, array): the transfer-matrix form
    (Eq. M31) at η = 0 with :func:`~foldwing_core.spatial.static_transfer`,
    expm in closed form.  At η = 0 every model has the steady loads (D(0) = 1),
    so this is the one F of static divergence for all of them.  Elementwise
    in U: one speed alone gets the same F as within an array, to the last bit
    (a scan and its refinement must agree on signs)."""
    U = np.atleast_1d(np.asarray(U, dtype=float))
    eta = np.zeros(U.shape, complex)
    g1, g3 = _static_gammas(wing, U)
    L = wing.span
    if kernel.available():           # the same steps per speed, compiled
        g1, g3 = np.broadcast_arrays(g1, g3)
        return kernel.static(g1.ravel(), g3.ravel(), sparse_functionals(wing), wing.l1 / L,
                             wing.l2 / L).reshape(U.shape)
    T = spatial.static_transfer(g1, g3, [wing.l1 / L, wing.l2 / L])
    return _transfer_log_f(wing, eta, T[:, 0], T[:, 1])


def _static_gammas(wing: Wing, U):
    """γ1 and γ3 at η = 0 (γ2 = γ4 = 0 there) at each speed of ``U`` (m/s): the
    column of 1 in G(U∞) = G(1)·U^d (spatial.gamma_polynomials' monomials), as
    one speed or many alike; ~40 µs less than term by term (spatial.gammas_direct)
    at each of a Brent refinement's speeds."""
    mono = spatial._gamma_monomials(wing, check_model("steady"))
    if mono is None:
        g1, _, g3, _ = spatial.gammas_direct(wing, "steady", np.zeros(U.shape, complex), U)
        return g1, g3
    G1, deg = mono
    power = (np.ones_like(U), U, U * U)
    return (G1[0, 0] * power[deg[0, 0]] + 0j, G1[2, 0] * power[deg[2, 0]] + 0j)


def _transfer_log_f(wing: Wing, eta, T1, T2) -> np.ndarray:
    """log F of M31 from the segments' transfer matrices T1, T2 (N, 6, 6): the
    basis is each segment's initial state, its far end T·s(0)."""
    S = np.zeros((T1.shape[0], 24, 12), dtype=complex)
    eye = np.eye(6)
    S[:, IN0:INL, 0:6] = eye
    S[:, INL:OUT0, 0:6] = T1
    S[:, OUT0:OUTL, 6:12] = eye
    S[:, OUTL:, 6:12] = T2
    sign, logabs = np.linalg.slogdet(_apply(wing, eta, S))
    with np.errstate(divide="ignore"):          # an exact root: log F = -inf
        return logabs + np.log(sign)


def _log_f(D, parts):
    """Eq. M30 from the exponential-basis D and its spatial solution; nan where
    the λ̂'s are too close for the exponential basis (caller falls back)."""
    lam_hat, lam, vec = parts["lam_hat"], parts["lam"], parts["vec"]
    sign, logabs = np.linalg.slogdet(D)
    B, A = vec[..., 1], vec[..., 0]
    # det E, E = [[B_k], [λ̂_k B_k], [A_k]], expanded along its last row:
    # Σ_k A_k B_{k+1} B_{k+2} (λ̂_{k+2} - λ̂_{k+1}), k cyclic
    diff = lam_hat[:, _PREV] - lam_hat[:, _NEXT]
    det_e = (A * B[:, _NEXT] * B[:, _PREV] * diff).sum(-1)
    a = np.abs(lam_hat)
    scale = a.max(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (logabs + np.log(sign) + lam.sum(-1) - math.log(64.0)
               - np.log(lam_hat.prod(-1)) - 4.0 * np.log(det_e))
        # the relative gap of the λ̂'s (model.md §4.4); λ̂ → 0 merges a ± pair
        gap = np.minimum(np.abs(diff).min(-1), a.min(-1)) / scale
    out[~((gap >= CONFLUENCE_GAP) & np.isfinite(out))] = np.nan
    return out


def characteristic(wing: Wing, aero: str, eta, U: float) -> np.ndarray:
    """log F(η): the analytic characteristic function of the folding wing, Eq. M30.

    F(η) = det D(η) · exp(Σλ*_k) / (64 ∏λ̂*_k · det(E)⁴)

    equals det of the boundary conditions in terms of the initial states of the
    two segments; it is entire in the γ's, independent of the order, sign and
    normalisation of the spatial roots and eigenvectors, and has no spurious
    zeros where λ̂'s coincide (the paper's "defective" cases).  Returned as a
    complex logarithm (Re = log|F|, Im = arg F mod 2π) so it never overflows.
    Vectorised over ``eta`` (rad/s).
    """
    eta = np.atleast_1d(np.asarray(eta, dtype=complex))
    if kernel.available():
        return _compiled(wing, aero, eta, U, fallback=True, basis=False)[0]
    return _with_fallback(wing, aero, eta, U, _log_f(*_spatial(wing, aero, eta, U)))


def characteristic_and_basis(wing: Wing, aero: str, eta, U: float):
    """(log F, D, S) at ``eta`` (1-D complex): :func:`characteristic` together
    with the boundary matrix D (N, 12, 12) and end states S (N, 24, 12) of the
    exponential basis at the same points, from one evaluation (Newton needs
    all three: F for the step, D and S for the mode signature)."""
    if kernel.available():
        return _compiled(wing, aero, eta, U, fallback=True)
    D, parts = _spatial(wing, aero, eta, U)
    return _with_fallback(wing, aero, eta, U, _log_f(D, parts)), D, parts["S"]


def _with_fallback(wing, aero, eta, U, out):
    bad = np.isnan(out)
    if bad.any():
        out[bad] = characteristic_tm(wing, aero, eta[bad], U)
    return out
