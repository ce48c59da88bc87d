"""The BLAS thread cliff (issue 15): the library in a user's plain process.

    python benchmarks/bench_blas.py [--repeat R] [--unprotected]

Runs, side by side in one run, each in a fresh subprocess:

* ``default``: the environment a user has — every BLAS/OpenMP thread variable
  removed, so OpenBLAS starts one thread per core;
* ``OPENBLAS=1``: the same with ``OPENBLAS_NUM_THREADS=1`` (what scripts/test sets);
* with ``--unprotected`` also ``default, unprotected``: the default environment
  with the library's own limit (foldwing_core/threads.py) switched off — the
  cliff as it was (the flutter() call only: its sweep takes many minutes).

and in each times (1) one ``flutter()`` call, duke at ψ = 30°, unsteady,
u_max = 60 m/s (median of 7 cold calls: the still-air cache cleared), and
(2) the paper's Fig. 7 sweep: ``flutter_boundary`` at ψ = 0, 1, …, 90° for the
three models, u_max = 60 m/s, ``processes=2``.  The variants alternate,
``--repeat`` rounds (default 2), best of the rounds per variant.  The ratios
to ``OPENBLAS=1`` are what to quote (target ≤ 1.2); absolute seconds drift
with the machine's load (printed).  The flutter speeds are compared too (largest relative difference
to ``OPENBLAS=1`` over the 274 results): the thread count must not change them.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
               "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def child(unprotected: bool, step: float) -> dict:
    """The measurements, in this (fresh) process."""
    sys.path.insert(0, ROOT)
    import numpy as np
    from threadpoolctl import threadpool_info

    from foldwing_core import flutter, flutter_boundary, presets, threads
    from foldwing_core.solve import _still_air

    blas_threads = max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
    if unprotected:
        class _Nothing:
            def restore_original_limits(self):
                pass
        threads._blas_to_one = _Nothing            # the library as it was: no limit
    wing = presets.duke(fold_angle=math.radians(30.0))
    times = []
    for _ in range(7):
        _still_air.cache_clear()
        t = time.perf_counter()
        r = flutter(wing, "unsteady", u_max=60.0)
        times.append(time.perf_counter() - t)
    out = dict(blas_threads=blas_threads, flutter_s=float(np.median(times)),
               flutter_speed=r.speed, sweep_s=math.nan, sweep_speeds={})
    if unprotected:
        return out
    psis = np.radians(np.arange(0.0, 90.0 + 1e-9, step))
    t = time.perf_counter()
    sweep = {a: flutter_boundary(presets.duke(), a, psis, u_max=60.0, processes=2).speed
             for a in ("steady", "quasi_steady", "unsteady")}
    out.update(sweep_s=time.perf_counter() - t,
               sweep_speeds={a: [None if math.isnan(v) else v for v in s.tolist()]
                             for a, s in sweep.items()})
    return out


def run(variant: str, step: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    if variant == "OPENBLAS=1":
        env["OPENBLAS_NUM_THREADS"] = "1"
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--step", str(step)]
    if variant.endswith("unprotected"):
        cmd.append("--unprotected")
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--unprotected", action="store_true",
                    help="also time flutter() with the library's limit off")
    ap.add_argument("--step", type=float, default=1.0,
                    help="fold-angle step of the sweep, deg (default 1: the paper's 91 angles)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.unprotected, a.step)))
        return
    variants = ["default", "OPENBLAS=1"] + (["default, unprotected"] if a.unprotected else [])
    best = {}
    for _ in range(a.repeat):
        for v in variants:
            r = run(v, a.step)
            b = best.setdefault(v, r)
            b["flutter_s"] = min(b["flutter_s"], r["flutter_s"])
            b["sweep_s"] = min(b["sweep_s"], r["sweep_s"])
    ref = best["OPENBLAS=1"]
    print(f"# load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"best of {a.repeat} rounds; sweep every {a.step:g} deg")
    print(f"{'environment':<22} {'BLAS threads':>12} {'flutter() [s]':>14} {'ratio':>6} "
          f"{'Fig. 7 sweep [s]':>17} {'ratio':>6}  max rel. speed difference")
    for v in variants:
        r = best[v]
        pairs = [(r["flutter_speed"], ref["flutter_speed"])] + [
            (x, y) for a in r["sweep_speeds"]
            for x, y in zip(r["sweep_speeds"][a], ref["sweep_speeds"][a])]
        diff = max(0.0 if x is None and y is None else
                   math.inf if x is None or y is None else abs(x - y) / abs(y)
                   for x, y in pairs)
        print(f"{v:<22} {r['blas_threads']:>12d} {r['flutter_s']:>14.3f} "
              f"{r['flutter_s'] / ref['flutter_s']:>6.2f} {r['sweep_s']:>17.1f} "
              f"{r['sweep_s'] / ref['sweep_s']:>6.2f}  {diff:.1e}")


if __name__ == "__main__":
    main()
