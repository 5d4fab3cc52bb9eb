"""Serial-parallel estimation model (SPEM, eq. 29/53) and composite weight law (eq. 30/54).

Prediction error chi = nu - nu_hat (eq. 52); SPEM (eq. 53)::

    nu_hat_dot = W^T phi(nu) + M^-1 mu + k3 chi + kc3 lx^kr sig(chi)^kr

Weight law (eq. 54), W of shape (P, 3)::

    W_dot = lam [ phi(nu) (e2 + c lx chi)^T - k4 W ]

with c = 1 for the composite law (CNL-FC, CNL) and c = 0 for NNL, which learns from the
tracking error alone (section 6).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..control.backstepping import sig


@njit(cache=True)
def spem(f_estimate, mu, mass, chi, k3, kc3, lx, kr):
    """nu_hat_dot of eq. 53."""
    return f_estimate + mu / mass + k3 * chi + kc3 * lx ** kr * sig(chi, kr)


@njit(cache=True)
def weight_law(weights, phi, e2, chi, lam, k4, lx, composite):
    """W_dot of eq. 54, shape (P, 3)."""
    return lam * (np.outer(phi, e2 + composite * lx * chi) - k4 * weights)
