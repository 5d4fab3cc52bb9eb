"""Levant first-order differentiator (eq. 23/51) estimating nu_c_dot.

Element-wise, per channel (docs/reading.md: eqs. 23/51 print the vector norm
``||nu_e - nu_c||^(1/2)``; the standard per-channel Levant form ``|.|^(1/2)`` is used, and eq. 51
prints ``nu_d`` for ``nu_e``, eq. 23 is right)::

    nu_f     = -ka |nu_e - nu_c|^(1/2) tanh(nu_e - nu_c) + nu_g
    nu_e_dot = nu_f
    nu_g_dot = -kb tanh(nu_g - nu_f)

``nu_f`` is the estimate of nu_c_dot used in the control law. Paper: ka = 100, kb = 1e-4.
"""

from __future__ import annotations

import numpy as np

from ..vmath import flat, jit, tanh


@jit
def levant(nu_e, nu_g, nu_c, ka, kb, nu_f, nu_g_dot):
    """Eq. 51 for every agent: nu_f (= nu_e_dot) into ``nu_f`` and nu_g_dot into ``nu_g_dot``;
    all arrays (3, N)."""
    ne = flat(nu_e)
    ng = flat(nu_g)
    nc = flat(nu_c)
    nf = flat(nu_f)
    ngd = flat(nu_g_dot)
    for k in range(ne.shape[0]):
        d = ne[k] - nc[k]
        f = -ka * np.sqrt(abs(d)) * tanh(d) + ng[k]
        nf[k] = f
        ngd[k] = -kb * tanh(ng[k] - f)


__all__ = ["levant"]
