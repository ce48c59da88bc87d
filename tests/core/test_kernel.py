"""The compiled kernel (foldwing_core/kernel.py) against the numpy path it replaces.

Both evaluate the same formulas (γ's, cubic, eigenvectors, end states, R·S,
Eq. M30) in a different order of operations (LU by hand against LAPACK), so
they agree to round-off amplified by the conditioning of D: 1e-12 relative on
F, D and S is ~10⁴ ulps, far below any tolerance of the solver (1e-10 on η),
and far above the ~1e-14 seen.  Both must also agree on *where* the basis is
abandoned for the transfer matrix (nan), or the two paths would take
different branches near a confluence.
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from foldwing_core import boundary, kernel, modes, presets
from foldwing_core.aero import MODELS
from helpers import random_wings

pytestmark = pytest.mark.skipif(not kernel.available(), reason="numba not installed")

WINGS = [presets.duke(math.radians(30)), presets.duke(math.radians(85)), presets.goland(),
         *(w.replace(psi=math.radians(a)) for w, a in zip(random_wings(7, 3), (10, 45, 70)))]


@pytest.mark.parametrize("aero", MODELS)
@pytest.mark.parametrize("wing", WINGS, ids=lambda w: f"c{w.c:.3g}_k{w.k:.3g}_psi{w.psi:.2f}")
def test_kernel_matches_the_numpy_path(wing, aero):
    rng = np.random.default_rng(11)
    worst = 0.0
    for U in (0.0, 3.0, 25.0, 140.0):
        # η over the region the solver visits: damped, growing, near the axes, large
        eta = (rng.normal(size=60) * 10 ** rng.uniform(-1, 3, 60)
               + 1j * rng.uniform(0, 1, 60) * 10 ** rng.uniform(-1, 3.5, 60))
        D0, parts = boundary._spatial(wing, aero, eta, U)
        f0 = boundary._log_f(D0, parts)
        f1, D1, S1 = boundary._compiled(wing, aero, eta, U)
        assert np.array_equal(np.isnan(f0), np.isnan(f1)), U      # the same fallbacks
        ok = ~np.isnan(f0)
        assert ok.sum() >= 30                 # not vacuous: most points keep the basis
        worst = max(worst, float(np.abs(np.expm1(f1[ok] - f0[ok])).max()))
        scale_D = np.abs(D0).max(axis=(1, 2), keepdims=True)
        worst = max(worst, float((np.abs(D1 - D0) / scale_D).max()),
                    float((np.abs(S1 - parts["S"]) / np.abs(parts["S"]).max(axis=(1, 2),
                                                                              keepdims=True)).max()))
    assert worst < 1e-12


def test_public_characteristic_uses_the_kernel_and_falls_back_at_eta_zero():
    """η = 0 (λ̂ = 0, confluent) goes to the transfer matrix in either path."""
    wing = presets.duke(0.5)
    eta = np.array([0.0, 30j, 1 + 60j])
    f = boundary.characteristic(wing, "unsteady", eta, 12.0)
    tm = boundary.characteristic_tm(wing, "unsteady", eta, 12.0)
    assert np.isfinite(f).all()
    assert np.abs(np.expm1(f - tm)).max() < 1e-8        # tm loses digits, the basis does not
    assert f[0] == tm[0]


def test_foldwing_kernel_numpy_switches_it_off():
    code = ("from foldwing_core import kernel, presets, flutter\n"
            "r = flutter(presets.duke(0.5), 'unsteady', u_max=40.0)\n"
            "print(kernel.available(), repr(r.speed))\n")
    out = {}
    for value in ("numpy", ""):
        env = dict(os.environ, FOLDWING_KERNEL=value)
        out[value] = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                    capture_output=True, text=True).stdout.split()
    assert out["numpy"][0] == "False" and out[""][0] == "True"
    # the same flutter speed from both paths, to the solver's tolerance
    assert abs(float(out["numpy"][1]) / float(out[""][1]) - 1) < 1e-8


@pytest.mark.parametrize("aero", MODELS)
def test_compiled_newton_takes_the_numpy_newtons_steps(aero, monkeypatch):
    """solve.newton compiled and in numpy, from the same perturbed starts: the
    same convergence flags and iteration counts, roots to 1e-11 (both stop
    within the 1e-10 tolerance; they differ by round-off in the last step),
    the same mode signatures (to the ~1e-6 of one inverse iteration)."""
    from foldwing_core import eigenvalues, solve
    squared = aero == "steady"
    for wing in WINGS[:4]:
        for U in (0.0, 12.0, 35.0):
            start = eigenvalues(wing, aero, U, 5) * (1 + 0.02 * (1 + 1j))
            start = start ** 2 if squared else start
            ours = solve.newton(wing, aero, U, start, maxiter=25, squared=squared)
            with monkeypatch.context() as m:
                m.setattr(kernel, "available", lambda: False)
                ref = solve.newton(wing, aero, U, start, maxiter=25, squared=squared)
            assert np.array_equal(ours[1], ref[1]) and np.array_equal(ours[2], ref[2])
            assert np.abs(ours[0] / ref[0] - 1).max() < 1e-11
            # D and S depend on the (arbitrary) order of the spatial roots, the
            # mode signature taken from them does not
            a = modes.signature_near_root(ours[4], ours[5])
            b = modes.signature_near_root(ref[4], ref[5])
            assert (np.abs(np.einsum("ni,ni->n", a.conj(), b)) > 1 - 1e-6).all()


def test_compiled_newton_falls_back_at_a_confluence():
    """A start at η = 0 (λ̂ = 0: no exponential basis) is evaluated through the
    transfer-matrix callback inside the compiled loop: finite, converged like numpy's."""
    from foldwing_core import solve
    wing = presets.duke(0.5)
    out = solve.newton(wing, "unsteady", 10.0, np.array([0.0 + 0j, 25j]), maxiter=25)
    assert np.isfinite(out[0]).all() and np.isfinite(out[3][out[1]]).all()


@pytest.mark.parametrize("angles, compiled", [("30", "False"), ("0,30", "True")])
def test_cli_one_case_skips_the_kernels_start_up(angles, compiled):
    """One fold angle of one model: numba's start-up (~1 s) costs more than the
    kernel saves, so the CLI runs the numpy path and never imports numba (a
    sweep runs the kernel).  The switch is scoped to the command: after it, the
    caller's process (a test, a script calling cli.main) has the kernel again."""
    code = ("import sys\nfrom foldwing_core import cli, kernel\n"
            f"cli.main(['flutter', '--preset', 'duke', '--fold-angle', '{angles}',"
            " '--u-max', '20', '--processes', '1'])\n"
            "print('numba' in sys.modules, kernel.available())\n")
    env = {k: v for k, v in os.environ.items() if k != "FOLDWING_KERNEL"}
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    assert out[-2:] == [compiled, "True"]
