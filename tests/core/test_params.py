"""Wing parameters: derived plate properties and validation (docs/model.md §1)."""
import math

import pytest

from foldwing_core import Wing, from_plate, presets


def test_duke_plate_properties_by_hand():
    # Table 3: ρ=2700, w=6.35e-4, c=0.08, λ_P=0.015 kg/m at x_P=0.02 m (Eq. A9, Nomenclature)
    w = presets.duke()
    assert w.m == pytest.approx(2700 * 6.35e-4 * 0.08 + 0.015, rel=1e-15)       # 0.15216
    assert w.S_y == pytest.approx(0.015 * 0.02, rel=1e-15)
    assert w.I_y == pytest.approx(2700 * 6.35e-4 * 0.08 ** 3 / 12 + 0.015 * 0.02 ** 2, rel=1e-15)
    assert w.EI == pytest.approx(7e10 * 0.08 * 6.35e-4 ** 3 / 12, rel=1e-15)     # 0.119489
    assert w.GJ == pytest.approx(2.5e10 * 0.08 * 6.35e-4 ** 3 / 3, rel=1e-15)    # 0.170699
    assert (w.k, w.a, w.rho_inf, w.l1, w.l2) == (0.55, 0.0, 1.225, 0.1, 0.17)


def test_goland_preset():
    g = presets.goland()
    assert g.span == pytest.approx(6.096)
    assert g.S_y == pytest.approx(35.71 * 0.18288)      # CG at 43 %, EA at 33 % chord
    assert math.isinf(g.k) and g.psi == 0.0 and g.a == -0.34


@pytest.mark.parametrize("field,value,text", [
    ("c", 0.0, "c = 0.0 is out of range; allowed range [1e-06, 1e+06] m"),
    ("l2", -1.0, "l2 = -1.0 is out of range; allowed range [1e-06, 1e+06] m"),
    ("psi", 2.0, "psi = 2.0 is out of range; allowed range [0, 1.5708] rad"),
    ("k", 0.0, "k = 0.0 is out of range; allowed range [1e-12, inf] N·m/rad"),
    ("EI", float("nan"), "EI = nan is not finite; allowed range [1e-09, 1e+15] N·m²"),
    ("rho_inf", float("inf"), "rho_inf = inf is not finite; allowed range [0, 100000] kg/m³"),
    ("a", 1.5, "a = 1.5 is out of range; allowed range (-1, 1)"),
    ("m", "heavy", "m = 'heavy' is not a number (str); allowed range [1e-09, 1e+09] kg/m"),
])
def test_invalid_field_names_field_value_and_range(field, value, text):
    with pytest.raises(ValueError) as e:
        presets.duke().replace(**{field: value})
    assert str(e.value) == text


def test_mass_matrix_must_be_positive_definite():
    with pytest.raises(ValueError, match=r"S_y = 1.0 is out of range; allowed range \(-0.0034"):
        presets.duke().replace(S_y=1.0)


def test_replace_is_validated_copy_and_rejects_unknown_fields():
    w = presets.duke()
    w2 = w.replace(psi=0.5)
    assert w2.psi == 0.5 and w.psi == 0.0
    with pytest.raises(ValueError, match="unknown wing field"):
        w.replace(span=3.0)
    with pytest.raises(Exception):
        w.c = 1.0                          # frozen


def test_rigid_hinge_is_inf():
    assert math.isinf(presets.duke(k=math.inf).k)
    with pytest.raises(ValueError, match="lambda_P"):
        from_plate(c=0.1, w=1e-3, E=1e9, G=1e9, rho=1e3, x_P=0, lambda_P=-1, l1=1, l2=1)
    assert isinstance(presets.duke(), Wing)
