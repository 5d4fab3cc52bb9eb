"""Finite-time backstepping: virtual control (eq. 21/49) and control law (eq. 26/50).

``sig(x)^a = |x|^a sign(x)`` element-wise; every gain is a scalar multiple of I (section 6).

Virtual control (eq. 49) with the sign erratum of ``READING.md`` section 3 (the paper prints
``- h^-1(...)``, with which eq. 24 does not follow and the loop is unstable)::

    nu_c = R(psi)^T [ eta_d_dot + (m_dot/m) e1 + h^-1 (-k1 z1 - kc1 sig(z1)^kr) ]

Control law (eq. 50) with the transpose erratum (``READING.md``: the cross term of
V = z1'z1/2 + e2'e2/2 cancels with g1^T h = R(psi)^T h, not h g1)::

    mu = M [ -W^T phi(nu) + nu_f - R(psi)^T (h z1) - k2 e2 - kc2 sig(e2)^kr ]
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..linalg import tmatvec
from ..vehicles.auv3dof import rotation


@njit(cache=True)
def sig(x, a):
    """sig(x)^a = |x|^a sign(x), element-wise."""
    return np.sign(x) * np.abs(x) ** a


@njit(cache=True)
def virtual_control(psi, eta_d_dot, e1, z1, h, m, m_dot, k1, kc1, kr):
    """nu_c of eq. 49 (body frame, m/s and rad/s)."""
    earth = eta_d_dot + (m_dot / m) * e1 + (-k1 * z1 - kc1 * sig(z1, kr)) / h
    return tmatvec(rotation(psi), earth)


@njit(cache=True)
def control_law(mass, f_estimate, nu_f, psi, h, z1, e2, k2, kc2, kr):
    """mu of eq. 50 (N, N, N m); ``f_estimate`` = W^T phi(nu), ``nu_f`` estimates nu_c_dot."""
    return mass * (-f_estimate + nu_f - tmatvec(rotation(psi), h * z1) - k2 * e2 - kc2 * sig(e2, kr))
