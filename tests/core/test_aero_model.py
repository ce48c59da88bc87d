"""The aero model as an object (issue 16): every rule the solver applies to a
model comes from its AeroModel, never from its name.

A model registered under another name with the same loads and properties as a
built-in one must give bit-identical results through every public entry point:
if any module still tested the name ("steady", "unsteady"), the twin would take
the other branch (damped instead of undamped tracking, no branch cut) and differ.
"""
import dataclasses
import math

import numpy as np
import pytest

from foldwing_core import MODELS, eigenvalues, flutter, loci, mode_shape, presets
from foldwing_core.aero import (QUASI_STEADY, STEADY, UNSTEADY, AeroModel, check_model,
                                load_coefficients)
from foldwing_core.flutter import stability


def twin(model: AeroModel) -> AeroModel:
    """``model`` under another name (its still-air roots declared shared with it)."""
    return dataclasses.replace(model, name=model.name + "_twin", title="twin",
                               still_air=model.still_air_model.name)


@pytest.fixture(scope="module")
def wing():
    return presets.duke(math.radians(30))


def test_strings_and_objects_name_the_same_model():
    assert MODELS == ("steady", "quasi_steady", "unsteady")
    assert [check_model(m) for m in MODELS] == [STEADY, QUASI_STEADY, UNSTEADY]
    assert all(check_model(m) is m for m in (STEADY, QUASI_STEADY, UNSTEADY))
    builtin = (STEADY, QUASI_STEADY, UNSTEADY)
    assert [m.undamped for m in builtin] == [True, False, False]
    assert [m.cut_on_negative_real for m in builtin] == [False, False, True]
    assert [m.still_air_model for m in builtin] == [STEADY, STEADY, UNSTEADY]
    for bad in ("potential", ["steady"], None):
        with pytest.raises(ValueError, match="aero = .* is unknown; allowed: steady, "
                                             "quasi_steady, unsteady"):
            check_model(bad)


@pytest.mark.parametrize("model", [STEADY, QUASI_STEADY, UNSTEADY], ids=lambda m: m.name)
def test_a_twin_model_gives_identical_eigenvalues(wing, model):
    eta = np.array([0.3 + 40j, -2.0 + 1.0j])
    for a, b in zip(load_coefficients(model.name, eta, 20.0, wing.c, wing.a, wing.rho_inf),
                    load_coefficients(twin(model), eta, 20.0, wing.c, wing.a, wing.rho_inf)):
        assert np.array_equal(a, b)
    ref = eigenvalues(wing, model.name, 20.0, 4)
    assert np.array_equal(eigenvalues(wing, twin(model), 20.0, 4), ref)


def test_a_model_registered_by_name_is_accepted_by_name(wing, monkeypatch):
    import foldwing_core.aero as aero
    monkeypatch.setitem(aero._REGISTRY, "qs_twin", twin(QUASI_STEADY))
    assert check_model("qs_twin") == twin(QUASI_STEADY)
    assert np.array_equal(eigenvalues(wing, "qs_twin", 20.0, 3),
                          eigenvalues(wing, "quasi_steady", 20.0, 3))


@pytest.mark.parametrize("model", [STEADY, QUASI_STEADY, UNSTEADY], ids=lambda m: m.name)
def test_a_twin_model_gives_identical_flutter_and_loci(wing, model):
    """Steady: tracked in s = η², coalescence refined on F(iω); unsteady: the
    branch cut; quasi-steady: an onset from a mode below the first grid speed."""
    ref = flutter(wing, model.name, u_max=40.0, n_modes=3, du=2.0)
    got = flutter(wing, twin(model), u_max=40.0, n_modes=3, du=2.0)
    assert ref.kind == got.kind == "flutter"
    assert got.speed == ref.speed and got.eta == ref.eta and got.mode == ref.mode
    assert got.intervals == ref.intervals and got.unstable_from_zero == ref.unstable_from_zero
    assert np.array_equal(got.loci.eta, ref.loci.eta)
    assert (got.aero, got.loci.aero) == (twin(model).name,) * 2
    lc = loci(wing, twin(model), [0.0, 10.0], 2)
    assert np.array_equal(lc.eta, loci(wing, model, [0.0, 10.0], 2).eta)
    ms = mode_shape(wing, twin(model), 10.0, lc.eta[-1, 0])
    assert np.array_equal(ms.h1, mode_shape(wing, model.name, 10.0, lc.eta[-1, 0]).h1)


@pytest.mark.parametrize("model", [STEADY, UNSTEADY], ids=lambda m: m.name)
def test_a_twin_model_gives_identical_sensitivities(wing, model):
    """Steady: the flutter point is a coalescence (a double root); unsteady: a crossing."""
    from foldwing_core.sensitivity import flutter_sensitivity
    ref = flutter_sensitivity(wing, model.name, ["EI"], u_max=40.0, n_modes=3)
    got = flutter_sensitivity(wing, twin(model), ["EI"], u_max=40.0, n_modes=3)
    assert got.kind == ref.kind == ("coalescence" if model.undamped else "crossing")
    assert (got.speed, got.dspeed, got.dfrequency) == (ref.speed, ref.dspeed, ref.dfrequency)


def test_the_stability_rule_is_the_models():
    """The steady model's roots are pairs ±η: a root with Re η < 0 off the axis
    grows (its mirror does); the same root of a damped model decays."""
    eta = np.array([-1.0 + 10j, 1e-12 + 10j, 1.0 + 10j])
    assert stability(eta, STEADY).tolist() == [1, 0, 1]
    assert stability(eta, dataclasses.replace(STEADY, undamped=False)).tolist() == [-1, 0, 1]
    assert stability(eta, twin(STEADY)).tolist() == [1, 0, 1]
