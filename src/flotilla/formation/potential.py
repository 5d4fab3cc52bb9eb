"""Artificial potential fields (eqs. 13-16 and 45-47) and the saddle remedy.

Potential of a distance X (eq. 13)::

    phi(X) = (k/2) (1/X - 1/R_s)   for 0 < X <= R_s,   0 otherwise

Agent-agent repulsion (eqs. 11-12, 45) is minus the gradient of sum_j phi(|q_j - q_i|)::

    s_i = sum_{j != i, d_ij <= R_s} (k/2) (q_i - q_j) / d_ij^3

Obstacle repulsion (eqs. 14-16, 46-47) uses the projection q_ik = O_k + R_k n_ik of the VSP
onto the obstacle boundary, so X = d_ik = |q_i - O_k| - R_k and::

    s_ik = sum_{k: d_ik <= R_s} (k/2) n_ik / d_ik^2,   n_ik = (q_i - O_k)/|q_i - O_k|

Saddle remedy (a departure from the paper, docs/reading.md, "the saddle in front of an
obstacle"): a pure gradient field around a disc has a saddle on the upstream face where the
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

Exact restructurings (same value, less work): a pair whose squared distance exceeds
R_s^2 (1 + 1e-12) is beyond R_s for sure, so its square root is skipped (:func:`_cut2`);
from ``cell_min`` agents on, the pairs within R_s come from the cell list of
:mod:`flotilla.formation.cells` (each pair once, both agents updated: the pair terms are
exact negatives). Positions are (2, N) arrays, agents contiguous.
"""

from __future__ import annotations

import numpy as np

from ..params import REMEDY_NONE, REMEDY_TANGENTIAL  # noqa: F401 (the remedy codes)
from ..vmath import jit
from .cells import build_cells, neighbour_cell


@jit
def potential(x, k, r_safe):
    """phi(X) of eq. 13 (J per unit mass, i.e. m^2/s^2 with k in m^3/s^2)."""
    if x <= 0.0 or x > r_safe:
        return 0.0
    return 0.5 * k * (1.0 / x - 1.0 / r_safe)


@jit
def _cut2(r_safe):
    """A bound on the squared distance beyond which sqrt(d2) > r_safe for sure (the margin
    covers the rounding of r_safe^2 and of the square root), so the exact test
    0 < sqrt(d2) <= r_safe is needed only below it; NaN fails the bound and takes the test."""
    return r_safe * r_safe * (1.0 + 1e-12)


@jit
def agent_repulsion(q, k, r_safe, out):
    """s_i of eq. 45 for every VSP into ``out`` (2, N), m/s^2, all pairs (j in index order)."""
    n = q.shape[1]
    cut2 = _cut2(r_safe)
    for i in range(n):
        sx = 0.0
        sy = 0.0
        for j in range(n):
            if j == i:
                continue
            dx = q[0, i] - q[0, j]
            dy = q[1, i] - q[1, j]
            d2 = dx * dx + dy * dy
            if d2 > cut2:
                continue
            d = np.sqrt(d2)
            if 0.0 < d <= r_safe:
                g = 0.5 * k / (d * d * d)
                sx += g * dx
                sy += g * dy
        out[0, i] = sx
        out[1, i] = sy


@jit
def _pair_force(q, i, j, k, r_safe, out):
    """Add the eq. 45 term of the pair (i, j) to both agents (exact negatives)."""
    dx = q[0, i] - q[0, j]
    dy = q[1, i] - q[1, j]
    d2 = dx * dx + dy * dy
    if d2 > _cut2(r_safe):
        return
    d = np.sqrt(d2)
    if 0.0 < d <= r_safe:
        g = 0.5 * k / (d * d * d)
        out[0, i] += g * dx
        out[1, i] += g * dy
        out[0, j] -= g * dx
        out[1, j] -= g * dy


@jit
def agent_repulsion_cells(q, k, r_safe, out, cl):
    """s_i of eq. 45 into ``out`` (2, N) through the cell list: each pair within R_s once.
    Falls back to :func:`agent_repulsion` when the cell list cannot be built. Returns the
    number of pairs examined."""
    n = q.shape[1]
    nx, ny, _, _, _ = build_cells(q, r_safe, cl)
    if nx == 0:
        agent_repulsion(q, k, r_safe, out)
        return n * (n - 1) // 2
    for i in range(n):
        out[0, i] = 0.0
        out[1, i] = 0.0
    start = cl.start
    order = cl.order
    examined = 0
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            for a in range(start[c], start[c + 1]):
                i = order[a]
                for nb in range(-1, 4):  # own cell (later points), then the half stencil
                    c2 = c if nb < 0 else neighbour_cell(cx, cy, nb, nx, ny)
                    if c2 < 0:
                        continue
                    for b in range(a + 1 if nb < 0 else start[c2], start[c2 + 1]):
                        _pair_force(q, i, order[b], k, r_safe, out)
                        examined += 1
    return examined


@jit
def _side(ux, uy, wx, wy, tol):
    """Sign of cross(u, w) with a dead zone |cross| <= tol mapped to 0."""
    c = ux * wy - uy * wx
    if c > tol:
        return 1.0
    if c < -tol:
        return -1.0
    return 0.0


@jit
def saddle_tangent(qx, qy, qsx, qsy, psx, psy, ax, ay, nx, ny, cx, cy, radius, cos_on):
    """(w, t_x, t_y): weight w in [0, 1] and unit tangent t_hat of the saddle remedy (module
    docstring) for the VSP at (qx, qy), its slot (qsx, qsy) moving at (psx, psy), attraction
    (ax, ay), outward normal (nx, ny) of the obstacle centred at (cx, cy);
    cos_on = cos(saddle_angle)."""
    a_norm = np.sqrt(ax ** 2 + ay ** 2)
    if a_norm == 0.0:
        return 0.0, 0.0, 0.0
    cos_t = -(ax * nx + ay * ny) / a_norm
    w = min(max((cos_t - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    p_norm = np.sqrt(psx ** 2 + psy ** 2)
    if p_norm > 1e-12:
        ux = psx / p_norm
        uy = psy / p_norm
    else:
        ux = ax / a_norm
        uy = ay / a_norm
    cos_f = -(ux * nx + uy * ny)  # upstream face: n close to -u
    w *= min(max((cos_f - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    tol = 1e-9 * radius
    side = _side(ux, uy, qsx - cx, qsy - cy, tol)
    if side == 0.0:
        side = _side(ux, uy, qx - cx, qy - cy, tol)
    if side == 0.0:
        side = 1.0
    px = side * -uy
    py = side * ux
    along = px * nx + py * ny
    tx = px - along * nx
    ty = py - along * ny
    t_norm = np.sqrt(tx ** 2 + ty ** 2)
    if t_norm < 1e-12:
        return w, -side * ny, side * nx
    return w, tx / t_norm, ty / t_norm


@jit
def braking_distance(relx, rely, rho, vx, vy, wx, wy, inv_2a):
    """The distance the VSP needs to stop its approach to a moving obstacle, v_RO^2 / (2
    a_max), v_RO = -(v - w) . n the speed toward it (0 when moving away): the velocity term
    of Ge and Cui (2002)."""
    v_ro = -((vx - wx) * relx + (vy - wy) * rely) / rho
    return v_ro * v_ro * inv_2a if v_ro > 0.0 else 0.0


@jit
def obstacle_repulsion(qx, qy, qsx, qsy, psx, psy, ax, ay, obstacles, k, r_safe, remedy,
                       saddle_gain, cos_on, vx, vy, obstacle_velocity, braking, inv_2a):
    """s_ik of eqs. 46-47 summed over the obstacles for one VSP at (qx, qy), m/s^2, with the
    saddle remedy when ``remedy`` is true (slot, slot velocity and attraction as in
    :func:`saddle_tangent`). ``obstacles`` rows are [O_x, O_y, R_k] (m). A VSP inside a disc
    gets no force here: that is a failure the simulator reports, not a state to integrate
    through. With ``braking`` (``[planner] moving_obstacle_term = "ge_cui"``) the distance of
    eq. 13 is the distance left after braking the approach, X = max(d - v_RO^2/(2 a_max),
    d/10) (:func:`braking_distance`; VSP velocity (vx, vy), obstacle velocities (K, 2),
    ``inv_2a`` = 1/(2 a_max)): the field reaches further and pushes harder toward an
    obstacle closing in, and is the printed one for a VSP moving away."""
    ox = 0.0
    oy = 0.0
    for kk in range(obstacles.shape[0]):
        relx = qx - obstacles[kk, 0]
        rely = qy - obstacles[kk, 1]
        rho = np.sqrt(relx ** 2 + rely ** 2)
        d = rho - obstacles[kk, 2]
        if braking and d > 0.0:
            d = max(d - braking_distance(relx, rely, rho, vx, vy, obstacle_velocity[kk, 0],
                                         obstacle_velocity[kk, 1], inv_2a), 0.1 * d)
        if not (0.0 < d <= r_safe):
            continue
        nx = relx / rho
        ny = rely / rho
        mag = 0.5 * k / (d * d)
        ox += mag * nx
        oy += mag * ny
        if remedy:
            w, tx, ty = saddle_tangent(qx, qy, qsx, qsy, psx, psy, ax, ay, nx, ny,
                                       obstacles[kk, 0], obstacles[kk, 1], obstacles[kk, 2],
                                       cos_on)
            if w > 0.0:
                ox += saddle_gain * w * mag * tx
                oy += saddle_gain * w * mag * ty
    return ox, oy


__all__ = ["potential", "agent_repulsion", "agent_repulsion_cells", "saddle_tangent",
           "obstacle_repulsion", "braking_distance", "REMEDY_NONE", "REMEDY_TANGENTIAL"]
