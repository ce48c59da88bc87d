"""Print the numbers recorded in VALIDATION.md (run: python scripts/validation_numbers.py)."""
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
import fe_reference as fe  # noqa: E402
from helpers import fe_args  # noqa: E402

from foldwing_core import divergence_speed, flutter, natural_frequencies, presets, theodorsen  # noqa: E402


def row(case, ref, ours, src):
    diff = abs(ours - ref) / abs(ref) if ref != 0 else abs(ours)
    print(f"| {case} | {ref:.10g} ({src}) | {ours:.10g} | {diff:.1e} |")


print("## Theodorsen")
for k, C in ((0.1, 0.83192 - 0.17230j), (0.5, 0.59794 - 0.15071j), (1.0, 0.53943 - 0.10027j)):
    d = theodorsen(1j * k)
    print(f"| C({k}) | {C} | {d.real:.6f}{d.imag:+.6f}j | {abs(d - C):.1e} |")

print("## Goland natural frequencies (rad/s) and flutter")
g = presets.goland()
w = natural_frequencies(g, 3) * 2 * math.pi
fe32 = fe.fe_natural_frequencies(**fe_args(g), n_elem=32, n=3) * 2 * math.pi
for i, lit in enumerate((7.66, 15.24, 38.80)):
    row(f"Goland mode {i + 1}, Hz", lit, w[i] / (2 * math.pi), "widely quoted")
    row(f"Goland mode {i + 1}, rad/s", fe32[i], w[i], "FE n=32")
r = flutter(g, "unsteady", u_max=160, n_modes=4, du=4)
row("Goland U_F m/s", 137.2, r.speed, "Goland & Luke 1948")
row("Goland U_F m/s", 138.0, r.speed, "Liska & Dowell 2009")
row("Goland U_F m/s", 137.0, r.speed, "exact strip theory, rho=1.225")
row("Goland omega_F rad/s", 70.7, r.frequency * 2 * math.pi, "Goland & Luke 1948")
row("Goland omega_F rad/s", 70.0, r.frequency * 2 * math.pi, "exact strip theory")
r2 = flutter(g.replace(rho_inf=1.2256), "unsteady", u_max=160, n_modes=4, du=4)
print(f"Goland at rho=1.2256 (Goland's 0.002378 slug/ft3): {r2.speed:.6f} m/s, {r2.frequency*2*math.pi:.4f} rad/s")
for aero in ("steady", "quasi_steady"):
    rr = flutter(g, aero, u_max=160, n_modes=4, du=4)
    print(f"Goland {aero}: {rr.kind} {rr.speed:.6f} m/s {rr.frequency*2*math.pi:.4f} rad/s")
e_c = g.c * (0.25 + g.a / 2)
q = g.GJ * math.pi ** 2 / (4 * g.span ** 2 * e_c * 2 * math.pi * g.c)
row("Goland divergence m/s", math.sqrt(2 * q / g.rho_inf), divergence_speed(g, 600), "closed form")

print("## Duke natural frequencies (Hz) vs FE Richardson(16,32)")
for deg in (0, 30, 60, 90):
    wing = presets.duke(math.radians(deg))
    ex = natural_frequencies(wing, 6)
    e16 = fe.fe_natural_frequencies(**fe_args(wing), n_elem=16)
    e32 = fe.fe_natural_frequencies(**fe_args(wing), n_elem=32)
    rich = (16 * e32 - e16) / 15
    print(f"| psi={deg} | " + ", ".join(f"{x:.8f}" for x in ex) + " | max rel diff FE32 "
          f"{np.abs(e32 / ex - 1).max():.1e}, Richardson {np.abs(rich / ex - 1).max():.1e} |")

print("## Duke flutter (m/s, Hz) vs FE n=16/32")
for aero in ("steady", "quasi_steady", "unsteady"):
    for deg in (0, 30, 60, 90):
        wing = presets.duke(math.radians(deg))
        r = flutter(wing, aero, u_max=60.0, du=1.0)
        out = f"| {aero} | {deg} | {r.kind} | {r.speed:.6f} | {r.frequency:.4f} | {r.mode} | {r.unstable_from_zero} |"
        for n in (16, 32):
            mats = fe.fe_matrices(**fe_args(wing), n_elem=n)
            U0 = max(1.0, math.floor(r.speed) - 1.0)
            i0 = int(np.searchsorted(r.loci.speeds, U0))
            U_fe, _ = fe.fe_flutter(aero, mats, r.loci.eta[i0], 60.0, dU=1.0, U0=U0)
            out += f" {U_fe:.6f} ({abs(U_fe / r.speed - 1):.1e}) |"
        print(out, flush=True)
