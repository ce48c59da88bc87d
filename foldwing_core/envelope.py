"""Flutter speed against fold angle (the paper's Fig. 7), docs/model.md §7."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .aero import check_model
from .flutter import FlutterResult, flutter
from .params import Wing

__all__ = ["FlutterBoundary", "flutter_boundary"]


@dataclass(frozen=True)
class FlutterBoundary:
    """Flutter (or divergence) speed per fold angle.

    ``psi`` rad; ``speed`` m/s; ``frequency`` Hz; ``mode`` the still-air mode
    index that goes unstable (-1 for divergence or none); ``kind`` per angle.
    ``mode_changes`` are the indices i where the critical mode differs from
    that at i-1 (the paper's asterisks).
    """
    aero: str
    psi: np.ndarray
    speed: np.ndarray
    frequency: np.ndarray
    mode: np.ndarray
    kind: tuple
    results: tuple

    @property
    def mode_changes(self) -> np.ndarray:
        return np.nonzero(self.mode[1:] != self.mode[:-1])[0] + 1


def _one(args) -> FlutterResult:
    wing, aero, psi, u_max, n_modes, du, first_only, time_budget = args
    return flutter(wing.replace(psi=psi), aero, u_max=u_max, n_modes=n_modes, du=du,
                   first_only=first_only, time_budget=time_budget)


def flutter_boundary(wing: Wing, aero: str, fold_angles, u_max: float = 100.0,
                     n_modes: int = 6, du: float | None = None,
                     processes: int | None = 1, first_only: bool = False,
                     time_budget: float | None = None) -> FlutterBoundary:
    """:func:`~foldwing_core.flutter.flutter` at each fold angle (rad, in [0, π/2]).

    ``processes`` > 1 spreads the angles over a process pool (each angle is
    independent); 1 runs them in this process.  ``first_only`` is passed on:
    the boundary is the same, the per-angle results stop at the first flutter
    onset (faster: nothing beyond it is tracked).  ``time_budget`` (s)
    bounds each angle's flutter() call.
    """
    check_model(aero)
    psis = np.atleast_1d(np.asarray(fold_angles, dtype=float))
    for p in psis:
        if not (0.0 <= p <= math.pi / 2):
            raise ValueError(f"fold_angles contains {p!r} rad; allowed range [0, pi/2]")
    jobs = [(wing, aero, float(p), u_max, n_modes, du, first_only, time_budget) for p in psis]
    if processes is not None and processes > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor
        pool = ProcessPoolExecutor(processes)
        try:
            futures = [pool.submit(_one, j) for j in jobs]
            res = [f.result() for f in futures]
        except BaseException:
            # the first error (a SolverTimeout, say) surfaces now, not after every angle
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    else:
        res = [_one(j) for j in jobs]
    return FlutterBoundary(
        aero, psis,
        np.array([r.speed for r in res]),
        np.array([r.frequency for r in res]),
        np.array([r.mode if r.mode is not None else -1 for r in res]),
        tuple(r.kind for r in res), tuple(res))
