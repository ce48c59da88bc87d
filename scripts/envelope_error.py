#!/usr/bin/env python3
"""Build a grid envelope and measure its interpolation error against the exact core
(foldwing_core.envelope.measure_error; the numbers in docs/ros.md §8).

    .venv/bin/python scripts/envelope_error.py --wing duke --aero unsteady --fold-step 2 --measure
"""
import argparse
import json
import time

from foldwing_core import Grid, build_envelope, measure_error, presets, wingfile


def main():
    ap = argparse.ArgumentParser(description="build an envelope and measure its "
                                 "interpolation error")
    ap.add_argument("--wing", default="duke", help="a preset name or a wing file")
    ap.add_argument("--aero", default="unsteady")
    ap.add_argument("--fold-step", type=float, default=2.0)
    ap.add_argument("--u-max", type=float, default=60.0)
    ap.add_argument("--du", type=float, default=0.5)
    ap.add_argument("--n-modes", type=int, default=6)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--measure", action="store_true")
    a = ap.parse_args()
    grid = Grid(a.fold_step, a.u_max, a.du, a.n_modes)
    t = time.monotonic()
    wing = presets.by_name(a.wing) if a.wing in presets.PRESETS else wingfile.load_wing(a.wing)
    e = build_envelope(wing, a.aero, grid, a.processes)
    print(f"envelope {e.key[:12]}: {len(e.psi)} fold angles x {len(e.speeds)} speeds x "
          f"{e.n_modes} modes, built in {e.build_seconds:.1f} s (this call {time.monotonic() - t:.2f} s)")
    if a.measure:
        t = time.monotonic()
        print(json.dumps(measure_error(e), indent=1), f"({time.monotonic() - t:.0f} s)")


if __name__ == "__main__":
    main()
