"""The run monitors of metrics.json, recomputed with NumPy from a record saved at every step.

The compiled loop updates its monitors (minima, maxima, timers) at *every* integration step,
inside the engine, and ``metrics.json`` reports them. Here each run saves every step
(``simulation.save_interval = simulation.dt``), so the saved Dataset holds every state the
monitors saw (the initial state at t = 0 included), and every monitor is recomputed from it
with plain NumPy, independently of ``flotilla.metrics`` and of the engine's code, from the
definitions in docs/results.md and the scenario's own values:

* min distance of the AUVs to each obstacle centre, and its agent;
* min inter-agent AUV distance, its pair and its time;
* error ranges per agent and axis over t >= ``simulation.transient``;
* settling times, funnel margin, max |control| per agent and axis;
* RBF grid exit time (the box built from the scenario's ``[rbf]`` values);
* max heading-rate demand |psi_d_dot| (not saved: recomputed with the NumPy twin's planner,
  tests/twin.py, from the saved VSP states);
* obstacle windows (from the saved VSP positions), stall events.

Only the public API is used (``flotilla.load_scenario``, ``Scenario.with_value``,
``flotilla.simulate``, ``Result.dataset``, ``Result.metrics``, and the scenario's own values
``scenario[section][key]``, ``scenario.obstacles``) and the twin, whose planner parameters
are built here from those values, so these tests do not depend on how the engine is written.

Conventions (docs/results.md, ``flotilla.metrics``):

* Samples: sample k is the state after integration step k, at t_k = k dt; sample 0 is the
  initial state. Extrema (distances, margins, controls, heading rates, error ranges) are over
  all samples, t = 0 included.
* Timers (grid exit time, stall timer) count dt for each step k >= 1 whose state is in the
  condition: step k stands for the interval ((k-1) dt, k dt]; the initial state has length 0.
* Obstacle windows: [t_first, t_last] of each run of integration steps k >= 1 at which some
  VSP is within R_s of an obstacle boundary (``flotilla.metrics.windows``: step k+1 at time
  (k+1) dt), rounded to 10 decimals.
* Settling time: the time of the first sample of the final run of samples at which every
  |e1 component| <= settle_band; 0 if that run starts at t = 0, null if the last sample is
  outside the band.

Tolerances: a monitor that *selects* a saved number (an extremum of the saved tracking
errors or controls, a time of the saved grid) is compared for exact equality; indices
(agents, pairs) exactly. A quantity that is *computed* from saved numbers is compared at the
round-off of that computation (each tolerance is stated where it is used).
"""

from __future__ import annotations

import copy
import math
import os
import sys
import types

import numpy as np
import pytest

import flotilla
from flotilla.dataset import stacked

sys.path.insert(0, os.path.dirname(__file__))
import twin  # noqa: E402

#: Distances sqrt(dx^2 + dy^2) and margins (m - |e|)/m recomputed here from the same saved
#: float64 positions / errors as the engine used: each is a handful of correctly rounded IEEE
#: operations, so the two sides agree to a few ulps (~1e-16 relative) whatever the order of
#: operations (e.g. hypot or norm instead of sqrt of a sum); at present they agree exactly.
#: 1e-12 leaves four orders of magnitude for that, and is still four orders below the
#: smallest real difference these runs can show: the minimum against the runner-up sample
#: (the neighbouring step at a smooth minimum, ~a dt^2 / 2 away) differs by >= 3e-8 relative
#: here (asserted below, with 1e-9), so a monitor one step off, or missing a step, fails.
RTOL_GEOMETRY = 1e-12

#: psi_d_dot is recomputed with the twin's planner (tau of eq. 44 with the repulsions and the
#: saddle remedy) from the saved q and p: the same formulas in another order of operations
#: (test_twin_compare.py measures ~1e-15 relative for tau; at present the maxima here agree
#: exactly), amplified by the cancellation in p_x tau_y - p_y tau_x where tau is nearly along
#: p, and by 1/|p|^2 where a VSP nearly stops (|p| ~ 0.05 m/s in the stall case). 1e-9
#: relative leaves several orders of magnitude for that and stays far below what a real
#: difference does to the maxima in these runs (measured: the reference slots taken at
#: t + dt, >= 4e-5 relative in every run; no agent repulsion, 0.14-0.73 where VSPs come
#: within R_s; no saddle remedy, 0.02). The absolute floor (1e-9 of the largest rate of the
#: run) covers agents whose VSP runs straight (max ~ 0).
RTOL_HEADING = 1e-9

#: Times the engine accumulates (grid exit time sums dt per step, the stall timer too): n
#: additions of dt carry a rounding of at most n * T * 1.1e-16 ~ 7e-12 s (n = 2500 steps,
#: T = 25 s here; measured ~1e-14 s); one step too many or too few is dt = 0.01 s.
ATOL_TIME = 1e-9


# ---------------------------------------------------------------------------
# Scenarios, each saved at every step
# ---------------------------------------------------------------------------

# (b) Three AUVs whose VSPs pass within R_s (2.5 m here) of two obstacles, in two windows
# inside the run: VSP 3 passes beside O2 at t ~ 5.9-6.5 s; VSP 1 meets O1 nearly head-on (its
# slot runs 0.8 m from the centre, through the disc) and goes round it from t ~ 6.7 s to
# ~ 15-16 s. The saddle remedy acts there, at the VSP's largest heading-rate demand
# ("tangential" and "none" give other paths).
# Agent 2 starts exactly on its slot with the slot's speed (settled from t = 0), the others
# start off their slots. The narrow RBF grid (u up to 1.6 m/s at a slot speed of 1.5 m/s,
# |r| <= 0.3 rad/s) is left for part of the run by some agents and not at all by others.
# Non-default transient and settle band, so that the monitors must read them.
OBSTACLES = """
[simulation]
duration = 18.0
dt = 0.01
save_interval = 0.01
transient = 3.0
settle_band = 0.1

[reference]
position = [0.0, 0.0]
velocity = [1.5, 0.0]

[formation]
offsets = [[10.0, 0.0], [-5.0, 8.0], [-5.0, -8.0]]

[[obstacle]]
center = [24.0, 0.8]
radius = 2.0

[[obstacle]]
center = [3.0, -11.0]
radius = 1.5

[initial]
pose = [[9.0, 1.0, 0.3], [-5.0, 8.0, 0.0], [-7.0, -6.5, -0.8]]
velocity = [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 0.0, 0.0]]

[planner]
safety_radius = 2.5
saddle_remedy = "{remedy}"

[rbf]
nodes = [3, 3, 2]
u_range = [-1.0, 1.6]
v_range = [-0.5, 0.5]
r_range = [-0.3, 0.3]
"""

# Stall detector: slots crawl at 0.01 m/s (below stall_speed) and the VSPs start faster and
# slow down (c2 = 0.5 1/s). VSP 2 falls below stall_speed at t ~ 1.6 s, VSP 1 at ~ 3 s: both
# stall (stall_ends_run = false, so the run goes on). VSP 3 starts at 2 m/s, is slow for
# only ~0.7 s < stall_time around its reversal at t ~ 4.1-4.7 s (the timer must reset), where
# it turns sharply (|psi_d_dot| up to ~60 rad/s), and stalls from t ~ 22 s. stall_time =
# 1.005 s is not a multiple of dt, so whether the timer reaches it does not depend on the
# rounding of a sum of dt. The r axis has one RBF node: the grid box is then the single
# value r = 0 (the middle of r_range).
STALL = """
obstacle = []

[simulation]
duration = 25.0
dt = 0.01
save_interval = 0.01
transient = 6.005
stall_speed = 0.05
stall_time = 1.005
stall_ends_run = false

[reference]
position = [0.0, 0.0]
velocity = [0.01, 0.0]

[formation]
offsets = [[10.0, 0.0], [-5.0, 8.0], [-5.0, -8.0]]

[initial]
pose = [[10.0, 0.0, 0.0], [-5.0, 8.0, 1.0], [-5.0, -8.0, 0.2]]
vsp_velocity = [[0.3, 0.0], [0.05, 0.1], [2.0, 0.5]]

[rbf]
nodes = [3, 3, 1]
r_range = [-1.0, 1.0]
"""


def fleet64_text() -> str:
    """64 AUVs on an 8 x 8 lattice (12 m apart): from 64 agents on the engine finds the
    closest pair and the agent repulsion with a cell list. Agents 4 and 5 (front rank, 12 m
    apart across the direction of travel) start with VSP velocities toward each other and
    pass within a few metres mid-run: the minimum pair is theirs, at t > 0. The others start
    near their slots (seeded jitter) with the reference velocity."""
    rng = np.random.default_rng(20240607)
    spacing = 12.0
    offsets, poses, vsp_vel = [], [], []
    for rank in range(8):
        for j in range(8):
            lx, ly = (3.5 - rank) * spacing, (j - 3.5) * spacing
            offsets.append([lx, ly])
            dx, dy = rng.uniform(-1.0, 1.0, 2)
            poses.append([lx + dx, ly + dy, float(rng.uniform(-0.5, 0.5))])
            vsp_vel.append([1.0, 0.0])
    poses[3][:2] = offsets[3]
    poses[4][:2] = offsets[4]
    vsp_vel[3] = [1.0, 2.5]
    vsp_vel[4] = [1.0, -2.5]

    def rows(a):
        return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in a) + "]"

    return f"""
obstacle = []

[simulation]
duration = 5.0
dt = 0.01
save_interval = 0.01
transient = 2.5

[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]

[formation]
offsets = {rows(offsets)}

[initial]
pose = {rows(poses)}
vsp_velocity = {rows(vsp_vel)}

[rbf]
nodes = [3, 3, 2]
"""


# VSP 1 starts within R_s of an obstacle (d = 3 m < R_s = 5 m at t = 0) and leaves its range
# at t ~ 3.9 s, moving on with its slot; VSP 2 stays far from it.
WINDOW_AT_START = """
[simulation]
duration = 6.0
dt = 0.01
save_interval = 0.01

[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]

[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]

[[obstacle]]
center = [10.0, -5.0]
radius = 2.0

[initial]
pose = [[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0]]
"""


def every_step(sc):
    return sc.with_value("simulation.save_interval", sc["simulation"]["dt"])


def make_scenario(name, tmp_dir):
    """(scenario, method) of a case, saved at every step."""
    if name.startswith("paper-"):
        # (a) The bundled paper scenario cut to 15 s: start-up reversals (|psi_d_dot| up to
        # ~10 rad/s), AUV pairs passing close (agents 2 and 5 at ~0.35 m), grid exits, one
        # agent still unsettled at the end. 10 s transient: 5 s of error ranges.
        sc = flotilla.load_scenario("paper").with_value("simulation.duration", 15.0)
        return every_step(sc), name[len("paper-"):]
    if name.startswith("obstacles-"):
        remedy, method = name[len("obstacles-"):].split("-", 1)
        text = OBSTACLES.replace("{remedy}", remedy)
    elif name == "stall":
        text, method = STALL, "CNL-FC"
    elif name == "stall-ends-run":
        text, method = STALL.replace("stall_ends_run = false", "stall_ends_run = true"), "CNL-FC"
    elif name == "fleet64":
        text, method = fleet64_text(), "CNL"
    elif name == "window-at-start":
        text, method = WINDOW_AT_START, "CNL-FC"
    else:
        raise AssertionError(name)
    path = tmp_dir / f"{name}.toml"
    path.write_text(text)
    return every_step(flotilla.load_scenario(path)), method


#: The completed runs every monitor test runs on ((c): the three methods on the paper and on
#: the obstacle fleet).
CASES = ["paper-CNL-FC", "paper-CNL", "paper-NNL", "obstacles-tangential-CNL-FC",
         "obstacles-none-NNL", "obstacles-tangential-CNL", "stall", "fleet64"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """runs(name): the case's run, simulated once per module, with its saved arrays as NumPy
    and the scenario values the recomputations need."""
    tmp_dir = tmp_path_factory.mktemp("scenarios")
    cache = {}

    def get(name):
        if name not in cache:
            sc, method = make_scenario(name, tmp_dir)
            res = flotilla.simulate(sc, method=method)
            ds = res.dataset
            cache[name] = types.SimpleNamespace(
                name=name, scenario=sc, method=method, metrics=res.metrics,
                dt=float(sc["simulation"]["dt"]), time=ds.time.values,
                pose=stacked(ds, "pose").values, velocity=stacked(ds, "velocity").values,
                error=stacked(ds, "tracking_error").values, funnel=ds.funnel.values,
                control=stacked(ds, "control").values, q=ds.vsp_position.values, p=ds.vsp_velocity.values,
                obstacles=np.array(sc.obstacles, dtype=float).reshape(-1, 3), n=sc.n_agents)
        return cache[name]

    return get


@pytest.fixture(params=CASES)
def run(request, runs):
    return runs(request.param)


# ---------------------------------------------------------------------------
# Independent recomputations (NumPy only)
# ---------------------------------------------------------------------------

def twin_planner_params(sc):
    """The planner parameters the twin reads, from the scenario's own values (not from the
    engine's Params)."""
    pl, ref = sc["planner"], sc["reference"]
    return types.SimpleNamespace(
        c1=pl["c1"], c2=pl["c2"], k_rep=pl["potential_gain"], r_safe=pl["safety_radius"],
        offsets=np.array(sc["formation"]["offsets"], float),
        ref_position=np.array(ref["position"], float),
        ref_velocity=np.array(ref["velocity"], float), ref_heading=float(ref["heading"]),
        obstacles=np.array(sc.obstacles, float).reshape(-1, 3),
        saddle_remedy={"none": 0, "tangential": 1}[pl["saddle_remedy"]],
        saddle_gain=pl["saddle_gain"], saddle_angle=pl["saddle_angle"])


def grid_box(sc):
    """(lo, hi) (3,) of the RBF grid box over (u, v, r): the extreme centres. Along an axis of
    n > 1 nodes they are the range's ends; one node sits at the middle of the range."""
    rbf = sc["rbf"]
    lo, hi = [], []
    for n_nodes, (a, b) in zip(rbf["nodes"], (rbf["u_range"], rbf["v_range"], rbf["r_range"])):
        if n_nodes > 1:
            lo.append(a)
            hi.append(b)
        else:
            lo.append((a + b) / 2.0)
            hi.append((a + b) / 2.0)
    return np.array(lo, float), np.array(hi, float)


def obstacle_centre_distances(pose, obstacles):
    """(T, N, K) distances of the AUV positions to the obstacle centres."""
    dx = pose[:, :, None, 0] - obstacles[None, None, :, 0]
    dy = pose[:, :, None, 1] - obstacles[None, None, :, 1]
    return np.sqrt(dx * dx + dy * dy)


def pair_distances(pose):
    """(T, M) AUV distances of the pairs (i, j), i < j, in lexicographic order, and the pairs."""
    i, j = np.triu_indices(pose.shape[1], k=1)
    dx = pose[:, i, 0] - pose[:, j, 0]
    dy = pose[:, i, 1] - pose[:, j, 1]
    return np.sqrt(dx * dx + dy * dy), i, j


def vsp_boundary_distances(q, obstacles):
    """(T, N, K) distances of the VSPs to the obstacle boundaries, |q - O_k| - R_k."""
    dx = q[:, :, None, 0] - obstacles[None, None, :, 0]
    dy = q[:, :, None, 1] - obstacles[None, None, :, 1]
    return np.sqrt(dx * dx + dy * dy) - obstacles[None, None, :, 2]


def runs_of(flags):
    """[(first, last), ...] index ranges of the runs of True in a 1-D bool array."""
    out, start = [], None
    for k, f in enumerate(flags):
        if f and start is None:
            start = k
        if not f and start is not None:
            out.append((start, k - 1))
            start = None
    if start is not None:
        out.append((start, len(flags) - 1))
    return out


def heading_rates(r):
    """(T, N) psi_d_dot = d/dt atan2(p_y, p_x) at every sample, from the twin's planner."""
    tp = twin_planner_params(r.scenario)
    out = np.empty(r.q.shape[:2])
    for k, t in enumerate(r.time):
        tau = twin.vsp_input(float(t), r.q[k], r.p[k], tp)
        out[k] = twin.heading_rate(r.p[k], tau)
    return out


def settling_times(r, band):
    """Per agent: time of the first sample of the final run of settled samples (every
    |e1 component| <= band); 0.0 if that run starts at t = 0; None if the last sample is
    unsettled."""
    unsettled = np.any(np.abs(r.error) > band, axis=2)  # (T, N)
    out = []
    for i in range(r.n):
        idx = np.flatnonzero(unsettled[:, i])
        if idx.size == 0:
            out.append(0.0)
        elif idx[-1] == r.time.size - 1:
            out.append(None)
        else:
            out.append(float(r.time[idx[-1] + 1]))
    return out


def stall_events(r):
    """[(agent 1-based, onset)] from the saved VSP speeds: a run of steps k >= 1 with
    |p| < stall_speed whose intervals ((k-1) dt, k dt] add up to >= stall_time; onset = the
    start of the run's first interval (0 when the slow run includes the initial state).
    Only the first event of each agent counts."""
    sim = r.scenario["simulation"]
    slow = np.hypot(r.p[:, :, 0], r.p[:, :, 1]) < sim["stall_speed"]
    need = math.ceil(sim["stall_time"] / r.dt)  # slow steps needed (see STALL: not integral)
    events = []
    for i in range(r.n):
        for first, last in runs_of(slow[:, i]):
            steps = last - max(first, 1) + 1  # the initial state has no interval
            if steps >= need:
                onset = 0.0 if first == 0 else float(r.time[first - 1])
                events.append((i + 1, onset))
                break
    return events


# ---------------------------------------------------------------------------
# The runs
# ---------------------------------------------------------------------------

def test_run_completes_and_saves_every_step(run):
    m = run.metrics
    assert m["status"] == "completed" and m["failure"] is None, m["failure"]
    n_steps = int(round(run.scenario["simulation"]["duration"] / run.dt))
    assert m["steps"] == n_steps and m["saved_samples"] == n_steps + 1
    assert run.time.size == n_steps + 1
    # The saved grid is t_k = k dt (the engine's times, which the monitors used).
    np.testing.assert_allclose(run.time, np.arange(n_steps + 1) * run.dt, rtol=0, atol=1e-9)
    assert run.time[0] == 0.0


# ---------------------------------------------------------------------------
# Distances
# ---------------------------------------------------------------------------

def test_min_distance_to_obstacle_centres_and_agents(run):
    m = run.metrics
    k = run.obstacles.shape[0]
    assert len(m["min_distance_to_obstacle_centre"]) == k
    assert len(m["min_distance_to_obstacle_centre_agent"]) == k
    if k == 0:
        return
    d = obstacle_centre_distances(run.pose, run.obstacles)  # (T, N, K)
    flat = d.reshape(-1, k)
    for j in range(k):
        best = int(np.argmin(flat[:, j]))  # first in (time, agent) order, as a strict < scan
        runner_up = np.partition(flat[:, j], 1)[1]
        # The argmin is unambiguous at the tolerance (else the agent could differ by rounding).
        assert runner_up > flat[best, j] * (1 + 1e3 * RTOL_GEOMETRY)
        assert math.isclose(m["min_distance_to_obstacle_centre"][j], flat[best, j],
                            rel_tol=RTOL_GEOMETRY, abs_tol=0.0), (j, run.name)
        assert m["min_distance_to_obstacle_centre_agent"][j] == best % run.n + 1


def test_min_inter_agent_distance_pair_and_time(run):
    m = run.metrics
    d, i, j = pair_distances(run.pose)  # (T, M)
    flat = d.ravel()
    best = int(np.argmin(flat))  # first in (time, pair) order
    t_best, pair = divmod(best, d.shape[1])
    runner_up = np.partition(flat, 1)[1]
    assert runner_up > flat[best] * (1 + 1e3 * RTOL_GEOMETRY)
    assert math.isclose(m["min_inter_agent_distance"], flat[best], rel_tol=RTOL_GEOMETRY,
                        abs_tol=0.0), run.name
    assert m["min_inter_agent_pair"] == [int(i[pair]) + 1, int(j[pair]) + 1]
    assert m["min_inter_agent_time"] == float(run.time[t_best])


# ---------------------------------------------------------------------------
# Tracking errors, funnel, control
# ---------------------------------------------------------------------------

def test_error_ranges_over_the_transient(run):
    m = run.metrics
    transient = run.scenario["simulation"]["transient"]
    assert m["transient"] == transient
    after = run.time >= transient
    if not after.any():  # the run ended before the transient: null
        assert m["error_range"] is None
        return
    e = run.error[after]  # (T', N, 3)
    expected = np.stack([e.min(axis=0), e.max(axis=0)], axis=-1)  # (N, 3, 2)
    got = np.array(m["error_range"], dtype=float)
    assert got.shape == (run.n, 3, 2)
    # Extrema of saved values: the same numbers, exactly.
    np.testing.assert_array_equal(got, expected)


def test_settling_times(run):
    m = run.metrics
    band = run.scenario["simulation"]["settle_band"]
    assert m["settle_band"] == band
    expected = settling_times(run, band)
    got = m["settling_time"]
    assert len(got) == run.n
    for i, (g, x) in enumerate(zip(got, expected)):
        if x is None:
            assert g is None, (i, g)
        else:
            # metrics.json rounds times to 10 decimals; one step off is dt = 0.01 s.
            assert g is not None and math.isclose(g, x, rel_tol=0.0, abs_tol=ATOL_TIME), \
                (i, g, x)


def test_funnel_margin(run):
    m = run.metrics
    mt = run.funnel[:, None, None]
    margin = (mt - np.abs(run.error)) / mt
    assert math.isclose(m["funnel_margin"], float(margin.min()), rel_tol=RTOL_GEOMETRY,
                        abs_tol=0.0), run.name


def test_max_control(run):
    m = run.metrics
    got = np.array(m["max_control"], dtype=float)
    assert got.shape == (run.n, 3)
    # max |mu| per agent and axis over every step: a saved number, exactly.
    np.testing.assert_array_equal(got, np.abs(run.control).max(axis=0))


# ---------------------------------------------------------------------------
# RBF grid, heading-rate demand
# ---------------------------------------------------------------------------

def test_rbf_grid_exit_time(run):
    m = run.metrics
    lo, hi = grid_box(run.scenario)
    nu = run.velocity[1:]  # steps k >= 1; the initial state counts for 0 s
    outside = np.any((nu < lo) | (nu > hi), axis=2)  # (T - 1, N)
    steps = outside.sum(axis=0)
    got = np.array(m["rbf_grid_exit_time"], dtype=float)
    assert got.shape == (run.n,)
    # The step count exactly (a sum of dt, so round(t / dt) is the number of steps) ...
    np.testing.assert_array_equal(np.round(got / run.dt).astype(int), steps)
    # ... and the time to the rounding of that sum.
    np.testing.assert_allclose(got, steps * run.dt, rtol=0.0, atol=ATOL_TIME)
    # After the transient only (steps whose time t_k >= transient), and the warning from it.
    late = outside & (run.time[1:, None] >= run.scenario["simulation"]["transient"])
    late_steps = late.sum(axis=0)
    got_late = np.array(m["rbf_grid_exit_time_after_transient"], dtype=float)
    np.testing.assert_array_equal(np.round(got_late / run.dt).astype(int), late_steps)
    warned = any("left the RBF grid" in w for w in m["warnings"])
    assert warned == bool(late_steps.max() * run.dt > 1.0 + ATOL_TIME)


def test_max_heading_rate_demand(run):
    m = run.metrics
    rates = np.abs(heading_rates(run))  # (T, N)
    expected = rates.max(axis=0)
    got = np.array(m["max_heading_rate_demand"], dtype=float)
    assert got.shape == (run.n,)
    np.testing.assert_allclose(got, expected, rtol=RTOL_HEADING,
                               atol=RTOL_HEADING * float(expected.max()))


# ---------------------------------------------------------------------------
# Obstacle windows, stalls
# ---------------------------------------------------------------------------

def test_obstacle_windows(run):
    m = run.metrics
    r_safe = run.scenario["planner"]["safety_radius"]
    if run.obstacles.shape[0] == 0:
        assert m["obstacle_windows"] == []
        return
    d = vsp_boundary_distances(run.q, run.obstacles)  # (T, N, K)
    # No VSP is within round-off of R_s at any step, so "d <= R_s" cannot flip by rounding.
    assert np.min(np.abs(d - r_safe)) > 1e-9
    active = np.any(d <= r_safe, axis=(1, 2))
    # Runs of active integration steps k >= 1 (sample k = step k; the initial state is not a
    # step), reported as [t_first, t_last].
    steps = active.copy()
    steps[0] = False
    expected = [[round(float(run.time[a]), 10), round(float(run.time[b]), 10)]
                for a, b in runs_of(steps)]
    assert m["obstacle_windows"] == expected, run.name


def test_stalls(run):
    m = run.metrics
    expected = stall_events(run)
    got = [(s["agent"], s["onset"]) for s in m["stalls"]]
    assert [a for a, _ in got] == [a for a, _ in expected]
    for (a, g), (_, x) in zip(got, expected):
        # onset = t - (sum of dt over the slow steps): the rounding of that sum.
        assert math.isclose(g, x, rel_tol=0.0, abs_tol=ATOL_TIME), (a, g, x)
    warned = [w for w in m["warnings"] if "stalled" in w]
    assert len(warned) == len(expected)


# ---------------------------------------------------------------------------
# The cases exercise what the comparisons above are meant to catch
# ---------------------------------------------------------------------------

def test_runs_are_discriminating(runs):
    """Each comparison above could fail: the runs hold the situations in which a plausible
    monitor bug (skipping t = 0, a wrong transient, a timer that does not reset, a wrong
    grid box, a missing planner term, an off-by-one step) changes the reported value."""
    paper = runs("paper-CNL-FC")
    # Extrema: some reached at t = 0 (heading-rate demand, funnel margin), some later.
    rates = np.abs(heading_rates(paper))
    at = paper.time[np.argmax(rates, axis=0)]
    assert np.any(at == 0.0) and np.any(at > 5.0)
    mt = paper.funnel[:, None, None]
    assert ((mt - np.abs(paper.error)) / mt).min(axis=(1, 2)).argmin() == 0
    stall = runs("stall")
    mt = stall.funnel[:, None, None]
    assert ((mt - np.abs(stall.error)) / mt).min(axis=(1, 2)).argmin() > 0
    # The closest AUV pair is reached mid-run (paper: agents 2 and 5 at ~13.7 s; 64 AUVs,
    # cell-list path: agents 4 and 5 at ~3.9 s, whose VSPs come within R_s).
    assert 1.0 < paper.metrics["min_inter_agent_time"] < 14.0
    fleet = runs("fleet64")
    assert fleet.n >= 64 and fleet.metrics["min_inter_agent_pair"] == [4, 5]
    assert 1.0 < fleet.metrics["min_inter_agent_time"] < 4.5
    assert np.min(np.hypot(*(fleet.q[:, 3] - fleet.q[:, 4]).T)) < 5.0
    # The transient matters: the error ranges over all samples are other ranges.
    for name in ("paper-CNL-FC", "obstacles-tangential-CNL", "stall"):
        r = runs(name)
        assert not np.array_equal(np.array(r.metrics["error_range"])[..., 1], r.error.max(axis=0))
    # Settling: 0 (from t = 0), mid-run, and null (unsettled at the end).
    settle = [x for c in CASES for x in runs(c).metrics["settling_time"]]
    assert 0.0 in settle and None in settle and any(x is not None and x > 5.0 for x in settle)
    # Grid exit: partial (0 < time < duration) and none, within one run.
    for name in ("paper-CNL-FC", "obstacles-tangential-CNL-FC"):
        exit_time = np.array(runs(name).metrics["rbf_grid_exit_time"])
        assert np.any(exit_time == 0.0) and np.any((exit_time > 0.1) & (exit_time < 10.0))
    # One RBF node along r: the box is r = 0 only, left by the turning agents alone.
    assert runs("stall").metrics["rbf_grid_exit_time"][0] == 0.0
    assert min(runs("stall").metrics["rbf_grid_exit_time"][1:]) > 5.0
    # Obstacle windows: two, strictly inside the run; the saddle remedy changes the VSP paths
    # (so its term in the twin's tau matters for psi_d_dot).
    for name in ("obstacles-tangential-CNL-FC", "obstacles-none-NNL"):
        w = runs(name).metrics["obstacle_windows"]
        assert len(w) == 2 and w[0][0] > 1.0 and w[-1][1] < 17.5
    tangential, printed = runs("obstacles-tangential-CNL-FC"), runs("obstacles-none-NNL")
    assert np.abs(tangential.q - printed.q).max() > 0.05
    assert (tangential.metrics["max_heading_rate_demand"]
            != printed.metrics["max_heading_rate_demand"])
    # ... and the remedy's term acts where VSP 1's heading-rate demand is largest: without
    # it, tau at the same saved states gives another maximum.
    no_remedy = copy.copy(tangential)
    no_remedy.scenario = tangential.scenario.with_value("planner.saddle_remedy", "none")
    assert not np.isclose(np.abs(heading_rates(no_remedy))[:, 0].max(),
                          tangential.metrics["max_heading_rate_demand"][0], rtol=1e-3)
    # Stalls: three events at different onsets; VSP 3 is first slow for less than stall_time
    # (the timer must reset before its stall); stall_time is not a whole number of steps.
    assert [s["agent"] for s in stall.metrics["stalls"]] == [1, 2, 3]
    stall_speed = stall.scenario["simulation"]["stall_speed"]
    slow3 = np.hypot(stall.p[:, 2, 0], stall.p[:, 2, 1]) < stall_speed
    spells = runs_of(slow3)
    assert len(spells) == 2 and (spells[0][1] - spells[0][0] + 1) * stall.dt < 1.0
    ratio = stall.scenario["simulation"]["stall_time"] / stall.dt
    assert abs(ratio - round(ratio)) > 0.1


# ---------------------------------------------------------------------------
# The initial state's window, and a run ended by a stall (both once engine bugs)
# ---------------------------------------------------------------------------

def test_obstacle_window_open_at_start(runs):
    r = runs("window-at-start")
    assert r.metrics["status"] == "completed"
    d = vsp_boundary_distances(r.q, r.obstacles)
    active = np.any(d <= r.scenario["planner"]["safety_radius"], axis=(1, 2))
    assert active[0] and not active[-1]  # active from the initial state on, then not
    expected = [[round(float(r.time[a]), 10), round(float(r.time[b]), 10)]
                for a, b in runs_of(active)]
    assert r.metrics["obstacle_windows"] == expected  # from t = 0, not from dt


def test_stalled_run_monitors_match_its_record(runs):
    r = runs("stall-ends-run")
    m = r.metrics
    assert m["status"] == "failed" and m["failure"]["kind"] == "vsp_stalled"
    assert r.time[-1] == m["simulated_time"]
    # Every monitor covers the states the run reports, and only those.
    assert max(m["rbf_grid_exit_time"]) <= m["simulated_time"] + ATOL_TIME
    assert m["min_inter_agent_time"] <= m["simulated_time"]
    test_min_inter_agent_distance_pair_and_time(r)
    test_rbf_grid_exit_time(r)
    test_max_heading_rate_demand(r)


def test_extend_runs_merges_across_chunks():
    """The loop summarises its per-step obstacle flags chunk by chunk (memory does not grow with
    the number of steps): runs that touch across a chunk boundary merge, others do not, and
    the windows are the same as from all the flags at once."""
    from flotilla.engine.monitors import extend_runs
    from flotilla.metrics import windows

    rng = np.random.default_rng(12)
    flags = rng.random(5000) < 0.3
    flags[1999:2002] = True  # a run across the boundary at 2000
    whole: list = []
    extend_runs(whole, flags, 0)
    chunked: list = []
    for k0 in range(0, 5000, 1000):
        extend_runs(chunked, flags[k0:k0 + 1000], k0)
    assert chunked == whole
    assert any(first < 2000 <= last for first, last in whole)
    # every run is maximal and matches the flags
    mask = np.zeros(5000, bool)
    for first, last in whole:
        assert flags[first:last + 1].all()
        assert first == 0 or not flags[first - 1]
        assert last == 4999 or not flags[last + 1]
        mask[first:last + 1] = True
    assert np.array_equal(mask, flags)
    assert windows([[0, 3], [7, 7]], 0.01) == [[0.0, 0.03], [0.07, 0.07]]
