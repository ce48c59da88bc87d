#!/usr/bin/env python3
"""The node benchmark, this tree against another revision, side by side in one run.

    .venv/bin/python benchmarks/ab_node.py [--base REV] [--rounds 5] [--seconds 10] [--rebuild]
                                           [--lean] [-p NAME:=VALUE ...]

(with the environment of bench_node.py).  Each round runs ``bench_node.py --json`` once
for the monitor of ``--base`` (from ``git archive``) and once for this tree's, in
alternating order, so a change of the machine's load hits both alike.  On a shared
machine one run is noise; the medians over rounds, and in how many rounds this tree
did better, are the comparison.  Prints one table; nothing asserts.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# name, how to read it from bench_node's JSON, lower is better
METRICS = [
    ("100 Hz in node p50, ms", lambda r: r["phases"][0]["node_ms"][0], True),
    ("100 Hz in node p99, ms", lambda r: r["phases"][0]["node_ms"][1], True),
    ("100 Hz end to end p99, ms", lambda r: r["phases"][0]["e2e_ms"][1], True),
    ("1 kHz in node p99, ms", lambda r: r["phases"][1]["node_ms"][1], True),
    ("1 kHz taken, %", lambda r: 100.0 * r["phases"][1]["taken"] / r["phases"][1]["sent"], False),
    ("100 Hz node CPU per input, ms", lambda r: r["phases"][0].get("cpu_ms_per_input"), True),
    ("1 kHz node CPU per input, ms", lambda r: r["phases"][1].get("cpu_ms_per_input"), True),
    ("~/check p99 during a rebuild, ms",
     lambda r: r["rebuild"]["check_ms"][1] if r.get("rebuild") else None, True),
    ("start-up to first margin, s", lambda r: r["startup_s"][0], True),
]


def tree(rev: str, dest: str) -> str:
    """foldwing_ros of ``rev`` (or of the working tree, rev None) under ``dest``."""
    os.makedirs(dest)
    if rev is None:
        shutil.copytree(os.path.join(ROOT, "foldwing_ros"), os.path.join(dest, "foldwing_ros"),
                        ignore=shutil.ignore_patterns("__pycache__"))
    else:
        tar = subprocess.run(["git", "-C", ROOT, "archive", rev, "foldwing_ros"], check=True,
                             capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", dest], input=tar, check=True)
    return dest


def one(path: str, a) -> dict:
    cmd = [sys.executable, os.path.join(HERE, "bench_node.py"), "--json", "--starts", "1",
           "--seconds", str(a.seconds), "--monitor-path", path]
    if not a.rebuild:
        cmd.append("--skip-rebuild")
    if a.lean:
        cmd.append("--lean")
    for kv in a.param:
        cmd += ["-p", kv]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"bench_node.py failed ({path}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="HEAD", help="git revision to compare against")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each rate phase")
    ap.add_argument("--rebuild", action="store_true", help="also ~/check during a rebuild")
    ap.add_argument("--lean", action="store_true", help="bench_node.py --lean (a lean probe)")
    ap.add_argument("-p", "--param", action="append", default=[],
                    help="NAME:=VALUE, a node parameter for both (repeatable)")
    a = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="fw_ab_")
    paths = {"base": tree(a.base, os.path.join(tmp, "base")),
             "this": tree(None, os.path.join(tmp, "this"))}
    runs = {"base": [], "this": []}
    load = []
    for k in range(a.rounds):
        for who in (("base", "this") if k % 2 == 0 else ("this", "base")):
            r = one(paths[who], a)
            runs[who].append(r)
            load += [r["loadavg_before"][0], r["loadavg_after"][0]]
            print(f"# round {k + 1} {who}: 100 Hz p99 {r['phases'][0]['node_ms'][1]:.2f} ms",
                  file=sys.stderr, flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"# {runs['this'][0]['date_utc']}; {runs['this'][0]['machine']}")
    print(f"# base {a.base} against this tree, {a.rounds} rounds in alternating order; "
          f"load average {min(load):.2f}-{max(load):.2f}")
    w = max(len(m[0]) for m in METRICS)
    print(f"{'metric':{w}}  {'base: median (range)':26}  {'this: median (range)':26}  "
          f"this/base  this better")
    for name, get, lower in METRICS:
        v = {who: [x for x in map(get, runs[who]) if x is not None] for who in runs}
        if not v["base"] or not v["this"]:
            continue
        med = {who: float(np.median(v[who])) for who in v}
        better = sum((t < b) if lower else (t > b) for b, t in zip(v["base"], v["this"]))
        cell = {who: f"{med[who]:.2f} ({min(v[who]):.2f}-{max(v[who]):.2f})" for who in v}
        print(f"{name:{w}}  {cell['base']:26}  {cell['this']:26}  "
              f"{med['this'] / med['base']:9.2f}  {better} of {len(v['this'])}")


if __name__ == "__main__":
    main()
