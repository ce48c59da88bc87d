"""Design-study throughput on Dask (issue 18): points per second with 1 and 2 workers,
and the Dask overhead per point against calling flutter() in a loop.

    .venv/bin/python benchmarks/bench_study.py            # 2048 points, ~10 min on 2 cores
    .venv/bin/python benchmarks/bench_study.py --points 256

The study is deliberately cheap so that the overhead shows: the duke wing, unsteady
aerodynamics, two modes tracked to u_max = 30 m/s on a 1 m/s grid (about 0.1 s a
point), over a Sobol sample of fold angle (0–90°) and hinge stiffness (0.1–10 N·m/rad,
log).  A real study (six modes to 60 m/s) costs ~3x more per point, which makes the
relative overhead ~3x smaller.

BLAS threads: the Dask nanny starts every worker with OPENBLAS_NUM_THREADS=1 (its
``distributed.nanny.pre-spawn-environ`` default); the flutter() loop runs in a child
process with the same setting, so the two differ only by Dask.  The clusters are
started before the clock starts (their start-up is reported on its own).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

CHEAP = {"u_max": 30.0, "n_modes": 2, "du": 1.0}


def study(n, chunk=None):
    from foldwing_core.study import parse_study
    rec = {"base": {"preset": "duke"},
           "vary": {"fold_angle_deg": {"low": 0.0, "high": 90.0},
                    "k": {"low": 0.1, "high": 10.0, "log": True}},
           "sample": {"method": "sobol", "n": n, "seed": 18}, "compute": dict(CHEAP)}
    if chunk:
        rec["chunk_size"] = chunk
    return parse_study(rec, "bench", text=json.dumps(rec))


def loop_child(n):
    """flutter() over the study's points in this process: seconds."""
    import math
    import warnings
    from foldwing_core import flutter, presets
    from foldwing_core.study import study_points
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    base = presets.duke()
    pts = study_points(study(n))
    t = time.perf_counter()
    for p in pts:
        flutter(base.replace(psi=math.radians(p["fold_angle_deg"]), k=p["k"]), "unsteady",
                first_only=True, **CHEAP)
    return time.perf_counter() - t


def dask_run(n, workers, chunk=None):
    """run_study on a LocalCluster of ``workers`` processes: (wall seconds, start-up
    seconds, chunk size, tasks, Σ seconds the points took inside the workers)."""
    from distributed import Client, LocalCluster
    from foldwing_core.study import load_results, run_study
    t = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    client.run(lambda: __import__("foldwing_core.flutter"))          # import on the workers
    startup = time.perf_counter() - t
    try:
        with tempfile.TemporaryDirectory() as out:
            s = run_study(study(n, chunk), os.path.join(out, "o"),
                          scheduler=cluster.scheduler_address)
            assert s.computed == n and s.failed == 0, s
            inside = float(load_results(os.path.join(out, "o")).time_s.sum())
            return s.seconds, startup, s.chunk_size, s.n_chunks, inside
    finally:
        client.close()
        cluster.close()


def task_overhead(n_tasks=400):
    """Round trip of an empty chunk task through a 1-worker LocalCluster, and the write
    of one 16-row chunk file: ms each."""
    from distributed import Client, LocalCluster
    from foldwing_core.study import _schema, _write_chunk, evaluate_point, run_chunk
    from foldwing_core import presets
    s = study(16)
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as c, \
            Client(c) as client:
        client.submit(run_chunk, s.base, s.compute, []).result()
        t = time.perf_counter()
        futs = [client.submit(run_chunk, s.base, s.compute, [], pure=False)
                for _ in range(n_tasks)]
        client.gather(futs)
        rtt = (time.perf_counter() - t) / n_tasks
    row = evaluate_point(presets.duke(), {"aero": "unsteady", "fold_angle_deg": 30.0,
                                          "k": 1.0}, s.compute)
    rows = [{"point": i, **row, "worker": "w", "run": 0} for i in range(16)]
    schema = _schema(s)
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        for c in range(50):
            _write_chunk(out, c, rows, schema)
        write = (time.perf_counter() - t) / 50
    return rtt * 1e3, write * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=2048, help="a power of 2 (Sobol)")
    ap.add_argument("--loop-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.loop_child:
        print(loop_child(args.points))
        return
    n = args.points
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    say = lambda *a: print(*a, flush=True)                          # noqa: E731
    say(f"# bench_study: {n} points (duke, unsteady, n_modes 2, u_max 30 m/s, du 1 m/s); "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    t1, su1, ch1, nt1, in1 = dask_run(n, 1)
    say(f"Dask, 1 worker:  {t1:7.1f} s  {n / t1:6.2f} points/s  chunks {ch1} x {nt1}  "
        f"(start-up {su1:.1f} s); points took {in1:.1f} s inside the worker: overhead "
        f"{1e3 * (t1 - in1) / n:.2f} ms a point")
    t2, su2, ch2, nt2, in2 = dask_run(n, 2)
    say(f"Dask, 2 workers: {t2:7.1f} s  {n / t2:6.2f} points/s  chunks {ch2} x {nt2}  "
        f"(start-up {su2:.1f} s); speed-up over 1 worker {t1 / t2:.2f}; load average "
        f"{os.getloadavg()[0]:.2f}")
    rtt, write = task_overhead()
    say(f"# one empty task through the scheduler and back: {rtt:.2f} ms; writing one "
        f"16-row chunk file: {write:.2f} ms")
    t_loop = float(subprocess.run([sys.executable, __file__, "--points", str(n),
                                   "--loop-child"], env=env, check=True, capture_output=True,
                                  text=True).stdout.split()[-1])
    say(f"flutter() loop:  {t_loop:7.1f} s  {n / t_loop:6.2f} points/s "
        f"({1e3 * t_loop / n:.1f} ms a point)")
    say(f"# Dask overhead against the loop (1 worker - loop): {1e3 * (t1 - t_loop) / n:+.2f} ms "
        f"a point ({100 * (t1 - t_loop) / t_loop:+.1f} %); load average at end "
        f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
