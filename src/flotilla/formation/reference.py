"""Formation reference: the tracking reference point (TRP) and each agent's slot (eq. 8/42).

On a curved path (formation.paths) or through a formation change the slots are computed by
:func:`slot_states` (the general form below); on the paper's straight line without changes
by :func:`slot_offsets` and :func:`reference_point`, which are the same law with psi_r
constant and l constant.

With a constant formation heading psi_r (the paper: psi_r = 0) the slot is::

    q_ri(t) = q_r(t) + R2(psi_r) l_i,   p_ri = p_r + R2_dot(psi_r) l_i = p_r

and the TRP moves in a straight line, q_r(t) = q_r(0) + p_r t (paper: q_r = [t + 200, 150] m,
p_r = [1, 0] m/s).
"""

from __future__ import annotations

import numpy as np

from ..vmath import jit, jit_alloc


@jit_alloc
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


@jit
def blend(u):
    """The quintic smoothstep b(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] and its first two
    derivatives (b' and b'' vanish at both ends, so a slot's velocity and acceleration are
    continuous through a formation change)."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    return (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - u) ** 2,
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u))


@jit
def formation_offset(t, offsets, change_times, change_blend, change_offsets, i):
    """Agent i's offset l_i(t) in the formation frame and its first two time derivatives
    (m, m/s, m/s^2): the shape before the first change, then each change c blends from the
    shape before it to its offsets over [t_c, t_c + T_c] with the quintic smoothstep (blends
    do not overlap: the scenario checks)."""
    lx, ly = offsets[i, 0], offsets[i, 1]
    dx = dy = ddx = ddy = 0.0
    for c in range(change_times.shape[0]):
        if t < change_times[c]:
            break
        duration = change_blend[c]
        b, b1, b2 = blend((t - change_times[c]) / duration)
        jx = change_offsets[c, i, 0] - lx
        jy = change_offsets[c, i, 1] - ly
        dx, dy = b1 * jx / duration, b1 * jy / duration
        ddx, ddy = b2 * jx / duration ** 2, b2 * jy / duration ** 2
        lx, ly = lx + b * jx, ly + b * jy
    return lx, ly, dx, dy, ddx, ddy


@jit
def slot_states(t, qrx, qry, vrx, vry, arx, ary, psi, w, wd, offsets, change_times,
                change_blend, change_offsets, slot_q, slot_p, slot_a):
    """Each slot's position, velocity and acceleration (2, N) at time t for the TRP at
    (q_r, v_r, a_r) with heading psi, psi_dot = w, psi_ddot = wd (eq. 42 with the derivatives
    of a turning heading and of a changing shape l(t); R = R(psi), J = rotation by +90 deg):

        q = q_r + R l,   v = v_r + R l' + w J R l,
        a = a_r + R l'' + 2 w J R l' + wd J R l - w^2 R l
    """
    c = np.cos(psi)
    s = np.sin(psi)
    for i in range(offsets.shape[0]):
        lx, ly, dx, dy, ddx, ddy = formation_offset(t, offsets, change_times, change_blend,
                                                    change_offsets, i)
        rx, ry = c * lx - s * ly, s * lx + c * ly
        ux, uy = c * dx - s * dy, s * dx + c * dy
        gx, gy = c * ddx - s * ddy, s * ddx + c * ddy
        slot_q[0, i] = qrx + rx
        slot_q[1, i] = qry + ry
        slot_p[0, i] = vrx + ux - w * ry
        slot_p[1, i] = vry + uy + w * rx
        slot_a[0, i] = arx + gx - 2.0 * w * uy - wd * ry - w * w * rx
        slot_a[1, i] = ary + gy + 2.0 * w * ux + wd * rx - w * w * ry


__all__ = ["slot_offsets", "reference_point", "blend", "formation_offset", "slot_states"]
