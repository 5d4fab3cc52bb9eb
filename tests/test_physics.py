"""Physics and numerics of the one-equation functions, each against an independent reference
(closed-form solution, finite differences, hand-computed values) with a stated tolerance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numba import njit

import flotilla
from flotilla.control.differentiator import levant
from flotilla.control.funnel import (funnel, funnel_gain, tracking_error, transformed_error,
                                     wrap_angle)
from flotilla.formation.potential import agent_repulsion, obstacle_repulsion, potential
from flotilla.formation.reference import slots
from flotilla.integrate import rk4
from flotilla.learning.rbf import features, grid_centres
from flotilla.simulate import initial_state, rk4_step
from flotilla.state import unpack
from flotilla.vehicles.auv3dof import (PAPER_DAMPING_LINEAR, PAPER_DAMPING_QUADRATIC, PAPER_MASS,
                                       coriolis, dynamics)

try:
    from scipy.linalg import expm
except ImportError:  # pragma: no cover - scipy is optional
    expm = None

MASS = np.array(PAPER_MASS)
D_LIN = np.array(PAPER_DAMPING_LINEAR)
D_QUAD = np.array(PAPER_DAMPING_QUADRATIC)
K_REP, R_SAFE = 4.0, 5.0


# ---------------------------------------------------------------------------
# Vehicle (eq. 41)
# ---------------------------------------------------------------------------

def test_coriolis_is_skew_symmetric():
    """C(nu) = -C(nu)^T exactly (its entries are +-m v, +-m u computed once each), so
    nu^T C(nu) nu = 0 up to the round-off of a 3-term sum (~1e-16 of |nu|^2 max(M))."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        nu = rng.normal(0.0, 3.0, 3)
        c = coriolis(nu, MASS)
        np.testing.assert_array_equal(c, -c.T)
        assert abs(nu @ c @ nu) <= 1e-13 * MASS.max() * (nu @ nu)
        # and it is the matrix of READING.md section 1
        u, v = nu[0], nu[1]
        ref = np.array([[0.0, 0.0, -215.0 * v], [0.0, 0.0, 215.0 * u],
                        [215.0 * v, -215.0 * u, 0.0]])
        np.testing.assert_array_equal(c, ref)


@njit
def _free_vehicle(t, x, p):
    """nu_dot of eq. 41 with mu = 0; p = (mass, d_lin, d_quad)."""
    return dynamics(x, np.zeros(3), p[0], p[1], p[2])


_free_step = rk4(_free_vehicle)


@njit
def _energy_path(nu0, dt, n_steps, p):
    out = np.empty(n_steps + 1)
    x = nu0.copy()
    out[0] = 0.5 * np.sum(p[0] * x * x)
    for k in range(n_steps):
        x = _free_step(k * dt, x, dt, p)
        out[k + 1] = 0.5 * np.sum(p[0] * x * x)
    return out


def test_kinetic_energy_is_dissipated_without_control():
    """With mu = 0: d/dt (nu^T M nu / 2) = -nu^T C nu - nu^T D nu = -nu^T D nu <= 0.

    RK4 at dt = 0.01 s: the energy drop per step, dt nu^T D nu >= dt d_min |nu|^2, dwarfs
    the local RK4 error O(dt^5), so the discrete energy must decrease at every step. Allowed
    slack per step: 1e-14 E_0 (round-off of the energy sum). Without damping the energy is
    a first integral (C skew; with m11 = m22, r is constant and (u, v) rotates at rate r):
    RK4 keeps it to its global error ~ n (r dt)^5 / 120, measured 1e-12 relative over
    1000 steps; allowed 1e-10.
    """
    rng = np.random.default_rng(1)
    p = (MASS, D_LIN, D_QUAD)
    for _ in range(10):
        nu0 = rng.normal(0.0, 2.0, 3)
        e = _energy_path(nu0, 0.01, 1000, p)
        assert np.all(np.diff(e) <= 1e-14 * e[0])
        assert e[-1] < 0.01 * e[0]  # and it is really dissipated
    zero = np.zeros(3)
    for _ in range(5):
        nu0 = rng.normal(0.0, 2.0, 3)
        e = _energy_path(nu0, 0.01, 1000, (MASS, zero, zero))
        np.testing.assert_allclose(e, e[0], rtol=1e-10)


# ---------------------------------------------------------------------------
# Integrator
# ---------------------------------------------------------------------------

@njit
def _spiral(t, x, p):
    """x' = A x, A = [[-a, w], [-w, -a]]: a decaying rotation; p = (a, w)."""
    a, w = p
    return np.array([-a * x[0] + w * x[1], -w * x[0] - a * x[1]])


@njit
def _riccati(t, x, p):
    """x' = -x^2 (exact: x0 / (1 + x0 t))."""
    return -x * x


_spiral_step = rk4(_spiral)
_riccati_step = rk4(_riccati)


def _integrate(step, x0, p, horizon, n):
    x = np.array(x0, float)
    dt = horizon / n
    for k in range(n):
        x = step(k * dt, x, dt, p)
    return x


def test_rk4_is_fourth_order():
    """Global error ~ C dt^4: halving dt divides it by 2^4 = 16. With errors between ~1e-3
    and ~1e-11 (far above round-off ~1e-15), the ratios must lie within 16 +- 1 (the O(dt^5)
    term shifts them by a few per cent at these steps; measured 15.8-16.4)."""
    a, w, horizon = 0.3, 2.0, 3.0
    x0 = np.array([1.0, 0.5])
    c, s = math.cos(w * horizon), math.sin(w * horizon)
    exact = math.exp(-a * horizon) * np.array([[c, s], [-s, c]]) @ x0
    errs = [np.linalg.norm(_integrate(_spiral_step, x0, (a, w), horizon, n) - exact)
            for n in (15, 30, 60, 120)]
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(15.0 < r < 17.0 for r in ratios), ratios

    x0 = np.array([1.0])
    exact = x0 / (1.0 + x0 * horizon)
    errs = [abs(_integrate(_riccati_step, x0, (0.0, 0.0), horizon, n) - exact)[0]
            for n in (30, 60, 120, 240)]
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(15.0 < r < 17.0 for r in ratios), ratios


# ---------------------------------------------------------------------------
# Virtual structure (eqs. 17, 42-44)
# ---------------------------------------------------------------------------

def _propagator_closed_form(c1, c2, t):
    """exp(A t), A = [[0, 1], [-c1, -c2]], for distinct real roots l1, l2 of
    s^2 + c2 s + c1 (overdamped: the paper's gains give c2^2 = 0.25 > 4 c1 = 0.2).
    Sylvester: exp(A t) = ((e1 - e2) A + (l1 e2 - l2 e1) I) / (l1 - l2)."""
    disc = math.sqrt(c2 * c2 - 4.0 * c1)
    l1, l2 = (-c2 + disc) / 2.0, (-c2 - disc) / 2.0
    e1, e2 = math.exp(l1 * t), math.exp(l2 * t)
    a = np.array([[0.0, 1.0], [-c1, -c2]])
    return ((e1 - e2) * a + (l1 * e2 - l2 * e1) * np.eye(2)) / (l1 - l2)


def _propagator(c1, c2, t):
    """exp(A t) for A = [[0, 1], [-c1, -c2]] (eq. 17: e'' + c2 e' + c1 e = 0)."""
    if expm is not None:
        return expm(np.array([[0.0, 1.0], [-c1, -c2]]) * t)
    return _propagator_closed_form(c1, c2, t)


@pytest.mark.skipif(expm is None, reason="scipy not installed")
def test_closed_form_propagator_matches_expm():
    """The fallback closed form and scipy's expm agree (1e-13: a few ulps of O(1) entries
    amplified by 1/(l1 - l2) ~ 4.5)."""
    for t in (0.0, 0.3, 5.0, 40.0):
        np.testing.assert_allclose(_propagator_closed_form(0.05, 0.5, t),
                                   expm(np.array([[0.0, 1.0], [-0.05, -0.5]]) * t),
                                   rtol=1e-13, atol=1e-13)


def test_vsp_subsystem_matches_closed_form():
    """No obstacles, VSPs > R_s apart: eq. 44 reduces to e'' = -c1 e - c2 e' for
    e = q - q_ri (p_ri constant), solved exactly by exp(A t). psi_d, integrated from its
    exact rate, must equal the continuous atan2(p_y, p_x) of that solution.

    Integrated with the closed loop's own compiled RK4 step (flotilla.simulate.rk4_step), so
    this checks the assembled planner: the VSP states depend on the VSP states only, the
    vehicles (started at their VSPs) ride along. Ten agents on the paper's offsets, with a
    rotated formation (psi_r = 0.3) and a slot velocity off the x axis.

    Tolerance: RK4's global error for eigenvalues |l| <= 0.37 1/s at dt = 0.01 s is about
    T |l|^5 dt^4 / 120 |z0| ~ 1e-13 over T = 20 s; round-off over 2000 steps on ~200 m
    positions adds up to ~1e-11 (measured: 6e-13 m, 5e-14 m/s). Allowed: 1e-9 (m, m/s, rad).
    """
    sc = flotilla.load_scenario("paper")
    p0, _ = sc.params()
    p = p0._replace(obstacles=np.zeros((0, 3)), ref_heading=0.3,
                    ref_velocity=np.array([0.9, 0.4]))
    n, n_rbf = p.offsets.shape[0], p.rbf_centres.shape[0]
    rng = np.random.default_rng(2)
    q_slot0, p_slot = slots(0.0, p.ref_position, p.ref_velocity, p.ref_heading, p.offsets)
    e0 = rng.uniform(-3.0, 3.0, (n, 2))
    de0 = rng.uniform(-0.3, 0.3, (n, 2))
    q0, v0 = q_slot0 + e0, p_slot + de0
    pose0 = np.column_stack([q0, np.arctan2(v0[:, 1], v0[:, 0])])
    x = initial_state(p, pose0, np.zeros((n, 3)), q0, v0)

    dt, n_steps, every = 0.01, 2000, 100
    # Dense exact headings for the unwrap: Phi(k dt) = Phi(dt)^k (2000 products of 2x2
    # matrices, round-off ~1e-13); the comparisons below use exp(A t) itself.
    step_phi = _propagator(p.c1, p.c2, dt)
    phi_k = np.eye(2)
    psi_exact_path = []
    for k in range(n_steps + 1):
        t = k * dt
        v_dense = p_slot + phi_k[1, 0] * e0 + phi_k[1, 1] * de0
        psi_exact_path.append(np.arctan2(v_dense[:, 1], v_dense[:, 0]))
        phi_k = phi_k @ step_phi
        if k % every == 0:
            phi = _propagator(p.c1, p.c2, t)  # closed form at t
            e = phi[0, 0] * e0 + phi[0, 1] * de0
            de = phi[1, 0] * e0 + phi[1, 1] * de0
            q_slot, _ = slots(t, p.ref_position, p.ref_velocity, p.ref_heading, p.offsets)
            q_ex, v_ex = q_slot + e, p_slot + de
            d = np.linalg.norm(q_ex[:, None] - q_ex[None], axis=-1) + np.eye(n) * 1e9
            assert d.min() > 2.0 * p.r_safe  # precondition: agent repulsion stays off
            assert np.linalg.norm(v_ex, axis=1).min() > 0.3  # psi_d well defined
            psi_ex = np.unwrap(np.array(psi_exact_path), axis=0)[-1]
            s = unpack(x, n, n_rbf)
            np.testing.assert_allclose(s.vsp_position, q_ex, rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.vsp_velocity, v_ex, rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.psi_d, psi_ex, rtol=0, atol=1e-9)
        if k < n_steps:
            x = rk4_step(t, x, dt, p)
    # the VSPs did converge to their slots (the test is not trivial)
    assert np.abs(e).max() < 0.15 * np.abs(e0).max()


# ---------------------------------------------------------------------------
# Potential fields (eqs. 13, 45-47) and the saddle remedy
# ---------------------------------------------------------------------------

def _grad(fun, q, h=1e-6):
    g = np.zeros(2)
    for c in range(2):
        e = np.zeros(2)
        e[c] = h
        g[c] = (fun(q + e) - fun(q - e)) / (2.0 * h)
    return g


# Central differences, h = 1e-6 m: truncation h^2 |phi'''|/6 <= 1e-12 * 3k/X^4 and round-off
# eps |phi| / h ~ 1e-16 * 4 / 1e-6 ~ 1e-9 for the distances used (X >= 0.5 m, so |phi| <= 4).
# Allowed: 1e-6 relative + 1e-7 absolute (m/s^2). Points stay >= 0.5 m from X = R_s, where
# the force has a kink, so no difference stencil straddles it.
FD_RTOL, FD_ATOL = 1e-6, 1e-7


def test_agent_repulsion_is_minus_gradient():
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.empty((6, 2))
        q[0] = rng.uniform(-1, 1, 2)
        for i in range(1, 6):  # a chain: each VSP 1..4.5 m from a previous one
            q[i] = q[rng.integers(i)] + rng.uniform(1.0, 4.5) * np.array(
                [math.cos(a := rng.uniform(0, 2 * math.pi)), math.sin(a)])
        d = np.linalg.norm(q[:, None] - q[None], axis=-1)
        if np.any((np.abs(d - R_SAFE) < 0.01) | ((d < 0.5) & (d > 0))):
            continue
        force = agent_repulsion(q, K_REP, R_SAFE)
        assert np.any(force != 0.0)
        for i in range(6):
            def v_i(qi, i=i):
                return sum(potential(float(np.linalg.norm(q[j] - qi)), K_REP, R_SAFE)
                           for j in range(6) if j != i)
            np.testing.assert_allclose(force[i], -_grad(v_i, q[i]), rtol=FD_RTOL, atol=FD_ATOL)


def test_potential_values():
    """phi(X) = (k/2)(1/X - 1/R_s) on (0, R_s], 0 elsewhere (eq. 13)."""
    assert potential(1.0, 4.0, 5.0) == pytest.approx(2.0 * (1.0 - 0.2), rel=1e-15)
    assert potential(5.0, 4.0, 5.0) == 0.0
    assert potential(5.0001, 4.0, 5.0) == 0.0
    assert potential(0.0, 4.0, 5.0) == 0.0
    assert potential(-1.0, 4.0, 5.0) == 0.0


OBSTACLES = np.array([[500.0, 150.0, 40.0], [300.0, 100.0, 20.0], [300.0, 200.0, 10.0]])


def _obstacle_potential(qi):
    """sum_k phi(|q_ik - q_i|) with q_ik the projection onto the boundary (eq. 47)."""
    total = 0.0
    for ox, oy, radius in OBSTACLES:
        centre = np.array([ox, oy])
        q_ik = centre + radius * (qi - centre) / np.linalg.norm(qi - centre)
        total += potential(float(np.linalg.norm(q_ik - qi)), K_REP, R_SAFE)
    return total


def _points_near_obstacles(rng, n, band=(0.5, 4.5)):
    q = np.empty((n, 2))
    for i in range(n):
        ox, oy, radius = OBSTACLES[rng.integers(len(OBSTACLES))]
        a = rng.uniform(0, 2 * math.pi)
        q[i] = [ox, oy] + (radius + rng.uniform(*band)) * np.array([math.cos(a), math.sin(a)])
    return q


def _repulsion(q, attraction, remedy, gain=1.0, angle=0.2, q_slot=None, p_slot=None):
    n = q.shape[0]
    q_slot = np.tile([700.0, 150.0], (n, 1)) if q_slot is None else q_slot
    p_slot = np.tile([1.0, 0.0], (n, 1)) if p_slot is None else p_slot
    return obstacle_repulsion(q, q_slot, p_slot, attraction, OBSTACLES, K_REP, R_SAFE, remedy,
                              gain, angle)


def test_obstacle_repulsion_is_minus_gradient():
    rng = np.random.default_rng(4)
    q = np.vstack([_points_near_obstacles(rng, 20), [[400.0, 150.0], [300.0, 130.0]]])
    force = _repulsion(q, rng.normal(size=q.shape), 0)
    for i in range(q.shape[0]):
        np.testing.assert_allclose(force[i], -_grad(_obstacle_potential, q[i]),
                                   rtol=FD_RTOL, atol=FD_ATOL)
    np.testing.assert_array_equal(force[-2:], 0.0)  # beyond R_s: no force at all
    assert np.all(np.linalg.norm(force[:-2], axis=1) > 0.0)


def _rotate(v, angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _ramp(c, angle):
    """The remedy's weight ramp (formation.potential docstring)."""
    return min(max((c - math.cos(angle)) / (1.0 - math.cos(angle)), 0.0), 1.0)


def test_saddle_remedy_is_off_outside_the_cone():
    """Remedy 1 == remedy 0 bit for bit wherever w = 0: the attraction more than
    saddle_angle away from -n_ik, or the VSP off the upstream face (n_ik more than
    saddle_angle away from -u, u the slot's direction of motion), or beyond R_s."""
    rng = np.random.default_rng(5)
    angle = 0.2
    q = np.vstack([_points_near_obstacles(rng, 60), _points_near_obstacles(rng, 10, (5.5, 20))])
    p_slot = rng.normal(0.0, 1.0, q.shape)
    att = np.empty_like(q)
    for i in range(q.shape[0]):
        dist = np.linalg.norm(q[i] - OBSTACLES[:, :2], axis=1) - OBSTACLES[:, 2]
        k = int(np.argmin(dist))
        n_hat = (q[i] - OBSTACLES[k, :2]) / np.linalg.norm(q[i] - OBSTACLES[k, :2])
        u = p_slot[i] / np.linalg.norm(p_slot[i])
        if i % 2 == 0:  # attraction outside the cone, VSP anywhere (also on the face)
            if i % 4 == 0:
                u = -n_hat
                p_slot[i] = rng.uniform(0.5, 2.0) * u
            beta = rng.choice([-1.0, 1.0]) * rng.uniform(angle * 1.01, math.pi)
        else:  # pulled straight at the centre, but off the upstream face
            off = rng.choice([-1.0, 1.0]) * rng.uniform(angle * 1.01, math.pi)
            p_slot[i] = rng.uniform(0.5, 2.0) * _rotate(-n_hat, off)
            beta = 0.0
        att[i] = rng.uniform(0.1, 3.0) * _rotate(-n_hat, beta)
    q_slot = q + rng.normal(0.0, 30.0, q.shape)
    a = _repulsion(q, att, 0, 1.0, angle, q_slot, p_slot)
    b = _repulsion(q, att, 1, 1.0, angle, q_slot, p_slot)
    np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(np.any(a != 0.0, axis=1)) == 60  # the repulsion did act
    # downstream face of O1 with the attraction along the flow: the paper's geometry
    q2 = np.array([[543.0, 150.0]])
    att2 = np.array([[0.5, 0.0]])
    np.testing.assert_array_equal(_repulsion(q2, att2, 0), _repulsion(q2, att2, 1))


@pytest.mark.parametrize("slot_y,vsp_y,side", [(151.0, 150.0, 1.0), (149.0, 150.0, -1.0),
                                               (150.0, 150.5, 1.0), (150.0, 149.5, -1.0),
                                               (150.0, 150.0, 1.0), (165.0, 147.0, 1.0)])
def test_saddle_remedy_on_the_saddle(slot_y, vsp_y, side):
    """VSP on O1's upstream face, slot moving along +x, attraction exactly -n (the saddle) or
    tilted by beta inside the cone: the remedy adds saddle_gain * w * |s_radial| along the
    tangent, w = ramp(-(a.n)/|a|) ramp(-(u.n)) (1 on the exact saddle), turning to the side
    of the centre line where the slot lies (slot on the line: the VSP's side; both on it:
    the left, +90 deg, side). Tolerance: a handful of ulps in the norms and dot products,
    1e-12 relative (the ramp's 1/(1 - cos(angle)) ~ 32 amplifies ulps in the cosines).
    """
    gain, angle = 0.7, 0.25
    centre, radius = OBSTACLES[0, :2], OBSTACLES[0, 2]
    q = np.array([[457.0, vsp_y]])
    rel = q[0] - centre
    rho = np.linalg.norm(rel)
    n_hat = rel / rho
    d = rho - radius
    radial = 0.5 * K_REP / d ** 2
    q_slot = np.array([[620.0, slot_y]])
    p_slot = np.array([[1.0, 0.0]])
    face = _ramp(-n_hat[0] * 1.0, angle)  # -(u . n) with u = [1, 0]
    assert (face == 1.0) == (vsp_y == 150.0) and face > 0.9
    for beta in (0.0, 0.1, -0.2, 0.24):
        att = (1.3 * _rotate(-n_hat, beta))[None]
        s0 = _repulsion(q, att, 0, gain, angle, q_slot, p_slot)
        s1 = _repulsion(q, att, 1, gain, angle, q_slot, p_slot)
        np.testing.assert_allclose(s0[0], radial * n_hat, rtol=1e-12)
        extra = s1[0] - s0[0]
        w = (1.0 if beta == 0.0 else _ramp(math.cos(beta), angle)) * face
        assert 0.0 < w <= 1.0
        assert abs(extra @ n_hat) <= 1e-12 * np.linalg.norm(extra)  # tangential
        np.testing.assert_allclose(np.linalg.norm(extra), gain * w * radial, rtol=1e-12)
        # t_hat = +-perp(n), oriented to the chosen side of the centre line
        tangent = np.array([-n_hat[1], n_hat[0]])
        tangent *= math.copysign(1.0, tangent[1] * side)
        np.testing.assert_allclose(extra, gain * w * radial * tangent, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------------
# Levant differentiator (eq. 51)
# ---------------------------------------------------------------------------

@njit
def _signal(t):
    return np.array([math.sin(t), 2.0 * math.cos(0.5 * t), 0.3 * math.sin(2.0 * t)])


@njit
def _signal_dot(t):
    return np.array([math.cos(t), -math.sin(0.5 * t), 0.6 * math.cos(2.0 * t)])


@njit
def _levant_rhs(t, x, p):
    _, nu_e_dot, nu_g_dot = levant(x[:3], x[3:], _signal(t), p[0], p[1])
    out = np.empty(6)
    out[:3] = nu_e_dot
    out[3:] = nu_g_dot
    return out


_levant_step = rk4(_levant_rhs)


@njit
def _levant_errors(dt, n_steps, p):
    x = np.zeros(6)
    err = np.empty((n_steps, 3))
    for k in range(n_steps):
        t = k * dt
        nu_f, _, _ = levant(x[:3], x[3:], _signal(t), p[0], p[1])
        err[k] = nu_f - _signal_dot(t)
        x = _levant_step(t, x, dt, p)
    return err


def test_levant_tracks_the_derivative():
    """nu_c = [sin t, 2 cos(t/2), 0.3 sin 2t] from nu_e = nu_g = 0, paper gains ka = 100,
    kb = 1e-4, RK4 with dt = 1e-3 s (halving dt changes nothing at the 1e-6 level).

    Expected accuracy: this first-order differentiator tracks with a lag d = nu_e - nu_c of
    size (|c'|/ka)^(2/3) and its error is d'; the quasi-steady lag breaks down where c'
    changes sign, over a time tau ~ |c''|^(-1/4) ka^(-1/2), which caps the error at about
    |c''|^(3/4) / sqrt(ka): 0.10, 0.06, 0.11 for the three channels (measured 0.11, 0.065,
    0.125). Allowed after a 1 s transient: 1.5 |c''|^(3/4)/sqrt(ka) peak, and 0.6 of that
    for the RMS (measured 0.34-0.47 of it).
    """
    ka, kb, dt = 100.0, 1e-4, 1e-3
    err = _levant_errors(dt, 12_000, (ka, kb))
    t = np.arange(12_000) * dt
    c_ddot = np.array([1.0, 0.5, 1.2])
    bound = c_ddot ** 0.75 / math.sqrt(ka)
    late = err[t >= 1.0]
    assert np.all(np.abs(late).max(axis=0) < 1.5 * bound), np.abs(late).max(axis=0) / bound
    rms = np.sqrt(np.mean(late ** 2, axis=0))
    assert np.all(rms < 0.6 * bound), rms / bound
    # the transient was real: the initial error is |c'(0)| = 1 in channel 0
    assert abs(err[0, 0]) > 0.9


# ---------------------------------------------------------------------------
# Funnel and error transformation (eqs. 18-22, 48)
# ---------------------------------------------------------------------------

def test_funnel_hand_values():
    m, m_dot = funnel(0.0, 10.0, 0.07, 1.0)
    assert m == 11.0 and m_dot == pytest.approx(-0.7, rel=1e-15)
    m, m_dot = funnel(10.0, 10.0, 0.07, 1.0)
    assert m == pytest.approx(10.0 * math.exp(-0.7) + 1.0, rel=1e-15)
    assert m_dot == pytest.approx(-0.7 * math.exp(-0.7), rel=1e-15)
    m, m_dot = funnel(1e4, 10.0, 0.07, 1.0)
    assert m == 1.0 and m_dot == pytest.approx(0.0, abs=1e-300)


def test_transformed_error_and_gain_hand_values():
    e1 = np.array([5.5, -5.5, 0.0])
    z1 = transformed_error(e1, 11.0)
    atanh_half = 0.5 * math.log(3.0)  # atanh(1/2) = 0.549306...
    np.testing.assert_allclose(z1, [atanh_half, -atanh_half, 0.0], rtol=1e-15, atol=0.0)
    h = funnel_gain(e1, 11.0)
    np.testing.assert_allclose(h, [11.0 / 90.75, 11.0 / 90.75, 1.0 / 11.0], rtol=1e-15)
    assert h[0] == pytest.approx(4.0 / 33.0, rel=1e-15)
    # h is dz1/de1 = (1/m) / (1 - (e1/m)^2) = m/(m^2 - e1^2); central difference, 1e-8
    de = 1e-6
    dz = (transformed_error(e1 + de, 11.0) - transformed_error(e1 - de, 11.0)) / (2 * de)
    np.testing.assert_allclose(dz, h, rtol=1e-8)
    # outside the funnel z1 is not finite
    assert not np.isfinite(transformed_error(np.array([11.0, -12.0, 0.0]), 11.0)[:2]).any()


def test_wrap_angle_hand_values():
    pi = math.pi
    cases = [(0.0, 0.0), (pi, pi), (-pi, pi), (3 * pi / 2, -pi / 2), (-3 * pi / 2, pi / 2),
             (2 * pi + 0.1, 0.1), (-7.0, -7.0 + 2 * pi), (13.0, 13.0 - 4 * pi), (1.0, 1.0)]
    for x, want in cases:
        assert wrap_angle(x) == pytest.approx(want, abs=4e-15), x
    xs = np.linspace(-30.0, 30.0, 2001)
    w = wrap_angle(xs)
    assert np.all((w > -pi) & (w <= pi))
    np.testing.assert_allclose(np.cos(w), np.cos(xs), atol=1e-13)
    np.testing.assert_allclose(np.sin(w), np.sin(xs), atol=1e-13)


def test_tracking_error_wraps_heading_only():
    eta = np.array([10.0, 5.0, 3.0])
    eta_d = np.array([9.0, 7.0, -3.0])
    e = tracking_error(eta, eta_d)
    np.testing.assert_allclose(e, [1.0, -2.0, 6.0 - 2 * math.pi], rtol=1e-15)
    np.testing.assert_array_equal(eta, [10.0, 5.0, 3.0])  # inputs untouched
    np.testing.assert_array_equal(eta_d, [9.0, 7.0, -3.0])


# ---------------------------------------------------------------------------
# RBF network (eq. 7)
# ---------------------------------------------------------------------------

def test_grid_centres_order():
    """u-major order: node (iu, iv, ir) has index (iu*nv + iv)*nr + ir; one node per axis
    sits at the middle of its range."""
    counts = (3, 2, 4)
    ranges = ((-2.0, 8.0), (-1.0, 1.0), (0.0, 3.0))
    c = grid_centres(counts, ranges)
    assert c.shape == (24, 3) and c.dtype == np.float64
    for iu, iv, ir in itertools.product(range(3), range(2), range(4)):
        want = [-2.0 + 5.0 * iu, -1.0 + 2.0 * iv, 1.0 * ir]
        np.testing.assert_allclose(c[(iu * 2 + iv) * 4 + ir], want, rtol=0, atol=1e-15)
    c1 = grid_centres((2, 1, 1), ((0.0, 1.0), (-1.0, 3.0), (2.0, 2.5)))
    np.testing.assert_array_equal(c1, [[0.0, 1.0, 2.25], [1.0, 1.0, 2.25]])
    # the paper grid: 7 x 7 x 3 = 147 nodes
    assert grid_centres((7, 7, 3), ((-2, 8), (-1, 1), (-1, 1))).shape == (147, 3)


def test_features_formula():
    """phi_j(nu) = exp(-|nu - c_j|^2 / (2 J)) / sqrt(2 pi J), against a scalar loop (1e-14
    relative: a 3-term sum and one exp, a few ulps; the exponent is <= ~40 here, so exp's
    relative error is ~1e-16 times the exponent)."""
    rng = np.random.default_rng(6)
    c = grid_centres((7, 7, 3), ((-2.0, 8.0), (-1.0, 1.0), (-1.0, 1.0)))
    for width in (1.0, 0.3, 2.5):
        for _ in range(5):
            nu = rng.uniform([-3, -2, -2], [9, 2, 2])
            phi = features(nu, c, width)
            ref = [math.exp(-sum((nu[k] - cj[k]) ** 2 for k in range(3)) / (2.0 * width))
                   / math.sqrt(2.0 * math.pi * width) for cj in c]
            np.testing.assert_allclose(phi, ref, rtol=1e-13, atol=0.0)
    # the peak value at a centre
    assert features(c[10].copy(), c, 1.0)[10] == pytest.approx(1.0 / math.sqrt(2 * math.pi),
                                                               rel=1e-15)
