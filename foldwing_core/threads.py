"""One BLAS thread inside the library's calls, whatever the caller's process uses.

The solver works on batches of 12×12 matrices.  Threaded OpenBLAS splits each
such product over the cores and then spends more time waking and joining its
threads than computing: on 2 cores one ``flutter()`` call took 2.1 s instead of
0.17 s, the Fig. 7 sweep 182 s instead of 18 s (issue 15; measured side by side
by ``benchmarks/bench_blas.py``).  Users do not set ``OPENBLAS_NUM_THREADS``, so
every public entry point is wrapped in :func:`one_blas_thread`: the outermost
call limits every BLAS library of the process to one thread (threadpoolctl) and
restores the caller's limits when it returns; nested calls only count.  Worker
processes the library starts call :func:`limit_process` once at start-up.

The limit is process-wide (BLAS has no per-thread setting), so while any thread
is inside a library call, BLAS runs single-threaded for the whole process.
"""
from __future__ import annotations

import functools
import importlib
import os
import sys
import threading

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread", "limit_process", "load"]

_lock = threading.Lock()
_depth = 0                  # library calls in progress in this process (all threads)
_limiters = []              # the limiters of the calls in progress: they restore the caller's limits
_controller = None          # found once, and again after load(): a scan costs ~1.3 ms


def _blas_to_one():
    """Limit every BLAS library to one thread; returns the limiter that undoes it.

    A threadpool_limits() per call would rescan the process's libraries, 1.7 ms a
    call (more than a mode_shape); a cached controller limits in ~20 µs.  It is
    built at the first call and again whenever :func:`load` brings in a module
    that may load another BLAS (scipy's comes with the compiled kernel).
    """
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


def _enter() -> None:
    global _depth
    with _lock:
        if _depth == 0:
            _limiters.append(_blas_to_one())
        _depth += 1


def _exit() -> None:
    global _depth
    with _lock:
        _depth -= 1
        if _depth == 0:
            while _limiters:             # the last one first: the first knows the caller's limits
                _limiters.pop().restore_original_limits()


def load(name: str):
    """``importlib.import_module(name)``; the first time, the BLAS libraries are
    scanned again, and one that the import loaded is limited too if a call is
    in progress (the library imports scipy and numba lazily: scipy's BLAS
    arrives mid-call)."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    module = importlib.import_module(name)
    global _controller
    with _lock:
        _controller = ThreadpoolController()
        if _depth > 0:
            _limiters.append(_controller.limit(limits=1, user_api="blas"))
    return module


def one_blas_thread(fn):
    """Run ``fn`` with one BLAS thread, restoring the caller's limits afterwards."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        _enter()
        try:
            return fn(*args, **kwargs)
        finally:
            _exit()
    return wrapper


def limit_process() -> None:
    """One BLAS thread for the rest of this process (a worker's initializer).

    Counted as a call that never returns, so the worker's own library calls
    neither limit again nor restore.
    """
    _enter()


def _after_fork_in_child() -> None:
    # a fork while another thread held the lock would leave it held forever;
    # the depth (and the BLAS state it describes) is inherited as it was
    global _lock
    _lock = threading.Lock()


os.register_at_fork(after_in_child=_after_fork_in_child)
