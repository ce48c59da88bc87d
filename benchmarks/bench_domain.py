"""The solver over its whole domain (issue 15): every default call finishes,
converges, gives the same result for any u_max that covers it, and lets no
warning escape.

    python benchmarks/bench_domain.py [--step DEG] [--wings N] [--processes P] [--out FILE]

Calls ``flutter(wing(ψ), aero, u_max=u)`` with its defaults otherwise for
ψ = 0…90° every ``--step`` degrees (default 1), the three models, u_max ∈
{60, 100, 200} m/s, the duke and goland presets and ``--wings`` seeded random
valid wings (tests/helpers.py: hinge stiffness, span and mass ratios over
their ranges).  Each call runs with warnings as errors; a call that raises is
counted with its exception.  Targets: no call over 5 s, none unconverged,
none inconsistent (the critical speed found with a smaller u_max that covers
it must be the same, to 1e-6, with every larger u_max), no warning, no error.
Prints the slowest calls, the counts and every failing case.

Run it in a plain process (no BLAS variables): that is how users call the
library.  Per-call seconds are wall time inside the worker process.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
from foldwing_core import flutter, presets  # noqa: E402
from helpers import random_wings  # noqa: E402

MODELS = ("steady", "quasi_steady", "unsteady")
U_MAX = (60.0, 100.0, 200.0)
SLOW = 5.0            # s, the per-call target


def _wings(n_random: int, seed: int):
    out = [("duke", presets.duke()), ("goland", presets.goland())]
    out += [(f"random{i}", w) for i, w in enumerate(random_wings(seed, n_random))]
    return out


def _call(job):
    name, wing, deg, aero, u_max = job
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            r = flutter(wing.replace(psi=math.radians(deg)), aero, u_max=u_max)
            out = dict(kind=r.kind, speed=r.speed, converged=r.converged, flag=r.flag,
                       exits=len(r.loci.exits), error=None)
        except Exception as e:                     # noqa: BLE001 - counted and printed
            out = dict(kind="error", speed=math.nan, converged=False, flag="", exits=0,
                       error=f"{type(e).__name__}: {str(e)[:120]}")
    out.update(name=name, deg=deg, aero=aero, u_max=u_max, seconds=time.perf_counter() - t)
    return out


def _inconsistent(rows):
    """(case, u_max pair) where a u_max that covers the critical speed and a larger one disagree."""
    bad = []
    by_case = {}
    for r in rows:
        by_case.setdefault((r["name"], r["deg"], r["aero"]), []).append(r)
    for case, rs in by_case.items():
        rs = sorted((r for r in rs if r["error"] is None), key=lambda r: r["u_max"])
        for i, a in enumerate(rs):
            for b in rs[i + 1:]:
                if math.isfinite(a["speed"]):
                    same = (a["kind"] == b["kind"]
                            and abs(a["speed"] - b["speed"]) <= 1e-6 * a["speed"])
                else:                              # nothing below a's u_max: b's is above it
                    same = not (b["speed"] < a["u_max"])
                if not same:
                    bad.append((case, a["u_max"], a["kind"], a["speed"],
                                b["u_max"], b["kind"], b["speed"]))
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--step", type=float, default=1.0, help="fold-angle step, degrees")
    ap.add_argument("--wings", type=int, default=4, help="number of random wings")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--out", help="also write every call as a JSON line to this file")
    ap.add_argument("--processes", type=int, default=1,
                    help="worker processes (each call is timed inside its worker)")
    args = ap.parse_args(argv)
    degs = np.arange(0.0, 90.0 + 1e-9, args.step)
    jobs = [(n, w, float(d), a, u) for n, w in _wings(args.wings, args.seed)
            for d in degs for a in MODELS for u in U_MAX]
    env = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
           if k in os.environ}
    print(f"{len(jobs)} calls: {len(degs)} fold angles x {len(MODELS)} models x "
          f"{len(U_MAX)} u_max x {2 + args.wings} wings; processes {args.processes}; "
          f"BLAS variables {env or 'none'}; load {os.getloadavg()[0]:.1f}", flush=True)
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.processes) as pool:
        for r in pool.map(_call, jobs, chunksize=4):
            rows.append(r)
            if len(rows) % max(1, len(jobs) // 20) == 0:
                print(f"  {len(rows)}/{len(jobs)} calls, {time.perf_counter() - t0:.0f} s",
                      flush=True)
    wall = time.perf_counter() - t0
    if args.out:
        with open(args.out, "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in rows)
    secs = np.array([r["seconds"] for r in rows])
    print(f"wall {wall:.0f} s; per call median {np.median(secs):.2f} s, "
          f"p99 {np.percentile(secs, 99):.2f} s, max {secs.max():.2f} s")
    print("slowest calls:")
    for r in sorted(rows, key=lambda r: -r["seconds"])[:10]:
        print(f"  {r['seconds']:6.2f} s  {r['name']:8s} {r['deg']:5.1f} deg  {r['aero']:12s} "
              f"u_max {r['u_max']:5.0f}  {r['kind']} {r['speed']:.4f}")
    slow = [r for r in rows if r["seconds"] > SLOW]
    unconv = [r for r in rows if r["error"] is None and not r["converged"]]
    errors = [r for r in rows if r["error"] is not None]
    incons = _inconsistent(rows)
    print(f"over {SLOW:g} s: {len(slow)}")
    print(f"unconverged: {len(unconv)}")
    for r in unconv:
        print(f"  {r['name']} {r['deg']:.1f} deg {r['aero']} u_max {r['u_max']:.0f}: {r['flag']}")
    print(f"errors or warnings: {len(errors)}")
    for r in errors:
        print(f"  {r['name']} {r['deg']:.1f} deg {r['aero']} u_max {r['u_max']:.0f}: {r['error']}")
    print(f"inconsistent across u_max: {len(incons)}")
    for c in incons:
        print("  ", c)
    exits = [r for r in rows if r["exits"] > 0]
    print(f"calls with a root that left through eta = 0 into the branch cut: {len(exits)}")
    for r in exits[:10]:
        print(f"  {r['name']} {r['deg']:.1f} deg {r['aero']} u_max {r['u_max']:.0f}")
    return 0 if not (slow or unconv or errors or incons) else 1


if __name__ == "__main__":
    sys.exit(main())
