"""Virtual structure points (VSPs): double integrators steered to their slots (eqs. 9-10, 43-44),
and the desired pose each AUV tracks.

VSP i (eq. 43)::

    q_dot = p,   p_dot = tau_i = c1 (q_ri - q_i) + c2 (p_ri - p_i) + s_i + s_ik     (eq. 44)

Desired pose eta_d = [q_i, psi_d], psi_d = atan2(p_y, p_x). The paper prints
arctan(v/u); atan2 keeps the quadrant and psi_d is carried as a state with the exact
derivative below, so it stays continuous through +-pi (``READING.md`` section 2)::

    psi_d_dot = (p_x tau_y - p_y tau_x) / (p_x^2 + p_y^2)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .potential import agent_repulsion, obstacle_repulsion


@njit(cache=True)
def attraction(q, p, q_slot, p_slot, c1, c2):
    """c1 (q_ri - q_i) + c2 (p_ri - p_i), the formation part of eq. 44 (N, 2), m/s^2."""
    return c1 * (q_slot - q) + c2 * (p_slot - p)


@njit(cache=True)
def vsp_input(q, p, q_slot, p_slot, obstacles, c1, c2, k, r_safe, remedy, saddle_gain,
              saddle_angle):
    """tau_i of eq. 44 for every VSP (N, 2), m/s^2."""
    a = attraction(q, p, q_slot, p_slot, c1, c2)
    return (a + agent_repulsion(q, k, r_safe)
            + obstacle_repulsion(q, q_slot, p_slot, a, obstacles, k, r_safe, remedy, saddle_gain,
                                 saddle_angle))


@njit(cache=True)
def heading_rate(p, tau):
    """psi_d_dot = (p_x tau_y - p_y tau_x)/|p|^2 for every VSP (N,), rad/s (inf at |p| = 0)."""
    return (p[:, 0] * tau[:, 1] - p[:, 1] * tau[:, 0]) / (p[:, 0] ** 2 + p[:, 1] ** 2)
