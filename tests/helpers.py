"""Shared test helpers: the FE reference's argument list from a Wing."""


def fe_args(wing):
    """Keyword arguments of tests/fe_reference.py functions for ``wing``."""
    return dict(m=wing.m, S_y=wing.S_y, I_y=wing.I_y, EI=wing.EI, GJ=wing.GJ, c=wing.c,
                a=wing.a, l1=wing.l1, l2=wing.l2, k=wing.k, psi=wing.psi,
                rho_inf=wing.rho_inf)
