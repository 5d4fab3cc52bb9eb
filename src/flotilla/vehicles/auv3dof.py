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

Written out (M diagonal, C and D as above)::

    f_u = ( m22 v r - (d_lin,u + d_quad,u |u|) u) / m11
    f_v = (-m11 u r - (d_lin,v + d_quad,v |v|) v) / m22
    f_r = (-(m22 v u - m11 u v) - (d_lin,r + d_quad,r |r|) r) / m33

The compiled functions work on all agents at once: arrays (3, N), agents contiguous.
"""

from __future__ import annotations

from ..vmath import flat, jit
from . import PAPER_DAMPING_LINEAR, PAPER_DAMPING_QUADRATIC, PAPER_MASS  # noqa: F401


@jit
def kinematics(nu, cos_psi, sin_psi, pose_dot):
    """eta_dot = R(psi) nu (eq. 41) into ``pose_dot`` (3, N)."""
    for i in range(nu.shape[1]):
        c = cos_psi[i]
        s = sin_psi[i]
        u = nu[0, i]
        v = nu[1, i]
        pose_dot[0, i] = c * u + (-s) * v
        pose_dot[1, i] = s * u + c * v
        pose_dot[2, i] = nu[2, i]


@jit
def uncertainty(nu, mass, damp_lin, damp_quad, inv_mass, f):
    """f(nu) = M^-1 (-C(nu) nu - D(nu) nu) (eq. 41, module docstring) into ``f`` (3, N): the
    dynamics the network learns. ``mass``, ``damp_lin``, ``damp_quad``, ``inv_mass`` = 1/mass:
    (3, N), each agent's own (a heterogeneous fleet)."""
    for i in range(nu.shape[1]):
        u = nu[0, i]
        v = nu[1, i]
        r = nu[2, i]
        m0 = mass[0, i]
        m1 = mass[1, i]
        f[0, i] = ((-((-m1 * v) * r) - (damp_lin[0, i] + damp_quad[0, i] * abs(u)) * u)
                   * inv_mass[0, i])
        f[1, i] = ((-((m0 * u) * r) - (damp_lin[1, i] + damp_quad[1, i] * abs(v)) * v)
                   * inv_mass[1, i])
        f[2, i] = ((-((m1 * v) * u + (-m0 * u) * v)
                    - (damp_lin[2, i] + damp_quad[2, i] * abs(r)) * r) * inv_mass[2, i])


@jit
def dynamics(f, acc, nu_dot):
    """nu_dot = f(nu) + M^-1 mu (eq. 41) into ``nu_dot`` (3, N); ``acc`` = M^-1 mu."""
    ff = flat(f)
    af = flat(acc)
    of = flat(nu_dot)
    for k in range(ff.shape[0]):
        of[k] = ff[k] + af[k]


__all__ = ["kinematics", "uncertainty", "dynamics", "PAPER_MASS", "PAPER_DAMPING_LINEAR",
           "PAPER_DAMPING_QUADRATIC"]
