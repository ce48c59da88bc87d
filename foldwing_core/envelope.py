"""Flutter speed against fold angle (the paper's Fig. 7), docs/model.md §7."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .aero import check_model
from .budget import check_budget
from .flutter import FlutterResult, check_grid, flutter
from .params import MAX_POINTS, Wing, check_wing, grid, integer
from .solve import _check_n
from .threads import limit_process, one_blas_thread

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


@one_blas_thread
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

    Parameters
    ----------
    wing : Wing
        Its own fold angle is replaced by each of ``fold_angles``.
    aero : {"steady", "quasi_steady", "unsteady"} or AeroModel
    fold_angles : array_like of float
        ψ, rad, in [0, π/2].
    u_max, n_modes, du : see :func:`~foldwing_core.flutter`.
    processes : int or None
        Worker processes (1: this process).
    first_only : bool
    time_budget : float, optional

    Returns
    -------
    FlutterBoundary
        Speed (m/s), frequency (Hz), mode and kind per fold angle.

    Examples
    --------
    >>> import numpy as np
    >>> from foldwing_core import presets, flutter_boundary
    >>> fb = flutter_boundary(presets.duke(), "unsteady", np.radians([0, 30]),
    ...                       u_max=40.0, n_modes=3, du=2.0)
    >>> fb.speed.round(3), fb.kind
    (array([29.326, 24.78 ]), ('flutter', 'flutter'))
    """
    # every argument checked here, before a worker starts: not once per angle in the pool
    check_wing(wing)
    name = check_model(aero).name
    psis = grid("fold_angles", fold_angles, 0.0, math.pi / 2, "rad")
    n_modes = _check_n(n_modes, "n_modes")
    check_grid(u_max, du)
    check_budget(time_budget)
    processes = 1 if processes is None else integer("processes", processes, 1, MAX_POINTS)
    jobs = [(wing, aero, float(p), u_max, n_modes, du, first_only, time_budget) for p in psis]
    if processes > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor
        # no more workers than angles (a fork pool starts them all at once); each
        # with one BLAS thread, however it is started (fork, spawn)
        pool = ProcessPoolExecutor(min(processes, len(jobs)), initializer=limit_process)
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
        name, psis,
        np.array([r.speed for r in res]),
        np.array([r.frequency for r in res]),
        np.array([r.mode if r.mode is not None else -1 for r in res]),
        tuple(r.kind for r in res), tuple(res))
