"""Reference paths (flotilla.formation.paths): the geometry of lines, circles, waypoint paths
and lawnmowers against closed forms, Fresnel integrals and adaptive quadrature; continuity at
every joint; the kinematics against central differences; the slot checks; bad geometry.

Tolerances are absolute, in the quantity's SI unit, and each is stated with its source: round-off
(float64, eps = 2.2e-16, on coordinates up to ~1e3 m: ~1e-13 m), the quadrature (< 1e-20 m/m),
or the finite-difference step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize, special

from flotilla.errors import ArgumentError
from flotilla.formation import paths as P

PAPER_OFFSETS = np.array([
    [30.0, 0.0], [10.0, -20.0], [10.0, 20.0], [-10.0, -40.0], [-10.0, 0.0],
    [-10.0, 40.0], [-30.0, -60.0], [-30.0, -30.0], [-30.0, 30.0], [-30.0, 60.0]])
SLOTS = [(0.0, 0.0), (30.0, 0.0), (-30.0, 60.0), (10.0, -60.0)]
#: Deflections +78.7, -45.8, +89.0, -35.2 deg; legs 459 to 607 m.
ROUTE = [[0.0, 0.0], [600.0, 0.0], [690.0, 450.0], [1200.0, 780.0], [900.0, 1260.0],
         [930.0, 1800.0]]


def traj(table, speed, ts):
    """path_point at each time of ``ts``, as an array (len(ts), 9)."""
    return np.array([P.path_point(float(t), speed, table) for t in ts])


def piece_state(table, i, sigma, speed, lx=0.0, ly=0.0):
    """Kinematics of piece i at sigma (the piece forced, so a joint's left limit can be
    taken): (qx, qy, vx, vy, ax, ay, psi, k, dk/ds) of the slot at offset (lx, ly)."""
    x, y, psi, k, dk = P.piece_point(table.x0[i], table.y0[i], table.psi0[i], table.k0[i],
                                     table.k1[i], table.k2[i], table.k3[i], sigma)
    c, s = math.cos(psi), math.sin(psi)
    v2 = speed * speed
    ref = np.array([x, y, speed * c, speed * s, -v2 * k * s, v2 * k * c])
    dq = np.array(P.slot_terms(c, s, speed * k, v2 * dk, lx, ly))
    return np.concatenate([ref + dq, [psi, k, dk]])


def paths_with_joints():
    """(name, table, length) of waypoint and lawnmower paths, every shape, L_t > 0."""
    out = []
    for shape in P.SHAPES:
        for lt in (None, 20.0, 120.0):  # 120 m: pairs at the shallow corners
            t, n = P.build_waypoints(ROUTE, 40.0, lt, shape)
            out.append((f"waypoints {shape} {lt}", t, n))
        t, n = P.build_lawnmower([10.0, -5.0], 0.4, 250.0, 100.0, 4, None, shape)
        out.append((f"lawnmower {shape}", t, n))
        t, n = P.build_lawnmower([0.0, 0.0], -2.0, 120.0, 60.0, 3, 10.0, shape, "right")
        out.append((f"lawnmower right {shape}", t, n))
    return out


JOINTED = paths_with_joints()


# ----------------------------------------------------------------------------- line, circle

@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5, math.pi])
def test_line_is_the_straight_reference(heading):
    table, length = P.build_line([200.0, 150.0], heading)
    assert length == math.inf
    speed = 1.3
    ts = np.linspace(0.0, 800.0, 101)
    got = traj(table, speed, ts)
    c, s = math.cos(heading), math.sin(heading)
    want = np.c_[200.0 + speed * c * ts, 150.0 + speed * s * ts]
    assert np.max(np.abs(got[:, :2] - want)) < 1e-12
    assert np.all(got[:, 2] == speed * c) and np.all(got[:, 3] == speed * s)
    assert np.all(got[:, 4:6] == 0.0) and np.all(got[:, 7:9] == 0.0)
    assert np.all(got[:, 6] == heading)


def test_line_heading_zero_is_the_paper_reference_bit_for_bit():
    """q_r = [t + 200, 150], p_r = [1, 0] (the engine's straight reference today)."""
    table, _ = P.build_line([200.0, 150.0], 0.0)
    ts = np.linspace(0.0, 500.0, 5001)
    got = traj(table, 1.0, ts)
    assert np.array_equal(got[:, 0], ts + 200.0) and np.all(got[:, 1] == 150.0)
    assert np.all(got[:, 2] == 1.0) and np.all(got[:, 3] == 0.0)


@pytest.mark.parametrize("turn,sign", [("ccw", 1.0), ("cw", -1.0)])
def test_circle(turn, sign):
    centre, radius, speed, a0 = np.array([100.0, -40.0]), 50.0, 1.5, 2.2
    table, length = P.build_circle(centre, radius, turn, a0)
    assert length == math.inf
    ts = np.linspace(0.0, 5000.0, 2001)  # 150 rad of turning
    g = traj(table, speed, ts)
    rel = g[:, :2] - centre
    assert np.max(np.abs(np.hypot(rel[:, 0], rel[:, 1]) - radius)) < 1e-9
    assert np.allclose(g[0, :2], centre + radius * np.array([math.cos(a0), math.sin(a0)]),
                       rtol=0, atol=1e-12)
    v = g[:, 2:4]
    assert np.max(np.abs(np.hypot(v[:, 0], v[:, 1]) - speed)) < 1e-12
    assert np.max(np.abs(np.sum(rel * v, axis=1))) < 1e-9 * radius * speed  # tangent
    assert np.all(sign * (rel[:, 0] * v[:, 1] - rel[:, 1] * v[:, 0]) > 0.0)  # ccw / cw
    assert np.all(g[:, 7] == sign * speed / radius) and np.all(g[:, 8] == 0.0)
    # centripetal: a = -(speed^2 / R^2) (q - c)
    assert np.max(np.abs(g[:, 4:6] + speed ** 2 / radius ** 2 * rel)) < 1e-12
    # after one lap (2 pi R / speed) it is back at the start
    back = P.path_point(2.0 * math.pi * radius / speed, speed, table)
    assert np.allclose(back[:2], g[0, :2], rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------- quadrature

@pytest.mark.parametrize("k0,c,psi0,sigma", [
    (0.0, 1.0 / 2500.0, 0.0, 50.0), (0.0, -3e-4, 1.1, 57.7), (0.01, 2e-4, -0.4, 35.0),
    (0.02, -4e-4, 2.9, 50.0), (0.0, 1.0 / 2500.0, 0.3, 125.0)])  # the last: 3.1 rad, unsplit
def test_clothoid_against_fresnel(k0, c, psi0, sigma):
    """psi = psi0 + k0 u + c u^2/2 = phi + (c/2)(u + k0/c)^2, phi = psi0 - k0^2/(2c); with
    a = sqrt(|c|/pi), int_0^sigma e^(i psi) = e^(i phi) [C + i sign(c) S]_(a k0/c)^(a (sigma +
    k0/c)) / a (scipy.special.fresnel)."""
    a = math.sqrt(abs(c) / math.pi)
    phi = psi0 - k0 * k0 / (2.0 * c)
    lo, hi = a * (k0 / c), a * (sigma + k0 / c)
    (s_hi, c_hi), (s_lo, c_lo) = special.fresnel(hi), special.fresnel(lo)
    w = np.exp(1j * phi) * ((c_hi - c_lo) + 1j * np.sign(c) * (s_hi - s_lo)) / a
    x, y, psi, k, dk = P.piece_point(3.0, -7.0, psi0, k0, c, 0.0, 0.0, sigma)
    assert abs(x - 3.0 - w.real) < 1e-10 and abs(y + 7.0 - w.imag) < 1e-10
    assert abs(psi - (psi0 + k0 * sigma + 0.5 * c * sigma ** 2)) < 1e-14
    assert abs(k - (k0 + c * sigma)) < 1e-15 and dk == c


def test_bloss_against_adaptive_quadrature():
    """A Bloss transition 0 -> 1/40 over 40 m (and a piece of it re-expanded about its
    start) against scipy.integrate.quad of cos, sin of its heading."""
    ka, kb, lt = 0.0, 1.0 / 40.0, 40.0

    def heading(u):
        x = u / lt
        return 0.2 + ka * u + (kb - ka) * lt * (x ** 3 - 0.5 * x ** 4)

    for piece in P._transition_specs(ka, kb, lt, "bloss"):
        k_end = P.piece_point(0, 0, 0, *piece[:4], piece[4])[3]
        assert max(abs(piece[0]), abs(k_end)) * piece[4] <= 0.5 + 1e-15
    want = [integrate.quad(f, 0.0, lt, epsabs=1e-13, epsrel=1e-13)[0]
            for f in (lambda u: math.cos(heading(u)), lambda u: math.sin(heading(u)))]
    x, y, psi, k, dk = P.piece_point(0.0, 0.0, 0.2, ka, 0.0, 3.0 * kb / lt ** 2,
                                     -2.0 * kb / lt ** 3, lt)
    assert abs(x - want[0]) < 1e-10 and abs(y - want[1]) < 1e-10
    assert abs(psi - heading(lt)) < 1e-15 and abs(k - kb) < 1e-16 and abs(dk) < 1e-18
    # chained sub-pieces end where the single piece ends
    rows, end = P._chain(0.0, 0.0, 0.2, P._transition_specs(ka, kb, lt, "bloss"))
    assert len(rows) == 2 and abs(end[0] - x) < 1e-12 and abs(end[1] - y) < 1e-12


def test_arc_chord_form_small_and_large_angles():
    """The chord form against the textbook arc p0 + (1/k)[sin - sin, cos - cos] where that
    is well conditioned, and the straight line where k sigma is tiny."""
    for k, sigma in [(0.02, 10.0), (-0.02, 300.0), (1.0 / 50.0, 1e4)]:
        x, y, *_ = P.piece_point(1.0, 2.0, 0.3, k, 0.0, 0.0, 0.0, sigma)
        a, b = 0.3, 0.3 + k * sigma
        assert abs(x - 1.0 - (math.sin(b) - math.sin(a)) / k) < 1e-9
        assert abs(y - 2.0 - (math.cos(a) - math.cos(b)) / k) < 1e-9
    x, y, *_ = P.piece_point(0.0, 0.0, 0.0, 1e-12, 0.0, 0.0, 0.0, 100.0)
    assert x == 100.0 and abs(y - 0.5e-12 * 100.0 ** 2) < 1e-20


# ----------------------------------------------------------------------------- continuity

@pytest.mark.parametrize("name,table,length", JOINTED, ids=[j[0] for j in JOINTED])
def test_continuity_at_every_joint(name, table, length):
    """Left limit (piece i-1 at its end) against the right one (piece i at 0) for the TRP
    and slots with offsets: position (round-off, 1e-9 m), heading, curvature; slot velocity
    and acceleration; the curvature rate too for Bloss (a clothoid's jumps, by its formula)."""
    speed = 1.2
    for i in range(1, len(table.s0)):
        assert table.s0[i] == table.s0[i - 1] + table.length[i - 1]
        for lx, ly in SLOTS:
            left = piece_state(table, i - 1, table.length[i - 1], speed, lx, ly)
            right = piece_state(table, i, 0.0, speed, lx, ly)
            assert np.max(np.abs(left[:4] - right[:4])) < 1e-9, (name, i)   # q, v
            assert abs(left[6] - right[6]) < 1e-12 and abs(left[7] - right[7]) < 1e-9
            jump = abs(left[8] - right[8])
            if "bloss" in name:
                assert np.max(np.abs(left[4:6] - right[4:6])) < 1e-9 and jump < 1e-12
            else:  # clothoid: |a jump| = speed^2 |dk/ds jump| |l|
                da = np.hypot(*(left[4:6] - right[4:6]))
                assert abs(da - speed ** 2 * jump * math.hypot(lx, ly)) < 1e-9
    # path_point picks the right piece at and between the joints
    s = np.concatenate([table.s0, table.s0[1:] - 1e-9, [length + 5.0]])
    for si in s:
        i = min(np.searchsorted(table.s0, si, side="right") - 1, len(table.s0) - 1)
        got = np.array(P.path_point(si / speed, speed, table))
        want = piece_state(table, i, si - table.s0[i], speed)
        assert np.max(np.abs(got[:6] - want[:6])) < 1e-9


def test_plain_arcs_jump_in_curvature():
    """transition_length = 0: tangent arcs, heading continuous, curvature jumps by 1/R."""
    table, _ = P.build_waypoints(ROUTE, 40.0, 0.0)
    jumps = [abs(table.k0[i] - table.k0[i - 1]) for i in range(1, len(table.s0) - 1)]
    assert np.allclose(jumps, 1.0 / 40.0, rtol=1e-15, atol=0)
    assert P.min_turn_radius(table) == 40.0


# ----------------------------------------------------------------------------- derivatives

def _curvature_bounds(table):
    """(K0, K1, K2, K3): max |k|, |dk/ds|, |d2k/ds2|, |d3k/ds3| over the finite pieces (k is
    a cubic in sigma per piece: sampled at 101 points, times 1.1)."""
    out = np.zeros(4)
    for i in np.flatnonzero(np.isfinite(table.length)):
        u = np.linspace(0.0, table.length[i], 101)
        k0, k1, k2, k3 = table.k0[i], table.k1[i], table.k2[i], table.k3[i]
        ders = [k0 + u * (k1 + u * (k2 + u * k3)), k1 + u * (2 * k2 + 3 * k3 * u),
                2 * k2 + 6 * k3 * u, 6 * k3 + 0 * u]
        out = np.maximum(out, [np.max(np.abs(d)) for d in ders])
    return 1.1 * out


def _fd_tolerances(table, speed, h, ell, scale):
    """Central-difference tolerances for (q, v, psi, psi_dot) with step h (s) and slot offset
    |l| = ell (m): the truncation h^2/6 max|f'''|, bounded from psi_dot = speed k,
    psi_ddot = speed^2 k', q_r''' = speed^3 (k' n - k^2 e), (R l)''' = psi''' J R l
    - 3 psi_dot psi_ddot R l - psi_dot^3 J R l (one derivative more for v), plus the
    round-off 8 eps scale / h of values up to ``scale``."""
    k0, k1, k2, k3 = _curvature_bounds(table)
    b3 = k2 + 3 * k0 * k1 + k0 ** 3
    b4 = k3 + 4 * k0 * k2 + 3 * k1 ** 2 + 6 * k0 ** 2 * k1 + k0 ** 4
    third = [speed ** 3 * (k0 ** 2 + k1 + b3 * ell), speed ** 4 * (b3 + b4 * ell),
             speed ** 3 * k2, speed ** 4 * k3]
    return [h * h / 6.0 * f + 8.0 * 2.2e-16 * scale / h for f in third]


@pytest.mark.parametrize("name,table,length", JOINTED[::2], ids=[j[0] for j in JOINTED[::2]])
def test_kinematics_against_central_differences(name, table, length):
    """(f(t + h) - f(t - h)) / 2h with h = 2e-4 s against the returned derivative, to the
    tolerance of _fd_tolerances (truncation from the path's curvature bounds, ~1e-9;
    round-off ~2e-8 m/s at |q| ~ 2e3 m). Times with a joint (or s = 0) within h are skipped:
    there derivatives of k jump (the joints are checked by their one-sided limits above)."""
    speed, h = 1.5, 2e-4
    rng = np.random.default_rng(3)
    ts = rng.uniform(-20.0, length / speed + 30.0, 150)
    joints = np.concatenate([[0.0], table.s0])
    ts = [t for t in ts if np.min(np.abs(joints - speed * t)) > 1.01 * speed * h]
    scale = max(np.max(np.abs(table.x0)), np.max(np.abs(table.y0))) + 100.0
    for lx, ly in SLOTS:
        tq, tv, _, _ = _fd_tolerances(table, speed, h, math.hypot(lx, ly), scale)
        for t in ts:
            f = np.array([P.slot_point(t + d, speed, table, lx, ly) for d in (-h, 0.0, h)])
            d = (f[2] - f[0]) / (2.0 * h)
            assert np.max(np.abs(d[:2] - f[1, 2:4])) < tq, (name, t, lx, ly)
            assert np.max(np.abs(d[2:4] - f[1, 4:6])) < tv, (name, t, lx, ly)
    _, _, tpsi, tw = _fd_tolerances(table, speed, h, 0.0, 10.0 * math.pi)
    for t in ts:
        g = traj(table, speed, [t - h, t, t + h])
        d = (g[2] - g[0]) / (2.0 * h)
        assert abs(d[6] - g[1, 7]) < tpsi and abs(d[7] - g[1, 8]) < tw, (name, t)


# ----------------------------------------------------------------------------- waypoints

def _transition_end(kb, lt, shape):
    """End (x, y) of a transition 0 -> kb over lt from the origin along +x, independently:
    the Fresnel integrals (clothoid) or scipy.integrate.quad (Bloss)."""
    if shape == "clothoid":
        a = math.sqrt(abs(kb / lt) / math.pi)
        s, c = special.fresnel(a * lt)
        return c / a, math.copysign(s / a, kb)
    heading = lambda u: kb * lt * ((u / lt) ** 3 - 0.5 * (u / lt) ** 4)  # noqa: E731
    return tuple(integrate.quad(f, 0.0, lt, epsabs=1e-13, epsrel=1e-13)[0]
                 for f in (lambda u: math.cos(heading(u)), lambda u: math.sin(heading(u))))


def _expected_corner_distance(theta, radius, lt, shape):
    """Distance of a symmetric turn to its corner, y_m / cos(theta/2), with y_m built from
    independent pieces: transition end (x_t, y_t) turning tau, then the arc to theta/2:
    y_m = y_t + R (cos tau - cos(theta/2)); a pair: y_m = y_t of the transition to theta/lt."""
    a = abs(theta)
    if lt == 0.0:
        return radius * (1.0 / math.cos(a / 2) - 1.0)
    if a >= lt / radius:
        _, yt = _transition_end(1.0 / radius, lt, shape)
        ym = yt + radius * (math.cos(lt / (2 * radius)) - math.cos(a / 2))
    else:
        _, ym = _transition_end(a / lt, lt, shape)
    return ym / math.cos(a / 2)


@pytest.mark.parametrize("shape", P.SHAPES)
@pytest.mark.parametrize("lt", [0.0, 15.0, 40.0, 150.0])
def test_waypoints_corners_ends_and_legs(shape, lt):
    radius, speed = 40.0, 1.0
    table, length = P.build_waypoints(ROUTE, radius, lt, shape)
    pts = np.array(ROUTE)
    assert np.array_equal(P.path_point(0.0, speed, table)[:2], pts[0])
    assert np.max(np.abs(np.array(P.path_point(length, speed, table)[:2]) - pts[-1])) < 1e-9
    # the straight pieces lie on their legs, with the legs' headings
    legs = pts[1:] - pts[:-1]
    lines = [i for i in range(len(table.s0)) if table.k0[i] == 0.0 and table.k1[i] == 0.0
             and table.k2[i] == 0.0]
    for i in lines:
        j = int(np.argmin([abs(math.remainder(table.psi0[i] - math.atan2(d[1], d[0]), 2 * math.pi))
                           for d in legs]))
        assert abs(math.remainder(table.psi0[i] - math.atan2(legs[j, 1], legs[j, 0]),
                                  2 * math.pi)) < 1e-12
        rel = np.array([table.x0[i], table.y0[i]]) - pts[j]
        assert abs(legs[j, 0] * rel[1] - legs[j, 1] * rel[0]) / np.hypot(*legs[j]) < 1e-9
    # the corners: turn midpoints, the nearest points of the path, at the expected distance
    s = np.linspace(0.0, length, 60001)
    q = traj(table, speed, s)[:, :2]
    for c in range(1, len(pts) - 1):
        u0, u1 = legs[c - 1], legs[c]
        theta = math.atan2(u0[0] * u1[1] - u0[1] * u1[0], u0 @ u1)
        want = _expected_corner_distance(theta, radius, lt, shape)
        dist = np.hypot(*(q - pts[c]).T)
        j = int(np.argmin(dist))
        assert dist[j] >= want - 1e-9, (c, theta)  # no sample nearer than the turn's midpoint
        best = optimize.minimize_scalar(
            lambda si: math.hypot(*(np.array(P.path_point(si, speed, table)[:2]) - pts[c])),
            bounds=(s[j - 2], s[j + 2]), method="bounded", options={"xatol": 1e-9})
        assert abs(best.fun - want) < 1e-9, (c, theta)
    if lt == 0.0:  # plain fillet: every arc starts R tan(theta/2) from its corner
        arcs = [i for i in range(len(table.s0)) if table.k0[i] != 0.0]
        for c, i in zip(range(1, len(pts) - 1), arcs):
            u0, u1 = legs[c - 1], legs[c]
            theta = math.atan2(u0[0] * u1[1] - u0[1] * u1[0], u0 @ u1)
            start = np.array([table.x0[i], table.y0[i]])
            assert abs(np.hypot(*(start - pts[c])) - radius * math.tan(abs(theta) / 2)) < 1e-9
            assert abs(table.length[i] - radius * abs(theta)) < 1e-12
            assert table.k0[i] == math.copysign(1.0 / radius, theta)


def test_waypoints_after_the_end_go_straight_and_pairs_are_gentler():
    table, length = P.build_waypoints([[0, 0], [100, 0], [200, 10]], 30.0, 60.0)
    theta = math.atan2(10.0, 100.0)  # 0.0997 rad < L_t/R = 2: a transition pair
    assert abs(P.min_turn_radius(table) - 60.0 / theta) < 1e-9
    end = P.path_point(length, 1.0, table)
    later = P.path_point(length + 50.0, 1.0, table)
    assert np.allclose(later[:2], np.array(end[:2]) + 50.0 * np.array([math.cos(theta),
                                                                       math.sin(theta)]),
                       rtol=0, atol=1e-9)
    assert later[6] == end[6] and later[7] == 0.0
    before = P.path_point(-10.0, 1.0, table)
    assert before[:2] == (-10.0, 0.0) and before[6] == 0.0


def test_collinear_points_need_no_turn():
    table, length = P.build_waypoints([[0, 0], [50, 0], [120, 0]], 30.0)
    assert length == 120.0 and np.all(table.k0 == 0.0) and np.all(table.psi0 == 0.0)


# ----------------------------------------------------------------------------- lawnmower

@pytest.mark.parametrize("shape", P.SHAPES)
@pytest.mark.parametrize("lt,first,heading", [(None, "left", 0.4), (0.0, "left", -1.0),
                                              (25.0, "right", 2.0), (60.0, "left", 0.0)])
def test_lawnmower_legs(shape, lt, first, heading):
    leg, spacing, n = 300.0, 70.0, 5
    table, length = P.build_lawnmower([20.0, 30.0], heading, leg, spacing, n, lt, shape, first)
    straight = [i for i in range(len(table.s0) - 1) if table.k0[i] == 0.0
                and table.k1[i] == 0.0 and table.k2[i] == 0.0]
    assert len(straight) == n
    ahead = np.array([math.cos(heading), math.sin(heading)])
    side = np.array([-ahead[1], ahead[0]]) * (1.0 if first == "left" else -1.0)
    for j, i in enumerate(straight):
        assert abs(table.length[i] - leg) < 1e-12
        rel = np.array([table.x0[i] - 20.0, table.y0[i] - 30.0])
        assert abs(rel @ side - j * spacing) < 1e-9                # spaced by `spacing`
        assert abs(rel @ ahead - (0.0 if j % 2 == 0 else leg)) < 1e-9  # starts line up
        turned = heading + (0.0 if j % 2 == 0 else math.pi)
        assert abs(math.remainder(table.psi0[i] - turned, 2 * math.pi)) < 1e-12  # alternate
    # the first turn is to the `first` side; after the last leg: straight on
    i = straight[0] + 1
    k_end = P.piece_point(0, 0, 0, table.k0[i], table.k1[i], table.k2[i], table.k3[i],
                          table.length[i])[3]
    assert np.sign(k_end) == (1.0 if first == "left" else -1.0)
    assert table.length[-1] == math.inf and table.k0[-1] == 0.0
    assert abs(math.remainder(table.psi0[-1] - table.psi0[straight[-1]], 2 * math.pi)) < 1e-12
    if lt == 0.0:
        assert P.min_turn_radius(table) == spacing / 2.0


def test_lawnmower_radius_with_transitions_is_solved_for_the_spacing():
    """With transitions the arc radius R < spacing/2 solves y_m(R) = spacing/2; its clothoid
    shift p = y_t - R (1 - cos tau) is near the classical L^2/(24 R)."""
    spacing, lt = 100.0, 50.0
    radius = P.lawnmower_radius(spacing, lt, "clothoid")
    xt, yt = _transition_end(1.0 / radius, lt, "clothoid")
    tau = lt / (2.0 * radius)
    shift = yt - radius * (1.0 - math.cos(tau))
    assert abs(radius + shift - spacing / 2.0) < 1e-9
    assert abs(shift - lt ** 2 / (24 * radius)) < 0.01 * shift
    assert P.lawnmower_radius(spacing, 0.0) == 50.0


# ----------------------------------------------------------------------------- slot checks

def test_slot_reversal_on_lawnmowers():
    """The paper's formation has slots 60 m to either side: with spacing 100 m (turns of
    about 50 m) both outer slots run backwards in the turns on their side; not with 130 m."""
    tight, _ = P.build_lawnmower([0, 0], 0.0, 400.0, 100.0, 4)
    flagged = P.slot_reversal(tight, PAPER_OFFSETS)
    radius = P.min_turn_radius(tight)
    assert 45.0 < radius < 50.0
    assert [(i, off) for i, off, _ in flagged] == [(6, 60.0), (9, 60.0)]
    assert all(abs(r - radius) < 1e-12 for _, _, r in flagged)
    wide, _ = P.build_lawnmower([0, 0], 0.0, 400.0, 130.0, 4)
    assert P.min_turn_radius(wide) > 60.0 and P.slot_reversal(wide, PAPER_OFFSETS) == []
    one_leg, _ = P.build_lawnmower([0, 0], 0.0, 400.0, 10.0, 1)
    assert P.slot_reversal(one_leg, PAPER_OFFSETS) == []


def test_slot_reversal_is_the_slot_running_backwards():
    """On a cw circle of 50 m the slot 55 m to the right (inward) moves against the path."""
    table, _ = P.build_circle([0, 0], 50.0, "cw", 0.0)
    assert P.slot_reversal(table, [[0.0, -55.0], [0.0, 55.0], [0.0, -45.0]]) == [
        (0, 55.0, 50.0)]
    inner, outer = [np.array(P.slot_point(3.0, 1.0, table, 0.0, ly)[2:4]) for ly in (-55.0, -45.0)]
    ahead = np.array(P.path_point(3.0, 1.0, table)[2:4])
    assert inner @ ahead < 0.0 < outer @ ahead


# ----------------------------------------------------------------------------- bad geometry

BAD = [
    (lambda: P.build_waypoints([[0, 0], [100, 0]], 0.0), "fillet_radius = 0.0"),
    (lambda: P.build_waypoints([[0, 0], [100, 0]], -5.0), "fillet_radius = -5.0"),
    (lambda: P.build_waypoints([[0, 0], [100, 0]], float("nan")), "fillet_radius = nan"),
    (lambda: P.build_waypoints([[0, 0], [100, 0]], True), "fillet_radius = True"),
    (lambda: P.build_waypoints([[0, 0]], 10.0), "points = [[0, 0]]: must be a list of at"),
    (lambda: P.build_waypoints(5, 10.0), "points = 5"),
    (lambda: P.build_waypoints([[0, 0], [1, 2, 3]], 10.0), "points[1] = [1, 2, 3]"),
    (lambda: P.build_waypoints([[0, 0], [0, float("inf")]], 10.0), "points[1]"),
    (lambda: P.build_waypoints([[0, 0], [50, 0], [50, 0], [90, 9]], 10.0),
     "points[2] = [50, 0]: repeats points[1]"),
    (lambda: P.build_waypoints([[0, 0], [50, 0], [0, 0]], 10.0), "back on itself"),
    (lambda: P.build_waypoints([[0, 0], [50, 0], [50, 50]], 60.0, 0.0),
     "the leg from points[0] is 50 m long but the turns at its ends need 60 m"),
    (lambda: P.build_waypoints([[0, 0], [100, 0], [100, 100], [0, 100]], 40.0),
     "the leg from points[1] is 100 m long"),
    (lambda: P.build_waypoints([[0, 0], [100, 0]], 10.0, -1.0), "transition_length = -1.0"),
    (lambda: P.build_waypoints([[0, 0], [100, 0]], 10.0, 5.0, "cubic"),
     "transition_shape = 'cubic': must be one of \"bloss\", \"clothoid\""),
    (lambda: P.build_lawnmower([0, 0], 0.0, 100.0, 0.0, 3), "spacing = 0.0"),
    (lambda: P.build_lawnmower([0, 0], 0.0, -100.0, 50.0, 3), "leg_length = -100.0"),
    (lambda: P.build_lawnmower([0, 0], 0.0, 100.0, 50.0, 0), "legs = 0: must be an integer"),
    (lambda: P.build_lawnmower([0, 0], 0.0, 100.0, 50.0, 2.0), "legs = 2.0"),
    (lambda: P.build_lawnmower([0, 0], 0.0, 100.0, 50.0, 3, 80.0),
     "transition_length = 80.0: must be <= 63.7102 m for spacing = 50 m"),
    (lambda: P.build_lawnmower([0, 0], 0.0, 100.0, 50.0, 3, None, "bloss", "up"),
     "first_turn = 'up'"),
    (lambda: P.build_lawnmower((0,), 0.0, 100.0, 50.0, 3), "origin = (0,)"),
    (lambda: P.build_circle([0, 0], 0.0), "radius = 0.0: must be a finite number > 0 (m)"),
    (lambda: P.build_circle([0, 0], 10.0, "left"), "turn = 'left'"),
    (lambda: P.build_circle([0, 0], 10.0, "cw", "north"), "start_angle = 'north'"),
    (lambda: P.build_line([0, 0], float("inf")), "heading = inf"),
    (lambda: P.check_speed(-1.0), "speed = -1.0: must be a finite number >= 0 (m/s)"),
]


@pytest.mark.parametrize("call,text", BAD, ids=[b[1][:40] for b in BAD])
def test_bad_geometry_is_refused_in_one_line(call, text):
    with pytest.raises(ArgumentError) as info:
        call()
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert text in message and "\n" not in message and len(message) < 300, message
