"""Obstacles that move: a constant velocity, or a polyline of waypoints at a constant speed.

Each obstacle k has a track: waypoints W_k0 ... W_k(n-1) (the first is its centre at t = 0),
the times T_k0 = 0 < T_k1 < ... at which it reaches them (|W_k(m+1) - W_km| / speed apart),
and a velocity w_k it keeps after the last waypoint (a constant-velocity obstacle is a track
of one waypoint with that velocity; an obstacle that follows waypoints stops at the last,
w_k = 0; a fixed obstacle is one waypoint and w_k = 0). Its centre at time t is

    O_k(t) = W_km + (t - T_km) / (T_k(m+1) - T_km) (W_k(m+1) - W_km)    T_km <= t < T_k(m+1)
    O_k(t) = W_k(n-1) + w_k (t - T_k(n-1))                                t >= T_k(n-1)

and its velocity is the segment's (W_k(m+1) - W_km) / (T_k(m+1) - T_km), or w_k. The radius is
constant. The potential field (eqs. 46-47), the obstacle checks and the distance monitors use
the centre at the time they are evaluated (every RK4 stage, every step). Tracks are padded to
one length P; rows past an obstacle's count are unused.
"""

from __future__ import annotations

import math

import numpy as np

from ..vmath import jit


@jit
def obstacle_state(t, radius, waypoints, times, counts, velocity, out, out_v):
    """Centres and radii O_k(t) = [x, y, R_k] into ``out`` (K, 3) and velocities into
    ``out_v`` (K, 2) at time t; ``radius`` (K,), ``waypoints`` (K, P, 2), ``times`` (K, P),
    ``counts`` (K,), ``velocity`` (K, 2)."""
    for k in range(out.shape[0]):
        n = counts[k]
        last = n - 1
        m = 0
        while m < last and times[k, m + 1] <= t:
            m += 1
        if m < last:  # on segment m
            span = times[k, m + 1] - times[k, m]
            f = (t - times[k, m]) / span
            vx = (waypoints[k, m + 1, 0] - waypoints[k, m, 0]) / span
            vy = (waypoints[k, m + 1, 1] - waypoints[k, m, 1]) / span
            out[k, 0] = waypoints[k, m, 0] + f * (waypoints[k, m + 1, 0] - waypoints[k, m, 0])
            out[k, 1] = waypoints[k, m, 1] + f * (waypoints[k, m + 1, 1] - waypoints[k, m, 1])
        else:  # past the last waypoint: its velocity
            vx = velocity[k, 0]
            vy = velocity[k, 1]
            out[k, 0] = waypoints[k, last, 0] + vx * (t - times[k, last])
            out[k, 1] = waypoints[k, last, 1] + vy * (t - times[k, last])
        out[k, 2] = radius[k]
        out_v[k, 0] = vx
        out_v[k, 1] = vy


def tracks(obstacles, motions) -> dict:
    """The track arrays of Params (``obstacle_waypoints`` (K, P, 2), ``obstacle_times``
    (K, P), ``obstacle_points`` (K,), ``obstacle_velocity`` (K, 2)) of ``obstacles`` [(x, y, R)]
    and their ``motions`` (per obstacle: {} fixed, {"velocity": [vx, vy]}, or {"path":
    [[x, y], ...], "speed": s} starting at the obstacle's centre)."""
    k = len(obstacles)
    paths = []
    for (x, y, _), mo in zip(obstacles, list(motions) + [{}] * (k - len(motions))):
        pts = [[float(x), float(y)]] + [list(map(float, p)) for p in mo.get("path", [])[1:]]
        paths.append((pts, float(mo.get("speed", 1.0)), mo.get("velocity", [0.0, 0.0])))
    width = max([len(p) for p, _, _ in paths], default=1)
    wp = np.zeros((k, width, 2))
    times = np.zeros((k, width))
    counts = np.ones(k, np.int64)
    vel = np.zeros((k, 2))
    for j, (pts, speed, v) in enumerate(paths):
        counts[j] = len(pts)
        wp[j, :len(pts)] = pts
        for m in range(1, len(pts)):
            times[j, m] = times[j, m - 1] + math.dist(pts[m - 1], pts[m]) / speed
        vel[j] = v
    return {"obstacle_waypoints": wp, "obstacle_times": times, "obstacle_points": counts,
            "obstacle_velocity": vel}


def positions_at(times_s, obstacles, tr: dict) -> np.ndarray:
    """(T, K, 2) centres of the obstacles at the times ``times_s`` (for results and plots)."""
    k = len(obstacles)
    radius = np.array([o[2] for o in obstacles], float).reshape(k)
    out = np.zeros((len(times_s), k, 2))
    cur = np.zeros((k, 3))
    vel = np.zeros((k, 2))
    for j, t in enumerate(times_s):
        obstacle_state(float(t), radius, tr["obstacle_waypoints"], tr["obstacle_times"],
                       tr["obstacle_points"], tr["obstacle_velocity"], cur, vel)
        out[j] = cur[:, :2]
    return out


__all__ = ["obstacle_state", "tracks", "positions_at"]
