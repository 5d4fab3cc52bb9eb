"""The every-step checks and running extrema of a run, written once.

After every integration step the loop checks the new state (flags, never exceptions):

===================  =========================================================================
kind                 condition
===================  =========================================================================
``diverged``         a non-finite number in the state
``left_funnel``      some |e1 component| >= m(t) (the output constraint of eq. 48)
``entered_obstacle`` a VSP inside an obstacle disc, |q_i - O_k| <= R_k
``vsp_stalled``      a VSP slower than ``stall_speed`` for ``stall_time`` seconds in a row
                     (ends the run only if ``stall_ends_run``; else recorded and the run goes on)
``collision``        two hulls overlap, |eta_xy,i - eta_xy,j| < r_i + r_j (``[vehicle] radius``);
                     always recorded as an event, ends the run only if ``collision_ends_run``
===================  =========================================================================

and updates the :class:`~flotilla.engine.layout.Monitor`: minimum AUV distance to each obstacle
centre (and agent), minimum AUV pair distance (pair, time), error ranges after the transient,
last unsettled time, funnel margin, time outside the RBF grid, stall timers, largest demanded
yaw rate and largest |mu|. The signals come from the first stage of the next step, which the
step leaves in the work buffers (:mod:`flotilla.engine.step`).
"""

from __future__ import annotations

import numpy as np

from ..control.backstepping import control_input
from ..vehicles.actuators import applied
from ..vehicles.sensors import MEASURED_MARGIN
from ..control.funnel import funnel
from ..formation.cells import closest_pair_all, closest_pair_cells, pairs_within
from ..vmath import jit, jit_alloc, jit_inner
from .layout import (COLLISION, DIVERGED, ENTERED_OBSTACLE, LEFT_FUNNEL, OK, VSP_PSI,
                     VSP_STALLED, unpack)
from .step import obstacles_at


@jit
def all_finite(x):
    """Whether every entry of x is finite: the largest exponent field (an integer reduction,
    which the compiler vectorises) is below the all-ones field of inf and NaN."""
    bits = x.view(np.uint64)
    expo = np.uint64(0x7FF0000000000000)
    worst = np.uint64(0)
    for k in range(bits.shape[0]):
        e = bits[k] & expo
        if e > worst:
            worst = e
    return worst < expo


@jit_alloc
def first_nonfinite_agent(s):
    """The first agent with a non-finite entry in any field of the State views s, or -1."""
    for i in range(s.pose.shape[0]):
        if not (np.all(np.isfinite(s.pose[i])) and np.all(np.isfinite(s.velocity[i]))
                and np.all(np.isfinite(s.vsp_position[i]))
                and np.all(np.isfinite(s.vsp_velocity[i]))
                and np.isfinite(s.psi_d[i]) and np.all(np.isfinite(s.nu_e[i]))
                and np.all(np.isfinite(s.nu_g[i])) and np.all(np.isfinite(s.nu_hat[i]))
                and np.all(np.isfinite(s.weights[i])) and np.all(np.isfinite(s.integrals[i]))):
            return i
    return -1


@jit
def funnel_violation(e, m):
    """(agent, axis) of the first |e1| >= m (or NaN) of ``e`` (3, N), or (-1, -1)."""
    for i in range(e.shape[1]):
        for a in range(3):
            if not (abs(e[a, i]) < m):
                return i, a
    return -1, -1


@jit
def closest_to_funnel(e, m):
    """(agent, axis, margin) of the smallest funnel margin (m - |e1|)/m of ``e`` (3, N)."""
    best = np.inf
    bi = 0
    bj = 0
    for i in range(e.shape[1]):
        for a in range(3):
            margin = (m - abs(e[a, i])) / m
            if margin < best:
                best, bi, bj = margin, i, a
    return bi, bj, best


@jit
def obstacle_check(s, obstacles, r_safe):
    """(code, agent, obstacle, active): ENTERED_OBSTACLE for the first VSP inside a disc, and
    whether some VSP is within R_s of an obstacle boundary (its repulsion acts)."""
    active = False
    for i in range(s.pose.shape[0]):
        for k in range(obstacles.shape[0]):
            dx = s.vsp_position[i, 0] - obstacles[k, 0]
            dy = s.vsp_position[i, 1] - obstacles[k, 1]
            d = np.sqrt(dx * dx + dy * dy) - obstacles[k, 2]
            if d <= 0.0:
                return ENTERED_OBSTACLE, i, k, False
            if d <= r_safe:
                active = True
    return OK, -1, -1, active


@jit_inner
def distance_monitors(t, s, obstacles, use_cells, pos, cl, mon):
    """Minimum AUV distance to each obstacle centre and between AUVs (``pos`` (2, N) scratch)."""
    n = s.pose.shape[0]
    for k in range(obstacles.shape[0]):
        for i in range(n):
            dx = s.pose[i, 0] - obstacles[k, 0]
            dy = s.pose[i, 1] - obstacles[k, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < mon.min_obstacle[k]:
                mon.min_obstacle[k] = d
                mon.min_obstacle_agent[k] = i
    for i in range(n):
        pos[0, i] = s.pose[i, 0]
        pos[1, i] = s.pose[i, 1]
    radius = mon.min_pair[0]
    if use_cells and np.isfinite(radius):
        # Only pairs closer than the running minimum can change it: the cell list finds
        # exactly the pairs within it.
        d, i, j = closest_pair_cells(pos, radius, cl)
    else:
        d, i, j = closest_pair_all(pos)
    if d < mon.min_pair[0]:
        mon.min_pair[0] = d
        mon.min_pair_agents[0] = i
        mon.min_pair_agents[1] = j
        mon.min_pair_time[0] = t


@jit_inner
def agent_monitors(t, dt, s, e, m, acc, mass, psi_d_dot, w, mon):
    """Error ranges, settling, funnel margin, max |mu|, RBF-grid exit time, max |psi_d_dot|
    and stall timers of every agent. Returns the first agent whose stall event began now,
    or -1."""
    stalled = -1
    for i in range(s.pose.shape[0]):
        unsettled = False
        for a in range(3):
            x = e[a, i]
            ax = abs(x)
            margin = (m - ax) / m
            if margin < mon.funnel_margin[0]:
                mon.funnel_margin[0] = margin
            if ax > w.settle_band:
                unsettled = True
            if t >= w.transient:
                mon.error_min[i, a] = min(mon.error_min[i, a], x)
                mon.error_max[i, a] = max(mon.error_max[i, a], x)
            mon.max_control[i, a] = max(mon.max_control[i, a],
                                        abs(control_input(mass, acc, a, i)))
        if unsettled:
            mon.last_unsettled[i] = t
        for a in range(3):
            nu = s.velocity[i, a]
            if nu < w.grid_lo[a] or nu > w.grid_hi[a]:
                mon.grid_out_time[i] += dt
                if t >= w.transient:
                    mon.grid_out_late[i] += dt
                break
        mon.max_heading_rate[i] = max(mon.max_heading_rate[i], abs(psi_d_dot[i]))
        speed = np.sqrt(s.vsp_velocity[i, 0] ** 2 + s.vsp_velocity[i, 1] ** 2)
        if speed < w.stall_speed:
            mon.stall_timer[i] += dt
            if mon.stall_timer[i] >= w.stall_time and np.isnan(mon.stall_onset[i]):
                mon.stall_onset[i] = t - mon.stall_timer[i]
                if stalled < 0:
                    stalled = i
        else:
            mon.stall_timer[i] = 0.0
    return stalled


@jit_inner
def actuator_monitors(dt, s, acc_app, mass, max_force, mon):
    """Time with some axis of the applied force tau = M acc_app at its limit, max |tau| per
    axis, and the control energy sum of |tau . nu| dt (a right Riemann sum over the steps:
    each step counts the power at its end state) of every agent."""
    for i in range(s.pose.shape[0]):
        at_limit = False
        power = 0.0
        for a in range(3):
            tau = control_input(mass, acc_app, a, i)
            if abs(tau) >= max_force[a] * (1.0 - 1e-12):  # at it, to the rounding of M M^-1
                at_limit = True
            mon.max_applied[i, a] = max(mon.max_applied[i, a], abs(tau))
            power += tau * s.velocity[i, a]
        if at_limit:
            mon.saturated_time[i] += dt
        if dt > 0.0:  # a check without a step (t = 0, after a fault) adds nothing, NaN neither
            mon.control_energy[i] += abs(power) * dt


@jit_inner
def collision_monitors(t, pos, hull_radius, hull_max, use_cells, cl, pi, pj, pd, mon):
    """Hull overlaps at t: a pair (i, j) whose centres ``pos`` (2, N) are closer than
    r_i + r_j. A new overlap opens an event [i, j, onset, least distance, its time, end]; an
    ongoing one updates its least distance; one that ended gets its end time. Returns the
    first pair (i, j) whose overlap began at t, or (-1, -1)."""
    m = pairs_within(pos, 2.0 * hull_max, use_cells, cl, pi, pj, pd)
    ev = mon.collision_events
    seen = mon.collision_seen
    open_n = min(mon.collision_count[0], ev.shape[0])
    seen[:] = False
    first_i, first_j = -1, -1
    for q in range(m):
        i, j, d = pi[q], pj[q], pd[q]
        if d >= hull_radius[i] + hull_radius[j]:
            continue
        e = 0
        while e < open_n and not (np.isnan(ev[e, 5]) and ev[e, 0] == i and ev[e, 1] == j):
            e += 1
        if e < open_n:  # ongoing
            seen[e] = True
            if d < ev[e, 3]:
                ev[e, 3] = d
                ev[e, 4] = t
        elif mon.collision_count[0] < ev.shape[0]:  # a new overlap
            c = mon.collision_count[0]
            ev[c, 0], ev[c, 1], ev[c, 2], ev[c, 3], ev[c, 4], ev[c, 5] = i, j, t, d, t, np.nan
            seen[c] = True
            mon.collision_count[0] = c + 1
            if first_i < 0:
                first_i, first_j = i, j
    for e in range(open_n):
        if np.isnan(ev[e, 5]) and not seen[e]:
            ev[e, 5] = t
    return first_i, first_j


@jit_inner
def sensor_monitors(dt, e_raw, m, mon):
    """Time each agent's measured error was at the funnel wall (kept inside it for the
    controller: vehicles.sensors.keep_inside)."""
    lim = (1.0 - MEASURED_MARGIN) * m
    for i in range(e_raw.shape[1]):
        for a in range(3):
            if abs(e_raw[a, i]) > lim:
                mon.measured_outside[i] += dt
                break


@jit_inner
def check(t, x, dt, ep, w, mon, ws):
    """The checks and monitor updates for a finite state x at t, from the signals the step
    left in ws. Returns (code, agent, axis, active)."""
    s = unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0])
    m, _ = funnel(t, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
    i, a = funnel_violation(ws.e, m)
    if i >= 0:
        return LEFT_FUNNEL, i, a, False
    if ep.use_moving:  # where they are at t
        obstacles_at(t, ep, ws)
    obstacles = ws.obstacles
    code, i, k, active = obstacle_check(s, obstacles, ep.r_safe)
    if code != OK:
        return code, i, k, False
    distance_monitors(t, s, obstacles, ep.use_cells, ws.rep, ws.cells, mon)
    if ep.use_collisions:  # ws.rep holds the AUV positions (distance_monitors)
        ci, cj = collision_monitors(t, ws.rep, ep.hull_radius, ep.hull_max, ep.use_cells,
                                    ws.cells, ws.pair_i, ws.pair_j, ws.pair_d, mon)
        if ci >= 0 and w.collision_ends_run:
            return COLLISION, ci, cj, False
    stalled = agent_monitors(t, dt, s, ws.e, m, ws.acc, ep.mass, ws.dv[0, VSP_PSI], w, mon)
    actuator_monitors(dt, s, applied(ep.use_limits, ws.acc, ws.acc_app), ep.mass, ep.max_force,
                      mon)
    if ep.use_sensors:
        sensor_monitors(dt, ws.e_raw, m, mon)
    if ep.use_safety:
        for i in range(ws.safe_status.shape[0]):
            if ws.safe_status[i] != 0:
                mon.safety_time[i] += dt
            if ws.safe_status[i] == 2:
                mon.safety_infeasible[i] += dt
    if stalled >= 0 and w.stall_ends_run:
        return VSP_STALLED, stalled, -1, active
    return OK, -1, -1, active


@jit_inner
def observe(t, x, dt, ep, w, mon, ws):
    """The non-finite test, then :func:`check`."""
    bad = first_nonfinite_agent(unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0]))
    if bad >= 0:
        return DIVERGED, bad, -1, False
    return check(t, x, dt, ep, w, mon, ws)


def extend_runs(runs: list, flags, k0: int) -> None:
    """Append the runs of True in ``flags`` (flags[j]: the state at step k0 + j) to ``runs``
    ([first, last] step indices, in order), merging with the last run where they touch. The
    loop summarises its per-step flags chunk by chunk this way, so memory does not grow with
    the number of steps."""
    f = np.asarray(flags, dtype=bool)
    if f.size == 0:
        return
    a = np.concatenate([[False], f, [False]])
    edges = np.flatnonzero(np.diff(a.astype(np.int8)))
    for start, stop in zip(edges[::2], edges[1::2]):
        first, last = k0 + int(start), k0 + int(stop) - 1
        if runs and runs[-1][1] == first - 1:
            runs[-1][1] = last
        else:
            runs.append([first, last])


__all__ = ["extend_runs", "all_finite", "first_nonfinite_agent", "check", "observe",
           "closest_to_funnel"]
