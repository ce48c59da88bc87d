"""The characteristic function compiled: log F, D and S at a batch of η (issue 17).

The same arithmetic as the numpy path of :mod:`foldwing_core.boundary`
(γ's, :func:`~foldwing_core.spatial._cubic_roots`, eigenvectors, end states,
R·S, Eq. M30; the transfer matrix M31 where the basis is confluent; the
Theodorsen function), written per point for numba: the numpy path spends
~1 ms per call on the fixed cost of ~150 numpy calls, for a handful of η,
where the arithmetic is a few microseconds per point.  The tests compare the
two to 1e-12 (tests/core/test_kernel.py).  The tracker's per-step rules
(:func:`rule`) are the other compiled part: the same source on both paths;
:func:`trial` runs a continuation step's Newton, signatures and rules in one call.

numba is imported on first use, not with the package (its import alone is
~0.5 s), and is optional: without it, or with ``FOLDWING_KERNEL=numpy`` in the
environment, :func:`available` is False and the numpy path runs.  The compiled
code is cached on disk (numba's ``cache=True``), so only the first process
after an install pays the compile.
"""
from __future__ import annotations

import contextlib
import functools
import os

import numpy as np

from . import threads

__all__ = ["available", "evaluate", "loaded", "newton", "numpy_path", "rule", "sparse",
           "static", "theodorsen", "transfer", "trial", "warm"]


@functools.lru_cache(maxsize=1)
def _compiled():
    """The compiled module (jit.py), or None (no numba, or FOLDWING_KERNEL=numpy)."""
    if os.environ.get("FOLDWING_KERNEL", "").strip().lower() == "numpy":
        return None
    try:
        # imports numba (and with it scipy's BLAS); compiles or loads the disk cache
        return threads.load(__package__ + ".jit")
    except ImportError:
        return None


_numpy_only = False


def available() -> bool:
    """True if the compiled kernel is in use (numba importable, not switched off
    by FOLDWING_KERNEL=numpy, not inside :func:`numpy_path`)."""
    return not _numpy_only and _compiled() is not None


def warm() -> bool:
    """Load the compiled kernel and every tracker rule now, by a tiny locus: a
    process that forks workers afterwards (the node's solver server) hands them
    all of it, where each would otherwise load it itself (~1 s).  Returns
    :func:`available` (False: nothing to load)."""
    if not available():
        return False
    from .loci import loci, root_gaps
    from .presets import duke
    loci(duke(), "unsteady", [0.0, 1.0], 2)
    root_gaps(np.array([1j]))            # the one rule a locus may not call from Python
    return True


def loaded() -> bool:
    """True if the compiled kernel and the tracker's rules are already in this
    process (:func:`warm`): its first solver call loads nothing.  Loads nothing itself."""
    if _numpy_only or _compiled.cache_info().currsize == 0 or _compiled() is None:
        return False
    return bool(_CALLED) and all(_compiled().rule(fn).signatures for fn in _CALLED)


@contextlib.contextmanager
def numpy_path():
    """The numpy path inside the block, without importing numba: for a process
    whose whole work is smaller than numba's start-up (~1 s; the CLI's one-case
    commands).  Scoped, not an environment variable: nothing it starts, and
    nothing after it, is changed."""
    global _numpy_only
    before, _numpy_only = _numpy_only, True
    try:
        yield
    finally:
        _numpy_only = before


#: the rules called from Python (the others run only inside jit.trial)
_CALLED = set()


def rule(fn):
    """``fn`` compiled, or ``fn`` itself on the numpy path: for the tracker's
    per-step rules, written once as loops over a few modes (plain Python that
    numba compiles).  Compiled lazily and cached on disk next to ``fn``'s own
    module, so an edit of that module recompiles it (a function compiled into
    one in jit.py would keep a stale copy: numba's cache checks only the
    caller's file; jit.trial calls its own copies, keyed to their source)."""
    if not available():
        return fn
    _CALLED.add(fn)
    return _compiled().rule(fn)


def sparse(R: np.ndarray):
    """(rows, cols, vals): the nonzero entries of the (14, 24) stacked
    functionals as flat arrays (a row has at most 3 of 24 nonzeros)."""
    rows, cols = np.nonzero(R)
    return rows.astype(np.int64), cols.astype(np.int64), np.ascontiguousarray(R[rows, cols])


def evaluate(G, factor, eta, R_sparse, l1, l2, gap_min, fallback=False, basis=True):
    """(log F, D (N, 12, 12), S (N, 24, 12)) at ``eta`` (1-D complex); log F is nan where the basis is confluent, or with
    ``fallback`` the transfer matrix's (Eq. M31) there.  ``basis`` False: D
    and S are not returned (arrays of one scratch matrix), for log F alone.

    ``G`` (4, 5): γ_i = G[i] @ [1, η, η², D, Dη]; ``factor`` = c/(2U∞) for the
    Theodorsen function D(η·factor), or None for a model without (D = 0);
    ``R_sparse`` the :func:`sparse` form of the (14, 24) stacked functionals
    (rows 12, 13 are the η² parts of BC9, BC10); ``l1``, ``l2`` the segment
    lengths over the span; ``gap_min`` the confluence gap of
    :data:`~foldwing_core.boundary.CONFLUENCE_GAP`.
    """
    rows, cols, vals = R_sparse
    return _compiled().batch(_exact(G, np.float64), float(factor or 0.0),
                             _exact(eta, np.complex128), rows, cols, vals,
                             float(l1), float(l2), float(gap_min), bool(fallback),
                             bool(basis))


def static(g1, g3, R_sparse, l1, l2) -> np.ndarray:
    """log F(0; U) at each speed from γ1 and γ3 there (1-D complex; γ2 = γ4 = 0
    at η = 0): :func:`foldwing_core.boundary.static_characteristic` compiled,
    the closed-form transfer matrices per speed; ``R_sparse``, ``l1``, ``l2``
    as for :func:`evaluate`."""
    rows, cols, vals = R_sparse
    return _compiled().static(_exact(g1, np.complex128), _exact(g3, np.complex128),
                              float(l1), float(l2), rows, cols, vals)


def trial(G, factor, starts, solved, z, conv, sig, pred, z_cur, live, strict, sig_prev,
          tol, maxiter, atol, squared, floor, R_sparse, l1, l2, gap_min, probe):
    """loci.Tracker._try's Newton, signatures and judgement compiled, in one call:
    fills ``z``, ``conv`` and ``sig`` of the ``solved`` modes (Newton from
    ``starts``) and returns ``ok`` per mode; the arguments as for :func:`newton`
    and loci._judge, ``probe`` modes._PROBE."""
    rows, cols, vals = R_sparse
    return _compiled().trial(_exact(G, np.float64), float(factor or 0.0), starts, solved, z,
                             conv, sig, pred, z_cur, live, bool(strict), sig_prev, float(tol),
                             int(maxiter), float(atol), bool(squared), float(floor), rows,
                             cols, vals, float(l1), float(l2), float(gap_min), probe)


def theodorsen(z) -> np.ndarray:
    """D(z) = K1/(K0 + K1) compiled (:func:`foldwing_core.aero.theodorsen`'s
    values, to ~1e-15) at a 1-D complex array.  For tests: compiled on first call."""
    return _compiled().theodorsen(_exact(z, np.complex128))


def _exact(a, dtype):
    """``a`` as the kernel's one signature has it: C-contiguous, writable (a
    read-only array is another numba type, and would cost a compile)."""
    if type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous:
        # as it mostly is (G read-only): np.require costs ~4 µs, this ~0.3
        return a if a.flags.writeable else a.copy()
    return np.require(a, dtype, ("C", "W"))


def transfer(G, theo, eta, R_sparse, l1, l2, gap_min=None):
    """log F at ``eta`` from the transfer matrix (Eq. M31, expm compiled) alone,
    with the Theodorsen values ``theo`` at ``eta``; the rest as for
    :func:`evaluate` (whose ``fallback`` uses it).  For tests: compiled on
    first call."""
    rows, cols, vals = R_sparse
    return _compiled().transfer(_exact(G, np.float64), _exact(theo, np.complex128),
                                _exact(eta, np.complex128), rows, cols, vals,
                                float(l1), float(l2))


def newton(G, factor, eta0, tol, maxiter, atol, squared, floor,
           R_sparse, l1, l2, gap_min):
    """:func:`foldwing_core.solve.newton` compiled: the same iterations and
    outputs, (eta, converged, iterations, step, D, S); ``factor`` as for
    :func:`evaluate`.  Theodorsen's function and the transfer-matrix
    fallback run compiled inside the loop: no call back into Python."""
    rows, cols, vals = R_sparse
    return _compiled().newton(_exact(G, np.float64), float(factor or 0.0),
                              _exact(np.atleast_1d(eta0), np.complex128), float(tol),
                              int(maxiter), float(atol), bool(squared), float(floor),
                              rows, cols, vals, float(l1), float(l2), float(gap_min))
