"""Formation reference: the tracking reference point (TRP) and each agent's slot (eq. 8/42).

With a constant formation heading psi_r (the paper: psi_r = 0) the slot is::

    q_ri(t) = q_r(t) + R2(psi_r) l_i,   p_ri = p_r + R2_dot(psi_r) l_i = p_r

and the TRP moves in a straight line, q_r(t) = q_r(0) + p_r t (paper: q_r = [t + 200, 150] m,
p_r = [1, 0] m/s).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..linalg import matvec


@njit(cache=True)
def rotation2(angle):
    """Planar rotation R2(alpha) of eq. 8."""
    c = np.cos(angle)
    s = np.sin(angle)
    out = np.empty((2, 2))
    out[0, 0] = c
    out[0, 1] = -s
    out[1, 0] = s
    out[1, 1] = c
    return out


@njit(cache=True)
def slots(t, ref_position, ref_velocity, ref_heading, offsets):
    """Slot positions q_ri (N, 2) and velocities p_ri (N, 2) at time t (eq. 42).

    ``ref_position`` is q_r at t = 0 (m), ``ref_velocity`` p_r (m/s), ``ref_heading`` psi_r
    (rad, constant, so R2_dot = 0), ``offsets`` the rows l_i (m).
    """
    n = offsets.shape[0]
    rot = rotation2(ref_heading)
    q_ref = ref_position + ref_velocity * t
    q = np.empty((n, 2))
    p = np.empty((n, 2))
    for i in range(n):
        q[i] = q_ref + matvec(rot, offsets[i])
        p[i] = ref_velocity
    return q, p
