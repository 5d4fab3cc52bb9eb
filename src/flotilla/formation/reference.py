"""Formation reference: the tracking reference point (TRP) and each agent's slot (eq. 8/42).

With a constant formation heading psi_r (the paper: psi_r = 0) the slot is::

    q_ri(t) = q_r(t) + R2(psi_r) l_i,   p_ri = p_r + R2_dot(psi_r) l_i = p_r

and the TRP moves in a straight line, q_r(t) = q_r(0) + p_r t (paper: q_r = [t + 200, 150] m,
p_r = [1, 0] m/s).
"""

from __future__ import annotations

import numpy as np

from ..vmath import jit


@jit
def slot_offsets(offsets, heading):
    """R2(psi_r) l_i (eq. 42) for the offset rows l_i of ``offsets`` (N, 2), as (2, N) (m)."""
    c = np.cos(heading)
    s = np.sin(heading)
    out = np.empty((2, offsets.shape[0]))
    for i in range(offsets.shape[0]):
        out[0, i] = c * offsets[i, 0] + (-s) * offsets[i, 1]
        out[1, i] = s * offsets[i, 0] + c * offsets[i, 1]
    return out


@jit
def reference_point(t, ref_position, ref_velocity):
    """(q_r, p_r) at time t: q_r = q_r(0) + p_r t (eq. 42), each a pair (x, y), m and m/s."""
    qx = ref_position[0] + ref_velocity[0] * t
    qy = ref_position[1] + ref_velocity[1] * t
    return qx, qy, ref_velocity[0], ref_velocity[1]


__all__ = ["slot_offsets", "reference_point"]
