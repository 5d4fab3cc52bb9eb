"""Physics and numerics of the equation functions, each against an independent reference
(closed-form solution, finite differences, hand-computed values) with a stated tolerance.

The equation functions are compiled structure-of-arrays kernels: arrays (axis, agent), agents
contiguous, writing into output arrays passed in. The tests call them from Python with
arrays they allocate, or drive them from small compiled loops (RK4 from
:mod:`flotilla.integrate`, stage by stage, as the engine does)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numba import njit

import flotilla
from flotilla.control.backstepping import control_law, virtual_control
from flotilla.control.differentiator import levant
from flotilla.control.funnel import funnel, tracking_error, transformed_error
from flotilla.engine.layout import prepare, unpack
from flotilla.engine.loop import initial_state
from flotilla.engine.loop import advance_at, evaluate_at, kernels_for
from flotilla.engine.step import new_work
from flotilla.formation.potential import agent_repulsion, obstacle_repulsion, potential
from flotilla.formation.reference import reference_point, slot_offsets
from flotilla.integrate import RK4_NODES, rk4_combine, rk4_stage
from flotilla.learning.rbf import (axis_gaussians, features, grid_axes, grid_centres,
                                   tensor_features)
from flotilla.vehicles.auv3dof import (PAPER_DAMPING_LINEAR, PAPER_DAMPING_QUADRATIC, PAPER_MASS,
                                       dynamics, kinematics, uncertainty)
from flotilla.vmath import wrap_angle

try:
    from scipy.linalg import expm
except ImportError:  # pragma: no cover - scipy is optional
    expm = None

MASS = np.array(PAPER_MASS)
D_LIN = np.array(PAPER_DAMPING_LINEAR)
D_QUAD = np.array(PAPER_DAMPING_QUADRATIC)
K_REP, R_SAFE = 4.0, 5.0
#: The compile options of the compiled core (flotilla.vmath.jit): with NumPy's error model a
#: division by zero gives inf/NaN, as in the engine, instead of raising. No cache=True: the
#: cache does not notice changes in the src functions these helpers call.
cjit = njit(error_model="numpy")


# ---------------------------------------------------------------------------
# Vehicle (eq. 41)
# ---------------------------------------------------------------------------

def _coriolis(nu):
    """C(nu) of READING.md section 1 (m11 = m22 = 215 kg)."""
    u, v = nu[0], nu[1]
    return np.array([[0.0, 0.0, -215.0 * v], [0.0, 0.0, 215.0 * u],
                     [215.0 * v, -215.0 * u, 0.0]])


def _f(nu, d_lin=D_LIN, d_quad=D_QUAD):
    """f(nu) (3, N) of the compiled model for the velocities nu (3, N)."""
    f = np.empty_like(nu)
    cols = lambda a: np.ascontiguousarray(np.repeat(np.asarray(a, float)[:, None],  # noqa: E731
                                                    nu.shape[1], axis=1))  # (3, N) per agent
    uncertainty(nu, cols(MASS), cols(d_lin), cols(d_quad), cols(1.0 / MASS), f)
    return f


def test_coriolis_does_no_work():
    """The Coriolis part of f is M^-1 (-C(nu) nu) with C the skew matrix of READING.md, so its
    power nu^T M f_C = -nu^T C nu vanishes; with damping nu^T M f = -nu^T D(nu) nu < 0.

    Checked on 50 agents at once (lanes). Round-off: each f_a carries about four roundings
    (products, sum, the factor 1/m) on terms of size m |nu|^2, and multiplying back by M one
    more, so M f - (-C nu - D nu) is within ~1e-15 of m_max |nu|^2 (d_max |nu|^2 for the
    damping terms); the power sums three such terms times |nu|. Allowed: 1e-14 relative to
    those scales (~45 u); measured 5e-17 (M f), 3e-17 (power of C) and 3e-16 relative (the
    power balance with damping).
    """
    rng = np.random.default_rng(0)
    nu = rng.normal(0.0, 3.0, (3, 50))
    zero = np.zeros(3)
    f_c = _f(nu, zero, zero)
    f = _f(nu)
    # lanes are independent: one agent at a time gives the same bits
    for i in (0, 17, 49):
        np.testing.assert_array_equal(_f(nu[:, i:i + 1].copy()), f[:, i:i + 1])
    for i in range(nu.shape[1]):
        n_i = nu[:, i]
        scale = n_i @ n_i
        c_nu = _coriolis(n_i) @ n_i
        d_nu = (D_LIN + D_QUAD * np.abs(n_i)) * n_i
        np.testing.assert_allclose(MASS * f_c[:, i], -c_nu, rtol=0,
                                   atol=1e-14 * MASS.max() * scale)
        np.testing.assert_allclose(MASS * f[:, i], -c_nu - d_nu, rtol=0,
                                   atol=1e-14 * (MASS.max() + np.abs(d_nu).max()) * scale)
        power_c = n_i @ (MASS * f_c[:, i])
        assert abs(power_c) <= 1e-14 * MASS.max() * scale ** 1.5
        power = n_i @ (MASS * f[:, i])
        dissipation = n_i @ d_nu
        assert dissipation > 0.0
        assert power == pytest.approx(-dissipation, rel=1e-14,
                                      abs=1e-14 * MASS.max() * scale ** 1.5)


def test_kinematics_and_dynamics_assembly():
    """eta_dot = R(psi) nu (eq. 41) for 20 agents: against NumPy's product with the rotation
    matrix (a 2-term sum of products, each side <= 2 u |nu| from exact; allowed 4 eps |nu| =
    8 u |nu|, measured 0.15 of it); the rotation preserves |(u, v)| (cos^2 + sin^2 = 1 to a
    few u from libm, plus the roundings: allowed 8 eps relative, measured 0.2 of it) and
    passes r through exactly. nu_dot = f + M^-1 mu is the plain sum, bit for bit."""
    rng = np.random.default_rng(10)
    n = 20
    nu = rng.normal(0.0, 2.0, (3, n))
    psi = rng.uniform(-7.0, 7.0, n)
    pose_dot = np.empty((3, n))
    kinematics(nu, np.cos(psi), np.sin(psi), pose_dot)
    eps = np.finfo(float).eps
    for i in range(n):
        c, s = math.cos(psi[i]), math.sin(psi[i])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(pose_dot[:, i], rot @ nu[:, i], rtol=0,
                                   atol=4 * eps * np.abs(nu[:, i]).max())
    np.testing.assert_allclose(np.hypot(pose_dot[0], pose_dot[1]), np.hypot(nu[0], nu[1]),
                               rtol=8 * eps)
    np.testing.assert_array_equal(pose_dot[2], nu[2])
    f, acc, nu_dot = rng.normal(size=(3, 3, n))
    dynamics(f, acc, nu_dot)
    np.testing.assert_array_equal(nu_dot, f + acc)


@cjit
def _energy_path(nu0, dt, n_steps, mass, d_lin, d_quad):
    """Kinetic energy nu^T M nu / 2 (n_steps + 1, N) of nu_dot = f(nu) (mu = 0), integrated
    with the RK4 stages of flotilla.integrate from nu0 (3, N)."""
    n = nu0.shape[1]
    m_c = np.empty((3, n))  # the model's per-agent (3, N) parameters: every agent the same
    dl_c = np.empty((3, n))
    dq_c = np.empty((3, n))
    for a in range(3):
        for i in range(n):
            m_c[a, i] = mass[a]
            dl_c[a, i] = d_lin[a]
            dq_c[a, i] = d_quad[a]
    inv_mass = 1.0 / m_c
    zero = np.zeros((3, n))
    y = nu0.copy()
    ys = np.empty_like(y)
    k = np.empty((4, 3, n))
    f = np.empty((3, n))
    out = np.empty((n_steps + 1, n))
    for step in range(n_steps + 1):
        for i in range(n):
            out[step, i] = 0.5 * (mass[0] * y[0, i] ** 2 + mass[1] * y[1, i] ** 2
                                  + mass[2] * y[2, i] ** 2)
        if step == n_steps:
            break
        for s in range(4):
            if s > 0:
                rk4_stage(y, k[s - 1], RK4_NODES[s] * dt, ys)
            uncertainty(y if s == 0 else ys, m_c, dl_c, dq_c, inv_mass, f)
            dynamics(f, zero, k[s])
        rk4_combine(y, k, dt, y)
    return out


def test_kinetic_energy_is_dissipated_without_control():
    """With mu = 0: d/dt (nu^T M nu / 2) = -nu^T C nu - nu^T D nu = -nu^T D nu <= 0.

    RK4 at dt = 0.01 s (10 vehicles as 10 lanes): the energy drop per step,
    dt nu^T D nu >= dt d_min |nu|^2, dwarfs the local RK4 error O(dt^5), so the discrete
    energy must decrease at every step. Allowed slack per step: 1e-14 E_0 (round-off of the
    energy sum). Without damping the energy is a first integral (C skew; with m11 = m22, r is
    constant and (u, v) rotates at rate r), which RK4 does not keep exactly: its stability
    polynomial shrinks the rotating part by |R(i r dt)|^2 = 1 - (r dt)^6/72 + ... per step
    (2.7e-9 relative over 1000 steps at r = 2.4 rad/s). The computed energy must follow that
    prediction to 1e-12 relative (round-off of 1000 steps, a few u each: measured 2.2e-13).
    """
    rng = np.random.default_rng(1)
    nu0 = rng.normal(0.0, 2.0, (3, 10))
    e = _energy_path(nu0, 0.01, 1000, MASS, D_LIN, D_QUAD)
    assert np.all(np.diff(e, axis=0) <= 1e-14 * e[0])
    assert np.all(e[-1] < 0.01 * e[0])  # and it is really dissipated
    zero = np.zeros(3)
    nu0 = rng.normal(0.0, 2.0, (3, 5))
    e = _energy_path(nu0, 0.01, 1000, MASS, zero, zero)
    # undamped: r is constant and (u, v) turns at rate r, so RK4 multiplies the (u, v) energy
    # by |R(i r dt)|^2 = (1 - z^2/2 + z^4/24)^2 + (z - z^3/6)^2 = 1 - z^6/72 + z^8/576 per
    # step, z = r dt (R the RK4 stability polynomial), and keeps the r energy.
    z = nu0[2] * 0.01
    gain = (1.0 - z ** 2 / 2 + z ** 4 / 24) ** 2 + (z - z ** 3 / 6) ** 2
    e_uv = 0.5 * MASS[0] * (nu0[0] ** 2 + nu0[1] ** 2)
    e_r = 0.5 * MASS[2] * nu0[2] ** 2
    want = e_r + e_uv * gain ** np.arange(1001)[:, None]
    np.testing.assert_allclose(e, want, rtol=1e-12)
    assert np.abs(e[-1] / e[0] - 1.0).max() > 1e-10  # the RK4 drift is resolved, not hidden


# ---------------------------------------------------------------------------
# Integrator
# ---------------------------------------------------------------------------

def _spiral(t, y):
    """x' = A x, A = [[-a, w], [-w, -a]]: a decaying rotation (a = 0.3, w = 2)."""
    return np.array([-0.3 * y[0] + 2.0 * y[1], -2.0 * y[0] - 0.3 * y[1]])


def _riccati(t, y):
    """x' = -x^2 (exact: x0 / (1 + x0 t))."""
    return -y * y


def _forced(t, y):
    """x' = cos(t) x (exact: x0 exp(sin t)): non-autonomous, so the stage times
    t + c_s h (RK4_NODES) matter."""
    return math.cos(t) * y


def _integrate(rhs, x0, horizon, n):
    """n RK4 steps of y' = rhs(t, y) composed from rk4_stage / rk4_combine as the engine does
    (state (R, 1): R rows, one lane)."""
    y = np.array(x0, float).reshape(-1, 1)
    h = horizon / n
    k = np.empty((4,) + y.shape)
    ys = np.empty_like(y)
    for step in range(n):
        t = step * h
        for s in range(4):
            if s > 0:
                rk4_stage(y, k[s - 1], RK4_NODES[s] * h, ys)
            k[s] = rhs(t + RK4_NODES[s] * h, y if s == 0 else ys)
        rk4_combine(y, k, h, y)
    return y[:, 0]


def test_rk4_is_fourth_order():
    """Global error ~ C dt^4: halving dt divides it by 2^4 = 16. With errors between ~1e-3
    and ~1e-11 (far above round-off ~1e-15), the ratios must lie within 16 +- 1 (the O(dt^5)
    term shifts them by a few per cent at these steps; measured 15.8-16.4; the forced problem
    has a larger dt^5 term and needs 120-960 steps for that: measured 16.1-16.5). A wrong
    weight or node in the tableau drops the order (ratios 2-8)."""
    horizon = 3.0
    x0 = np.array([1.0, 0.5])
    c, s = math.cos(2.0 * horizon), math.sin(2.0 * horizon)
    exact = math.exp(-0.3 * horizon) * np.array([[c, s], [-s, c]]) @ x0
    errs = [np.linalg.norm(_integrate(_spiral, x0, horizon, n) - exact)
            for n in (15, 30, 60, 120)]
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(15.0 < r < 17.0 for r in ratios), ratios

    for rhs, exact, ns in ((_riccati, 1.0 / (1.0 + horizon), (30, 60, 120, 240)),
                           (_forced, math.exp(math.sin(horizon)), (120, 240, 480, 960))):
        errs = [abs(_integrate(rhs, [1.0], horizon, n)[0] - exact) for n in ns]
        ratios = [errs[i] / errs[i + 1] for i in range(3)]
        assert all(15.0 < r < 17.0 for r in ratios), (rhs.__name__, ratios)


def test_rk4_tableau_and_in_place_combine():
    """RK4_NODES is the classic c = (0, 1/2, 1/2, 1); rk4_stage is y + (c_s h) K elementwise,
    and rk4_combine into y itself (as the engine calls it) gives the same bits as into a fresh
    array (each element reads y before writing it)."""
    assert RK4_NODES == (0.0, 0.5, 0.5, 1.0)
    rng = np.random.default_rng(11)
    y = rng.normal(size=(5, 7))
    k = rng.normal(size=(4, 5, 7))
    out = np.empty_like(y)
    rk4_stage(y, k[1], 0.05, out)
    np.testing.assert_array_equal(out, y + 0.05 * k[1])
    rk4_combine(y, k, 0.1, out)
    want = y + (0.1 / 6.0) * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
    np.testing.assert_allclose(out, want, rtol=0, atol=4e-16 * np.abs(want).max())
    y2 = y.copy()
    rk4_combine(y2, k, 0.1, y2)
    np.testing.assert_array_equal(y2, out)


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


def _slots(t, p):
    """Slot positions q_ri (N, 2) and velocities p_ri (N, 2) at t (eq. 42)."""
    qx, qy, px, py = reference_point(t, p.ref_position, p.ref_velocity)
    off = slot_offsets(np.ascontiguousarray(p.offsets, dtype=float), p.ref_heading)
    n = off.shape[1]
    return np.array([qx, qy]) + off.T, np.tile([px, py], (n, 1))


def test_slot_offsets_rotate_the_formation():
    """R2(psi_r) l_i: distances between slots and to the TRP are those of the offsets; at
    psi_r = pi/2 the rotation is [x, y] -> [-y, x] (to the ulp of cos(pi/2) ~ 6e-17 * |l|)."""
    offsets = np.array([[30.0, 0.0], [10.0, -20.0], [-10.0, 40.0]])
    r = slot_offsets(offsets, 0.7)
    assert r.shape == (2, 3)
    np.testing.assert_allclose(np.linalg.norm(r, axis=0), np.linalg.norm(offsets, axis=1),
                               rtol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(r[:, 0] - r[:, 1]),
                               np.linalg.norm(offsets[0] - offsets[1]), rtol=1e-15)
    np.testing.assert_allclose(slot_offsets(offsets, math.pi / 2).T,
                               np.column_stack([-offsets[:, 1], offsets[:, 0]]),
                               rtol=0, atol=1e-14)
    qx, qy, px, py = reference_point(2.5, np.array([200.0, 150.0]), np.array([1.0, -0.5]))
    assert (qx, qy, px, py) == (202.5, 148.75, 1.0, -0.5)


def test_vsp_subsystem_matches_closed_form():
    """No obstacles, VSPs > R_s apart: eq. 44 reduces to e'' = -c1 e - c2 e' for
    e = q - q_ri (p_ri constant), solved exactly by exp(A t). psi_d, integrated from its
    exact rate, must equal the continuous atan2(p_y, p_x) of that solution.

    Integrated with the engine's own compiled RK4 step (flotilla.engine.step: evaluate, then
    advance), so this checks the assembled planner: the VSP states depend on the VSP states
    only, the vehicles (started at their VSPs) ride along. Ten agents on the paper's offsets,
    with a rotated formation (psi_r = 0.3) and a slot velocity off the x axis.

    Tolerance: RK4's global error for eigenvalues |l| <= 0.37 1/s at dt = 0.01 s is about
    T |l|^5 dt^4 / 120 |z0| ~ 1e-13 over T = 20 s; round-off over 2000 steps on ~200 m
    positions adds up to ~1e-11 (measured: 1.2e-12 m, 4e-13 m/s, 1e-12 rad). Allowed: 1e-9
    (m, m/s, rad).
    """
    sc = flotilla.load_scenario("paper")
    p0, _ = sc.params()
    p = p0._replace(obstacles=np.zeros((0, 3)), ref_heading=0.3,
                    ref_velocity=np.array([0.9, 0.4]))
    n, n_rbf = p.offsets.shape[0], p.rbf_centres.shape[0]
    rng = np.random.default_rng(2)
    q_slot0, p_slot = _slots(0.0, p)
    e0 = rng.uniform(-3.0, 3.0, (n, 2))
    de0 = rng.uniform(-0.3, 0.3, (n, 2))
    q0, v0 = q_slot0 + e0, p_slot + de0
    pose0 = np.column_stack([q0, np.arctan2(v0[:, 1], v0[:, 0])])
    x = initial_state(p, pose0, np.zeros((n, 3)), q0, v0)
    x_new = np.empty_like(x)

    dt, n_steps, every = 0.01, 2000, 100
    ep = prepare(p)
    ws = new_work(ep, dt)
    kernels = kernels_for(ep)
    evaluate_at(kernels, 0.0, x, ep, ws)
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
            q_slot, _ = _slots(t, p)
            q_ex, v_ex = q_slot + e, p_slot + de
            d = np.linalg.norm(q_ex[:, None] - q_ex[None], axis=-1) + np.eye(n) * 1e9
            assert d.min() > 2.0 * p.r_safe  # precondition: agent repulsion stays off
            assert np.linalg.norm(v_ex, axis=1).min() > 0.3  # psi_d well defined
            psi_ex = np.unwrap(np.array(psi_exact_path), axis=0)[-1]
            s = unpack(x, n, n_rbf)
            assert s.weights.shape == (n, 3, n_rbf)
            np.testing.assert_allclose(s.vsp_position, q_ex, rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.vsp_velocity, v_ex, rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.psi_d, psi_ex, rtol=0, atol=1e-9)
        if k < n_steps:
            advance_at(kernels, t, x, x_new, dt, (k + 1) * dt, ws.wc, ep, ws)
            x, x_new = x_new, x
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
    """s_i (eq. 45) = -grad_i sum_j phi(|q_j - q_i|), and the pair forces cancel (Newton's
    third law: sum_i s_i = 0 to round-off, 1e-12 of the largest force)."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(5):
        q = np.empty((6, 2))
        q[0] = rng.uniform(-1, 1, 2)
        for i in range(1, 6):  # a chain: each VSP 1..4.5 m from a previous one
            q[i] = q[rng.integers(i)] + rng.uniform(1.0, 4.5) * np.array(
                [math.cos(a := rng.uniform(0, 2 * math.pi)), math.sin(a)])
        d = np.linalg.norm(q[:, None] - q[None], axis=-1)
        if np.any((np.abs(d - R_SAFE) < 0.01) | ((d < 0.5) & (d > 0))):
            continue
        force = np.empty((2, 6))
        agent_repulsion(np.ascontiguousarray(q.T), K_REP, R_SAFE, force)
        force = force.T
        assert np.any(force != 0.0)
        np.testing.assert_allclose(force.sum(axis=0), 0.0, atol=1e-12 * np.abs(force).max())
        for i in range(6):
            def v_i(qi, i=i):
                return sum(potential(float(np.linalg.norm(q[j] - qi)), K_REP, R_SAFE)
                           for j in range(6) if j != i)
            np.testing.assert_allclose(force[i], -_grad(v_i, q[i]), rtol=FD_RTOL, atol=FD_ATOL)
        checked += 1
    assert checked >= 3  # the skip above did not empty the test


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
    """s_ik summed over OBSTACLES (eqs. 46-47, with the remedy when ``remedy``) for each row
    of q (n, 2): obstacle_repulsion works on one VSP at a time."""
    n = q.shape[0]
    q_slot = np.tile([700.0, 150.0], (n, 1)) if q_slot is None else q_slot
    p_slot = np.tile([1.0, 0.0], (n, 1)) if p_slot is None else p_slot
    cos_on = math.cos(angle)
    out = np.empty((n, 2))
    for i in range(n):
        out[i] = obstacle_repulsion(q[i, 0], q[i, 1], q_slot[i, 0], q_slot[i, 1], p_slot[i, 0],
                                    p_slot[i, 1], attraction[i, 0], attraction[i, 1], OBSTACLES,
                                    K_REP, R_SAFE, bool(remedy), gain, cos_on, 0.0, 0.0,
                                    np.zeros((len(OBSTACLES), 2)), False, 0.0)
    return out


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

@cjit
def _signal(t, out):
    """nu_c(t) = [sin t, 2 cos(t/2), 0.3 sin 2t] into out (3, 1)."""
    out[0, 0] = math.sin(t)
    out[1, 0] = 2.0 * math.cos(0.5 * t)
    out[2, 0] = 0.3 * math.sin(2.0 * t)


@cjit
def _levant_errors(dt, n_steps, ka, kb):
    """nu_f - nu_c_dot (n_steps, 3) along an RK4 integration (flotilla.integrate stages) of
    eq. 51 from nu_e = nu_g = 0; state rows [nu_e, nu_g] (6, 1)."""
    y = np.zeros((6, 1))
    ys = np.empty_like(y)
    k = np.empty((4, 6, 1))
    nu_c = np.empty((3, 1))
    nu_f = np.empty((3, 1))
    g_dot = np.empty((3, 1))
    err = np.empty((n_steps, 3))
    for step in range(n_steps):
        t = step * dt
        _signal(t, nu_c)
        levant(y[0:3], y[3:6], nu_c, ka, kb, nu_f, g_dot)
        err[step, 0] = nu_f[0, 0] - math.cos(t)
        err[step, 1] = nu_f[1, 0] + math.sin(0.5 * t)
        err[step, 2] = nu_f[2, 0] - 0.6 * math.cos(2.0 * t)
        for s in range(4):
            if s > 0:
                rk4_stage(y, k[s - 1], RK4_NODES[s] * dt, ys)
            _signal(t + RK4_NODES[s] * dt, nu_c)
            src = y if s == 0 else ys
            levant(src[0:3], src[3:6], nu_c, ka, kb, k[s, 0:3], k[s, 3:6])  # nu_e_dot = nu_f
        rk4_combine(y, k, dt, y)
    return err


def test_levant_hand_values():
    """Eq. 51 per channel: nu_f = -ka |d|^(1/2) tanh(d) + nu_g, d = nu_e - nu_c, and
    nu_g_dot = -kb tanh(nu_g - nu_f), on 3 x 4 random lanes against NumPy (the compiled tanh
    is within 3 ulp of libm (tests/test_vmath.py) and sqrt is exact-rounded: 1e-14 relative
    of the largest term ka |d|^(1/2))."""
    rng = np.random.default_rng(12)
    nu_e, nu_g, nu_c = rng.normal(0.0, 1.0, (3, 3, 4))
    ka, kb = 100.0, 0.3
    nu_f = np.empty((3, 4))
    g_dot = np.empty((3, 4))
    levant(nu_e, nu_g, nu_c, ka, kb, nu_f, g_dot)
    d = nu_e - nu_c
    want_f = -ka * np.sqrt(np.abs(d)) * np.tanh(d) + nu_g
    np.testing.assert_allclose(nu_f, want_f, rtol=0,
                               atol=1e-14 * ka * np.sqrt(np.abs(d)).max())
    np.testing.assert_allclose(g_dot, -kb * np.tanh(nu_g - nu_f), rtol=1e-14, atol=1e-17)


def test_levant_tracks_the_derivative():
    """nu_c = [sin t, 2 cos(t/2), 0.3 sin 2t] from nu_e = nu_g = 0, paper gains ka = 100,
    kb = 1e-4, RK4 with dt = 1e-3 s (halving dt changes nothing at the 1e-6 level).

    Expected accuracy: this first-order differentiator tracks with a lag d = nu_e - nu_c of
    size (|c'|/ka)^(2/3) and its error is d'; the quasi-steady lag breaks down where c'
    changes sign, over a time tau ~ |c''|^(-1/4) ka^(-1/2), which caps the error at about
    |c''|^(3/4) / sqrt(ka): 0.10, 0.06, 0.11 for the three channels (measured 0.11, 0.065,
    0.125). Allowed after a 1 s transient: 1.5 |c''|^(3/4)/sqrt(ka) peak, and 0.6 of that
    for the RMS (measured 0.27-0.46 of it).
    """
    ka, kb, dt = 100.0, 1e-4, 1e-3
    err = _levant_errors(dt, 12_000, ka, kb)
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


def _transform(e, m):
    """(z1, h) of eqs. 48, 22 for e (3, N): h = 1 / h_inv."""
    e = np.ascontiguousarray(e, dtype=float)
    z = np.empty_like(e)
    h_inv = np.empty_like(e)
    transformed_error(e, m, z, h_inv)
    with np.errstate(divide="ignore"):  # h_inv = 0 on the funnel wall
        return z, 1.0 / h_inv


def test_transformed_error_and_gain_hand_values():
    """z1 = atanh(e1/m), h = m/(m^2 - e1^2) element-wise, two agents (columns) at once.
    Tolerance 1e-15 relative (~5 ulp at these values): the compiled atanh is within 3 ulp
    (tests/test_vmath.py), h takes three roundings ((m^2 - e^2), * 1/m, 1/h_inv)."""
    e1 = np.array([[5.5, -5.5], [-5.5, 0.0], [0.0, 5.5]])
    z1, h = _transform(e1, 11.0)
    atanh_half = 0.5 * math.log(3.0)  # atanh(1/2) = 0.549306...
    want_z = np.array([[1.0, -1.0], [-1.0, 0.0], [0.0, 1.0]]) * atanh_half
    np.testing.assert_allclose(z1, want_z, rtol=1e-15, atol=0.0)
    want_h = np.where(e1 == 0.0, 1.0 / 11.0, 11.0 / 90.75)
    np.testing.assert_allclose(h, want_h, rtol=1e-15)
    assert h[0, 0] == pytest.approx(4.0 / 33.0, rel=1e-15)
    # h is dz1/de1 = (1/m) / (1 - (e1/m)^2) = m/(m^2 - e1^2); central difference, 1e-8
    # (h = 1e-6 on |z'''| ~ 1e-2: truncation 1e-14, round-off 1e-16/1e-6 = 1e-10 of |z| ~ 0.5)
    de = 1e-6
    dz = (_transform(e1 + de, 11.0)[0] - _transform(e1 - de, 11.0)[0]) / (2 * de)
    np.testing.assert_allclose(dz, h, rtol=1e-8)
    # Inside the funnel, against NumPy over random errors. atanh amplifies a relative change u
    # of its argument x = e1/m into |x| u / (1 - x^2) absolute: e1 * (1/m) is up to 2 u from
    # e1/m, and for x < 0 the identity 0.5 log1p(2x/(1 - x)) loses <= 2 u |x|/(1 + x) <=
    # 4 u |x|/(1 - x^2) (tests/test_vmath.py); plus atanh's 3 ulp (<= 6 u |z1|). Allowed:
    # 6 u |z1| + 8 u |x|/(1 - x^2); measured 0.26 of it.
    rng = np.random.default_rng(13)
    e_rand = rng.uniform(-0.999, 0.999, (3, 40)) * 2.5
    z_rand, h_rand = _transform(e_rand, 2.5)
    x = e_rand / 2.5
    z_np = np.arctanh(x)
    u = 2.0 ** -53
    tol = 6 * u * np.abs(z_np) + 8 * u * np.abs(x) / (1.0 - x * x)
    assert np.all(np.abs(z_rand - z_np) <= tol), (np.abs(z_rand - z_np) / tol).max()
    np.testing.assert_allclose(h_rand, 2.5 / (2.5 ** 2 - e_rand ** 2), rtol=2e-15)
    # outside the funnel z1 is not finite
    z_out, _ = _transform(np.array([[11.0], [-12.0], [0.0]]), 11.0)
    assert not np.isfinite(z_out[:2]).any()
    assert z_out[0, 0] == np.inf  # exactly on the wall: +inf


def test_wrap_angle_hand_values():
    pi = math.pi
    cases = [(0.0, 0.0), (pi, pi), (-pi, pi), (3 * pi / 2, -pi / 2), (-3 * pi / 2, pi / 2),
             (2 * pi + 0.1, 0.1), (-7.0, -7.0 + 2 * pi), (13.0, 13.0 - 4 * pi), (1.0, 1.0)]
    for x, want in cases:
        assert wrap_angle(x) == pytest.approx(want, abs=4e-15), x
    xs = np.linspace(-30.0, 30.0, 2001)
    w = np.array([wrap_angle(x) for x in xs])
    assert np.all((w > -pi) & (w <= pi))
    np.testing.assert_allclose(np.cos(w), np.cos(xs), atol=1e-13)
    np.testing.assert_allclose(np.sin(w), np.sin(xs), atol=1e-13)


def test_tracking_error_wraps_heading_only():
    """e1 = eta - eta_d, heading wrapped (eq. 18); two agents; inputs untouched."""
    eta = np.array([[10.0, 0.0], [5.0, 1.0], [3.0, 0.5]])
    eta_d = np.array([[9.0, 100.0], [7.0, -200.0], [-3.0, 0.25]])
    e = np.empty((3, 2))
    tracking_error(eta, eta_d, e)
    np.testing.assert_allclose(e, [[1.0, -100.0], [-2.0, 201.0], [6.0 - 2 * math.pi, 0.25]],
                               rtol=1e-15)
    np.testing.assert_array_equal(eta, [[10.0, 0.0], [5.0, 1.0], [3.0, 0.5]])
    np.testing.assert_array_equal(eta_d, [[9.0, 100.0], [7.0, -200.0], [-3.0, 0.25]])


# ---------------------------------------------------------------------------
# Backstepping (eqs. 49, 50)
# ---------------------------------------------------------------------------

def _sig(x, a):
    return np.sign(x) * np.abs(x) ** a


def test_virtual_control_and_control_law_formulas():
    """Eqs. 49 and 50 (with the errata of the backstepping docstring) against a NumPy
    transcription, four agents at once:
    nu_c = R^T [eta_d_dot + (m_dot/m) e1 + h^-1 (-k1 z1 - kc1 sig(z1)^kr)] and
    M^-1 mu = -W^T phi + nu_f - R^T (h z1) - k2 e2 - kc2 sig(e2)^kr. Tolerance 1e-13 of the
    largest term: the compiled sig is exp(kr log|x|), whose relative error grows with
    kr |log|x|| (a few here, tests/test_vmath.py), a few ulps on each of ~6 terms (measured
    2e-4 of the tolerance)."""
    rng = np.random.default_rng(14)
    n = 4
    psi = rng.uniform(-4.0, 4.0, n)
    c, s = np.cos(psi), np.sin(psi)
    eta_d_dot, e, nu, f_hat, nu_f = rng.normal(0.0, 1.0, (5, 3, n))
    m, m_dot = 3.0, -0.2
    z, h = _transform(e, m)  # |e| < m for these draws (asserted finite below)
    assert np.all(np.isfinite(z))
    h_inv = 1.0 / h
    k1, kc1, kr, k2, kc2 = 0.6, 0.3, 0.6, 0.8, 0.4
    nu_c = np.empty((3, n))
    virtual_control(c, s, eta_d_dot, e, z, h_inv, m, m_dot, k1, kc1, kr, nu_c)
    bracket = eta_d_dot + (m_dot / m) * e + h_inv * (-k1 * z - kc1 * _sig(z, kr))
    rt = np.array([[c, s, 0 * c], [-s, c, 0 * c], [0 * c, 0 * c, 1 + 0 * c]])  # R^T (3,3,n)
    want_nu_c = np.einsum("abi,bi->ai", rt, bracket)
    np.testing.assert_allclose(nu_c, want_nu_c, rtol=0, atol=1e-13 * np.abs(bracket).max())
    e2 = np.empty((3, n))
    acc = np.empty((3, n))
    control_law(nu, nu_c, f_hat, nu_f, c, s, z, h_inv, k2, kc2, kr, e2, acc)
    np.testing.assert_array_equal(e2, nu - nu_c)
    want_acc = (-f_hat + nu_f - np.einsum("abi,bi->ai", rt, z / h_inv) - k2 * e2
                - kc2 * _sig(e2, kr))
    np.testing.assert_allclose(acc, want_acc, rtol=0,
                               atol=1e-13 * np.abs(z / h_inv).max() + 1e-13)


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


def _features(nu, centres, width):
    """phi (N, P) of the direct form for velocities nu (N, 3)."""
    phi = np.empty((nu.shape[0], centres.shape[0]))
    features(np.ascontiguousarray(nu.T), centres, width, phi)
    return phi


def test_features_formula():
    """phi_j(nu) = exp(-|nu - c_j|^2 / (2 J)) / sqrt(2 pi J), against a scalar loop (1e-13
    relative: a 3-term sum and one exp, a few ulps; the exponent is <= ~60 here, so the
    rounding of the sum and of 1/(2J) moves exp by ~1e-16 times the exponent). Five agents
    (rows) at once."""
    rng = np.random.default_rng(6)
    c = grid_centres((7, 7, 3), ((-2.0, 8.0), (-1.0, 1.0), (-1.0, 1.0)))
    for width in (1.0, 0.3, 2.5):
        nu = rng.uniform([-3, -2, -2], [9, 2, 2], (5, 3))
        phi = _features(nu, c, width)
        for i in range(5):
            ref = [math.exp(-sum((nu[i, k] - cj[k]) ** 2 for k in range(3)) / (2.0 * width))
                   / math.sqrt(2.0 * math.pi * width) for cj in c]
            np.testing.assert_allclose(phi[i], ref, rtol=1e-13, atol=0.0)
    # the peak value at a centre
    assert _features(c[10:11].copy(), c, 1.0)[0, 10] == pytest.approx(
        1.0 / math.sqrt(2 * math.pi), rel=1e-15)


def test_separable_features_equal_direct_form():
    """On a tensor grid phi_(a,b,e) = g_u,a g_v,b g_r,e / sqrt(2 pi J) (rbf docstring): the
    engine's separable form (axis_gaussians + tensor_features) equals the direct form.
    Tolerance 1e-13 relative: three exps and two products against one exp of the summed
    exponent (<= ~60 here), whose rounding moves the result by ~1e-16 times the exponent."""
    rng = np.random.default_rng(15)
    c = grid_centres((7, 7, 3), ((-2.0, 8.0), (-2.5, 2.5), (-2.0, 2.0)))
    au, av, ar = grid_axes(c)
    n = 6
    for width in (1.0, 0.4):
        nu = np.ascontiguousarray(rng.uniform([-3, -3, -3], [9, 3, 3], (n, 3)).T)
        inv_two_j = 1.0 / (2.0 * width)
        gu, gv, gr = np.empty((7, n)), np.empty((7, n)), np.empty((3, n))
        axis_gaussians(nu[0], au, inv_two_j, gu)
        axis_gaussians(nu[1], av, inv_two_j, gv)
        axis_gaussians(nu[2], ar, inv_two_j, gr)
        phi = np.empty((n, 147))
        tensor_features(gu, gv, gr, 1.0 / math.sqrt(2.0 * math.pi * width), np.empty(21), phi)
        np.testing.assert_allclose(phi, _features(nu.T, c, width), rtol=1e-13, atol=0.0)
        assert phi.min() > 0.0  # no underflow: the comparison is relative everywhere
