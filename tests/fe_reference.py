"""Independent finite-element reference model of the two-segment folding wing
of Liska & Dowell (AIAA J. 47(11), 2009).  Pure numpy/scipy; used only as a
second method against the exact (continuum) solver.  Run it for self-checks.

Conventions (those of the paper)
--------------------------------
* x aft, y spanwise; h = plunge of the elastic axis (EA), positive DOWN; phi =
  twist about +y, positive NOSE UP (a point x aft of the EA moves down by
  h + x phi).  Lift L positive UP, moment M about the EA positive nose up.
  a: EA at a*c/2 aft of midchord.  Time dependence exp(eta t), eta [rad/s].
* Inboard h1(y1), phi1(y1), clamped (h1 = h1' = phi1 = 0 at y1 = 0).
  Outboard h2(y2), phi2(y2) are measured in the frame that translates with
  h1(l1) and twists with phi1(l1), so h2(0) = phi2(0) = 0; all rotation about
  the hinge line is in h2'(0).  Strip variables (Eqs. 3-4):
  alpha_1 = phi1, h_U1 = h1,  alpha_2 = phi1(l1) cos psi + phi2,
  h_U2 = h1(l1) cos psi + h2.

Energies (App. A with m = rho w c + lambda_P, S_y = lambda_P x_P,
I_y = rho w c^3/12 + lambda_P x_P^2; "d" = time derivative, t-quantities at y1=l1)
  T1 = 1/2 int_0^l1 (m h1d^2 + 2 S_y h1d phi1d + I_y phi1d^2) dy1
  T2 = 1/2 int_0^l2 (m hU2d^2 + 2 S_y hU2d alpha2d + I_y alpha2d^2) dy2
     + 1/2 sin^2 psi [m l2 h1td^2 + 2 S_y l2 h1td phi1td + (I_y l2 + m l2^3/3) phi1td^2]
  U  = 1/2 sum_i int (EI h_i''^2 + GJ phi_i'^2) + 1/2 k (h2'(0) - h1'(l1))^2.
  Derivation of T2: the velocity of the outboard point (x, y2) is
  v = y2 sin(psi) phi1td e_x + [(h1td + x phi1td) cos psi + h2d + x phi2d] n_2
      - (h1td + x phi1td) sin(psi) e_2   (n_2 plate normal, e_2 outboard span),
  integrated over the plate (gives A4 exactly) and over the line mass at x_P.
  The line-mass part differs from A5 AS PRINTED (A5 has phi2/h2 where phi1(l1)/
  h1(l1) belong and cos psi on the wrong terms); the form above is the one
  consistent with A4, Eqs. 14/16 and the inertia terms of BCs 9-10, and equals
  printed A5 for psi = 0.

Aerodynamics (strip theory; delta W = sum int M d(alpha) - L d(h_U), Eq. 12)
  steady:       L = pi rho c U^2 alpha,  M = pi/2 rho c^2 U^2 (1/2+a) alpha
  quasi-steady: alpha -> alpha + eta h_U / U in both (nothing else)
  unsteady:     Eqs. 9-10, D(etabar) = K1/(K0+K1), etabar = eta c/(2U).
With L = l_h h_U + l_a alpha, M = m_h h_U + m_a alpha the generalized
aerodynamic force moved to the left-hand side is
  l_h P_hh + l_a P_ha - m_h P_ah - m_a P_aa,   P_xy = int X^T Y  (both segments,
X, Y = FE interpolation rows of h_U or alpha, including the cos psi tip terms)
which gives, with U- and D-free matrices from fe_matrices,
  steady:       T = eta^2 M + K + U^2 K_c
  quasi-steady: T = eta^2 M + eta U C_qs + K + U^2 K_c
  unsteady:     T = eta^2 (M + M_a) + eta U (C_nc + D C_c) + K + U^2 D K_c.

Discretisation: Hermite cubic beam elements for h, Lagrange elements of degree
p_torsion (default 3) for phi, n_elem equal elements per segment, exact Gauss
quadrature; k = inf is imposed exactly by eliminating h2'(0) := h1'(l1).
Eigenvalue errors fall as h^4 (bending dominated), h^6 for pure torsion.
Solvers: QEP eigenvalues from the companion matrix of the Jacobi-scaled,
K-preconditioned problem (K^-1 T) in nu ~ 1/eta; every eigenvalue is then
polished by Newton whose residual uses K q = B_K^T (B_K q) (iterative
refinement), which removes the ~eps n^4 roundoff floor of the assembled
Hermite stiffness: errors keep falling as h^4 down to ~1e-12 (n_elem ~ 100).
"""
import math
import numpy as np
import scipy.linalg as sla
from scipy.optimize import brentq
from scipy.special import kve

PI = math.pi


# ----------------------------------------------------------------- elements
def _hermite(xi, he):
    """Cubic Hermite shapes (w_a, w'_a, w_b, w'_b) on [0, he]: N, dN/dy, d2N/dy2."""
    N = np.array([1 - 3*xi**2 + 2*xi**3, he*(xi - 2*xi**2 + xi**3),
                  3*xi**2 - 2*xi**3, he*(-xi**2 + xi**3)])
    d1 = np.array([(-6*xi + 6*xi**2)/he, 1 - 4*xi + 3*xi**2,
                   (6*xi - 6*xi**2)/he, -2*xi + 3*xi**2])
    d2 = np.array([(-6 + 12*xi)/he**2, (-4 + 6*xi)/he,
                   (6 - 12*xi)/he**2, (-2 + 6*xi)/he])
    return N, d1, d2


def _lagrange(xi, p, he):
    """Equispaced Lagrange shapes of degree p on [0, he]: N, dN/dy."""
    C = np.linalg.inv(np.vander(np.linspace(0, 1, p + 1), p + 1, increasing=True))
    X = np.vander(xi, p + 1, increasing=True)
    dX = np.hstack([np.zeros((len(xi), 1)), X[:, :-1] * np.arange(1, p + 1)])
    return (X @ C).T, (dX @ C).T / he


# ----------------------------------------------------------------- assembly
def fe_matrices(m, S_y, I_y, EI, GJ, c, a, l1, l2, k, psi, rho_inf, n_elem,
                p_torsion=3):
    """Global matrices on the free dofs (full vector = dof_map @ reduced).
    Keys: M, K (structure), B_K (K = B_K^T B_K); P_hh, P_ha, P_aa
    (int h_U h_U, h_U alpha, alpha alpha); aerodynamic M_a, C_nc, C_c, K_c,
    C_qs (see _aero_coefficient_matrices); dof_map; c, a, rho_inf.
    Dof order per segment: (w, w') at n_elem+1 nodes, then
    phi at p_torsion*n_elem+1 nodes; inboard first; constrained dofs removed."""
    n, p = int(n_elem), int(p_torsion)
    nb, nt = 2 * (n + 1), p * n + 1              # bending / torsion dofs per segment
    ns = nb + nt
    N = 2 * ns
    ih1, ih1p, ip1 = 2 * n, 2 * n + 1, nb + p * n   # inboard tip dofs
    ih20, ih2p0, ip20 = ns, ns + 1, ns + nb          # outboard root dofs
    cp, sp = math.cos(psi), math.sin(psi)
    gx, gw = np.polynomial.legendre.leggauss(p + 3)
    xi, wq = 0.5 * (gx + 1), 0.5 * gw
    H, A, Hpp, Ap, W = [], [], [], [], []
    for s, ls in enumerate((l1, l2)):
        he = ls / n
        Nh, _, d2h = _hermite(xi, he)
        Na, d1a = _lagrange(xi, p, he)
        for e in range(n):
            blk = [np.zeros((len(xi), N)) for _ in range(4)]
            ib = s * ns + 2 * e + np.arange(4)
            it = s * ns + nb + p * e + np.arange(p + 1)
            blk[0][:, ib], blk[2][:, ib] = Nh.T, d2h.T
            blk[1][:, it], blk[3][:, it] = Na.T, d1a.T
            if s == 1:                           # h_U2, alpha_2 carry the inboard tip
                blk[0][:, ih1] += cp
                blk[1][:, ip1] += cp
            for lst, b in zip((H, A, Hpp, Ap), blk):
                lst.append(b)
            W.append(wq * he)
    H, A, Hpp, Ap = (np.vstack(x) for x in (H, A, Hpp, Ap))
    W = np.concatenate(W)[:, None]
    Phh, Pha, Paa = H.T @ (W * H), H.T @ (W * A), A.T @ (W * A)
    M = m * Phh + S_y * (Pha + Pha.T) + I_y * Paa
    tip = [ih1, ip1]                             # in-plane motion of outboard wing
    M[np.ix_(tip, tip)] += sp**2 * np.array([[m * l2, S_y * l2],
                                            [S_y * l2, I_y * l2 + m * l2**3 / 3]])
    rigid = math.isinf(k)
    r = np.zeros((1, N))                         # hinge rotation h2'(0) - h1'(l1)
    r[0, ih2p0], r[0, ih1p] = 1.0, -1.0
    B_K = np.vstack([np.sqrt(EI * W) * Hpp, np.sqrt(GJ * W) * Ap]
                    + ([] if rigid else [math.sqrt(k) * r]))
    K = B_K.T @ B_K                              # = int EI h''^2 + GJ phi'^2 + k (..)^2
    removed = {0, 1, nb, ih20, ip20} | ({ih2p0} if rigid else set())
    free = [i for i in range(N) if i not in removed]
    T = np.zeros((N, len(free)))
    T[free, np.arange(len(free))] = 1.0
    if rigid:
        T[ih2p0, free.index(ih1p)] = 1.0         # h2'(0) = h1'(l1) exactly
    P = {key: T.T @ X @ T for key, X in (("P_hh", Phh), ("P_ha", Pha), ("P_aa", Paa))}
    return dict(M=T.T @ M @ T, K=T.T @ K @ T, B_K=B_K @ T, dof_map=T, c=c, a=a,
                rho_inf=rho_inf, **P,
                **_aero_coefficient_matrices(P["P_hh"], P["P_ha"], P["P_aa"],
                                             c, a, rho_inf))


# ----------------------------------------------------------- aerodynamics
def _aero_coefficient_matrices(Phh, Pha, Paa, c, a, r):
    """Speed-independent aerodynamic matrices (see module docstring):
      steady:        K_a = U^2 K_c
      quasi-steady:  C_a = U C_qs,              K_a = U^2 K_c
      unsteady:      M_a, C_a = U (C_nc + D C_c), K_a = U^2 D K_c."""
    Pah = Pha.T
    return dict(
        M_a=(PI/4*r*c**2*Phh - PI/8*r*c**3*a*(Pha + Pah)
             + PI/16*r*c**4*(1/8 + a**2)*Paa),            # apparent mass
        C_nc=PI/4*r*c**2*Pha + PI/8*r*c**3*(0.5 - a)*Paa,  # non-circulatory, /U
        C_c=(PI*r*c*Phh + PI/2*r*c**2*(0.5 - a)*Pha        # circulatory, /(U D)
             - PI/2*r*c**2*(0.5 + a)*Pah - PI/4*r*c**3*(0.25 - a**2)*Paa),
        K_c=PI*r*c*Pha - PI/2*r*c**2*(0.5 + a)*Paa,        # /(U^2 D)
        C_qs=PI*r*c*Phh - PI/2*r*c**2*(0.5 + a)*Pah)       # /U


def theodorsen_D(etabar):
    """Generalized Theodorsen function D = K1/(K0+K1) (scaled Bessels)."""
    z = complex(etabar)
    k0, k1 = kve(0, z), kve(1, z)
    return k1 / (k0 + k1)


def _D_and_slope(eta, U, c):
    """D(eta c/2U) and dD/deta; U = 0 -> (1/2, 0) (all D-terms vanish anyway)."""
    if U == 0:
        return 0.5, 0.0
    z = complex(eta) * c / (2 * U)
    k0, k1 = kve(0, z), kve(1, z)                # K0' = -K1, K1' = -K0 - K1/z
    dDdz = (k1**2 - k0**2 - k0 * k1 / z) / (k0 + k1)**2
    return k1 / (k0 + k1), dDdz * c / (2 * U)


def _aero_parts(model, U, mats):
    """(M_a, C0, C1, K0, K1): T = eta^2(M+M_a) + eta(C0 + D C1) + K + K0 + D K1."""
    Z = np.zeros_like(mats["K"])
    if model == "steady":
        return Z, Z, Z, U**2 * mats["K_c"], Z
    if model == "quasi_steady":
        return Z, U * mats["C_qs"], Z, U**2 * mats["K_c"], Z
    if model == "unsteady":
        return mats["M_a"], U * mats["C_nc"], U * mats["C_c"], Z, U**2 * mats["K_c"]
    raise ValueError(model)


def fe_aero_matrices(model, eta, U, mats):
    """(M_a, C_a(eta), K_a(eta)) such that T = eta^2(M+M_a) + eta C_a + K + K_a."""
    Ma, C0, C1, K0, K1 = _aero_parts(model, U, mats)
    D = _D_and_slope(eta, U, mats["c"])[0] if model == "unsteady" else 1.0
    return Ma, C0 + D * C1, K0 + D * K1


def fe_dynamic_matrix(model, eta, U, mats):
    """T(eta) = eta^2 (M + M_a) + eta C_a(eta) + K + K_a(eta) at speed U."""
    Ma, Ca, Ka = fe_aero_matrices(model, eta, U, mats)
    return eta**2 * (mats["M"] + Ma) + eta * Ca + mats["K"] + Ka


# ---------------------------------------------------------------- solvers
def _prep(model, U, mats):
    """Jacobi-scaled (s = diag(K)^-1/2), K-preconditioned coefficients
        K~^-1 T~(eta) = (G0 + D H0) + eta (G1 + D H1) + eta^2 G2   (D = 1 unless
    unsteady), O(1) on the low modes; plus what the accurate residual needs."""
    s = 1.0 / np.sqrt(np.diag(mats["K"]))
    sc = np.outer(s, s)
    cho = sla.cho_factor(sc * mats["K"])
    parts = _aero_parts(model, U, mats)
    Ma, C0, C1, K0, K1 = parts
    G = lambda X: sla.cho_solve(cho, sc * X)
    return dict(G2=G(mats["M"] + Ma), G1=G(C0), H1=G(C1), G0=np.eye(len(s)) + G(K0),
                H0=G(K1), s=s, cho=cho, parts=parts, model=model, U=U)


def _qep(G2, G1, G0):
    """All eta of (G0 + eta G1 + eta^2 G2) x = 0 via the companion matrix in
    nu = w_r/eta (w_r <= lowest |eta|): low modes <-> |nu| = O(1), so they get
    ~eps relative accuracy (QZ on the raw pencil loses ~eps w_max^2/w^2)."""
    n = len(G0)
    w_r = 1.0 / np.sqrt(np.abs(G2).sum(axis=0).max())
    P = np.linalg.solve(G0, np.hstack([G2, G1]))
    Cm = np.block([[np.zeros((n, n)), np.eye(n)],
                   [-w_r**2 * P[:, :n], -w_r * P[:, n:]]])
    with np.errstate(divide="ignore", invalid="ignore"):
        return w_r / sla.eig(Cm, right=False)


def _newton(pr, mats, eta, tol, maxit):
    """Newton on [T(eta) q = 0, v.q = 1].  Jacobian from the preconditioned
    coefficients; residual T q evaluated accurately with K q = B_K^T (B_K q)
    (no n^4 cancellation), then preconditioned by K~^-1 -- i.e. Newton with
    iterative refinement; 2 extra sweeps after |d eta| < tol |eta|."""
    G2, G1, H1, G0, H0, s = (pr[x] for x in ("G2", "G1", "H1", "G0", "H0", "s"))
    Ma, C0, C1, K0, K1 = pr["parts"]
    unst, U, cc, N = pr["model"] == "unsteady", pr["U"], mats["c"], len(s)
    DD = lambda e: _D_and_slope(e, U, cc) if unst else (1.0, 0.0)
    D = DD(eta)[0]
    q = np.ones(N, complex)
    e1 = eta * (1 + 1e-9)                                # inverse iteration
    for _ in range(2):
        q = np.linalg.solve(G0 + D * H0 + e1 * (G1 + D * H1) + e1**2 * G2, q)
        q /= np.linalg.norm(q)
    v, extra = q.conj(), 0
    for _ in range(maxit):
        D, dD = DD(eta)
        F = G0 + D * H0 + eta * (G1 + D * H1) + eta**2 * G2
        dF = G1 + D * H1 + dD * (H0 + eta * H1) + 2 * eta * G2
        x = s * q
        Tx = (eta**2 * ((mats["M"] + Ma) @ x) + eta * ((C0 + D * C1) @ x)
              + mats["B_K"].T @ (mats["B_K"] @ x) + (K0 + D * K1) @ x)
        r = sla.cho_solve(pr["cho"], s * Tx)
        J = np.block([[F, (dF @ q)[:, None]], [v[None, :], np.zeros((1, 1))]])
        dx = np.linalg.solve(J, -np.concatenate([r, [v @ q - 1]]))
        q, eta = q + dx[:N], eta + dx[N]
        if abs(dx[N]) < tol * abs(eta):
            extra += 1
            if extra > 2:
                return eta
    raise RuntimeError(f"Newton did not converge (last eta = {eta})")


def fe_natural_frequencies(m, S_y, I_y, EI, GJ, c, a, l1, l2, k, psi, rho_inf,
                           n_elem, n=6, p_torsion=3):
    """First n in-vacuo natural frequencies [Hz]: scaled inverse eigh, then
    polished by the accurate-residual Newton (_newton, U = 0)."""
    mt = fe_matrices(m, S_y, I_y, EI, GJ, c, a, l1, l2, k, psi, rho_inf, n_elem,
                     p_torsion)
    s = 1.0 / np.sqrt(np.diag(mt["K"]))
    sc = np.outer(s, s)
    mu = sla.eigh(sc * mt["M"], sc * mt["K"], eigvals_only=True)[::-1][:n]
    pr = _prep("steady", 0.0, mt)
    w = [_newton(pr, mt, 1j / np.sqrt(x), 1e-12, 20).imag for x in mu]
    return np.array(w) / (2 * PI)


def fe_eigenvalues(model, U, eta_guesses, m=None, S_y=None, I_y=None, EI=None,
                   GJ=None, c=None, a=None, l1=None, l2=None, k=None, psi=None,
                   rho_inf=None, n_elem=None, mats=None, tol=1e-10, maxit=50,
                   qep_start=True):
    """Aeroelastic eigenvalues eta [rad/s], one per guess (pass either the
    physical parameters or mats=fe_matrices(...)).
    steady / quasi_steady: all eigenvalues of the QEP (2N companion); the one
    nearest each guess is returned (polished by _newton, same eigenvalue).
    unsteady: the nearest eigenvalue of the QEP with D frozen at D(guess)
    picks the branch (qep_start=False: start at the guess itself -- cheaper,
    for continuation), then Newton on T(eta) q = 0 to |d eta| < tol |eta|."""
    if mats is None:
        mats = fe_matrices(m, S_y, I_y, EI, GJ, c, a, l1, l2, k, psi, rho_inf, n_elem)
    pr = _prep(model, U, mats)
    guesses = np.atleast_1d(np.asarray(eta_guesses, dtype=complex))
    if qep_start and model != "unsteady":
        lam = _qep(pr["G2"], pr["G1"], pr["G0"])
        guesses = [lam[np.argmin(abs(lam - g))] for g in guesses]
    elif qep_start:
        out = []
        for g in guesses:
            D = _D_and_slope(g, U, mats["c"])[0]
            lam = _qep(pr["G2"], pr["G1"] + D * pr["H1"], pr["G0"] + D * pr["H0"])
            out.append(lam[np.argmin(abs(lam - g))])
        guesses = out
    return np.array([_newton(pr, mats, g, tol, maxit) for g in guesses])


def fe_flutter(model, mats, eta0, U_max, dU=2.0, U0=None):
    """Lowest speed U_f (searched on U0, U0+dU, ... <= U_max, refined to ~1e-10
    relative) at which an oscillatory eigenvalue reaches Re(eta) = 0.
    steady / quasi_steady: every QEP eigenvalue with Im(eta) > 0 and
    |eta| < 1.25 max|eta0| is screened, bisection on "unstable".
    unsteady: the modes starting at eta0 (near U0) are tracked by continuation
    and Re(eta(U)) = 0 is solved by brentq.  Returns (U_f, eta_f) or (None, None)."""
    U0 = dU if U0 is None else U0
    eta0 = np.asarray(eta0, dtype=complex)
    cap = 1.25 * abs(eta0).max()
    if model != "unsteady":
        def worst(U):
            pr = _prep(model, U, mats)
            lam = _qep(pr["G2"], pr["G1"], pr["G0"])
            lam = lam[(lam.imag > 1e-6 * abs(lam)) & (abs(lam) < cap)]
            return lam[np.argmax(lam.real / abs(lam))]
        unstable = lambda U: (lambda e: e.real > 1e-9 * abs(e))(worst(U))
        lo, hi = 0.0, U0                         # eta is neutral at U = 0
        while hi <= U_max:
            if unstable(hi):
                while hi - lo > 1e-10 * hi:
                    mid = 0.5 * (lo + hi)
                    lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
                return hi, worst(hi)
            lo, hi = hi, hi + dU
        return None, None
    ev = lambda U, g: fe_eigenvalues(model, U, g, mats=mats, qep_start=False)
    U, etas, prev = U0, fe_eigenvalues(model, U0, eta0, mats=mats), None
    while U < U_max:
        e1 = ev(U + dU, etas if prev is None else 2 * etas - prev)
        best = (None, None)
        for i in [i for i in range(len(e1)) if e1[i].real > 0 >= etas[i].real]:
            g = lambda u: [etas[i] + (e1[i] - etas[i]) * (u - U) / dU]
            uf = brentq(lambda u: ev(u, g(u))[0].real, U, U + dU, xtol=1e-10 * U)
            if best[0] is None or uf < best[0]:
                best = (uf, ev(uf, g(uf))[0])
        if best[0] is not None:
            return best
        prev, etas, U = etas, e1, U + dU
    return None, None


# ------------------------------------------------------------ self checks
def _strip(model, eta, U, c, a, r):
    """(l_h, l_a, m_h, m_a): L = l_h h_U + l_a alpha, M = m_h h_U + m_a alpha."""
    if model == "steady":
        return 0.0, PI*r*c*U**2, 0.0, PI/2*r*c**2*U**2*(0.5+a)
    if model == "quasi_steady":
        return (PI*r*c*U*eta, PI*r*c*U**2, PI/2*r*c**2*U*(0.5+a)*eta,
                PI/2*r*c**2*U**2*(0.5+a))
    D = _D_and_slope(eta, U, c)[0]
    Q = PI*r*c*U*D                                # Eq. 9-10 circulatory factor
    return (PI/4*r*c**2*eta**2 + Q*eta,
            PI/4*r*c**2*(U*eta - c*a/2*eta**2) + Q*(U + c/2*(0.5-a)*eta),
            PI/8*r*c**3*a*eta**2 + Q*c/2*(0.5+a)*eta,
            -PI/8*r*c**3*(U*(0.5-a)*eta + c/2*(1/8+a**2)*eta**2)
            + Q*c/2*(0.5+a)*(U + c/2*(0.5-a)*eta))


def _transfer_eigenvalue(model, eta0, U, m, S_y, I_y, EI, GJ, c, a, l1, l2, k,
                         psi, rho_inf):
    """Continuum cross-check (not FE): y = [h, h', h'', h''', phi, phi'] obeys
    y' = A(eta) y on each segment (outboard written in the absolute strip
    variables h_U2, alpha_2); hinge rows = boundary terms of the same energies
    (Table 2 with the sin^2 inertia).  Complex secant on det of the 9x9 matrix."""
    cp, sp2 = math.cos(psi), math.sin(psi)**2
    e = np.eye(6)
    def det(eta):
        lh, la, mh, ma = _strip(model, eta, U, c, a, rho_inf)
        A = np.zeros((6, 6), complex)
        A[0, 1] = A[1, 2] = A[2, 3] = A[4, 5] = 1
        A[3, 0], A[3, 4] = -(eta**2*m + lh)/EI, -(eta**2*S_y + la)/EI
        A[5, 0], A[5, 4] = (eta**2*S_y - mh)/GJ, (eta**2*I_y - ma)/GJ
        y1 = sla.expm(A*l1)[:, [2, 3, 5]]            # clamped root: h''(0), h'''(0), phi'(0)
        E2 = sla.expm(A*l2)
        Dm = np.zeros((9, 9), complex)
        Dm[0] = np.r_[-cp*y1[0], e[0]]               # h_U2(0) = h1(l1) cos
        Dm[1] = np.r_[-cp*y1[4], e[4]]               # alpha_2(0) = phi1(l1) cos
        Dm[2] = (np.r_[-y1[1], e[1]] if math.isinf(k) else   # spring / rigid slope
                 np.r_[-k*y1[1] - EI*y1[2], k*e[1]])
        Dm[3] = np.r_[-y1[2], e[2]]                  # bending moment continuity
        Dm[4] = np.r_[-EI*y1[3] + eta**2*sp2*l2*(m*y1[0] + S_y*y1[4]), EI*cp*e[3]]
        Dm[5] = np.r_[GJ*y1[5] + eta**2*sp2*((I_y*l2 + m*l2**3/3)*y1[4]
                                             + S_y*l2*y1[0]), -GJ*cp*e[5]]
        Dm[6:, 3:] = E2[[2, 3, 5]]                   # free tip
        return np.linalg.det(Dm)
    x0, x1 = complex(eta0), complex(eta0)*(1 + 1e-7)
    f0, f1 = det(x0), det(x1)
    for _ in range(100):
        x0, x1 = x1, x1 - f1*(x1 - x0)/(f1 - f0)
        f0, f1 = f1, det(x1)
        if abs(x1 - x0) < 1e-14*abs(x1) or f1 == 0:
            return x1
    raise RuntimeError("transfer secant did not converge")


if __name__ == "__main__":
    # Run with OPENBLAS_NUM_THREADS=1 on small machines.  Takes a few minutes.
    np.set_printoptions(linewidth=150)
    fmt = lambda v: " ".join(f"{x:9.2e}" for x in v)
    c, E, G, kd, w, xP, lP, rho = 0.08, 7e10, 2.5e10, 0.55, 6.35e-4, 0.02, 0.015, 2700.0
    duke = dict(m=rho * w * c + lP, S_y=lP * xP, I_y=rho * w * c**3 / 12 + lP * xP**2,
                EI=E * c * w**3 / 12, GJ=G * c * w**3 / 3, c=c, a=0.0, l1=0.1, l2=0.17,
                k=kd, rho_inf=1.225)
    gol = dict(m=35.71, S_y=35.71 * 0.18288, I_y=8.64, EI=9.77e6, GJ=0.987e6, c=1.8288,
               a=-0.34, l1=3.048, l2=3.048, k=math.inf, psi=0.0, rho_inf=1.225)

    # 1) psi = 0, k = inf, S_y = 0: uniform cantilever of length L = l1 + l2
    for name, P in (("Goland props", gol), ("duke props", duke)):
        P = dict(P, S_y=0.0, k=math.inf, psi=0.0)
        L = P["l1"] + P["l2"]
        bls = [brentq(lambda x: 1 + math.cos(x) * math.cosh(x), b - 0.01, b + 0.01)
               for b in (1.87510407, 4.69409113, 7.85475744)]   # full-precision beta L
        wb = [(bl / L)**2 * math.sqrt(P["EI"] / P["m"]) for bl in bls]
        wt = [(2 * j - 1) * PI / (2 * L) * math.sqrt(P["GJ"] / P["I_y"]) for j in (1, 2, 3)]
        print(f"\n[1] uniform cantilever, {name}, l1={P['l1']}, l2={P['l2']}: |dw|/w for "
              "bending 1-3 | torsion 1-3")
        for ne in (1, 2, 4, 8, 16, 32, 64):
            fe = 2 * PI * fe_natural_frequencies(**P, n_elem=ne, n=16)
            err = [abs(fe[np.argmin(abs(fe - x))] - x) / x for x in wb + wt]
            print(f"  n_elem={ne:3d}: {fmt(err[:3])} | {fmt(err[3:])}")

    # 2) FE vs continuum transfer-matrix solution (same energies, no FE)
    print("\n[2] duke wing, U=20 m/s: max |eta_FE - eta_exact|/|eta| over the 4 lowest modes")
    for psd in (0, 30, 60, 90):
        P = dict(duke, psi=math.radians(psd))
        f = fe_natural_frequencies(**P, n_elem=32, n=4)
        for model in ("steady", "quasi_steady", "unsteady"):
            ex = np.array([_transfer_eigenvalue(model, e, 20.0, **P) for e in
                           fe_eigenvalues(model, 20.0, 2j * PI * f, **P, n_elem=32)])
            errs = [np.max(abs(fe_eigenvalues(model, 20.0, ex, **P, n_elem=ne) - ex) / abs(ex))
                    for ne in (4, 8, 16, 32)]
            print(f"  psi={psd:2d} {model:12s} n_elem=4,8,16,32: {fmt(errs)}")

    # 3) Duke wing natural frequencies
    print("\n[3] Duke wing:", {q: f"{v:.6g}" for q, v in duke.items()})
    for psd in (0, 30, 60, 90):
        print(f" psi={psd:2d} deg, first 6 natural frequencies [Hz]:")
        for ne in (10, 20, 40, 80):
            f = fe_natural_frequencies(**duke, psi=math.radians(psd), n_elem=ne)
            print(f"   n_elem={ne:3d}: " + " ".join(f"{x:15.10f}" for x in f))
        f = [_transfer_eigenvalue("steady", 2j * PI * x, 0.0, **duke, psi=math.radians(psd)).imag
             / (2 * PI) for x in f]
        print("   transfer : " + " ".join(f"{x:15.10f}" for x in f))
    psi = math.radians(30)
    for ne in (20, 40):
        mt = fe_matrices(**duke, psi=psi, n_elem=ne)
        f = fe_natural_frequencies(**duke, psi=psi, n_elem=ne)
        for model in ("steady", "quasi_steady", "unsteady"):
            ev = fe_eigenvalues(model, 20.0, 2j * PI * f, mats=mt)
            print(f" Duke psi=30 U=20 {model:12s} n_elem={ne}: eta [rad/s] =\n   "
                  + "\n   ".join(f"{e.real:+.10f} {e.imag:+.10f}j" for e in ev))
    print(" Duke flutter (n_elem=16, modes 1-4 tracked / screened):")
    for psd in (0, 30, 60, 90):
        P = dict(duke, psi=math.radians(psd))
        mt = fe_matrices(**P, n_elem=16)
        f = fe_natural_frequencies(**P, n_elem=16, n=4)
        for model in ("steady", "quasi_steady", "unsteady"):
            Uf, ef = fe_flutter(model, mt, 2j * PI * f, 80.0, dU=0.5, U0=0.5)
            print(f"   psi={psd:2d} {model:12s}: U_f = {Uf}, eta_f = {ef}")

    # 4) Goland wing
    for ne in (4, 8, 16, 32):
        w = 2 * PI * fe_natural_frequencies(**gol, n_elem=ne, n=4)
        print(f"\n[4] Goland n_elem={ne}: omega [rad/s] = {w}")
        mt = fe_matrices(**gol, n_elem=ne)
        for model in ("steady", "quasi_steady", "unsteady"):
            Uf, ef = fe_flutter(model, mt, 1j * w, 250.0, dU=5.0)
            print(f"  {model:12s} flutter: U_f = {Uf!r} m/s, eta_f = {ef!r}")
