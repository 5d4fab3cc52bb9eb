"""Fully actuated 3-DOF AUV in the horizontal plane (paper eq. 41).

State of one vehicle:

=========  =====================  ===========
symbol     meaning                unit
=========  =====================  ===========
eta        pose [x, y, psi]       m, m, rad   (earth frame)
nu         velocity [u, v, r]     m/s, m/s, rad/s (body frame)
mu         control [X, Y, N]      N, N, N m
=========  =====================  ===========

Model (eq. 41)::

    eta_dot = R(psi) nu
    nu_dot  = f(nu) + M^-1 mu,   f(nu) = M^-1 (-C(nu) nu - D(nu) nu)

with the paper's values M = diag(215, 215, 80) (kg, kg, kg m^2),
C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]] and
D(nu) = diag(d_lin + d_quad |nu|), d_lin = [100, 200, 50], d_quad = [100, 300, 50]
(N s/m, N s^2/m^2 and the yaw equivalents). ``f`` is the dynamics the controller does not
know and the RBF network learns; M is known to the controller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..linalg import matvec

#: Paper values (section 6). Units: kg, kg, kg m^2.
PAPER_MASS = (215.0, 215.0, 80.0)
#: Linear damping [N s/m, N s/m, N m s/rad].
PAPER_DAMPING_LINEAR = (100.0, 200.0, 50.0)
#: Quadratic damping [N s^2/m^2, N s^2/m^2, N m s^2/rad^2].
PAPER_DAMPING_QUADRATIC = (100.0, 300.0, 50.0)


@njit(cache=True)
def rotation(psi):
    """Body-to-earth rotation R(psi) of eq. 41, a 3x3 matrix."""
    c = np.cos(psi)
    s = np.sin(psi)
    out = np.zeros((3, 3))
    out[0, 0] = c
    out[0, 1] = -s
    out[1, 0] = s
    out[1, 1] = c
    out[2, 2] = 1.0
    return out


@njit(cache=True)
def coriolis(nu, mass):
    """Coriolis-centripetal matrix C(nu) of eq. 41 (skew-symmetric)."""
    u, v = nu[0], nu[1]
    out = np.zeros((3, 3))
    out[0, 2] = -mass[1] * v
    out[1, 2] = mass[0] * u
    out[2, 0] = mass[1] * v
    out[2, 1] = -mass[0] * u
    return out


@njit(cache=True)
def damping(nu, damp_lin, damp_quad):
    """Damping matrix D(nu) = diag(d_lin + d_quad |nu|) of eq. 41."""
    out = np.zeros((3, 3))
    for j in range(3):
        out[j, j] = damp_lin[j] + damp_quad[j] * abs(nu[j])
    return out


@njit(cache=True)
def uncertainty(nu, mass, damp_lin, damp_quad):
    """f(nu) = M^-1 (-C(nu) nu - D(nu) nu), eq. 41: the dynamics the network learns."""
    return (-matvec(coriolis(nu, mass), nu) - matvec(damping(nu, damp_lin, damp_quad), nu)) / mass


@njit(cache=True)
def kinematics(eta, nu):
    """eta_dot = R(psi) nu, eq. 41."""
    return matvec(rotation(eta[2]), nu)


@njit(cache=True)
def dynamics(nu, mu, mass, damp_lin, damp_quad):
    """nu_dot = f(nu) + M^-1 mu, eq. 41 (M diagonal)."""
    return uncertainty(nu, mass, damp_lin, damp_quad) + mu / mass
