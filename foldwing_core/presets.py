"""Named wings: the paper's test case and the Goland wing."""
from __future__ import annotations

import math

from .params import LIMITS, Wing, from_plate, real, short

__all__ = ["duke", "goland", "PRESETS", "by_name"]


def duke(fold_angle: float = 0.0, **changes) -> Wing:
    """Liska & Dowell's wind-tunnel test case (Table 3), fold angle ψ in rad.

    Table 3 prints the line-mass density λ_P = 1.5e-2 with unit m; it is kg/m.
    """
    fold_angle = real("fold_angle", fold_angle, *LIMITS["psi"])   # named as the caller did
    wing = from_plate(c=8.00e-2, w=6.35e-4, E=7.00e10, G=2.50e10, rho=2.70e3,
                      x_P=2.00e-2, lambda_P=1.50e-2, l1=1.00e-1, l2=1.70e-1,
                      k=5.50e-1, psi=fold_angle)
    return wing.replace(**changes) if changes else wing


def goland(**changes) -> Wing:
    """The Goland wing (Goland 1945; Goland & Luke 1948) as an unfolded wing.

    ψ = 0 and a rigid hinge, so the two segments form one uniform cantilever of
    semi-span 6.096 m (20 ft), split at mid-span; chord 1.8288 m (6 ft),
    elastic axis at 33 % chord (a = -0.34), centre of mass at 43 % chord,
    i.e. 0.1 c = 0.18288 m aft of the elastic axis.
    """
    m = 35.71
    wing = Wing(c=1.8288, l1=3.048, l2=3.048, m=m, S_y=m * 0.18288, I_y=8.64,
                EI=9.77e6, GJ=0.987e6, a=-0.34, k=math.inf, psi=0.0)
    return wing.replace(**changes) if changes else wing


PRESETS = {"duke": duke, "goland": goland}


def by_name(name: str) -> Wing:
    """The preset ``name`` (one of :data:`PRESETS`) with its default fold angle."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"preset = {short(name)} is unknown; allowed: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]()
