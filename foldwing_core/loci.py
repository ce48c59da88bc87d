"""Eigenvalue loci against airspeed, tracked from still air (docs/model.md §7).

Each mode starts at its still-air root η = iω_k (U = 0, exact on the imaginary
axis) and is continued in U∞: a quadratic predictor from the last three accepted
points, Newton as corrector, and step halving whenever a step is doubtful —
Newton failed, two modes landed on one root, a mode moved by more than a
fraction of its distance to its neighbours, or its end-state signature (the
24 boundary states of its null vector, a basis-free mode shape) correlates
poorly with the previous one (MAC < 0.8).  A coalescence on the imaginary axis
(undamped steady model) is crossed by restarting the colliding pair off the
axis, where the new complex pair lives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .aero import check_model
from .budget import SolverTimeout, budgeted
from .modes import _signature_near_root, end_states
from .params import Wing
from .solve import SolverError, _check_n, _check_speed, _newton, eigenvalues, still_air_roots

__all__ = ["Loci", "loci", "Tracker"]

#: Newton iterations per continuation step (see Tracker._try)
NEWTON_ITER = 25


@dataclass(frozen=True)
class Loci:
    """Tracked eigenvalues: ``eta[i, k]`` (rad/s, Im ≥ 0) of mode k at ``speeds[i]`` (m/s).

    Two modes that merged into one complex pair (e.g. two real roots meeting
    on the real axis) both report the upper root of that pair.

    ``converged[i, k]`` is False where Newton did not reach the tolerance (the
    value is then the last iterate).  ``steps`` counts accepted continuation
    steps and ``halvings`` rejected ones.
    """
    aero: str
    speeds: np.ndarray
    eta: np.ndarray
    converged: np.ndarray
    steps: int = 0
    halvings: int = 0

    @property
    def frequency(self) -> np.ndarray:
        """Im η / 2π, Hz."""
        return self.eta.imag / (2 * math.pi)

    @property
    def damping_ratio(self) -> np.ndarray:
        """ζ = -Re η / |η| (positive = stable)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return -self.eta.real / np.abs(self.eta)


def _mac(a, b):
    return abs(np.vdot(a, b)) ** 2


@dataclass
class Tracker:
    """Continuation state of ``n`` modes; :meth:`advance` moves it to a new speed."""
    wing: Wing
    aero: str
    U: float
    eta: np.ndarray
    sig: list
    U_prev: float | None = None
    eta_prev: np.ndarray | None = None
    U_prev2: float | None = None
    eta_prev2: np.ndarray | None = None
    steps: int = 0
    halvings: int = 0
    reseeds: int = 0
    converged: np.ndarray = field(default=None)
    eta0_scale: float = 1.0          # |η| of the lowest still-air mode, rad/s

    @classmethod
    def from_still_air(cls, wing: Wing, aero: str, n: int) -> "Tracker":
        eta = 1j * still_air_roots(wing, aero, n)
        sig = list(end_states(wing, aero, 0.0, eta)[0])
        return cls(wing, aero, 0.0, eta, sig, converged=np.ones(n, bool),
                   eta0_scale=float(abs(eta[0])))

    def _predict(self, U):
        """Quadratic extrapolation through the last three accepted points
        (secant with two, constant with one); a mode just through a
        coalescence (square-root branch) is caught by the step control."""
        if self.U_prev is None:
            return self.eta.copy()
        lin = self.eta + (self.eta - self.eta_prev) / (self.U - self.U_prev) * (U - self.U)
        if self.U_prev2 is None or not self.converged.all():
            return lin
        u0, u1, u2 = self.U, self.U_prev, self.U_prev2
        e0, e1, e2 = self.eta, self.eta_prev, self.eta_prev2
        return (e0 * (U - u1) * (U - u2) / ((u0 - u1) * (u0 - u2))
                + e1 * (U - u0) * (U - u2) / ((u1 - u0) * (u1 - u2))
                + e2 * (U - u0) * (U - u1) / ((u2 - u0) * (u2 - u1)))

    def _gaps(self, eta):
        """Distance from each mode to its nearest neighbour or its own mirror image."""
        n = len(eta)
        gaps = np.empty(n)
        for k in range(n):
            others = [abs(eta[k] - eta[j]) for j in range(n) if j != k]
            if abs(eta[k].imag) > 1e-9 * abs(eta[k]):       # a real root is its own mirror
                others.append(2 * abs(eta[k].imag))
            gaps[k] = min(others) if others else abs(eta[k])
        return np.maximum(gaps, 1e-6 * np.abs(eta).max())

    def _try(self, U, pred, starts=None, strict=True, base=None):
        """Newton for every mode from ``starts`` — or, given a previous trial
        ``base``, only for the modes it did not accept; ``ok`` per mode says
        it is accepted (converged, distinct and — if ``strict`` — close to its
        prediction and correlated with its previous shape).

        Newton gets NEWTON_ITER iterations: two suffice from a good
        prediction, but near crowded roots (the steady model at divergence)
        it converges slowly, and fewer iterations make the step control
        creep (measured: with 10, the steady locus at ψ = 55° ran past 20 s)."""
        starts = pred if starts is None else starts
        if base is None:
            solve = np.arange(len(pred))
            eta, conv, sig = np.empty(len(pred), complex), np.empty(len(pred), bool), [None] * len(pred)
        else:
            solve = np.nonzero(~base[2])[0]
            eta, conv, sig = base[0].copy(), base[1].copy(), list(base[3])
        atol = 1e-10 * abs(self.eta0_scale)
        e, c, _, _, D, S = _newton(self.wing, self.aero, U, starts[solve],
                                   maxiter=NEWTON_ITER, atol=atol)
        eta[solve], conv[solve] = e, c
        # the signature from the last Newton evaluation, within one step of the root
        for k, q in zip(solve, _signature_near_root(D, S)):
            sig[k] = q
        gaps = self._gaps(pred)
        move = np.abs(eta - pred)
        ok = conv & ((move <= 0.5 * gaps) | (not strict))
        # two modes on one root collide.  (Two modes on the two roots of one
        # conjugate pair are legitimate: two real roots merge into such a pair.)
        for i in range(len(eta)):
            for j in range(i):
                if abs(eta[i] - eta[j]) <= 1e-7 * abs(eta[i]):
                    ok[i] = ok[j] = False
        if ok.all() and strict:
            for k in range(len(eta)):
                if _mac(sig[k], self.sig[k]) < 0.8 and move[k] > 1e-3 * gaps[k]:
                    ok[k] = False
        return eta, conv, ok, sig

    def _split(self, U, pred, trial):
        """Restart the modes ``trial`` failed off their line of collision (a
        pair meeting on the imaginary axis leaves it as ±σ + iω; one meeting on
        the real axis as σ ± iω); the accepted modes are kept."""
        bad = np.nonzero(~trial[2])[0]
        gaps = self._gaps(pred)
        for direction in (1.0, 1j):
            for sgn in (1.0, -1.0):
                starts = pred.copy()
                side = sgn
                for k in bad:
                    starts[k] = pred[k] + side * direction * 0.05 * gaps[k]
                    side = -side
                out = self._try(U, pred, starts, strict=False, base=trial)
                if out[2].all():
                    return out
        return None

    def _reseed(self, U, pred, trial):
        """Give modes that continuation lost (Newton failed, or they collided
        with another mode) the unclaimed roots of a global search nearest to
        their predictions.  Returns the repaired trial, or None."""
        eta, conv, ok, _ = trial
        try:
            cands = list(eigenvalues(self.wing, self.aero, U, len(pred) + 4))
        except SolverTimeout:
            raise
        except (SolverError, ValueError):
            return None
        eta = eta.copy()

        def same(a, b):
            return abs(a - b) <= 1e-7 * max(abs(a), 1e-300)
        free = [c for c in cands if not any(same(c, eta[k]) for k in np.nonzero(ok)[0])]
        for k in np.nonzero(~ok)[0]:
            if not free:
                return None
            # a candidate or its conjugate, whichever continues the mode
            opts = [(abs(c - pred[k]), i, c) for i, c in enumerate(free)]
            opts += [(abs(c.conjugate() - pred[k]), i, c.conjugate()) for i, c in enumerate(free)]
            _, i, c = min(opts, key=lambda t: t[0])
            eta[k] = c
            free.pop(i)
        sig = list(end_states(self.wing, self.aero, U, eta)[0])
        return eta, np.ones(len(eta), bool), np.ones(len(eta), bool), sig

    def advance(self, U_target: float, h_max: float):
        """Continue every mode to ``U_target`` (m/s) with steps ≤ ``h_max``.

        Never hangs: below h_max/2¹² a doubtful step is repaired from a global
        search (:meth:`_reseed`), or else accepted with its modes flagged in
        :attr:`converged` as Newton left them.
        """
        h_min = h_max / 2 ** 12
        h = getattr(self, "_h", h_max)
        while self.U < U_target:
            h = min(h, h_max, U_target - self.U)
            while True:
                U = self.U + h
                pred = self._predict(U)
                trial = self._try(U, pred)
                if not trial[2].all():
                    trial = self._split(U, pred, trial) or trial
                if trial[2].all() or h <= h_min:
                    break
                h *= 0.5
                self.halvings += 1
            if not trial[2].all():
                trial = self._reseed(U, pred, trial) or trial
                self.reseeds += 1
            eta, conv, ok, sig = trial
            self.U_prev2, self.eta_prev2 = self.U_prev, self.eta_prev
            self.U_prev, self.eta_prev = self.U, self.eta
            self.U, self.eta, self.sig, self.converged = U, eta, sig, conv & ok
            self.steps += 1
            h = min(2.0 * h, h_max) if ok.all() else h_max / 16
        self._h = h
        return self.eta


@budgeted
def loci(wing: Wing, aero: str, speeds, n_modes: int = 6, h_max: float | None = None,
         stop=None) -> Loci:
    """Track the first ``n_modes`` still-air modes over ``speeds`` (m/s, ascending, ≥ 0).

    ``h_max`` bounds the continuation step (default: the largest requested
    spacing, and at most 2 % of the last speed).  ``stop(eta)``, if given, is
    called with the rows tracked so far (i+1, n_modes); when it returns True
    tracking ends and the loci end at that speed.  ``time_budget`` (s) as
    for :func:`~foldwing_core.solve.eigenvalues`.
    """
    check_model(aero)
    n_modes = _check_n(n_modes)
    speeds = np.asarray([_check_speed(u) for u in np.atleast_1d(speeds)], dtype=float)
    if len(speeds) == 0 or np.any(np.diff(speeds) < 0):
        raise ValueError("speeds must be a non-empty ascending sequence of m/s ≥ 0")
    if h_max is None:
        spacing = np.diff(np.concatenate([[0.0], speeds])).max()
        h_max = max(min(spacing, 0.02 * max(speeds[-1], 1.0)), 1e-3)
    tr = Tracker.from_still_air(wing, aero, n_modes)
    out = np.empty((len(speeds), n_modes), complex)
    conv = np.empty((len(speeds), n_modes), bool)
    for i, U in enumerate(speeds):
        eta = tr.advance(U, h_max)
        # a mode may be continued through the real axis into Im η < 0; its
        # conjugate is the root in the upper half-plane that the paper plots
        out[i] = np.where(eta.imag < 0, eta.conj(), eta)
        conv[i] = tr.converged
        if stop is not None and stop(out[:i + 1]):
            speeds, out, conv = speeds[:i + 1], out[:i + 1], conv[:i + 1]
            break
    return Loci(aero, speeds, out, conv, tr.steps, tr.halvings)
