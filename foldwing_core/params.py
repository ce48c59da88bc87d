"""Wing parameters: the immutable input of every computation (docs/model.md §1).

All quantities are SI and radians.  A :class:`Wing` is validated when it is
built, so every other module may assume a physically meaningful wing.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["Wing", "from_plate"]

_POS = (0.0, math.inf, False, False)        # (low, high, low inclusive, high inclusive)


def _check(name: str, value, low: float, high: float, low_in: bool, high_in: bool,
           allow_inf: bool = False) -> float:
    """Return ``value`` as float or raise ``ValueError`` naming field, value and range."""
    lo = "[" if low_in else "("
    hi = "]" if high_in else ")"
    rng = f"{lo}{low:g}, {'inf' if high == math.inf else f'{high:g}'}{hi}"
    if allow_inf:
        rng += " (inf allowed)"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number; allowed range {rng}") from None
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
        raise ValueError(f"{name} = {x!r} is not finite; allowed range {rng}")
    if math.isinf(x):
        return x
    ok_lo = x >= low if low_in else x > low
    ok_hi = x <= high if high_in else x < high
    if not (ok_lo and ok_hi):
        raise ValueError(f"{name} = {x!r} is out of range; allowed range {rng}")
    return x


@dataclass(frozen=True)
class Wing:
    """A two-segment uniform folding wing (Liska & Dowell 2009, Fig. 1).

    Parameters
    ----------
    c : float
        Chord, m.
    l1, l2 : float
        Span of the inboard and outboard segments, m.
    m : float
        Mass per unit span, kg/m.
    S_y : float
        Static mass moment per unit span about the elastic axis (positive when
        the centre of mass is aft of it), kg.
    I_y : float
        Mass moment of inertia per unit span about the elastic axis, kg·m.
    EI : float
        Bending rigidity E·I_xx, N·m².
    GJ : float
        Torsional rigidity G·J, N·m².
    a : float
        Elastic axis position: a·c/2 aft of mid-chord (dimensionless, -1 < a < 1).
    k : float
        Hinge spring, N·m/rad; ``math.inf`` for a rigid hinge.
    psi : float
        Fold angle, rad, 0 ≤ ψ ≤ π/2.
    rho_inf : float
        Free-stream air density, kg/m³ (0 means vacuum).
    """

    c: float
    l1: float
    l2: float
    m: float
    S_y: float
    I_y: float
    EI: float
    GJ: float
    a: float = 0.0
    k: float = math.inf
    psi: float = 0.0
    rho_inf: float = 1.225

    def __post_init__(self):
        spec = {
            "c": _POS, "l1": _POS, "l2": _POS, "m": _POS, "I_y": _POS,
            "EI": _POS, "GJ": _POS,
            "S_y": (-math.inf, math.inf, False, False),
            "a": (-1.0, 1.0, False, False),
            "psi": (0.0, math.pi / 2, True, True),
            "rho_inf": (0.0, math.inf, True, False),
        }
        for name, (lo, hi, li, hin) in spec.items():
            object.__setattr__(self, name, _check(name, getattr(self, name), lo, hi, li, hin))
        object.__setattr__(self, "k", _check("k", self.k, 0.0, math.inf, False, False,
                                             allow_inf=True))
        # The sectional mass matrix [[m, S_y], [S_y, I_y]] must be positive definite
        # (radius of gyration about the CM real); otherwise the kinetic energy is indefinite.
        bound = math.sqrt(self.m * self.I_y)
        if abs(self.S_y) >= bound:          # not S_y² ≥ m·I_y: that overflows for huge S_y
            raise ValueError(f"S_y = {self.S_y!r} is out of range; allowed range "
                             f"(-{bound:g}, {bound:g}) = ±sqrt(m·I_y) with m = {self.m:g}, "
                             f"I_y = {self.I_y:g}")

    @property
    def span(self) -> float:
        """ℓ1 + ℓ2, m (also the length scale of the non-dimensional solution)."""
        return self.l1 + self.l2

    def replace(self, **changes) -> "Wing":
        """A validated copy with ``changes`` applied (unknown names raise ValueError)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown wing field(s) {sorted(unknown)}; fields are "
                             f"{[f.name for f in dataclasses.fields(self)]}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Field name → value (SI, radians)."""
        return dataclasses.asdict(self)


def from_plate(*, c: float, w: float, E: float, G: float, rho: float, x_P: float,
               lambda_P: float, l1: float, l2: float, k: float = math.inf,
               psi: float = 0.0, rho_inf: float = 1.225) -> Wing:
    """The paper's flat plate with a spanwise line mass (Nomenclature, Eq. A9).

    The plate (density ``rho`` kg/m³, thickness ``w`` m, chord ``c`` m, moduli
    ``E``, ``G`` Pa) has its elastic axis at mid-chord (a = 0); a line mass
    ``lambda_P`` kg/m sits ``x_P`` m aft of it.  Then (docs/model.md §1)
    m = ρwc + λ_P, S_y = λ_P x_P, I_y = ρwc³/12 + λ_P x_P²,
    EI = E c w³/12, GJ = G c w³/3 (thin-plate limit of J).
    """
    args = dict(c=c, w=w, E=E, G=G, rho=rho)
    for name, v in args.items():
        _check(name, v, *_POS)
    _check("lambda_P", lambda_P, 0.0, math.inf, True, False)
    _check("x_P", x_P, -math.inf, math.inf, False, False)
    return Wing(c=c, l1=l1, l2=l2,
                m=rho * w * c + lambda_P,
                S_y=lambda_P * x_P,
                I_y=rho * w * c ** 3 / 12.0 + lambda_P * x_P ** 2,
                EI=E * c * w ** 3 / 12.0,
                GJ=G * c * w ** 3 / 3.0,
                a=0.0, k=k, psi=psi, rho_inf=rho_inf)
