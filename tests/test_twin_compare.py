"""The compiled engine against the independent NumPy twin (tests/twin.py).

``flotilla.engine.step.rhs`` and ``twin.rhs`` implement the same equations (paper eqs. 41-54
with the errata of READING.md) from separate code. They are compared

* pointwise, at random states built to exercise every branch of the planner and controller
  (agent repulsion on, obstacle repulsion on with the saddle remedy active (0 < w <= 1) and
  inactive (attraction outside the cone, or VSP off the upstream face), tracking errors
  inside the funnel, random weights, the three methods, the bundled 10-AUV scenario and
  small 3-AUV fleets with a rotated formation and a coarse RBF grid);
* over one RK4 step of the engine (``evaluate`` + ``advance``: VSP stages first, then the
  vehicles, the weight law's RK4 in closed form) against the twin's joint RK4 step;
* over a short closed-loop run of the compiled loop (``engine.loop.integrate``) from the
  bundled scenario's initial state against ``twin.simulate``.

Layout: the engine stores the weights as W^T, (N, 3, P) per agent; the twin as W, (N, P, 3).
:func:`to_twin` and :func:`from_twin` transpose when converting; every other field has the
same shape on both sides.

Tolerance of the pointwise comparison (``RTOL`` below): both sides evaluate the same formulas
in IEEE double precision, but with different elementary functions and a different order of
operations. The engine uses its own vectorised exp, log, tanh, atanh, sin and cos
(``flotilla.vmath``, each accurate to a few ulps, against NumPy's libm), reassociated dot
products over the RBF nodes (``vmath.jit_sum``) and the separable form of the features
(three per-axis Gaussians multiplied, instead of one exp per node), (axis, agent) loops
against NumPy's ``stack`` / ``einsum``. Each elementary result then differs by at most a few
ulps (~1e-16 relative), amplified by the condition number of the expression that follows:
sums of terms of opposite sign (tau = attraction + repulsions, nu_c = R^T[...], mu = M[...])
lose relative accuracy in proportion to (sum of |terms|)/|result|, and atanh,
h = m/(m^2 - e^2) and sqrt|nu_e - nu_c| amplify by their logarithmic derivatives (a few units
for the states built here, errors kept at most half the funnel width). So every array is
compared with ``rtol = 1e-12`` *and* an absolute floor of ``1e-12`` times the largest
magnitude in that array, which absorbs the cancellation in the small components of an array
whose scale is set by its large ones; the magnitude is taken per component of the last axis
(x, y and psi apart; see :func:`_close`, which returns the largest scaled difference).
Measured on 2026-12-15: per evaluation <= 1.2e-15 of the component's scale in every field
but nu_g (8e-15: nu_g_dot = -kb tanh(nu_g - nu_f) is only as accurate as its argument, the
difference of nu_g and nu_f = nu_g + (Levant term), which cancels where the Levant term is
small against nu_g); per RK4 step <= 1e-15 in the state. A real formula difference (a sign,
a transpose, a missing term) is O(1); even a relative change of 1e-10 in one term (the
features, the weight law, atanh, the repulsion, the remedy's tangent) fails these
comparisons.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import flotilla
from flotilla.engine.layout import VSP_P, State, prepare, state_size, unpack
from flotilla.engine.loop import advance_at, evaluate_at, initial_state, integrate, kernels_for
from flotilla.engine.step import new_work, rhs
from flotilla.params import METHODS, method_params

sys.path.insert(0, os.path.dirname(__file__))
import twin  # noqa: E402

RTOL = 1e-12

#: Outputs of engine.step.rhs; the twin's key for each is the same (psi_d_dot is the twin's
#: ds["psi_d"]).
OUTPUT_KEYS = ("desired_pose", "tracking_error", "funnel", "nu_c", "nu_f", "e2", "control", "f",
               "f_estimate", "prediction_error", "tau", "psi_d_dot", "applied_control")

# Small fleet: rotated formation (psi_r != 0, so R2(psi_r) l_i is exercised), a slot velocity
# that is not along x, two obstacles, coarse RBF grid (P = 3*3*2 = 18), saddle remedy on.
SMALL_FLEET = """
[simulation]
duration = 10.0
dt = 0.01

[reference]
position = [0.0, 0.0]
heading = 0.4
speed = 0.9433981132056603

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

# The same fleet in a current across its path, with thrust limits that bind (ocean.current,
# vehicles.actuators).
SMALL_FLEET_OCEAN = (SMALL_FLEET + "\n[current]\nspeed = 0.6\ndirection = 2.0\n"
                     "\n[actuator]\nmax_force = [300.0, 200.0, 40.0]\n")


# ... and with navigation noise on the pose and the velocity, sampled at 20 Hz (two steps).
SMALL_FLEET_SENSORS = (SMALL_FLEET_OCEAN + "\n[sensors]\npose_std = [0.5, 0.4, 0.05]\n"
                       "velocity_std = [0.05, 0.04, 0.01]\nrate = 50.0\nseed = 11\n")


# ... and thrusters with a lag, a rate limit and the auxiliary anti-windup system (the limits
# bind), in the current.
SMALL_FLEET_LAG = (SMALL_FLEET + "\n[current]\nspeed = 0.6\ndirection = 2.0\n"
                   "\n[actuator]\nmax_force = [300.0, 200.0, 40.0]\ntime_constant = 0.05\n"
                   "max_rate = [4000.0, 3000.0, 1.0e6]\nanti_windup = \"auxiliary\"\n"
                   "anti_windup_gain = 2.0\n")

# ... and a current whose speed and direction vary, and navigation noise with a Gauss-Markov
# bias (sampled every second step), thrusters that clip and Chen, Ge and Ren's anti-windup
# (its nonlinear term is stiff: compared per step and stage, not over a run).
SMALL_FLEET_DRIFT = (SMALL_FLEET + "\n[current]\nspeed = 0.6\ndirection = 2.0\n"
                     "speed_std = 0.2\ndirection_std = 0.3\ntime_constant = 0.05\nseed = 5\n"
                     "\n[actuator]\nmax_force = [300.0, 200.0, 40.0]\nanti_windup = \"chen\"\n"
                     "anti_windup_threshold = 0.05\n\n[sensors]\npose_std = [0.5, 0.4, 0.05]\nrate = 50.0\nseed = 11\n"
                     "bias_std = [0.3, 0.2, 0.02, 0.05, 0.04, 0.01]\nbias_time_constant = 0.1\n")

# ... and obstacles that move (one at a constant velocity, one along waypoints), with the
# braking term of Ge and Cui.
SMALL_FLEET_MOVING = (SMALL_FLEET.replace(
    "center = [60.0, 40.0]\nradius = 8.0\n",
    "center = [60.0, 40.0]\nradius = 8.0\nvelocity = [-0.3, 0.2]\n").replace(
    "center = [20.0, 30.0]\nradius = 5.0\n",
    "radius = 5.0\npath = [[20.0, 30.0], [26.0, 22.0], [40.0, 25.0]]\nspeed = 1.5\n")
    .replace("[planner]\n", "[planner]\nmoving_obstacle_term = \"ge_cui\"\nmax_deceleration = 0.3\n"))

# ... on a circle, with a formation change blending during the compared times.
SMALL_FLEET_CIRCLE = (SMALL_FLEET.replace(
    "position = [0.0, 0.0]\nheading = 0.4\nspeed = 0.9433981132056603\n",
    "kind = \"circle\"\ncenter = [10.0, 40.0]\nradius = 45.0\nstart_angle = -1.8\n"
    "speed = 1.2\n")
    + "\n[[formation.change]]\ntime = 4.0\noffsets = [[14.0, 0.0], [0.0, 7.0], [0.0, -7.0]]\n"
    "blend_time = 30.0\n")

# ... on a lawnmower with clothoid transitions, without the feed-forward.
SMALL_FLEET_MOWER = (SMALL_FLEET.replace(
    "position = [0.0, 0.0]\nheading = 0.4\nspeed = 0.9433981132056603\n",
    "kind = \"lawnmower\"\norigin = [-8.0, -6.0]\nheading = 0.4\nleg_length = 12.0\n"
    "spacing = 40.0\nlegs = 3\ntransition_length = 6.0\ntransition_shape = \"clothoid\"\n"
    "speed = 1.0\n").replace("[planner]\n", "[planner]\nfeedforward = false\n"))

# ... with the safety-barrier filter (its SPEM prediction, the obstacles as barriers, a robust
# margin), hulls of 0.5 m: agents 0 and 1, 1-4.5 m apart, meet their barrier in some states.
SMALL_FLEET_SAFE = (SMALL_FLEET + "\n[safety]\nfilter = \"barrier\"\nmargin = 0.5\nk1 = 4.0\n"
                    "k0 = 4.0\nprediction = \"spem\"\nrobust_margin = 0.2\n"
                    "\n[vehicle]\nradius = 0.5\n")

# ... and a heterogeneous fleet: every agent its own M and damping (the controller knows
# each agent's own M).
SMALL_FLEET_HETERO = (SMALL_FLEET_OCEAN + "\n[vehicle]\nmass = [[215.0, 215.0, 80.0], "
                      "[180.0, 200.0, 60.0], [260.0, 240.0, 95.0]]\n"
                      "damping_linear = [[100.0, 200.0, 50.0], [80.0, 150.0, 40.0], "
                      "[120.0, 260.0, 60.0]]\n"
                      "damping_quadratic = [100.0, 300.0, 50.0]\n")


def paper_params():
    p, _ = flotilla.load_scenario("paper").params()
    return p


def small_params(text):
    p, _ = flotilla.parse_scenario(text).params()
    return p


def sizes(p):
    return p.offsets.shape[0], p.rbf_centres.shape[0]


# ---------------------------------------------------------------------------
# Layout conversion
# ---------------------------------------------------------------------------

def to_twin(x, p) -> dict:
    """The twin's state dict (copies) of the engine's flat state x: weights W^T -> W."""
    s = unpack(x, *sizes(p))
    d = {k: np.array(getattr(s, k), dtype=float, copy=True) for k in State._fields}
    d["weights"] = np.ascontiguousarray(d["weights"].transpose(0, 2, 1))
    return d


def from_twin(d, p) -> np.ndarray:
    """The engine's flat state of the twin's state dict: weights W -> W^T."""
    n, n_rbf = sizes(p)
    x = np.zeros(state_size(n, n_rbf))
    s = unpack(x, n, n_rbf)
    for k in State._fields:
        v = d[k].transpose(0, 2, 1) if k == "weights" else d[k]
        getattr(s, k)[...] = v
    return x


def test_layout_conversion_round_trips():
    """to_twin / from_twin are inverse, and W^T of the engine is the transpose of W: weight
    (agent i, node j, axis a) of the twin sits at flat offset ... + (i*3 + a)*P + j."""
    p = small_params(SMALL_FLEET)
    n, n_rbf = sizes(p)
    x = np.arange(state_size(n, n_rbf), dtype=float)
    d = to_twin(x, p)
    assert d["weights"].shape == (n, n_rbf, 3)
    np.testing.assert_array_equal(from_twin(d, p), x)
    w0 = 3 * n + 3 * n + 2 * n + 2 * n + n + 3 * n * 3  # offset of the weights block
    i, j, a = 2, 5, 1
    assert d["weights"][i, j, a] == x[w0 + (i * 3 + a) * n_rbf + j]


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
    n, n_rbf = sizes(p)
    x = np.zeros(state_size(n, n_rbf))
    s = unpack(x, n, n_rbf)
    q_slot, p_slot = twin.reference_slots(t, p)
    q = q_slot + rng.uniform(-2.0, 2.0, (n, 2))
    v = p_slot + rng.uniform(-0.5, 0.5, (n, 2))

    # agent repulsion: agent 1 close to agent 0
    q[1] = q[0] + rng.uniform(1.0, 4.5) * _unit(rng.uniform(-np.pi, np.pi))

    obstacles = twin.obstacles_at(t, p)[0]  # where they are at t (they may move)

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
    s.weights[:] = rng.normal(0.0, 0.5, (n, n_rbf, 3)).transpose(0, 2, 1)  # W -> W^T
    s.integrals[:] = rng.uniform(0.0, 10.0, (n, 4))
    ep = prepare(p)
    if ep.use_lag:  # thrusters' state near the limits, some beyond them (clipped)
        s.thrust[:] = rng.uniform(-1.5, 1.5, (n, 3)) * np.where(np.isfinite(p.max_force),
                                                                 p.max_force, 500.0)
    if ep.use_windup:  # both branches of the auxiliary system: |zeta| below and above sigma
        s.windup[:] = rng.normal(0.0, 0.2, (n, 3))
        s.windup[0] = 0.2 * p.anti_windup_threshold / np.sqrt(3.0)
    if ep.use_bias:
        s.sensor_bias[:] = rng.normal(0.0, 1.0, (n, 6)) * p.bias_std
    if ep.use_variation:
        s.current_offset[:] = rng.normal(0.0, 1.0, 2) * p.current_std
    return x


def active_fields(p):
    """The State fields a step changes for these parameters (the last four only when their
    section switches them on)."""
    ep = prepare(p)
    off = {"thrust": not ep.use_lag, "windup": not ep.use_windup,
           "sensor_bias": not ep.use_bias, "current_offset": not ep.use_variation}
    return [k for k in State._fields if not off.get(k, False)]


def branches(t, s, p):
    """Which branches a state exercises, computed with the twin's own geometry."""
    q, v = s["vsp_position"], s["vsp_velocity"]
    d_pair = np.linalg.norm(q[:, None] - q[None], axis=-1)
    np.fill_diagonal(d_pair, np.inf)
    p_t = p._replace(obstacles=twin.obstacles_at(t, p)[0])
    _, _, d, n_hat, active = twin.obstacle_geometry(q, p_t)
    q_slot, p_slot = twin.reference_slots(t, p)
    a = twin.attraction(q, v, q_slot, p_slot, p)
    wt = twin.saddle_tangent(q, q_slot, p_slot, a, n_hat, active, p_t)
    w = np.linalg.norm(wt, axis=-1)  # |w t_hat| = w
    for arr in (d_pair, d):  # no exact boundary points
        assert not np.any(np.abs(arr - p.r_safe) < 1e-6)
    return {
        "agent_repulsion": bool(np.any(d_pair <= p.r_safe)),
        "obstacle_in_cone": bool(np.any(active & (w > 0.0) & (w <= 1.0 + 1e-15))),
        "obstacle_off_cone": int(np.sum(active & (w == 0.0))),
    }


def _close(a, b, what, rtol=RTOL, tag="rhs", per_axis=True):
    """a == b to ``rtol`` with an absolute floor of rtol times the largest |b| (module
    docstring); records and returns the largest difference scaled by that magnitude.

    With ``per_axis`` (the default) the largest magnitude is taken per component of the last
    axis ([x, y, psi], [u, v, r], the four integrals, ...), so that a heading (O(1) rad) is
    not judged against a floor set by positions of hundreds of metres; ``per_axis=False``
    takes it over the whole array (the RBF features, whose last axis is the node)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), what
    if b.size == 0:
        return 0.0
    if per_axis and b.ndim >= 2:
        scale = np.max(np.abs(b.reshape(-1, b.shape[-1])), axis=0)
    else:
        scale = np.full(b.shape[-1:] if b.ndim else (), np.max(np.abs(b)))
    err = np.abs(a - b)
    bad = err > rtol * np.abs(b) + rtol * scale
    if np.any(bad):
        raise AssertionError(f"{tag}: {what}: {int(bad.sum())} of {b.size} entries differ by more "
                             f"than rtol = {rtol:g} (+ floor); largest |a - b| / scale = "
                             f"{float(np.max(err / np.where(scale > 0, scale, 1.0))):.3e}\n"
                             f"a = {a}\nb = {b}")
    return float(np.max(err / np.where(scale > 0, scale, 1.0)))


def compare_rhs(t, x, p, where, ep=None):
    """engine.step.rhs against twin.rhs at (t, x): every derivative and every output."""
    ep = prepare(p) if ep is None else ep
    x_in = x.copy()
    x_dot, out = rhs(t, x, ep)
    np.testing.assert_array_equal(x, x_in)  # rhs does not write its input
    ds_t, out_t = twin.rhs(t, to_twin(x, p), p)
    got = to_twin(x_dot, p)  # d/dt W^T -> d/dt W
    worst = 0.0
    for key in State._fields:
        worst = max(worst, _close(got[key], ds_t[key], f"{where}: d/dt {key}"))
    twin_out = dict(out_t, psi_d_dot=ds_t["psi_d"])
    assert set(OUTPUT_KEYS) == set(out._fields)
    for key in OUTPUT_KEYS:
        worst = max(worst, _close(getattr(out, key), twin_out[key], f"{where}: {key}"))
    return worst


# ---------------------------------------------------------------------------
# Pointwise comparison
# ---------------------------------------------------------------------------

# Paper: t up to 320 s covers the wide funnel at start-up and the narrow one later, and the
# times when the slots pass O2/O3 (t ~ 70-130 s) and O1 (t ~ 240-320 s).
CASES = [("paper", None, 6, (0.0, 320.0)),
         ("small-remedy", SMALL_FLEET, 5, (0.0, 20.0)),
         ("small-printed", SMALL_FLEET_PRINTED, 5, (0.0, 20.0)),
         ("small-ocean", SMALL_FLEET_OCEAN, 5, (0.0, 20.0)),
         ("small-sensors", SMALL_FLEET_SENSORS, 5, (0.0, 20.0)),
         ("small-hetero", SMALL_FLEET_HETERO, 5, (0.0, 20.0)),
         ("small-lag", SMALL_FLEET_LAG, 5, (0.0, 20.0)),
         ("small-drift", SMALL_FLEET_DRIFT, 5, (0.0, 20.0)),
         ("small-moving", SMALL_FLEET_MOVING, 5, (0.0, 20.0)),
         ("small-circle", SMALL_FLEET_CIRCLE, 5, (0.0, 20.0)),
         ("small-mower", SMALL_FLEET_MOWER, 5, (0.0, 30.0)),
         ("small-safe", SMALL_FLEET_SAFE, 8, (0.0, 20.0))]


@pytest.fixture(scope="module")
def base_params():
    return {name: (paper_params() if text is None else small_params(text))
            for name, text, _, _ in CASES}


@pytest.mark.parametrize("name,text,n_states,t_range", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_rhs_matches_twin(base_params, name, text, n_states, t_range, method):
    p = method_params(base_params[name], method)
    ep = prepare(p)
    assert ep.separable and not ep.use_cells  # the production path for these fleets
    rng = np.random.default_rng([20240531, METHODS.index(method), len(name)])
    seen = {"agent_repulsion": 0, "obstacle_in_cone": 0, "obstacle_off_cone": 0}
    for j in range(n_states):
        t = float(rng.uniform(*t_range))
        x = random_state(p, t, rng)
        for key, hit in branches(t, to_twin(x, p), p).items():
            seen[key] += hit
        compare_rhs(t, x, p, f"{name}/{method} state {j} t={t:.3f}", ep)
    assert seen["agent_repulsion"] == n_states
    assert seen["obstacle_in_cone"] == n_states
    if p.offsets.shape[0] > 4:  # agents 3 and 4 (both ways of missing the cone)
        assert seen["obstacle_off_cone"] >= 2 * n_states


def test_method_switches_act(base_params):
    """The three methods give different derivatives at the same state (the switches reach
    the compiled core), and the comparison above is not vacuous for them."""
    p0 = base_params["paper"]
    x = random_state(p0, 3.0, np.random.default_rng(7))
    derivs = {m: rhs(3.0, x, prepare(method_params(p0, m)))[0] for m in METHODS}
    assert not np.array_equal(derivs["CNL-FC"], derivs["CNL"])
    assert not np.array_equal(derivs["CNL-FC"], derivs["NNL"])
    # NNL changes only the weight law (eq. 54, composite = 0): every other field is the same.
    n, n_rbf = sizes(p0)
    a, b = unpack(derivs["CNL-FC"], n, n_rbf), unpack(derivs["NNL"], n, n_rbf)
    for key in State._fields:
        if key != "weights":
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_remedy_switch_acts(base_params):
    """With a VSP in the saddle cone, remedy on and off differ in tau (and the twin agrees)."""
    p1 = base_params["small-remedy"]
    p0 = p1._replace(saddle_remedy=0)
    x = random_state(p1, 5.0, np.random.default_rng(11))
    tau1 = rhs(5.0, x, prepare(p1))[1].tau
    tau0 = rhs(5.0, x, prepare(p0))[1].tau
    assert not np.array_equal(tau1[2], tau0[2])
    np.testing.assert_array_equal(tau1[:2], tau0[:2])
    compare_rhs(5.0, x, p0, "remedy off")


# ---------------------------------------------------------------------------
# One RK4 step
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", [c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_rk4_step_matches_twin(base_params, name, method):
    """One engine step (VSP stages first, vehicles, closed-form weight RK4) against the
    twin's joint RK4 step, from random states; then the signals the step leaves in the work
    buffers (the first stage at the new state) against the twin's rhs there.

    Tolerance RTOL with the floor, as pointwise: the step end is y + (dt/6)(K1 + 2K2 + 2K3 +
    K4) of four evaluations that each agree to ~1e-15 of their scale; dt = 0.01 scales the
    increments down, so the per-step difference is that of the evaluations or less. The
    closed-form weight step regroups the same RK4 sums (test_engine checks the identity to
    1e-14 on O(1) data). Measured: <= 1e-15 of each component's scale in the state, ~3e-16
    in W. The signals at the new state carry one more cancellation: e1 = eta - eta_d is a few
    metres out of positions of hundreds, so an ulp of the new x (~6e-14 m) is ~1e-14 of e1,
    and mu = M[... - R^T h z1 - k2 e2 ...] inherits it: measured 8e-15 (e1), 1.1e-14 (mu),
    below RTOL by a factor of ~100.
    """
    p = method_params(base_params[name], method)
    ep = prepare(p)
    rng = np.random.default_rng([91, METHODS.index(method), len(name)])
    dt = 0.01
    for j in range(2):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        want = twin.rk4_step(t, to_twin(x, p), dt, p)
        ws = new_work(ep, dt)
        evaluate_at(kernels_for(ep), t, x, ep, ws)
        x_new = np.full_like(x, np.nan)
        advance_at(kernels_for(ep), t, x, x_new, dt, t + dt, ws.wc, ep, ws)
        got = to_twin(x_new, p)
        where = f"{name}/{method} state {j}:"
        for key in State._fields:
            _close(got[key], want[key], f"{where} step {key}", tag="step")
        # The step did something to every field in use (the comparison is not of the old
        # state); the discrete ones change only at a new sample (checked in test_ocean).
        old = to_twin(x, p)
        for key in active_fields(p):
            if key not in ("sensor_bias", "current_offset"):
                assert not np.array_equal(got[key], old[key]), key
        # ws holds the first stage at (t + dt, x_new): compare with the twin there.
        ds_t, out_t = twin.rhs(t + dt, want, p)
        _close(ws.e.T, out_t["tracking_error"], f"{where} new tracking_error", tag="step")
        _close(ws.nu_c.T, out_t["nu_c"], f"{where} new nu_c", tag="step")
        _close((ep.mass * ws.acc).T, out_t["control"], f"{where} new control",
               tag="step")
        _close(ws.f_hat.T, out_t["f_estimate"], f"{where} new f_estimate", tag="step")
        _close(ws.dv[0, VSP_P:VSP_P + 2].T, out_t["tau"], f"{where} new tau", tag="step")
        _close(ws.phi[0], out_t["phi"], f"{where} new phi", tag="step",
               per_axis=False)


# ---------------------------------------------------------------------------
# Short closed-loop integration
# ---------------------------------------------------------------------------

def test_short_closed_loop_run_matches_twin():
    """200 RK4 steps of dt = 0.01 s of the compiled loop (engine.loop.integrate) from the
    bundled scenario's initial state, against twin.simulate.

    Tolerance: each step adds a difference of a few ulps (see the module docstring), and the
    loop propagates it with the growth of the error dynamics. In these first 2 s the loop is
    at its stiffest: the VSPs reverse (psi_d swings by ~pi, |psi_d_dot| up to ~10 rad/s), the
    Levant differentiator runs with ka = 100 through sqrt|nu_e - nu_c|, whose slope is
    unbounded at each zero crossing, and the finite-time terms |x|^0.6 likewise. Round-off
    grows accordingly: measured, the largest difference after 200 steps is ~3e-14 of the
    component's scale (the yaw rate r, scale ~0.1 rad/s, against rates of O(1)-O(10) that
    feed it; ~1e-14 in nu_e, nu_hat, ~3e-15 in W and nu_g; 4e-14 in the recorded control
    mu at the end, through the gains h z1, k2 e2 of eq. 50); pose and the VSP states agree
    bit for bit here (the velocity differences, ~1e-15 m/s times dt, are below an ulp of
    positions of ~200 m, and the planner does not see the vehicles). We allow
    ``rtol = 1e-10`` with an absolute floor of 1e-10 times each component's largest
    magnitude: three orders of magnitude above the measured round-off growth, and still many
    orders below the effect of any formula difference (which changes the state by
    O(dt) = 1e-2 relative per step).
    """
    sc = flotilla.load_scenario("paper")
    p, w = sc.params()
    ini = sc.initial()
    x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"],
                       ini["vsp_velocity"])
    dt, n_steps = 0.01, 200
    raw = integrate(p, w, x0, dt, n_steps * dt, 0.5)
    assert raw.failure is None and raw.steps == n_steps
    s_twin = twin.simulate(to_twin(x0, p), p, dt, n_steps)
    got = to_twin(raw.final_state, p)
    assert np.all(np.isfinite(raw.final_state))
    for key in State._fields:
        _close(got[key], s_twin[key], f"run {key}", rtol=1e-10, tag="run")
    # the run did something: VSPs moved, weights learnt, integrals accumulated
    assert np.max(np.abs(got["weights"])) > 0.0
    assert np.all(got["integrals"][:, 0] > 0.0)
    assert np.max(np.abs(got["vsp_position"] - to_twin(x0, p)["vsp_position"])) > 1.0
    # The last saved sample is the final state and the signals there (first stage at T).
    rec = raw.record
    assert rec.time[-1] == pytest.approx(n_steps * dt, abs=1e-12)
    _, out_t = twin.rhs(n_steps * dt, s_twin, p)
    np.testing.assert_array_equal(rec.pose[-1], unpack(raw.final_state, *sizes(p)).pose)
    for field, key in (("tracking_error", "tracking_error"), ("control", "control"),
                       ("f_estimate", "f_estimate"), ("virtual_control", "nu_c")):
        _close(getattr(rec, field)[-1], out_t[key], f"run record {field}", rtol=1e-10,
               tag="run")



def test_the_ocean_case_exercises_the_current_and_the_limits(base_params):
    """In the small-ocean case the limits bind at some of the compared states (applied !=
    command) and the current changes f (the comparison above would not see a missing term
    otherwise)."""
    p = base_params["small-ocean"]
    ep = prepare(p)
    assert ep.use_current and ep.use_limits
    rng = np.random.default_rng([20240531, 0, len("small-ocean")])
    clipped = changed = 0
    for _ in range(5):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        _, out = rhs(t, x, ep)
        clipped += int(np.sum(out.applied_control != out.control))
        s = to_twin(x, p)
        still = twin.plant_f(s["velocity"], p)
        changed += int(np.sum(np.abs(out.f - still) > 1e-6))
    assert clipped > 0 and changed > 0


def test_the_sensor_case_feeds_the_noise_to_the_controller_only(base_params):
    """Same states, with and without the noise: the control differs, the true plant's f and
    the true tracking error do not (the comparison above would not see noise both sides
    forgot)."""
    noisy, clean = base_params["small-sensors"], base_params["small-ocean"]
    rng = np.random.default_rng(5)
    x = random_state(noisy, 3.0, rng)
    _, a = rhs(3.0, x, prepare(noisy))
    _, b = rhs(3.0, x, prepare(clean))
    assert np.all(a.control != b.control)
    np.testing.assert_array_equal(a.f, b.f)
    np.testing.assert_array_equal(a.tracking_error, b.tracking_error)


def test_the_lag_case_exercises_lag_and_rate_limit(base_params):
    """In the small-lag case, at the compared states, the rate limit binds on some axes and
    not on others and the applied force is the clipped thrusters' state (not the command)."""
    p = base_params["small-lag"]
    ep = prepare(p)
    assert ep.use_lag and ep.use_windup and ep.use_limits and not ep.windup_chen
    rng = np.random.default_rng([20240531, 0, len("small-lag")])
    at_rate = free = 0
    for _ in range(5):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        x_dot, out = rhs(t, x, ep)
        s, ds = to_twin(x, p), to_twin(x_dot, p)
        rate = np.abs(ds["thrust"])
        at_rate += int(np.sum(rate == np.broadcast_to(p.max_rate, rate.shape)))
        free += int(np.sum(rate < np.broadcast_to(p.max_rate, rate.shape)))
        np.testing.assert_allclose(out.applied_control,  # M (M^-1 tau): an ulp
                                   np.clip(s["thrust"], -p.max_force, p.max_force), rtol=1e-15)
        assert np.any(out.applied_control != out.control)
    assert at_rate > 0 and free > 0


def test_the_drift_case_exercises_both_branches_of_chens_system(base_params):
    """In the small-drift case the compared states have |zeta| below and above sigma (both
    branches of the 'chen' form), and its nonlinear term changes zeta_dot."""
    p = base_params["small-drift"]
    ep = prepare(p)
    assert ep.use_windup and ep.windup_chen and ep.use_bias and ep.use_variation
    rng = np.random.default_rng([20240531, 0, len("small-drift")])
    inside = outside = 0
    for _ in range(5):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        linear = prepare(p._replace(anti_windup=1))
        a = to_twin(rhs(t, x, ep)[0], p)["windup"]
        b = to_twin(rhs(t, x, linear)[0], p)["windup"]
        norm = np.linalg.norm(to_twin(x, p)["windup"], axis=1)
        inside += int(np.sum(norm < p.anti_windup_threshold))
        outside += int(np.sum(norm >= p.anti_windup_threshold))
        np.testing.assert_array_equal(a[norm < p.anti_windup_threshold],
                                      b[norm < p.anti_windup_threshold])
        assert np.all(a[norm >= p.anti_windup_threshold] != b[norm >= p.anti_windup_threshold])
    assert inside > 0 and outside > 0


def test_the_moving_case_exercises_the_moving_discs_and_the_braking_term(base_params):
    """At the compared states the obstacles are away from their t = 0 centres, and the
    braking term changes tau of the VSP near an obstacle (agent 2) in some states."""
    p = base_params["small-moving"]
    ep = prepare(p)
    assert ep.use_moving and ep.braking
    rng = np.random.default_rng([20240531, 0, len("small-moving")])
    changed = 0
    for _ in range(5):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        assert np.all(np.abs(twin.obstacles_at(t, p)[0][:, :2] - p.obstacles[:, :2]) > 0)
        a = rhs(t, x, ep)[1].tau
        b = rhs(t, x, prepare(p._replace(moving_obstacle_term=0)))[1].tau
        changed += int(np.any(a[2] != b[2]))
        np.testing.assert_array_equal(a[:2], b[:2])
    assert changed > 0


@pytest.mark.parametrize("name", ["small-lag", "small-drift", "small-moving", "small-circle",
                                  "small-mower"])
def test_short_run_with_the_world_on_matches_twin(base_params, name):
    """100 RK4 steps of the compiled loop against twin.simulate with the lag, the rate limit,
    the anti-windup system, the varying current and the biased, sampled sensors: the
    discrete states (bias, current offsets) step at the same samples, bit for bit in their
    draws; everything else to the round-off bound of the paper's run (1e-10 with the floor)."""
    # Chen's nonlinear term is stiff (control.anti_windup): the run uses the linear form.
    sc = flotilla.parse_scenario({"small-lag": SMALL_FLEET_LAG, "small-moving": SMALL_FLEET_MOVING,
                                  "small-circle": SMALL_FLEET_CIRCLE,
                                  "small-mower": SMALL_FLEET_MOWER,
                                  "small-drift": SMALL_FLEET_DRIFT.replace('"chen"',
                                                                           '"auxiliary"')}[name])
    p, w = sc.params()
    ini = sc.initial()
    x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"],
                       ini["vsp_velocity"])
    dt, n_steps = 0.01, 100
    raw = integrate(p, w, x0, dt, n_steps * dt, 0.5)
    assert raw.failure is None and raw.steps == n_steps
    s_twin = twin.simulate(to_twin(x0, p), p, dt, n_steps)
    got = to_twin(raw.final_state, p)
    for key in active_fields(p):
        _close(got[key], s_twin[key], f"{name} run {key}", rtol=1e-10, tag="run")
    start = to_twin(x0, p)
    if name == "small-drift":  # the discrete states moved (50 and 100 samples)
        assert not np.array_equal(got["sensor_bias"], start["sensor_bias"])
        assert not np.array_equal(got["current_offset"], start["current_offset"])
    elif name == "small-lag":
        assert np.max(np.abs(got["thrust"])) > 0.0 and np.max(np.abs(got["windup"])) > 0.0


def test_the_safe_case_exercises_the_filter(base_params):
    """At the compared states of the small-safe case the filter changes the command of some
    agents and leaves others bit for bit (both branches), and the twin agrees (above)."""
    p = base_params["small-safe"]
    ep = prepare(p)
    assert ep.use_safety and ep.safety_spem
    rng = np.random.default_rng([20240531, 0, len("small-safe")])
    changed = kept = 0
    for _ in range(8):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        a = rhs(t, x, ep)[1].control
        b = rhs(t, x, prepare(p._replace(safety=0)))[1].control
        diff = np.any(a[:, :2] != b[:, :2], axis=1)
        changed += int(diff.sum())
        kept += int((~diff).sum())
        np.testing.assert_array_equal(a[:, 2], b[:, 2])  # the yaw command is never touched
    assert changed > 0 and kept > 0
