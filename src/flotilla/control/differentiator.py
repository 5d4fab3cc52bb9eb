"""Levant first-order differentiator (eq. 23/51) estimating nu_c_dot.

Element-wise, per channel (``READING.md`` section 3: eqs. 23/51 print the vector norm
``||nu_e - nu_c||^(1/2)``; the standard per-channel Levant form ``|.|^(1/2)`` is used, and eq. 51
prints ``nu_d`` for ``nu_e``, eq. 23 is right)::

    nu_f     = -ka |nu_e - nu_c|^(1/2) tanh(nu_e - nu_c) + nu_g
    nu_e_dot = nu_f
    nu_g_dot = -kb tanh(nu_g - nu_f)

``nu_f`` is the estimate of nu_c_dot used in the control law. Paper: ka = 100, kb = 1e-4.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def levant(nu_e, nu_g, nu_c, ka, kb):
    """(nu_f, nu_e_dot, nu_g_dot) of eq. 51."""
    d = nu_e - nu_c
    nu_f = -ka * np.sqrt(np.abs(d)) * np.tanh(d) + nu_g
    return nu_f, nu_f, -kb * np.tanh(nu_g - nu_f)
