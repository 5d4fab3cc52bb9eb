"""Reference paths for the tracking reference point (TRP): lines, circles, waypoint paths and
lawnmower surveys, with curvature-continuous transitions (docs/paths.md).

Units are SI throughout: positions and lengths in m, arc length s in m, headings in rad,
curvature k in 1/m, curvature rate dk/ds in 1/m^2, speed in m/s, time in s.

**Piece table.** A path is a table of pieces (:class:`PathTable`, one float64 array per field,
one entry per piece). Piece i starts at arc length s0_i (m) at (x0_i, y0_i) (m) with heading
psi0_i (rad, from +x, counter-clockwise positive) and has length L_i (m, the last one is inf).
Inside it, with sigma = s - s0_i in [0, L_i], the curvature is a cubic in sigma::

    k(sigma)    = k0 + k1 sigma + k2 sigma^2 + k3 sigma^3                      (1/m)
    psi(sigma)  = psi0 + k0 sigma + k1 sigma^2/2 + k2 sigma^3/3 + k3 sigma^4/4  (rad)
    p(sigma)    = p0 + int_0^sigma [cos psi, sin psi] dsigma'                   (m)

Lines have k = 0, arcs k = k0 != 0 (k > 0 turns left, counter-clockwise, radius 1/|k0|),
transitions k1, k2, k3 != 0. Lines and arcs use the exact chord form (no cancellation: the
difference of sines of the textbook form is written as a product)::

    p(sigma) = p0 + sigma sinc(k0 sigma/2) [cos(psi0 + k0 sigma/2), sin(psi0 + k0 sigma/2)]

with sinc x = sin(x)/x, and 1 - x^2/6 for |x| < 1e-4 (the omitted x^4/120 < 1e-18).
Transitions use 10-node Gauss-Legendre quadrature on [0, sigma]; every transition is split at
build time so that max |k| L_i <= 0.5 rad per piece, which leaves the quadrature error far
below round-off (the 10-node error term is ~ 6e-31 L (max|k| L)^20 for an integrand of phase
rate max|k|; tests/test_paths.py holds it to the Fresnel integrals to 1e-10 m, also for one
unsplit piece turning 3 rad). Each piece's start is the end of the piece before it by the same
evaluator, so the pieces join to round-off.

**Transitions.** A transition of length L_t from curvature ka to kb turns by
(ka + kb) L_t / 2 rad for both shapes:

* ``"bloss"`` (default): k = ka + (kb - ka)(3u^2 - 2u^3), u = sigma/L_t (the Bloss railway
  transition). Both k and dk/ds are continuous at its ends, so every slot's velocity *and
  acceleration* are continuous (the slot acceleration holds psi_ddot = speed^2 dk/ds, below).
* ``"clothoid"``: k = ka + (kb - ka) u (Euler spiral). k is continuous, dk/ds jumps by
  (kb - ka)/L_t at both ends: the TRP's velocity and acceleration are continuous, a slot at
  offset l has a velocity that is continuous and an acceleration that jumps by
  speed^2 |kb - ka| |l| / L_t.

**Turns.** A corner of deflection theta (rad, signed, |theta| < pi) with radius R and
transition length L_t is, for |theta| >= L_t/R, transition(0 -> 1/R), arc of 1/R over
R (|theta| - L_t/R), transition(1/R -> 0); for |theta| < L_t/R a symmetric pair
transition(0 -> k_m), transition(k_m -> 0) with k_m = |theta|/L_t < 1/R (same length, smaller
maximum curvature); L_t = 0 gives the plain tangent arc (curvature jumps 0 -> 1/R). Each turn
turns by exactly theta and is symmetric about the bisector, so with (x_m, y_m) the midpoint of
the left turn drawn from the origin along +x, its tangent length (corner to either end) and
its distance to the corner are::

    T = x_m + y_m tan(|theta|/2),      d_corner = y_m / cos(|theta|/2)

(plain arc: T = R tan(|theta|/2), d_corner = R (1/cos(|theta|/2) - 1)).

**Motion.** The TRP moves at s = speed t (:func:`path_point`). For s < 0 it is on the straight
line backwards along the start heading (k = 0); after the end of the finite pieces the
table's last piece (length inf) continues the path: straight along the last heading for
waypoints and lawnmowers, the circle itself for circles, the line for lines::

    q_r = p(s),  v_r = speed [cos psi, sin psi],  a_r = speed^2 k(s) [-sin psi, cos psi]
    psi_dot = speed k(s),   psi_ddot = speed^2 dk/ds(s)

A slot with offset l = (lx, ly) in the path frame (x ahead, y to the left) is (eq. 42 with the
derivatives of a turning psi; J = rotation by +90 deg; :func:`slot_point`)::

    q = q_r + R(psi) l,  v = v_r + psi_dot J R(psi) l,
    a = a_r + psi_ddot J R(psi) l - psi_dot^2 R(psi) l

In the path frame the slot's velocity is speed [1 - k ly, k lx]: a slot whose inward lateral
offset (ly sign(k)) reaches the turn radius 1/|k| stops or runs backwards
(:func:`slot_reversal`).

Errors are :class:`flotilla.errors.ArgumentError` (a ValueError) naming the key, the value and
what is allowed, one line each.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import ArgumentError
from ..vmath import jit

_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)
_GL_N = 10
#: Largest max|k| * length (rad) of one transition piece (see the module docstring).
MAX_PIECE_TURN = 0.5
_SINC_SWITCH = 1.0e-4
SHAPES = ("bloss", "clothoid")


class PathTable(NamedTuple):
    """The pieces of a path, one float64 array (n,) per field (module docstring): start arc
    length s0 (m), start position x0, y0 (m), start heading psi0 (rad), curvature
    coefficients k0 (1/m), k1 (1/m^2), k2 (1/m^3), k3 (1/m^4) of
    k(sigma) = k0 + k1 sigma + k2 sigma^2 + k3 sigma^3, and length (m; the last is inf)."""

    s0: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    psi0: np.ndarray
    k0: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    length: np.ndarray


# ----------------------------------------------------------------------------- compiled core

@jit
def _sinc(x):
    """sin(x)/x, by 1 - x^2/6 for |x| < 1e-4 (truncation x^4/120 < 1e-18)."""
    if abs(x) < _SINC_SWITCH:
        return 1.0 - x * x / 6.0
    return np.sin(x) / x


@jit
def _heading(psi0, k0, k1, k2, k3, u):
    """psi(u) = psi0 + k0 u + k1 u^2/2 + k2 u^3/3 + k3 u^4/4 (rad), by Horner."""
    return psi0 + u * (k0 + u * (0.5 * k1 + u * (k2 / 3.0 + u * (0.25 * k3))))


@jit
def piece_point(x0, y0, psi0, k0, k1, k2, k3, sigma):
    """(x, y, psi, k, dk/ds) at sigma (m) into one piece (module docstring). Lines and arcs
    (k1 = k2 = k3 = 0): p = p0 + sigma sinc(k0 sigma/2) [cos, sin](psi0 + k0 sigma/2);
    transitions: p = p0 + (sigma/2) sum_j w_j [cos, sin] psi(sigma (1 + x_j)/2) (10-node
    Gauss-Legendre)."""
    psi = _heading(psi0, k0, k1, k2, k3, sigma)
    k = k0 + sigma * (k1 + sigma * (k2 + sigma * k3))
    dk = k1 + sigma * (2.0 * k2 + 3.0 * k3 * sigma)
    if k1 == 0.0 and k2 == 0.0 and k3 == 0.0:
        half = 0.5 * k0 * sigma
        chord = sigma * _sinc(half)
        mid = psi0 + half
        return x0 + chord * np.cos(mid), y0 + chord * np.sin(mid), psi, k, dk
    h = 0.5 * sigma
    sx = 0.0
    sy = 0.0
    for j in range(_GL_N):
        a = _heading(psi0, k0, k1, k2, k3, h * (1.0 + _GL_X[j]))
        sx += _GL_W[j] * np.cos(a)
        sy += _GL_W[j] * np.sin(a)
    return x0 + h * sx, y0 + h * sy, psi, k, dk


@jit
def _find_piece(s0, s):
    """The largest i with s0[i] <= s (0 if none), by bisection (s0 increasing)."""
    lo = 0
    hi = s0.shape[0] - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if s0[mid] <= s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@jit
def path_point(t, speed, table):
    """The TRP at time t (s) moving at ``speed`` (m/s) along ``table``: (qx, qy, vx, vy, ax,
    ay, psi, psi_dot, psi_ddot) in m, m/s, m/s^2, rad, rad/s, rad/s^2, at s = speed t:
    v = speed [cos psi, sin psi], a = speed^2 k [-sin psi, cos psi], psi_dot = speed k,
    psi_ddot = speed^2 dk/ds. For s < 0: q = p(0) + s [cos psi(0), sin psi(0)], k = 0."""
    s = speed * t
    if s < table.s0[0]:
        psi = table.psi0[0]
        c = np.cos(psi)
        sn = np.sin(psi)
        d = s - table.s0[0]
        return (table.x0[0] + d * c, table.y0[0] + d * sn, speed * c, speed * sn, 0.0, 0.0,
                psi, 0.0, 0.0)
    i = _find_piece(table.s0, s)
    x, y, psi, k, dk = piece_point(table.x0[i], table.y0[i], table.psi0[i], table.k0[i],
                                   table.k1[i], table.k2[i], table.k3[i], s - table.s0[i])
    c = np.cos(psi)
    sn = np.sin(psi)
    v2 = speed * speed
    return x, y, speed * c, speed * sn, -v2 * k * sn, v2 * k * c, psi, speed * k, v2 * dk


@jit
def slot_terms(cos_psi, sin_psi, psi_dot, psi_ddot, lx, ly):
    """The slot's offsets from the TRP for l = (lx, ly) (m) in the path frame:
    (dqx, dqy, dvx, dvy, dax, day) = R l, psi_dot J R l, psi_ddot J R l - psi_dot^2 R l
    (R = R(psi), J = rotation by +90 deg; m, m/s, m/s^2). The TRP's (cos psi, sin psi) are
    passed so that a fleet shares one evaluation of the path."""
    rx = cos_psi * lx - sin_psi * ly
    ry = sin_psi * lx + cos_psi * ly
    w2 = psi_dot * psi_dot
    return (rx, ry, -psi_dot * ry, psi_dot * rx, -psi_ddot * ry - w2 * rx,
            psi_ddot * rx - w2 * ry)


@jit
def slot_point(t, speed, table, lx, ly):
    """A slot at path-frame offset l = (lx, ly) (m) at time t: (qx, qy, vx, vy, ax, ay) =
    q_r + R l, v_r + psi_dot J R l, a_r + psi_ddot J R l - psi_dot^2 R l (eq. 42 with the
    derivatives of a turning heading; m, m/s, m/s^2)."""
    qx, qy, vx, vy, ax, ay, psi, w, wd = path_point(t, speed, table)
    dqx, dqy, dvx, dvy, dax, day = slot_terms(np.cos(psi), np.sin(psi), w, wd, lx, ly)
    return qx + dqx, qy + dqy, vx + dvx, vy + dvy, ax + dax, ay + day


# ----------------------------------------------------------------------------- validation

def _number(key, value, *, low=None, strict=True, unit="m"):
    """``value`` as a float if it is a finite real number (not a bool) and, with ``low``,
    above it (``strict``) or at least it; else ArgumentError naming ``key``."""
    bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
    allowed = f"must be a finite number{bound} ({unit})"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ArgumentError(key, value, allowed)
    x = float(value)
    if not math.isfinite(x) or (low is not None and (x <= low if strict else x < low)):
        raise ArgumentError(key, value, allowed)
    return x


def _pair(key, value):
    """``value`` as two finite floats [x, y] (m), else ArgumentError naming ``key``."""
    allowed = "must be a pair [x, y] of finite numbers (m)"
    try:
        items = list(value)
    except TypeError:
        raise ArgumentError(key, value, allowed) from None
    if len(items) != 2:
        raise ArgumentError(key, value, allowed)
    for item in items:
        if isinstance(item, bool) or not isinstance(item, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(item)):
            raise ArgumentError(key, value, allowed)
    return float(items[0]), float(items[1])


def _choice(key, value, options):
    """``value`` if it is one of ``options`` (strings), else ArgumentError naming ``key``."""
    if not isinstance(value, str) or value not in options:
        raise ArgumentError(key, value, "must be one of " + ", ".join(f'"{o}"' for o in options))
    return value


def check_speed(speed):
    """``speed`` (m/s) as a float if it is finite and >= 0, else ArgumentError ("speed")."""
    return _number("speed", speed, low=0.0, strict=False, unit="m/s")


# ----------------------------------------------------------------------------- building

def _transition_specs(ka, kb, length, shape):
    """Pieces (k0, k1, k2, k3, L) of a transition from curvature ka to kb (1/m) over
    ``length`` (m): clothoid k = ka + (kb - ka) u, Bloss k = ka + (kb - ka)(3u^2 - 2u^3),
    u = sigma/length, split into n equal pieces with max|k| L/n <= MAX_PIECE_TURN, each
    re-expanded about its start (k(a + x) = k(a) + k'(a) x + k''(a)/2 x^2 + k3 x^3)."""
    dk = kb - ka
    if shape == "clothoid":
        c = (ka, dk / length, 0.0, 0.0)
    else:
        c = (ka, 0.0, 3.0 * dk / length ** 2, -2.0 * dk / length ** 3)
    n = max(1, math.ceil(max(abs(ka), abs(kb)) * length / MAX_PIECE_TURN))
    out = []
    for j in range(n):
        a = length * j / n
        piece = length - a if j == n - 1 else length / n
        k0 = c[0] + a * (c[1] + a * (c[2] + a * c[3]))
        k1 = c[1] + a * (2.0 * c[2] + 3.0 * c[3] * a)
        k2 = c[2] + 3.0 * c[3] * a
        out.append((k0, k1, k2, c[3], piece))
    return out


def _turn_specs(deflection, radius, transition, shape):
    """Pieces of a left turn by ``deflection`` in (0, pi] rad (module docstring, Turns):
    transition(0 -> 1/R), arc, transition(1/R -> 0) when deflection >= L_t/R, else the
    pair through k_m = deflection/L_t; L_t = 0: the plain arc. Returns (first half, all)."""
    if transition == 0.0:
        arc = radius * deflection
        return [(1.0 / radius, 0.0, 0.0, 0.0, 0.5 * arc)], [(1.0 / radius, 0.0, 0.0, 0.0, arc)]
    if deflection >= transition / radius:
        k = 1.0 / radius
        arc = radius * deflection - transition
        into = _transition_specs(0.0, k, transition, shape)
        out = _transition_specs(k, 0.0, transition, shape)
        if arc <= 0.0:
            return into, into + out
        return (into + [(k, 0.0, 0.0, 0.0, 0.5 * arc)],
                into + [(k, 0.0, 0.0, 0.0, arc)] + out)
    k = deflection / transition
    into = _transition_specs(0.0, k, transition, shape)
    return into, into + _transition_specs(k, 0.0, transition, shape)


def _chain(x, y, psi, specs, s=0.0, sign=1.0):
    """Rows (s0, x0, y0, psi0, k0, k1, k2, k3, L) of the pieces ``specs`` (curvatures times
    ``sign``: -1 turns right) laid end to end from (x, y, psi) at arc length s; each start is
    the previous piece's end by :func:`piece_point`. Returns (rows, (x, y, psi, s))."""
    rows = []
    for k0, k1, k2, k3, length in specs:
        if length <= 0.0:
            continue
        # + 0.0: a right turn's zero coefficients stay +0.0, not -0.0
        k0, k1, k2, k3 = (sign * k0 + 0.0, sign * k1 + 0.0, sign * k2 + 0.0, sign * k3 + 0.0)
        rows.append((s, x, y, psi, k0, k1, k2, k3, length))
        x, y, psi, _, _ = piece_point(x, y, psi, k0, k1, k2, k3, length)
        s = s + length
    return rows, (x, y, psi, s)


def _table(rows, end):
    """The :class:`PathTable` of ``rows`` followed by a straight piece of infinite length from
    ``end`` = (x, y, psi, s) (the straight continuation after the path's end)."""
    x, y, psi, s = end
    rows = list(rows) + [(s, x, y, psi, 0.0, 0.0, 0.0, 0.0, math.inf)]
    cols = np.array(rows, dtype=np.float64).T
    return PathTable(*(np.ascontiguousarray(col) for col in cols))


def _turn_geometry(deflection, radius, transition, shape):
    """(specs, T, d_corner) of a left turn by ``deflection`` in (0, pi) rad: its pieces, its
    tangent length T = x_m + y_m tan(deflection/2) and its distance to the corner
    y_m / cos(deflection/2), (x_m, y_m) the end of its first half drawn from the origin
    along +x (module docstring, Turns)."""
    half, specs = _turn_specs(deflection, radius, transition, shape)
    _, (xm, ym, _, _) = _chain(0.0, 0.0, 0.0, half)
    a = 0.5 * deflection
    return specs, xm + ym * math.tan(a), ym / math.cos(a)


def build_line(position, heading):
    """The straight line from ``position`` (m) along ``heading`` (rad): one piece of
    infinite length, p(s) = position + s [cos heading, sin heading]. Returns
    (table, inf)."""
    x, y = _pair("position", position)
    h = _number("heading", heading, unit="rad")
    return _table([], (x, y, h, 0.0)), math.inf


def build_circle(center, radius, turn="ccw", start_angle=0.0):
    """The circle about ``center`` (m) of ``radius`` (m), counter-clockwise (``turn =
    "ccw"``, k = +1/radius, heading start_angle + pi/2) or clockwise ("cw", k = -1/radius,
    heading start_angle - pi/2), starting at center + radius [cos, sin](start_angle) (the
    polar angle from +x, rad). One arc of infinite length: returns (table, inf)."""
    cx, cy = _pair("center", center)
    r = _number("radius", radius, low=0.0)
    direction = _choice("turn", turn, ("ccw", "cw"))
    a = _number("start_angle", start_angle, unit="rad")
    sign = 1.0 if direction == "ccw" else -1.0
    row = (0.0, cx + r * math.cos(a), cy + r * math.sin(a), a + sign * 0.5 * math.pi,
           sign / r, 0.0, 0.0, 0.0, math.inf)
    cols = np.array([row], dtype=np.float64).T
    return PathTable(*(np.ascontiguousarray(col) for col in cols)), math.inf


def _transition(transition_length, default, shape):
    """The transition length (m; None: ``default``) and shape, checked."""
    length = default if transition_length is None else transition_length
    length = _number("transition_length", length, low=0.0, strict=False)
    return length, _choice("transition_shape", shape, SHAPES)


def _waypoint_legs(points):
    """(points (n, 2), unit leg directions (n-1, 2), leg lengths (n-1,)) of ``points``,
    refusing fewer than 2 points, non-finite values and consecutive points < 1e-6 m apart."""
    try:
        items = list(points)
    except TypeError:
        raise ArgumentError("points", points, "must be a list of at least 2 [x, y] pairs (m)") \
            from None
    if len(items) < 2:
        raise ArgumentError("points", points, "must be a list of at least 2 [x, y] pairs (m)")
    p = np.array([_pair(f"points[{i}]", item) for i, item in enumerate(items)])
    d = np.diff(p, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    for j, dist in enumerate(lengths):
        if dist < 1e-6:
            raise ArgumentError(f"points[{j + 1}]", items[j + 1],
                                f"repeats points[{j}] (distance {dist:.3g} m): consecutive "
                                f"points must be at least 1e-6 m apart")
    return p, d / lengths[:, None], lengths


def _corner_turns(p, u, radius, transition, shape):
    """Per interior point i: (signed deflection theta_i, turn pieces, tangent length T_i),
    theta_i = wrap(atan2 u_i - atan2 u_(i-1)); a point where the path turns back on itself
    (|theta| within 1e-9 of pi) is refused."""
    turns = []
    for i in range(1, len(p) - 1):
        theta = math.atan2(u[i - 1, 0] * u[i, 1] - u[i - 1, 1] * u[i, 0],
                           u[i - 1, 0] * u[i, 0] + u[i - 1, 1] * u[i, 1])
        if abs(theta) > math.pi - 1e-9:
            raise ArgumentError(f"points[{i}]", p[i].tolist(),
                                "turns the path back on itself (deflection 180 deg): "
                                "add a point beside the reversal")
        if theta == 0.0:
            turns.append((0.0, [], 0.0))
            continue
        specs, tangent, _ = _turn_geometry(abs(theta), radius, transition, shape)
        turns.append((theta, specs, tangent))
    return turns


def build_waypoints(points, fillet_radius, transition_length=None, transition_shape="bloss"):
    """Straight legs through ``points`` (at least 2 [x, y], m) joined at each interior point
    by a symmetric turn of radius ``fillet_radius`` (m) with transitions of
    ``transition_length`` (m, default fillet_radius; 0: plain tangent arcs) of
    ``transition_shape`` ("bloss" or "clothoid"): leg j keeps d_j - T_j - T_(j+1) (m)
    straight (T the turns' tangent lengths, module docstring). Starts at points[0] heading to
    points[1], ends at the last point, then goes straight on. Returns (table, length)."""
    radius = _number("fillet_radius", fillet_radius, low=0.0)
    transition, shape = _transition(transition_length, radius, transition_shape)
    p, u, lengths = _waypoint_legs(points)
    turns = _corner_turns(p, u, radius, transition, shape)
    tangent = [0.0] + [t for _, _, t in turns] + [0.0]
    rows = []
    end = (p[0, 0], p[0, 1], math.atan2(u[0, 1], u[0, 0]), 0.0)
    for j, dist in enumerate(lengths):
        straight = dist - tangent[j] - tangent[j + 1]
        if straight < -1e-9 * dist:
            raise ArgumentError(
                f"points[{j + 1}]", p[j + 1].tolist(),
                f"the leg from points[{j}] is {dist:.6g} m long but the turns at its ends need "
                f"{dist - straight:.6g} m (fillet_radius = {radius:g}, transition_length = "
                f"{transition:g}): move the points apart or use a smaller fillet_radius or "
                f"transition_length")
        new, end = _chain(*end[:3], [(0.0, 0.0, 0.0, 0.0, max(straight, 0.0))], s=end[3])
        rows += new
        if j < len(turns) and turns[j][1]:
            theta, specs, _ = turns[j]
            new, end = _chain(*end[:3], specs, s=end[3], sign=math.copysign(1.0, theta))
            rows += new
    return _table(rows, end), end[3]


def _half_turn_offset(radius, transition, shape):
    """Lateral offset y_m (m) of the midpoint of a left 180 deg turn (module docstring,
    Turns): the legs it joins are 2 y_m apart."""
    half, _ = _turn_specs(math.pi, radius, transition, shape)
    return _chain(0.0, 0.0, 0.0, half)[1][1]


def lawnmower_radius(spacing, transition, shape="bloss"):
    """The arc radius R (m) of the 180 deg turns that puts the legs ``spacing`` (m) apart:
    the root of y_m(R) = spacing/2 on [L_t/pi, spacing/2] by bisection (R = spacing/2 when
    L_t = 0; with transitions R < spacing/2 by the shift of the transitions). Refuses a
    transition longer than the pure transition pair of that spacing, L_t > spacing/(2 g),
    g = y_m / L_t of the pair (g = 0.4383 for clothoids, the Fresnel integral S(1))."""
    if transition == 0.0:
        return 0.5 * spacing
    g = _half_turn_offset(1.0 / math.pi, 1.0, shape)
    longest = spacing / (2.0 * g)
    if transition > longest:
        raise ArgumentError("transition_length", transition,
                            f"must be <= {longest:.6g} m for spacing = {spacing:g} m (the "
                            f"180 deg turns cannot be built with longer transitions)")
    lo, hi = transition / math.pi, 0.5 * spacing
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _half_turn_offset(mid, transition, shape) < 0.5 * spacing:
            lo = mid
        else:
            hi = mid
    return hi


def _lawnmower_args(origin, heading, leg_length, spacing, legs, transition_length,
                    transition_shape, first_turn):
    """The checked arguments of :func:`build_lawnmower`."""
    x, y = _pair("origin", origin)
    h = _number("heading", heading, unit="rad")
    leg = _number("leg_length", leg_length, low=0.0)
    d = _number("spacing", spacing, low=0.0)
    if isinstance(legs, bool) or not isinstance(legs, (int, np.integer)) or legs < 1:
        raise ArgumentError("legs", legs, "must be an integer >= 1")
    transition, shape = _transition(transition_length, 0.5 * d, transition_shape)
    side = _choice("first_turn", first_turn, ("left", "right"))
    return x, y, h, leg, d, int(legs), transition, shape, 1.0 if side == "left" else -1.0


def build_lawnmower(origin, heading, leg_length, spacing, legs, transition_length=None,
                    transition_shape="bloss", first_turn="left"):
    """A lawnmower survey: ``legs`` straight legs of ``leg_length`` (m), the first from
    ``origin`` (m) along ``heading`` (rad), each next one reversed and ``spacing`` (m) further
    to the side of ``first_turn`` ("left": counter-clockwise first, legs stacked to the left
    of the first heading), joined by 180 deg turns alternating left/right of radius
    :func:`lawnmower_radius` (spacing/2 without transitions) with transitions of
    ``transition_length`` (m, default spacing/2). Every leg starts where the one before it
    ended along the track; after the last leg the path goes straight on.
    Returns (table, length)."""
    x, y, h, leg, d, n, transition, shape, side = _lawnmower_args(
        origin, heading, leg_length, spacing, legs, transition_length, transition_shape,
        first_turn)
    specs = []
    if n > 1:
        radius = lawnmower_radius(d, transition, shape)
        specs = _turn_specs(math.pi, radius, transition, shape)[1]
    rows = []
    end = (x, y, h, 0.0)
    for j in range(n):
        new, end = _chain(*end[:3], [(0.0, 0.0, 0.0, 0.0, leg)], s=end[3])
        rows += new
        if j < n - 1:
            new, end = _chain(*end[:3], specs, s=end[3], sign=side * (1.0 if j % 2 == 0 else -1.0))
            rows += new
    return _table(rows, end), end[3]


# ----------------------------------------------------------------------------- checks

def _curvature_ends(table):
    """Curvature (1/m) at the start and at the end of every piece (an infinite piece has
    constant curvature); within a piece k is monotone, so these bound it."""
    k_start = np.asarray(table.k0, dtype=float)
    k_end = k_start.copy()
    for i, length in enumerate(table.length):
        if math.isfinite(length):
            k_end[i] = table.k0[i] + length * (table.k1[i] + length * (table.k2[i]
                                                                       + length * table.k3[i]))
    return k_start, k_end


def min_turn_radius(table):
    """The smallest radius of curvature 1/|k| (m) over the whole path (arcs, and the peak of
    a transition pair that has no arc); inf for a path with no curvature."""
    k_start, k_end = _curvature_ends(table)
    peak = max(np.max(np.abs(k_start)), np.max(np.abs(k_end)))
    return math.inf if peak == 0.0 else 1.0 / peak


def slot_reversal(table, offsets):
    """Slots that stop or run backwards somewhere along the path: a list of (row index of
    ``offsets`` (0-based), inward lateral offset (m), turn radius (m)), one per such slot, for
    each slot l = (lx, ly) whose inward offset |ly| on the side it is inward of reaches the
    tightest turn radius of that side (1 - k ly <= 0: the slot's along-track speed
    speed (1 - k ly) is <= 0; left turns, k > 0, for ly > 0; right turns for ly < 0)."""
    k_start, k_end = _curvature_ends(table)
    k_left = max(0.0, np.max(k_start), np.max(k_end))
    k_right = max(0.0, -np.min(k_start), -np.min(k_end))
    out = []
    for i, row in enumerate(np.asarray(offsets, dtype=float).reshape(-1, 2)):
        ly = row[1]
        k = k_left if ly > 0.0 else k_right
        if k > 0.0 and abs(ly) * k >= 1.0:
            out.append((i, float(abs(ly)), 1.0 / k))
    return out


__all__ = ["PathTable", "SHAPES", "MAX_PIECE_TURN", "piece_point", "path_point", "slot_terms",
           "slot_point", "check_speed", "build_line", "build_circle", "build_waypoints",
           "lawnmower_radius", "build_lawnmower", "min_turn_radius", "slot_reversal"]
