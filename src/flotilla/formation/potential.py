"""Artificial potential fields (eqs. 13-16 and 45-47) and the saddle remedy.

Potential of a distance X (eq. 13)::

    phi(X) = (k/2) (1/X - 1/R_s)   for 0 < X <= R_s,   0 otherwise

Agent-agent repulsion (eqs. 11-12, 45) is minus the gradient of sum_j phi(|q_j - q_i|)::

    s_i = sum_{j != i, d_ij <= R_s} (k/2) (q_i - q_j) / d_ij^3

Obstacle repulsion (eqs. 14-16, 46-47) uses the projection q_ik = O_k + R_k n_ik of the VSP
onto the obstacle boundary, so X = d_ik = |q_i - O_k| - R_k and::

    s_ik = sum_{k: d_ik <= R_s} (k/2) n_ik / d_ik^2,   n_ik = (q_i - O_k)/|q_i - O_k|

Saddle remedy (a departure from the paper, ``../shared/paper/READING.md`` section 2, "KNOWN
LIMITATION"): a pure gradient field around a disc has a saddle on the upstream face where the
repulsion is exactly anti-parallel to the attraction; a VSP whose slot runs through the disc
centre stalls there. The remedy adds a tangential (non-gradient) component, in the spirit of
the vortex fields of De Luca & Oriolo (1994), that is *zero unless* the VSP is on the
obstacle's upstream face and pulled at its centre: both the attraction
a_i = c1 (q_ri - q_i) + c2 (p_ri - p_i) and the flow direction u = p_ri/|p_ri| must lie
within ``saddle_angle`` of -n_ik::

    ramp(c) = clip((c - cos(saddle_angle)) / (1 - cos(saddle_angle)), 0, 1)
    w = ramp(-(a . n)/|a|) * ramp(-(u . n))
    s_ik += saddle_gain * w * |s_ik,radial| * t_hat

t_hat is the unit tangent of the disc (orthogonal to n) that points to the side of the
obstacle's centre line (the line through O_k along the slot velocity p_ri) where the slot
lies; a slot on the line takes the VSP's side, and a VSP on the line the left (+90 degree)
side. Away from the saddle cone (w = 0) the field is exactly the printed one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: ``saddle_remedy`` codes used inside the compiled core.
REMEDY_NONE = 0
REMEDY_TANGENTIAL = 1


@njit(cache=True)
def potential(x, k, r_safe):
    """phi(X) of eq. 13 (J per unit mass, i.e. m^2/s^2 with k in m^3/s^2)."""
    if x <= 0.0 or x > r_safe:
        return 0.0
    return 0.5 * k * (1.0 / x - 1.0 / r_safe)


@njit(cache=True)
def agent_repulsion(q, k, r_safe):
    """s_i of eq. 45 for every VSP: q (N, 2) -> (N, 2), m/s^2."""
    n = q.shape[0]
    out = np.zeros((n, 2))
    for i in range(n):
        for j in range(n):
            if j == i:
                continue
            dx = q[i, 0] - q[j, 0]
            dy = q[i, 1] - q[j, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if 0.0 < d <= r_safe:
                g = 0.5 * k / (d * d * d)
                out[i, 0] += g * dx
                out[i, 1] += g * dy
    return out


@njit(cache=True)
def _sign_side(u, w, tol):
    """Sign of cross(u, w) with a dead zone |cross| <= tol mapped to 0."""
    c = u[0] * w[1] - u[1] * w[0]
    if c > tol:
        return 1.0
    if c < -tol:
        return -1.0
    return 0.0


@njit(cache=True)
def saddle_tangent(q_i, q_slot, p_slot, attraction, n, centre, radius, saddle_angle):
    """Weight w in [0, 1] and unit tangent t_hat of the saddle remedy (module docstring)."""
    t_hat = np.zeros(2)
    a_norm = np.sqrt(attraction[0] ** 2 + attraction[1] ** 2)
    if a_norm == 0.0:
        return 0.0, t_hat
    cos_t = -(attraction[0] * n[0] + attraction[1] * n[1]) / a_norm
    cos_on = np.cos(saddle_angle)
    w = min(max((cos_t - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, t_hat
    p_norm = np.sqrt(p_slot[0] ** 2 + p_slot[1] ** 2)
    u = p_slot / p_norm if p_norm > 1e-12 else attraction / a_norm
    cos_f = -(u[0] * n[0] + u[1] * n[1])  # upstream face: n close to -u
    w *= min(max((cos_f - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, t_hat
    tol = 1e-9 * radius
    side = _sign_side(u, q_slot - centre, tol)
    if side == 0.0:
        side = _sign_side(u, q_i - centre, tol)
    if side == 0.0:
        side = 1.0
    perp = side * np.array([-u[1], u[0]])
    along = perp[0] * n[0] + perp[1] * n[1]
    t = perp - along * n
    t_norm = np.sqrt(t[0] ** 2 + t[1] ** 2)
    if t_norm < 1e-12:
        t_hat[0] = -side * n[1]
        t_hat[1] = side * n[0]
    else:
        t_hat = t / t_norm
    return w, t_hat


@njit(cache=True)
def obstacle_repulsion(q, q_slot, p_slot, attraction, obstacles, k, r_safe, remedy, saddle_gain,
                       saddle_angle):
    """s_ik of eqs. 46-47 summed over obstacles, for every VSP: (N, 2), m/s^2.

    ``obstacles`` rows are [O_x, O_y, R_k] (m). ``remedy`` is ``REMEDY_NONE`` (the printed law)
    or ``REMEDY_TANGENTIAL`` (module docstring). A VSP inside a disc gets no force here: that
    is a failure the simulator reports, not a state to integrate through.
    """
    n_agents = q.shape[0]
    out = np.zeros((n_agents, 2))
    for i in range(n_agents):
        for kk in range(obstacles.shape[0]):
            centre = obstacles[kk, :2]
            radius = obstacles[kk, 2]
            rel = q[i] - centre
            rho = np.sqrt(rel[0] ** 2 + rel[1] ** 2)
            d = rho - radius
            if not (0.0 < d <= r_safe):
                continue
            n = rel / rho
            mag = 0.5 * k / (d * d)
            out[i] += mag * n
            if remedy == REMEDY_TANGENTIAL:
                w, t_hat = saddle_tangent(q[i], q_slot[i], p_slot[i], attraction[i], n, centre,
                                          radius, saddle_angle)
                if w > 0.0:
                    out[i] += saddle_gain * w * mag * t_hat
    return out


@njit(cache=True)
def obstacle_distances(q, obstacles):
    """d_ik = |q_i - O_k| - R_k for every agent and obstacle: (N, K), m (negative inside)."""
    out = np.empty((q.shape[0], obstacles.shape[0]))
    for i in range(q.shape[0]):
        for kk in range(obstacles.shape[0]):
            dx = q[i, 0] - obstacles[kk, 0]
            dy = q[i, 1] - obstacles[kk, 1]
            out[i, kk] = np.sqrt(dx * dx + dy * dy) - obstacles[kk, 2]
    return out
