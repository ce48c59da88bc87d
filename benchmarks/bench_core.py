"""Core speed benchmarks (issue 5), measured side by side in one run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_core.py [--quick]

Prints: case, ours, baseline, ratio, accuracy; then the cost-growth table.
Absolute seconds drift on a shared machine; the ratios are what to quote.

"Equal accuracy" against the paper's grid method: the grid's error is about
its cell size, so reaching our 1e-10 would need ~1e10 cells per axis.  We
therefore time the grid at the resolution where its worst error over the
same eigenvalues first drops below 1e-3 relative (a hundred-million-fold less
accurate than ours) and report T_grid / T_ours at that point — a lower bound
on the ratio at truly equal accuracy.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from foldwing_core import eigenvalues, flutter_boundary, loci, presets  # noqa: E402
from foldwing_core.solve import grid_roots, search_box  # noqa: E402


def timed(fn, repeat=1):
    best = math.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller sweep (Fig. 7 at 5° steps)")
    args = ap.parse_args(argv)
    wing = presets.duke(math.radians(30))
    rows = []

    # 1. one unsteady locus, 0..60 m/s in 0.5 m/s, 6 modes (target ≤ 0.2 s)
    speeds = np.arange(0.0, 60.0 + 1e-9, 0.5)
    t_loc, lc = timed(lambda: loci(wing, "unsteady", speeds, 6), repeat=3)
    # each tracked η against the nearest root of an independent global search
    err = 0.0
    for i in range(0, len(speeds), 20):
        ref = eigenvalues(wing, "unsteady", speeds[i], 10)
        for e in lc.eta[i]:
            e = e if e.imag >= 0 else e.conjugate()
            err = max(err, np.abs(ref - e).min() / abs(e))
    rows.append(("unsteady locus, 121 speeds x 6 modes", t_loc, 0.2, "target 0.2 s",
                 f"max |Δη|/|η| vs global search {err:.1e}"))

    # 2. ours vs the paper's grid at one speed (3 eigenvalues of the quasi-steady model)
    U = 20.0
    t_ours, exact = timed(lambda: eigenvalues(wing, "quasi_steady", U, 3), repeat=3)
    box = search_box(wing, "quasi_steady", 3)
    n, t_grid, g_err = 100, None, None
    while n <= 3200:
        t_g, g = timed(lambda: grid_roots(wing, "quasi_steady", U, box, n, n))
        e = max(np.abs(g - x).min() / abs(x) if len(g) else np.inf for x in exact)
        if e < 1e-3:
            t_grid, g_err = t_g, e
            break
        n *= 2
    rows.append((f"3 eigenvalues at U = {U} m/s, ours vs grid {n}x{n}", t_ours, t_grid,
                 f"ratio {t_grid / t_ours:.0f}x" if t_grid else "grid never reached 1e-3",
                 f"ours 1e-10 (Newton), grid {g_err:.1e}"))

    # 3. Fig. 7: flutter vs fold angle, 3 models, 2 processes
    step = 5 if args.quick else 1
    psi = np.radians(np.arange(0, 91, step))
    t_fig7, bs = timed(lambda: [flutter_boundary(presets.duke(), a, psi, u_max=60.0, du=1.0,
                                                 processes=2)
                                for a in ("steady", "quasi_steady", "unsteady")])
    n_pts = 3 * len(psi)
    ok = all(r.converged for b in bs for r in b.results)
    rows.append((f"Fig. 7: {n_pts} flutter points (2 processes)", t_fig7,
                 20.0 * n_pts / 273, f"target {20.0 * n_pts / 273:.1f} s", f"all converged: {ok}"))

    print(f"{'case':55} {'ours [s]':>10} {'baseline [s]':>13}  ratio / target   accuracy")
    for case, ours, base, ratio, acc in rows:
        b = f"{base:13.3f}" if base is not None else f"{'-':>13}"
        print(f"{case:55} {ours:10.3f} {b}  {ratio:15}  {acc}")

    print("\ncost growth of one unsteady locus (0..60 m/s)")
    print(f"{'modes':>6} {'speeds':>7} {'time [s]':>9} {'steps':>6}")
    for nm in (2, 4, 6, 8):
        t, lc = timed(lambda: loci(wing, "unsteady", speeds, nm))
        print(f"{nm:6d} {len(speeds):7d} {t:9.3f} {lc.steps:6d}")
    for ns in (31, 61, 121, 241):
        sp = np.linspace(0, 60, ns)
        t, lc = timed(lambda: loci(wing, "unsteady", sp, 6))
        print(f"{6:6d} {ns:7d} {t:9.3f} {lc.steps:6d}")


if __name__ == "__main__":
    main()
