"""Self-checks of the NumPy twin (tests/twin.py) against independent references."""

import copy
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import twin  # noqa: E402


def make_state(p, rng, pos_err=0.5, head_err=0.1):
    """A valid state: VSPs near their slots, AUVs inside the funnel."""
    n = len(p.offsets)
    n_rbf = len(p.rbf_centres)
    q_ri, p_ri = twin.reference_slots(0.0, p)
    q = q_ri + rng.uniform(-2.0, 2.0, (n, 2))
    pv = p_ri + rng.uniform(-0.2, 0.2, (n, 2))
    psi_d = np.arctan2(pv[:, 1], pv[:, 0])
    pose = np.column_stack([q + rng.uniform(-pos_err, pos_err, (n, 2)),
                            psi_d + rng.uniform(-head_err, head_err, n)])
    velocity = np.column_stack([rng.uniform(0.6, 1.2, n),
                                rng.uniform(0.1, 0.3, n),
                                rng.uniform(0.1, 0.3, n)])
    return {
        "pose": pose,
        "velocity": velocity,
        "vsp_position": q,
        "vsp_velocity": pv,
        "psi_d": psi_d,
        "nu_e": velocity + 0.5,
        "nu_g": np.zeros((n, 3)),
        "nu_hat": velocity - 0.05,
        "weights": rng.normal(0.0, 0.01, (n, n_rbf, 3)),
        "integrals": np.zeros((n, 4)),
        "thrust": np.zeros((n, 3)),
        "windup": np.zeros((n, 3)),
        "sensor_bias": np.zeros((n, 6)),
        "current_offset": np.zeros(2),
    }


def potential(x, p):
    """phi(X) = (k/2)(1/X - 1/R_s) for 0 < X <= R_s, else 0 (eq. 13)."""
    return 0.5 * p.k_rep * (1.0 / x - 1.0 / p.r_safe) if 0.0 < x <= p.r_safe else 0.0


def test_plant_f_matches_explicit_matrices():
    p = twin.paper_params()
    rng = np.random.default_rng(1)
    nu = rng.normal(0.0, 1.5, (20, 3))
    got = twin.plant_f(nu, p)
    m11, m22, m33 = p.mass
    for i, (u, v, r) in enumerate(nu):
        M = np.diag(p.mass)
        C = np.array([[0.0, 0.0, -m22 * v],
                      [0.0, 0.0, m11 * u],
                      [m22 * v, -m11 * u, 0.0]])
        D = np.diag(p.damp_lin + p.damp_quad * np.abs(nu[i]))
        ref = np.linalg.solve(M, -C @ nu[i] - D @ nu[i])
        np.testing.assert_allclose(got[i], ref, rtol=1e-13, atol=1e-13)


def test_agent_repulsion_is_minus_gradient():
    p = twin.paper_params()
    q = np.array([[0.0, 0.0], [3.0, 1.0], [-1.5, 2.5], [1.0, -2.0],
                  [20.0, 20.0], [22.0, 21.0]])
    force = twin.agent_repulsion(q, p)
    h = 1e-6
    for i in range(len(q)):
        def v_i(qi):
            return sum(potential(np.linalg.norm(q[j] - qi), p)
                       for j in range(len(q)) if j != i)
        grad = np.zeros(2)
        for c in range(2):
            e = np.zeros(2)
            e[c] = h
            grad[c] = (v_i(q[i] + e) - v_i(q[i] - e)) / (2 * h)
        np.testing.assert_allclose(force[i], -grad, rtol=1e-6, atol=1e-8)


def test_obstacle_repulsion_is_minus_gradient_printed_law():
    p = twin.paper_params()
    p.saddle_remedy = 0
    # points 1..4.5 m outside O1, O2, O3, plus one far from all obstacles
    q = np.array([[500.0 - 42.0, 151.0], [300.0, 100.0 + 23.5], [312.0, 203.0],
                  [544.5, 150.5], [400.0, 150.0]])
    q_ri, p_ri = twin.reference_slots(0.0, p)
    q_ri, p_ri = q_ri[:len(q)], p_ri[:len(q)]
    force = twin.obstacle_repulsion(q, np.zeros_like(q), q_ri, p_ri, p)

    def v_k(qi):
        total = 0.0
        for ox, oy, radius in p.obstacles:
            centre = np.array([ox, oy])
            q_ik = centre + radius * (qi - centre) / np.linalg.norm(qi - centre)
            total += potential(np.linalg.norm(q_ik - qi), p)
        return total

    h = 1e-6
    for i in range(len(q)):
        grad = np.zeros(2)
        for c in range(2):
            e = np.zeros(2)
            e[c] = h
            grad[c] = (v_k(q[i] + e) - v_k(q[i] - e)) / (2 * h)
        np.testing.assert_allclose(force[i], -grad, rtol=1e-6, atol=1e-8)
    assert np.all(force[4] == 0.0)


def test_saddle_remedy_is_tangential_and_turns_to_slot_side():
    p = twin.paper_params()
    # VSP 3 m upstream of O1 on its axis, slot straight ahead and slightly above
    q = np.array([[457.0, 150.0]])
    pv = np.array([[1.0, 0.0]])
    p.offsets = np.array([[600.0 - 200.0, 1.0]])     # slot at [600, 151]
    q_ri, p_ri = twin.reference_slots(0.0, p)
    p.saddle_remedy = 0
    printed = twin.obstacle_repulsion(q, pv, q_ri, p_ri, p)
    p.saddle_remedy = 1
    remedied = twin.obstacle_repulsion(q, pv, q_ri, p_ri, p)
    extra = remedied - printed
    n = np.array([-1.0, 0.0])
    assert abs(extra[0] @ n) < 1e-12                  # tangential
    assert extra[0, 1] > 0.0                          # toward the slot (+y)
    a = twin.attraction(q, pv, q_ri, p_ri, p)[0]
    cos_t = (a @ -n) / np.linalg.norm(a)
    cos_on = np.cos(p.saddle_angle)
    w = (cos_t - cos_on) / (1.0 - cos_on)
    assert 0.99 < w < 1.0
    np.testing.assert_allclose(np.linalg.norm(extra[0]),
                               p.saddle_gain * w * np.linalg.norm(printed[0]),
                               rtol=1e-12)
    # downstream face: attraction points away from the centre -> no remedy
    q2 = np.array([[543.0, 150.0]])
    p.offsets = np.array([[700.0 - 200.0, 0.0]])
    q_ri, p_ri = twin.reference_slots(0.0, p)
    p.saddle_remedy = 0
    a = twin.obstacle_repulsion(q2, pv, q_ri, p_ri, p)
    p.saddle_remedy = 1
    b = twin.obstacle_repulsion(q2, pv, q_ri, p_ri, p)
    np.testing.assert_array_equal(a, b)


def test_rhs_shapes_and_keys():
    p = twin.paper_params()
    s = make_state(p, np.random.default_rng(2))
    ds, out = twin.rhs(0.3, s, p)
    assert set(ds) == set(s)
    for k in s:
        assert ds[k].shape == s[k].shape, k
        assert np.all(np.isfinite(ds[k])), k
    n, n_rbf = 10, 147
    shapes = {"tau": (n, 2), "desired_pose": (n, 3), "tracking_error": (n, 3),
              "z1": (n, 3), "nu_c": (n, 3), "nu_f": (n, 3), "e2": (n, 3),
              "control": (n, 3), "f": (n, 3), "f_estimate": (n, 3),
              "prediction_error": (n, 3), "phi": (n, n_rbf)}
    for k, shape in shapes.items():
        assert out[k].shape == shape, k
    assert isinstance(out["funnel"], float)
    assert out["funnel"] == pytest.approx(10.0 * np.exp(-0.07 * 0.3) + 1.0)
    # RBF grid order: index = (iu*7 + iv)*3 + ir
    c = p.rbf_centres
    assert c.shape == (147, 3)
    np.testing.assert_allclose(c[(2 * 7 + 5) * 3 + 1],
                               [-2 + 2 * 10 / 6, -1 + 5 * 2 / 6, 0.0])


def test_z1_dynamics_with_exact_velocity_tracking():
    """With nu = nu_c, eq. 24 gives z1_dot = -k1 z1 - kc1 sig(z1)^kr."""
    p = twin.paper_params()
    s = make_state(p, np.random.default_rng(3), pos_err=2.0, head_err=0.5)
    t = 1.0
    _, out = twin.rhs(t, s, p)
    s["velocity"] = out["nu_c"].copy()
    ds, out = twin.rhs(t, s, p)
    h = 1e-6
    plus = {k: s[k] + h * ds[k] for k in s}
    minus = {k: s[k] - h * ds[k] for k in s}
    z_plus = twin.rhs(t + h, plus, p)[1]["z1"]
    z_minus = twin.rhs(t - h, minus, p)[1]["z1"]
    z_dot = (z_plus - z_minus) / (2 * h)
    z1 = out["z1"]
    expect = -p.k1 * z1 - p.kc1 * twin.sig(z1, p.kr)
    np.testing.assert_allclose(z_dot, expect, rtol=1e-5, atol=1e-6)


def test_rk4_is_fourth_order():
    """Step halving on a smooth trajectory gives error ratios near 2^4 = 16.

    The finite-time terms sig(.)^0.6 and the Levant sqrt|.| are not smooth at
    zero and their arguments reach zero within ~0.02 s under the paper's gains,
    which would mask the order.  So this check uses the CNL gains
    (kc1 = kc2 = kc3 = 0), lev_ka = 1, no obstacles, and a start where the
    differentiator error nu_e - nu_c and the velocities stay away from zero.
    """
    p = twin.paper_params()
    p.obstacles = np.zeros((0, 3))
    p.kc1 = p.kc2 = p.kc3 = 0.0
    p.lev_ka = 1.0
    s0 = make_state(p, np.random.default_rng(4))
    s0["pose"] = np.column_stack([s0["vsp_position"] + [0.5, 0.3],
                                  s0["psi_d"] + 0.2])
    _, out = twin.rhs(0.0, s0, p)
    s0["velocity"] = out["nu_c"] + 0.1
    s0["nu_e"] = out["nu_c"] + 3.0
    s0["nu_hat"] = s0["velocity"] - 0.05

    horizon = 0.2
    finals = [twin.simulate(copy.deepcopy(s0), p, horizon / n, n)
              for n in (8, 16, 32, 64)]

    def flat(s):
        return np.concatenate([s[k].ravel() for k in twin.STATE_KEYS])

    y = [flat(s) for s in finals]
    diffs = [np.linalg.norm(y[i] - y[i + 1]) for i in range(3)]
    ratios = [diffs[i] / diffs[i + 1] for i in range(2)]
    for ratio in ratios:
        assert 14.0 < ratio < 18.5, ratios
