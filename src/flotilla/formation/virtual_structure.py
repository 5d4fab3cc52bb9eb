"""Virtual structure points (VSPs): double integrators steered to their slots (eqs. 9-10, 43-44),
and the desired pose each AUV tracks.

VSP i (eq. 43)::

    q_dot = p,   p_dot = tau_i = c1 (q_ri - q_i) + c2 (p_ri - p_i) + s_i + s_ik     (eq. 44)

Desired pose eta_d = [q_i, psi_d], psi_d = atan2(p_y, p_x). The paper prints
arctan(v/u); atan2 keeps the quadrant and psi_d is carried as a state with the exact
derivative below, so it stays continuous through +-pi (docs/reading.md)::

    psi_d_dot = (p_x tau_y - p_y tau_x) / (p_x^2 + p_y^2)

The planner does not depend on the vehicles, so the engine integrates the VSPs' RK4 stages
before the vehicles' (:mod:`flotilla.engine.step`).
"""

from __future__ import annotations

from ..vmath import jit
from .potential import agent_repulsion, agent_repulsion_cells, obstacle_repulsion
from .reference import reference_point


@jit
def vsp_input(t, q, p, slot_offset, ref_position, ref_velocity, obstacles, c1, c2, k, r_safe,
              remedy, saddle_gain, cos_on, use_cells, rep, cl, tau, psi_d_dot,
              obstacle_velocity, braking, inv_2a, general, slot_q, slot_p, slot_a, feedforward):
    """tau_i of eq. 44 (with eqs. 45-47 and the saddle remedy) into ``tau`` (2, N) and
    psi_d_dot into ``psi_d_dot`` (N,) for every VSP at time t. ``q``, ``p`` (2, N) VSP
    positions and velocities, ``slot_offset`` (2, N) R2(psi_r) l_i; ``rep`` (2, N) scratch
    for s_i (through the cell list ``cl`` when ``use_cells``)."""
    if use_cells:
        agent_repulsion_cells(q, k, r_safe, rep, cl)
    else:
        agent_repulsion(q, k, r_safe, rep)
    qrx, qry, prx, pry = reference_point(t, ref_position, ref_velocity)
    for i in range(q.shape[1]):
        qx = q[0, i]
        qy = q[1, i]
        if general:
            qsx, qsy, prx, pry = slot_q[0, i], slot_q[1, i], slot_p[0, i], slot_p[1, i]
        else:
            qsx = qrx + slot_offset[0, i]
            qsy = qry + slot_offset[1, i]
        ax = c1 * (qsx - qx) + c2 * (prx - p[0, i])
        ay = c1 * (qsy - qy) + c2 * (pry - p[1, i])
        ox, oy = obstacle_repulsion(qx, qy, qsx, qsy, prx, pry, ax, ay, obstacles, k, r_safe,
                                    remedy, saddle_gain, cos_on, p[0, i], p[1, i],
                                    obstacle_velocity, braking, inv_2a)
        tx = ax + rep[0, i] + ox
        ty = ay + rep[1, i] + oy
        if general and feedforward:  # after the remedy, which reads the attraction alone
            tx += slot_a[0, i]
            ty += slot_a[1, i]
        tau[0, i] = tx
        tau[1, i] = ty
        px = p[0, i]
        py = p[1, i]
        psi_d_dot[i] = (px * ty - py * tx) / (px ** 2 + py ** 2)


__all__ = ["vsp_input"]
