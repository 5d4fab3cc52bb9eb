"""The compiled closed loop against the independent NumPy twin (tests/twin.py).

``flotilla.closed_loop.closed_loop`` and ``twin.rhs`` implement the same equations (paper
eqs. 41-54 with the errata of READING.md) from separate code. They are compared

* pointwise, at random states built to exercise every branch of the planner and controller
  (agent repulsion on, obstacle repulsion on with the saddle remedy active (0 < w <= 1) and
  inactive (attraction outside the cone, or VSP off the upstream face), tracking errors
  inside the funnel, random weights, the three methods, the bundled 10-AUV scenario and
  small 3-AUV fleets with a rotated formation and a coarse RBF grid);
* over a short closed-loop RK4 integration from the bundled scenario's initial state.

Tolerance of the pointwise comparison (``RTOL`` below): both sides evaluate the same formulas
in IEEE double precision, but in a different order of operations (vectorised NumPy sums and
``einsum`` against Numba loops and ``@``; ``stack`` of rotated components against a 3x3 matrix
product, ...). Each elementary result then differs by at most a few ulps (~1e-16 relative),
amplified by the condition number of the expression that follows: sums of terms of opposite
sign (tau = attraction + repulsions, nu_c = R^T[...], mu = M[...]) lose relative accuracy in
proportion to (sum of |terms|)/|result|, and atanh, h = m/(m^2 - e^2) and sqrt|nu_e - nu_c|
amplify by their logarithmic derivatives (a few units for the states built here, errors kept
at most half the funnel width). So every array is compared with ``rtol = 1e-12`` *and* an
absolute floor of ``1e-12`` times the largest magnitude in that array, which absorbs the
cancellation in the small components of an array whose scale is set by its large ones.
Measured discrepancies are ~1e-15 relative; a real formula difference (a sign, a transpose,
a missing term) is O(1).
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import flotilla
from flotilla.closed_loop import closed_loop
from flotilla.params import METHODS, method_params
from flotilla.simulate import initial_state, rk4_step
from flotilla.state import State, state_size, unpack

sys.path.insert(0, os.path.dirname(__file__))
import twin  # noqa: E402

RTOL = 1e-12

#: Outputs of closed_loop and the twin's key for each (psi_d_dot is the twin's ds["psi_d"]).
OUTPUT_KEYS = ("desired_pose", "tracking_error", "funnel", "nu_c", "nu_f", "e2", "control", "f",
               "f_estimate", "prediction_error", "tau", "psi_d_dot")

# Small fleet: rotated formation (psi_r != 0, so R2(psi_r) l_i is exercised), a slot velocity
# that is not along x, two obstacles, coarse RBF grid (P = 3*3*2 = 18), saddle remedy on.
SMALL_FLEET = """
[simulation]
duration = 10.0
dt = 0.01

[reference]
position = [0.0, 0.0]
velocity = [0.8, 0.5]
heading = 0.4

[formation]
offsets = [[12.0, 0.0], [-6.0, 9.0], [-6.0, -9.0]]

[[obstacle]]
center = [60.0, 40.0]
radius = 8.0

[[obstacle]]
center = [20.0, 30.0]
radius = 5.0

[initial]
pose = [[11.0, 5.0, 0.5], [-9.0, 6.0, 0.2], [0.0, -10.0, 0.7]]

[planner]
saddle_remedy = "tangential"
saddle_gain = 0.7
saddle_angle = 0.3

[rbf]
nodes = [3, 3, 2]
u_range = [-1.0, 4.0]
v_range = [-1.5, 1.5]
r_range = [-0.5, 0.5]
width = 0.7
"""

# The same fleet with the printed law (saddle remedy off) and a different funnel.
SMALL_FLEET_PRINTED = (SMALL_FLEET.replace('saddle_remedy = "tangential"', 'saddle_remedy = "none"')
                       + "\n[funnel]\namplitude = 4.0\ndecay = 0.2\nfloor = 0.5\n")


def paper_params():
    p, _ = flotilla.load_scenario("paper").params()
    return p


def small_params(text):
    p, _ = flotilla.parse_scenario(text).params()
    return p


# ---------------------------------------------------------------------------
# Random states
# ---------------------------------------------------------------------------

def _unit(angle):
    return np.array([np.cos(angle), np.sin(angle)])


def random_state(p, t, rng):
    """A flat state vector at time t that exercises every branch (see module docstring).

    * VSPs near their slots; agent 1 is put 1..4.5 m from agent 0 (agent repulsion on).
    * Agent 2 is put 0.5..4.5 m outside a random obstacle *on its upstream face* (n_ik within
      0.8 saddle_angle of minus the slot velocity), with its velocity chosen so that the
      attraction points within 0.8 saddle_angle of -n_ik: the remedy's cone, 0 < w <= 1.
      If N > 4, agents 3 and 4 are put in the same band of an obstacle with w = 0, printed law
      only: agent 3 on the upstream face with the attraction well outside the cone, agent 4
      pulled at the centre but off the upstream face.
    * The AUVs are inside the funnel: |e1| < m/2 per axis (heading error < min(m/2, 2.5) rad),
      and pose / psi_d carry random multiples of 2 pi (wrap of the heading error).
    * nu, nu_e, nu_g, nu_hat, W and the integrals random.
    Distances never equal R_s (the band ends at 4.5 m < R_s = 5 m).
    """
    n = p.offsets.shape[0]
    n_rbf = p.rbf_centres.shape[0]
    x = np.zeros(state_size(n, n_rbf))
    s = unpack(x, n, n_rbf)
    q_slot, p_slot = twin.reference_slots(t, p)
    q = q_slot + rng.uniform(-2.0, 2.0, (n, 2))
    v = p_slot + rng.uniform(-0.5, 0.5, (n, 2))

    # agent repulsion: agent 1 close to agent 0
    q[1] = q[0] + rng.uniform(1.0, 4.5) * _unit(rng.uniform(-np.pi, np.pi))

    obstacles = np.asarray(p.obstacles)

    def near_obstacle(i, face_in, att_in):
        """Put VSP i 0.5..4.5 m outside a random obstacle. The remedy acts (w > 0) only if
        n_ik is within saddle_angle of -u (u = p_slot/|p_slot|, the upstream face) *and* the
        attraction is within saddle_angle of -n_ik; each condition is met (offset <= 0.8
        saddle_angle, so 0 < w <= 1) or missed (offset >= saddle_angle + 0.2, so w = 0)."""
        k = rng.integers(len(obstacles))
        centre, radius = obstacles[k, :2], obstacles[k, 2]
        flow = p_slot[i] / np.linalg.norm(p_slot[i])
        if face_in:
            off = rng.uniform(-0.8, 0.8) * p.saddle_angle
        else:
            off = rng.choice([-1.0, 1.0]) * rng.uniform(p.saddle_angle + 0.2, np.pi)
        n_hat = _unit(np.arctan2(-flow[1], -flow[0]) + off)
        q[i] = centre + (radius + rng.uniform(0.5, 4.5)) * n_hat
        if att_in:
            beta = rng.uniform(-0.8, 0.8) * p.saddle_angle
        else:
            beta = rng.choice([-1.0, 1.0]) * rng.uniform(p.saddle_angle + 0.2, np.pi)
        a = rng.uniform(0.2, 2.0) * _unit(np.arctan2(-n_hat[1], -n_hat[0]) + beta)
        # attraction a = c1 (q_slot - q) + c2 (p_slot - v)  =>  v
        v[i] = p_slot[i] - (a - p.c1 * (q_slot[i] - q[i])) / p.c2

    near_obstacle(2, face_in=True, att_in=True)
    if n > 4:
        near_obstacle(3, face_in=True, att_in=False)
        near_obstacle(4, face_in=False, att_in=True)

    m = twin.funnel(t, p)[0]
    psi_d = np.arctan2(v[:, 1], v[:, 0]) + 2.0 * np.pi * rng.integers(-2, 3, n)
    e_pos = rng.uniform(-0.5, 0.5, (n, 2)) * m
    e_psi = rng.uniform(-1.0, 1.0, n) * min(0.5 * m, 2.5)
    s.pose[:, :2] = q + e_pos
    s.pose[:, 2] = psi_d + e_psi + 2.0 * np.pi * rng.integers(-2, 3, n)
    s.velocity[:] = np.column_stack([rng.uniform(-1.0, 6.0, n), rng.uniform(-1.0, 1.0, n),
                                     rng.uniform(-1.0, 1.0, n)])
    s.vsp_position[:] = q
    s.vsp_velocity[:] = v
    s.psi_d[:] = psi_d
    s.nu_e[:] = s.velocity + rng.normal(0.0, 1.0, (n, 3))
    s.nu_g[:] = rng.normal(0.0, 0.5, (n, 3))
    s.nu_hat[:] = s.velocity + rng.normal(0.0, 0.2, (n, 3))
    s.weights[:] = rng.normal(0.0, 0.5, (n, n_rbf, 3))
    s.integrals[:] = rng.uniform(0.0, 10.0, (n, 4))
    return x


def as_dict(s: State) -> dict:
    return {k: np.array(getattr(s, k), dtype=float, copy=True) for k in State._fields}


def branches(t, s, p):
    """Which branches a state exercises, computed with the twin's own geometry."""
    q, v = s["vsp_position"], s["vsp_velocity"]
    d_pair = np.linalg.norm(q[:, None] - q[None], axis=-1)
    np.fill_diagonal(d_pair, np.inf)
    _, _, d, n_hat, active = twin.obstacle_geometry(q, p)
    q_slot, p_slot = twin.reference_slots(t, p)
    a = twin.attraction(q, v, q_slot, p_slot, p)
    wt = twin.saddle_tangent(q, q_slot, p_slot, a, n_hat, active, p)
    w = np.linalg.norm(wt, axis=-1)  # |w t_hat| = w
    for arr in (d_pair, d):  # no exact boundary points
        assert not np.any(np.abs(arr - p.r_safe) < 1e-6)
    return {
        "agent_repulsion": bool(np.any(d_pair <= p.r_safe)),
        "obstacle_in_cone": bool(np.any(active & (w > 0.0) & (w <= 1.0 + 1e-15))),
        "obstacle_off_cone": int(np.sum(active & (w == 0.0))),
    }


def compare_rhs(t, x, p, where):
    n, n_rbf = p.offsets.shape[0], p.rbf_centres.shape[0]
    ds_c, out_c = closed_loop(t, unpack(x, n, n_rbf), p)
    s_dict = as_dict(unpack(x.copy(), n, n_rbf))
    ds_t, out_t = twin.rhs(t, s_dict, p)
    got = unpack(ds_c, n, n_rbf)
    worst = 0.0
    for key in State._fields:
        worst = max(worst, _close(getattr(got, key), ds_t[key], f"{where}: d/dt {key}"))
    twin_out = dict(out_t, psi_d_dot=ds_t["psi_d"])
    for key in OUTPUT_KEYS:
        worst = max(worst, _close(getattr(out_c, key), twin_out[key], f"{where}: {key}"))
    return worst


def _close(a, b, what):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), what
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale, err_msg=what)
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else 0.0


# ---------------------------------------------------------------------------
# Pointwise comparison
# ---------------------------------------------------------------------------

# Paper: t up to 320 s covers the wide funnel at start-up and the narrow one later, and the
# times when the slots pass O2/O3 (t ~ 70-130 s) and O1 (t ~ 240-320 s).
CASES = [("paper", None, 8, (0.0, 320.0)),
         ("small-remedy", SMALL_FLEET, 6, (0.0, 20.0)),
         ("small-printed", SMALL_FLEET_PRINTED, 6, (0.0, 20.0))]


@pytest.mark.parametrize("name,text,n_states,t_range", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_closed_loop_matches_twin(name, text, n_states, t_range, method):
    base = paper_params() if text is None else small_params(text)
    p = method_params(base, method)
    rng = np.random.default_rng([20240531, METHODS.index(method), len(name)])
    seen = {"agent_repulsion": 0, "obstacle_in_cone": 0, "obstacle_off_cone": 0}
    for j in range(n_states):
        t = float(rng.uniform(*t_range))
        x = random_state(p, t, rng)
        s_dict = as_dict(unpack(x.copy(), p.offsets.shape[0], p.rbf_centres.shape[0]))
        for key, hit in branches(t, s_dict, p).items():
            seen[key] += hit
        compare_rhs(t, x, p, f"{name}/{method} state {j} t={t:.3f}")
    assert seen["agent_repulsion"] == n_states
    assert seen["obstacle_in_cone"] == n_states
    if p.offsets.shape[0] > 4:  # agents 3 and 4 (both ways of missing the cone)
        assert seen["obstacle_off_cone"] >= 2 * n_states


def test_method_switches_act():
    """The three methods give different derivatives at the same state (the switches reach
    the compiled core), and the comparison above is not vacuous for them."""
    p0 = paper_params()
    x = random_state(p0, 3.0, np.random.default_rng(7))
    n, n_rbf = p0.offsets.shape[0], p0.rbf_centres.shape[0]
    derivs = {m: closed_loop(3.0, unpack(x, n, n_rbf), method_params(p0, m))[0] for m in METHODS}
    assert not np.array_equal(derivs["CNL-FC"], derivs["CNL"])
    assert not np.array_equal(derivs["CNL-FC"], derivs["NNL"])


def test_remedy_switch_acts():
    """With a VSP in the saddle cone, remedy on and off differ in tau (and the twin agrees)."""
    p1 = small_params(SMALL_FLEET)
    p0 = p1._replace(saddle_remedy=0)
    x = random_state(p1, 5.0, np.random.default_rng(11))
    n, n_rbf = p1.offsets.shape[0], p1.rbf_centres.shape[0]
    tau1 = closed_loop(5.0, unpack(x, n, n_rbf), p1)[1].tau
    tau0 = closed_loop(5.0, unpack(x, n, n_rbf), p0)[1].tau
    assert not np.array_equal(tau1[2], tau0[2])
    np.testing.assert_array_equal(tau1[:2], tau0[:2])
    compare_rhs(5.0, x, p0, "remedy off")


# ---------------------------------------------------------------------------
# Short closed-loop integration
# ---------------------------------------------------------------------------

def test_short_closed_loop_run_matches_twin():
    """200 RK4 steps of dt = 0.01 s from the bundled scenario's initial state.

    Tolerance: each step adds a difference of a few ulps (see the module docstring), and the
    loop propagates it with the growth of the error dynamics. In these first 2 s the loop is
    at its stiffest: the VSPs reverse (psi_d swings by ~pi, |psi_d_dot| up to ~10 rad/s), the
    Levant differentiator runs with ka = 100 through sqrt|nu_e - nu_c|, whose slope is
    unbounded at each zero crossing, and the finite-time terms |x|^0.6 likewise. Round-off
    grows accordingly: measured, the largest difference after 200 steps is ~1e-13 of the
    field's scale or less (in nu_g, whose scale ~2e-4 is tiny against the O(1)-O(10) rates
    that feed it, and in W; ~1e-15 in nu, nu_e, nu_hat; the VSP states agree bit for bit
    because the planner does not see the vehicles). We allow ``rtol = 1e-10`` with an
    absolute floor of 1e-10 times each field's largest magnitude: three orders of magnitude
    above the measured round-off growth, and still many orders below the effect of any
    formula difference (which changes the state by O(dt) = 1e-2 relative per step).
    """
    sc = flotilla.load_scenario("paper")
    p, _ = sc.params()
    x = initial_state(p, **sc.initial())
    n, n_rbf = p.offsets.shape[0], p.rbf_centres.shape[0]
    s_twin = as_dict(unpack(x.copy(), n, n_rbf))
    dt = 0.01
    for k in range(200):
        x = rk4_step(k * dt, x, dt, p)
        s_twin = twin.rk4_step(k * dt, s_twin, dt, p)
    got = unpack(x, n, n_rbf)
    assert np.all(np.isfinite(x))
    for key in State._fields:
        a, b = getattr(got, key), s_twin[key]
        scale = float(np.max(np.abs(b)))
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * scale, err_msg=key)
    # the run did something: VSPs moved, weights learnt, integrals accumulated
    assert np.max(np.abs(got.weights)) > 0.0
    assert np.all(got.integrals[:, 0] > 0.0)
