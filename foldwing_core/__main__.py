"""`foldwing` command line (``python -m foldwing_core``): modes, eig, flutter.

Fold angles are typed in degrees here (the one user-facing edge); everything
inside is SI and radians.  Errors are one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from . import MODELS, __version__, eigenvalues, flutter, natural_frequencies, presets
from .modes import mode_shape


def _angles_deg(text: str) -> list[float]:
    """'30' or '0,30,60' or '0:90:5' (start:stop:step, inclusive) → degrees."""
    if ":" in text:
        a, b, s = (float(v) for v in text.split(":"))
        if s <= 0:
            raise ValueError(f"--fold-angle step {s:g} must be > 0")
        return list(np.arange(a, b + 0.5 * s, s))
    return [float(v) for v in text.split(",")]


def _wing(args, deg: float):
    if not 0.0 <= deg <= 90.0:
        raise ValueError(f"--fold-angle = {deg:g} deg is out of range; allowed range [0, 90] deg")
    return presets.by_name(args.preset).replace(psi=math.radians(deg))


def _models(args):
    return list(MODELS) if args.aero == "all" else [args.aero]


def cmd_modes(args):
    rows = []
    for deg in _angles_deg(args.fold_angle):
        wing = _wing(args, deg)
        f = natural_frequencies(wing, args.n)
        for k, fk in enumerate(f):
            ms = mode_shape(wing, "steady", 0.0, 1j * 2 * math.pi * fk)
            kind = "bending" if ms.bending_fraction >= 0.5 else "torsion"
            rows.append(dict(fold_angle_deg=deg, mode=k, frequency_hz=fk, kind=kind,
                             bending_fraction=ms.bending_fraction))
    if args.json:
        return rows
    print(f"{'fold [deg]':>10} {'mode':>4} {'f [Hz]':>14} {'kind':>8}")
    for r in rows:
        print(f"{r['fold_angle_deg']:10.2f} {r['mode']:4d} {r['frequency_hz']:14.8f} {r['kind']:>8}")


def cmd_eig(args):
    rows = []
    for deg in _angles_deg(args.fold_angle):
        wing = _wing(args, deg)
        for aero in _models(args):
            for k, e in enumerate(eigenvalues(wing, aero, args.speed, args.n)):
                zeta = -e.real / abs(e) if e != 0 else float("nan")
                rows.append(dict(fold_angle_deg=deg, aero=aero, speed_m_s=args.speed, index=k,
                                 eta_re=e.real, eta_im=e.imag,
                                 frequency_hz=e.imag / (2 * math.pi), damping_ratio=zeta))
    if args.json:
        return rows
    print(f"{'fold [deg]':>10} {'aero':>12} {'Re η [1/s]':>14} {'Im η [rad/s]':>14} "
          f"{'f [Hz]':>10} {'ζ':>10}")
    for r in rows:
        print(f"{r['fold_angle_deg']:10.2f} {r['aero']:>12} {r['eta_re']:14.6f} "
              f"{r['eta_im']:14.6f} {r['frequency_hz']:10.4f} {r['damping_ratio']:10.6f}")


def cmd_flutter(args):
    rows = []
    for deg in _angles_deg(args.fold_angle):
        wing = _wing(args, deg)
        for aero in _models(args):
            r = flutter(wing, aero, u_max=args.u_max, n_modes=args.n)
            rows.append(dict(fold_angle_deg=deg, aero=aero, kind=r.kind, speed_m_s=r.speed,
                             frequency_hz=r.frequency, mode=r.mode,
                             flutter_speed_m_s=r.flutter_speed,
                             divergence_speed_m_s=r.divergence_speed,
                             unstable_from_zero=r.unstable_from_zero,
                             converged=r.converged))
    if args.json:
        return rows
    print(f"{'fold [deg]':>10} {'aero':>12} {'kind':>10} {'U [m/s]':>12} {'f [Hz]':>10} "
          f"{'mode':>4} {'U_D [m/s]':>10}  notes")
    for r in rows:
        note = (f"modes {r['unstable_from_zero']} unstable from U=0+"
                if r["unstable_from_zero"] else "")
        if not r["converged"]:
            note += " (some eigenvalues not converged)"
        mode = "-" if r["mode"] is None else str(r["mode"])
        print(f"{r['fold_angle_deg']:10.2f} {r['aero']:>12} {r['kind']:>10} "
              f"{r['speed_m_s']:12.6f} {r['frequency_hz']:10.4f} {mode:>4} "
              f"{r['divergence_speed_m_s']:10.4f}  {note}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="foldwing", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"foldwing {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--preset", default="duke", choices=sorted(presets.PRESETS))
    common.add_argument("--fold-angle", default="0",
                        help="fold angle ψ in DEGREES: 30, 0,30,60 or 0:90:5")
    common.add_argument("--n", type=int, default=6, help="number of modes")
    common.add_argument("--json", action="store_true", help="one JSON document on stdout")
    for name, fn, hlp in (("modes", cmd_modes, "still-air natural frequencies (Hz)"),
                          ("eig", cmd_eig, "eigenvalues η at one airspeed"),
                          ("flutter", cmd_flutter, "flutter / divergence speed")):
        sp = sub.add_parser(name, parents=[common], help=hlp)
        sp.set_defaults(fn=fn)
        if name != "modes":
            sp.add_argument("--aero", default="unsteady", choices=list(MODELS) + ["all"])
        if name == "eig":
            sp.add_argument("--speed", type=float, required=True, help="U∞, m/s")
        if name == "flutter":
            sp.add_argument("--u-max", type=float, default=60.0, help="highest U∞ searched, m/s")
    args = p.parse_args(argv)
    try:
        out = args.fn(args)
    except ValueError as exc:
        print(f"foldwing: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        json.dump({"command": args.cmd, "version": __version__, "preset": args.preset,
                   "rho_inf_kg_m3": presets.by_name(args.preset).rho_inf, "results": out},
                  sys.stdout, indent=1, default=float)
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
