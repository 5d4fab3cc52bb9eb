"""The ocean and the thrusters: a current (relative-velocity hydrodynamics) and thrust limits
(static saturation). The engine's equations are compared with the NumPy twin per step in
tests/test_twin_compare.py (case small-ocean); here: exact solutions, the limits held at every
step, what the keys accept, and that a run without them is the still-water run."""

import json
import math

import numpy as np
import pytest

import flotilla
from flotilla.errors import ScenarioError

V, BETA = 0.5, 0.7  # a current of 0.5 m/s toward 40 degrees from +x
PSI0 = 0.3

DRIFT = f"""
[simulation]
duration = 100.0
dt = 0.01
save_interval = 1.0

[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]

[formation]
offsets = [[10.0, 0.0]]

[initial]
pose = [[10.0, 0.0, {PSI0}]]
velocity = [[{V * math.cos(BETA - PSI0)!r}, {V * math.sin(BETA - PSI0)!r}, 0.0]]

[current]
speed = {V}
direction = {BETA}

[actuator]
max_force = [0.0, 0.0, 0.0]

[funnel]
amplitude = 1000.0
decay = 0.001
"""


def test_an_auv_without_thrust_drifts_with_the_water():
    """Zero thrust (max_force = 0), starting at the water's velocity: the velocity through
    the water stays 0, so the AUV moves with the current, x(t) = x0 + V_c t, exactly (the
    RK4 of a constant velocity), heading and body velocity constant."""
    r = flotilla.simulate(flotilla.parse_scenario(DRIFT))
    assert r.status == "completed", r.failure
    ds = r.dataset
    t = ds.time.values
    want = np.array([10.0, 0.0]) + V * np.array([math.cos(BETA), math.sin(BETA)]) * t[:, None]
    np.testing.assert_allclose(ds.position.values[:, 0], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ds.heading.values[:, 0], PSI0, rtol=0, atol=1e-12)
    assert np.all(ds.applied_control_force.values == 0.0)
    assert np.any(ds.control_force.values != 0.0)  # the controller did ask for thrust
    assert r.metrics["saturated_fraction"] == [1.0]  # at its (zero) limit all along
    assert r.metrics["control_energy"] == [0.0]


@pytest.fixture(scope="module")
def limited():
    s = (flotilla.load_scenario("paper").with_value("simulation.duration", 30.0)
         .with_value("actuator.max_force", [3000.0, 2500.0, 1500.0])
         .with_value("current.speed", 0.3).with_value("current.direction", 1.2))
    return s, flotilla.simulate(s)


def test_the_applied_force_stays_within_the_limits_at_every_step(limited):
    s, r = limited
    lim = np.array(s["actuator"]["max_force"])
    ds = r.dataset
    applied = np.concatenate([ds.applied_control_force.values,
                              ds.applied_control_moment.values[..., None]], axis=-1)
    command = np.concatenate([ds.control_force.values, ds.control_moment.values[..., None]],
                             axis=-1)
    ulp = 1e-12 * lim  # tau = M (M^-1 tau): one rounding
    assert np.all(np.abs(applied) <= lim + ulp)  # every saved sample
    assert np.all(np.array(r.metrics["max_applied_control"]) <= lim + ulp)  # every step
    # the limits bind (else this test shows nothing) and the applied force is the clip
    assert np.any(np.abs(command) > lim)
    np.testing.assert_allclose(applied, np.clip(command, -lim, lim), rtol=1e-15, atol=0)
    frac = np.array(r.metrics["saturated_fraction"])
    assert np.any(frac > 0.0) and np.all(frac < 1.0)
    assert np.all(np.array(r.metrics["control_energy"]) > 0.0)


def test_control_energy_is_the_sum_of_the_power(limited):
    """control_energy = sum over steps of |tau . nu| dt; from the samples saved every 0.1 s
    the same sum over the coarser grid agrees to a few per cent (a check of the definition,
    not of its rounding)."""
    s, r = limited
    ds = r.dataset
    tau = np.concatenate([ds.applied_control_force.values,
                          ds.applied_control_moment.values[..., None]], axis=-1)
    nu = np.concatenate([ds.linear_velocity.values, ds.yaw_rate.values[..., None]], axis=-1)
    power = np.abs(np.sum(tau * nu, axis=-1))  # (T, N)
    coarse = np.sum(power[1:], axis=0) * s["simulation"]["save_interval"]
    np.testing.assert_allclose(r.metrics["control_energy"], coarse, rtol=0.05)


def test_without_the_sections_the_run_is_the_still_water_run(short_paper):
    """[current] speed 0 and infinite limits are the defaults, and the engine then skips both
    models: the same numbers bit for bit as a scenario that never names them."""
    a = flotilla.simulate(short_paper)
    b = flotilla.simulate(short_paper.with_value("current.speed", 0.0)
                          .with_value("actuator.max_force", [math.inf] * 3))
    for name in a.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)
    np.testing.assert_array_equal(a.dataset.applied_control_force.values,
                                  a.dataset.control_force.values)


@pytest.mark.parametrize("key,value,allowed", [
    ("current.speed", -0.1, "a finite number >= 0 and <= 5"),
    ("current.speed", 5.5, "a finite number >= 0 and <= 5"),
    ("current.speed", math.nan, "a finite number >= 0 and <= 5"),
    ("current.direction", 12.0, "a finite number >= -10 and <= 10"),
    ("actuator.max_force", [1000.0, -1.0, 10.0], "an array of 3 numbers (inf: none), each >= 0"),
    ("actuator.max_force", [1000.0, 10.0], "an array of 3 numbers (inf: none), each >= 0"),
    ("actuator.max_force", [math.nan, 1.0, 1.0], "an array of 3 numbers (inf: none), each >= 0"),
    ("actuator.max_force", [-math.inf, 1.0, 1.0], "an array of 3 numbers (inf: none), each >= 0"),
])
def test_bad_values_are_refused_with_one_line(short_paper, key, value, allowed):
    with pytest.raises(ScenarioError) as exc:
        short_paper.with_value(key, value)
    assert str(exc.value).endswith(f": {allowed}")
    assert exc.value.key.startswith(key)


def test_the_toml_round_trip_keeps_an_infinite_limit(short_paper, tmp_path):
    s = short_paper.with_value("actuator.max_force", [2000.0, math.inf, 500.0])
    path = tmp_path / "s.toml"
    path.write_text(s.to_toml())
    again = flotilla.load_scenario(path)
    assert again["actuator"]["max_force"] == [2000.0, math.inf, 500.0]
    json.dumps(again.given["actuator"], allow_nan=True)


# -- sensors ------------------------------------------------------------------------------------


def test_white_noise_has_the_requested_std():
    """10^5 samples of each of the six components of one agent: std within 3 %, mean within
    3 standard errors of 0, neighbours uncorrelated (|r| < 0.01)."""
    from numba import njit

    from flotilla.vehicles.sensors import measurement_noise

    std_p, std_v = np.array([0.5, 0.2, 0.03]), np.array([0.05, 0.02, 0.004])

    @njit
    def draw(n):
        out = np.empty((n, 6))
        noise = np.empty((6, 2))
        for k in range(n):
            measurement_noise(k * 0.01, 100.0, 42, std_p, std_v, noise)
            out[k] = noise[:, 1]
        return out

    x = draw(100_000)
    want = np.concatenate([std_p, std_v])
    np.testing.assert_allclose(x.std(axis=0), want, rtol=0.03)
    assert np.all(np.abs(x.mean(axis=0)) < 3 * want / np.sqrt(len(x)))
    r = [np.corrcoef(x[:-1, c], x[1:, c])[0, 1] for c in range(6)]
    assert max(abs(v) for v in r) < 0.01


def _noisy(short_paper, **keys):
    s = short_paper.with_value("simulation.duration", 10.0)
    for k, v in keys.items():
        s = s.with_value(f"sensors.{k}", v)
    return s


def test_noise_is_reproducible_and_zero_noise_is_no_noise(short_paper):
    s = _noisy(short_paper, pose_std=[0.2, 0.2, 0.02], velocity_std=[0.02, 0.02, 0.005],
               seed=3)
    a, b = flotilla.simulate(s), flotilla.simulate(s)
    for name in a.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)
    c = flotilla.simulate(s.with_value("sensors.seed", 4))
    assert not np.array_equal(a.dataset.position.values, c.dataset.position.values)
    meas = a.dataset.measured_position.values - a.dataset.position.values
    assert 0.1 < float(meas.std()) < 0.3  # the measured pose carries the 0.2 m noise
    # every std 0 (and any rate, any seed): bit for bit the run without [sensors]
    base = short_paper.with_value("simulation.duration", 10.0)
    zero = _noisy(short_paper, seed=9, rate=25.0)
    d, e = flotilla.simulate(base), flotilla.simulate(zero)
    for name in d.dataset.data_vars:
        np.testing.assert_array_equal(d.dataset[name].values, e.dataset[name].values)


def test_noise_is_held_between_samples(short_paper):
    """At rate 10 Hz (every 10 steps of 0.01 s) the measured pose minus the true one is the
    noise sample, the same within each 0.1 s period; saved every step here."""
    s = (_noisy(short_paper, pose_std=[0.3, 0.3, 0.0], rate=10.0)
         .with_value("simulation.save_interval", 0.01).with_value("simulation.duration", 1.0))
    ds = flotilla.simulate(s).dataset
    n = ds.measured_position.values - ds.position.values  # (T, N, 2)
    k = np.floor(ds.time.values * 10.0 + 1e-6).astype(int)
    for period in range(10):
        inside = n[k == period]
        np.testing.assert_allclose(inside, inside[:1].repeat(len(inside), 0), rtol=0, atol=1e-9)
    assert not np.allclose(n[k == 0][0], n[k == 1][0])
    np.testing.assert_array_equal(ds.measured_heading.values, ds.heading.values)  # std 0


def test_a_measured_error_beyond_the_funnel_gives_no_nan(short_paper):
    """Pose noise of 5 m against a funnel floor of 1 m: the measured error keeps reaching the
    wall while the true error need not. The controller gets it kept inside (no NaN), the
    time is counted, and the run ends either completed or with a recorded failure, never
    with a NaN in the saved states."""
    s = (_noisy(short_paper, pose_std=[5.0, 5.0, 0.0]).with_value("simulation.duration", 60.0))
    r = flotilla.simulate(s)
    assert max(r.metrics["measured_outside_funnel_time"]) > 0.0
    assert np.all(np.isfinite(r.dataset.position.values))
    assert r.status == "completed" or r.failure.kind in ("left_funnel", "entered_obstacle")


def test_a_sensor_rate_above_the_step_rate_is_refused(short_paper):
    with pytest.raises(ScenarioError, match="sensors.rate = 200.0: 0 \\(every step\\) or <= "
                                            "1/simulation.dt = 100 Hz"):
        short_paper.with_value("sensors.rate", 200.0)


# -- heterogeneous fleets --------------------------------------------------------------------


def test_identical_rows_are_the_homogeneous_fleet(short_paper):
    """[vehicle] keys take one row per agent; ten copies of the paper's row give the paper's
    run bit for bit (the engine always works per agent)."""
    from flotilla.vehicles import PAPER_MASS

    rows = [list(PAPER_MASS)] * 10
    a = flotilla.simulate(short_paper)
    b = flotilla.simulate(short_paper.with_value("vehicle.mass", rows))
    for name in a.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)


def test_each_agent_moves_with_its_own_mass(short_paper):
    """A heavier agent 1 (twice the mass, the same damping): its commanded force is about
    twice the homogeneous fleet's at the start (the controller uses each agent's own M, and
    the acceleration it asks for is almost the same), the others' are unchanged at t = 0."""
    from flotilla.vehicles import PAPER_MASS

    rows = [list(PAPER_MASS)] * 10
    rows[0] = [2 * m for m in PAPER_MASS]
    a = flotilla.simulate(short_paper).dataset
    b = flotilla.simulate(short_paper.with_value("vehicle.mass", rows)).dataset
    np.testing.assert_allclose(b.control_force.values[0, 0], 2 * a.control_force.values[0, 0],
                               rtol=1e-12)
    np.testing.assert_array_equal(b.control_force.values[0, 1:], a.control_force.values[0, 1:])


@pytest.mark.parametrize("value,key,allowed", [
    ([[215.0, 215.0, 80.0]] * 3, "vehicle.mass",
     "3 numbers, or one row per agent (10 rows, as formation.offsets)"),
    ([[215.0, 215.0, 80.0]] * 9 + [[0.0, 215.0, 80.0]], "vehicle.mass[9][0]",
     "an array of 3 finite numbers, each > 0"),
    ([[215.0, 215.0]] * 10, "vehicle.mass[0]", "an array of 3 finite numbers, each > 0"),
])
def test_bad_rows_are_refused(short_paper, value, key, allowed):
    with pytest.raises(ScenarioError) as exc:
        short_paper.with_value("vehicle.mass", value)
    assert exc.value.key == key and str(exc.value).endswith(allowed)


def test_fleet_spread_draws_each_vehicle_and_keeps_the_poses():
    from flotilla.vehicles import PAPER_DAMPING_LINEAR, PAPER_MASS

    plain = flotilla.fleet_scenario(12, seed=5)
    a = flotilla.fleet_scenario(12, seed=5, vehicle_spread=0.2)
    b = flotilla.fleet_scenario(12, seed=5, vehicle_spread=0.2)
    assert a["initial"]["pose"] == plain["initial"]["pose"]
    assert a["vehicle"]["mass"] == b["vehicle"]["mass"]  # seeded
    mass = np.array(a["vehicle"]["mass"])
    lin = np.array(a["vehicle"]["damping_linear"])
    assert mass.shape == (12, 3) and len({tuple(r) for r in mass}) == 12
    assert np.all(np.abs(mass / PAPER_MASS - 1) <= 0.2 + 1e-6)
    assert np.all(np.abs(lin / PAPER_DAMPING_LINEAR - 1) <= 0.2 + 1e-6)
    r = flotilla.simulate(a.with_value("simulation.duration", 5.0))
    assert r.status == "completed"
    with pytest.raises(flotilla.ArgumentError, match="vehicle_spread"):
        flotilla.fleet_scenario(12, vehicle_spread=1.5)


def test_a_batch_of_heterogeneous_scenarios(short_paper):
    from flotilla.batch import simulate_batch
    from flotilla.vehicles import PAPER_MASS

    rows = [[m * (1 + 0.05 * i) for m in PAPER_MASS] for i in range(10)]
    s = short_paper.with_value("vehicle.mass", rows)
    b = simulate_batch(s, seeds=[0, 1])
    single = flotilla.simulate(flotilla.batch.with_seed(s, 1))
    np.testing.assert_array_equal(b.dataset.position.values[1], single.dataset.position.values)


# -- thruster lag, rate limit, anti-windup -------------------------------------------------------


def _lag_response(command, thrust0, time_constant, max_rate, dt, n):
    """RK4 of the engine's lag law (vehicles.actuators.lag_rate) for a constant command."""
    from flotilla.integrate import RK4_NODES, rk4_combine, rk4_stage
    from flotilla.vehicles.actuators import lag_rate

    mass = np.ones((3, 1))
    acc = np.asarray(command, float).reshape(3, 1)  # M = 1: acc = mu
    y = np.asarray(thrust0, float).reshape(3, 1).copy()
    k = np.zeros((4, 3, 1))
    ys = np.zeros((3, 1))
    out = [y[:, 0].copy()]
    for _ in range(n):
        lag_rate(acc, mass, y, time_constant, max_rate, k[0])
        for s in range(1, 4):
            rk4_stage(y, k[s - 1], RK4_NODES[s] * dt, ys)
            lag_rate(acc, mass, ys, time_constant, max_rate, k[s])
        rk4_combine(y, k, dt, y)
        out.append(y[:, 0].copy())
    return np.array(out)


def test_the_lag_step_response_is_the_closed_form():
    """A step of the command from 0: tau_a(t) = mu (1 - exp(-t/T)) per axis (no rate limit);
    RK4 at dt/T = 0.02 is exact to ~1e-9 of mu."""
    mu, T, dt, n = np.array([1000.0, -400.0, 50.0]), 0.5, 0.01, 300
    got = _lag_response(mu, np.zeros(3), T, np.full(3, np.inf), dt, n)
    t = np.arange(n + 1)[:, None] * dt
    np.testing.assert_allclose(got, mu * (1.0 - np.exp(-t / T)), rtol=0, atol=1e-9 * 1000.0)


def test_the_rate_limit_ramps_then_the_lag_takes_over():
    """With max_rate R below mu/T the thrusters ramp at R until (mu - tau_a)/T = R, at
    t1 = (mu - R T)/R, then follow the lag: tau_a = mu - R T exp(-(t - t1)/T)."""
    mu, T, R, dt, n = 1000.0, 0.5, 500.0, 0.001, 3000
    got = _lag_response([mu, 0.0, 0.0], np.zeros(3), T, np.array([R, R, R]), dt, n)[:, 0]
    t = np.arange(n + 1) * dt
    t1 = (mu - R * T) / R
    want = np.where(t <= t1, R * t, mu - R * T * np.exp(-(t - t1) / T))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 * mu)  # the kink at t1: O(dt^2)


@pytest.fixture(scope="module")
def lagging(short_paper):
    s = (short_paper.with_value("actuator.max_force", [3000.0, 2500.0, 1500.0])
         .with_value("actuator.time_constant", 0.1)
         .with_value("actuator.max_rate", [30000.0, 25000.0, 15000.0]))
    return s, flotilla.simulate(s)


def test_lagging_thrusters_stay_within_their_limits(lagging):
    s, r = lagging
    lim = np.array(s["actuator"]["max_force"])
    ds = r.dataset
    tau = np.concatenate([ds.applied_control_force.values,
                          ds.applied_control_moment.values[..., None]], axis=-1)
    assert np.all(np.abs(tau) <= lim + 1e-9)  # every saved sample
    assert np.all(np.array(r.metrics["max_applied_control"]) <= lim + 1e-9)  # every step
    assert max(r.metrics["saturated_fraction"]) > 0.0
    # the thrusters lag: the applied force is not the command, even below the limits
    mu = np.concatenate([ds.control_force.values, ds.control_moment.values[..., None]], -1)
    inside = np.abs(mu) < 0.5 * lim
    assert np.any(np.abs(tau - mu)[inside] > 1.0)


def test_anti_windup_changes_a_saturated_run_and_nothing_without_limits(short_paper):
    """With limits that bind, 'auxiliary' changes the run; without limits or a lag (Delta = 0,
    zeta stays 0) it gives the run without it bit for bit."""
    limited = short_paper.with_value("actuator.max_force", [1500.0, 1500.0, 800.0])
    a = flotilla.simulate(limited)
    b = flotilla.simulate(limited.with_value("actuator.anti_windup", "auxiliary"))
    assert not np.array_equal(a.dataset.control_force.values, b.dataset.control_force.values)
    c = flotilla.simulate(short_paper)
    d = flotilla.simulate(short_paper.with_value("actuator.anti_windup", "auxiliary"))
    for name in c.dataset.data_vars:
        np.testing.assert_array_equal(c.dataset[name].values, d.dataset[name].values)


# -- Gauss-Markov bias and current ------------------------------------------------------------


def test_the_bias_has_its_std_and_correlation_time(short_paper):
    """A run of 1,000 correlation times (T_b = 1 s, 1,000 s, sampled at 10 Hz, no white
    noise): the measured minus the true pose is the bias alone; its std is within 10 % of
    bias_std and its correlation time, -Delta / ln(lag-1 autocorrelation), within 10 % of
    T_b, pooled over the 4 agents and x, y, psi. (Expected sampling error: about 3 % and
    1.5 %.)"""
    offsets = [[10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [0.0, -10.0]]
    std = np.array([0.05, 0.08, 0.004])
    s = flotilla.parse_scenario(
        f"[formation]\noffsets = {offsets}\n[initial]\nseed = 2\nspread = 10.0\n"
        "[simulation]\nduration = 1000.0\nsave_interval = 0.1\n"
        f"[sensors]\nbias_std = {[float(x) for x in std] + [0.0, 0.0, 0.0]}\nbias_time_constant = 1.0\n"
        "rate = 10.0\nseed = 3\n[reference]\nposition = [0.0, 0.0]\n", name="bias")
    r = flotilla.simulate(s)
    assert r.status == "completed"
    ds = r.dataset
    b = np.concatenate([ds.measured_position.values - ds.position.values,
                        (ds.measured_heading.values - ds.heading.values)[..., None]], -1)
    b = b / std  # (T, N, 3), unit std
    assert np.all(np.isfinite(b))
    got_std = np.sqrt(np.mean(b ** 2))
    x0, x1 = b[:-1].reshape(-1), b[1:].reshape(-1)
    rho = np.sum(x0 * x1) / np.sum(x0 * x0)
    tau = -0.1 / np.log(rho)
    assert abs(got_std - 1.0) < 0.10, got_std
    assert abs(tau - 1.0) < 0.10, tau


def test_a_varying_current_is_seeded_and_its_absence_is_the_constant_current(short_paper):
    base = short_paper.with_value("current.speed", 0.4).with_value("current.direction", 1.0)
    a = flotilla.simulate(base)
    b = flotilla.simulate(base.with_value("current.seed", 7).with_value("current.time_constant",
                                                                       50.0))
    for name in a.dataset.data_vars:  # stds 0: the seed and time constant change nothing
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)
    varying = base.with_value("current.speed_std", 0.2).with_value("current.direction_std", 0.5)
    c = flotilla.simulate(varying.with_value("current.seed", 1))
    d = flotilla.simulate(varying.with_value("current.seed", 1))
    e = flotilla.simulate(varying.with_value("current.seed", 2))
    np.testing.assert_array_equal(c.dataset.position.values, d.dataset.position.values)
    assert not np.array_equal(c.dataset.position.values, e.dataset.position.values)
    assert not np.array_equal(a.dataset.position.values, c.dataset.position.values)


def test_the_variation_steps_as_its_closed_form():
    """step_variation is the exact Gauss-Markov step: after one sample the offset is
    a d + sqrt(1 - a^2) sigma w_k with the keyed w_k; no new sample, no change."""
    from flotilla.ocean.current import step_variation
    from flotilla.vehicles.sensors import gaussian

    std, a = np.array([0.2, 0.3]), np.exp(-0.01 / 5.0)
    d = np.array([0.1, -0.2])
    step_variation(0.5, 0.505, 100.0, 9, std, a, d)  # floor(50.5) == floor(50.0): no sample
    np.testing.assert_array_equal(d, [0.1, -0.2])
    step_variation(0.5, 0.51, 100.0, 9, std, a, d)
    want = [a * 0.1 + np.sqrt(1 - a * a) * 0.2 * gaussian(9, 0, 51, 16),
            a * -0.2 + np.sqrt(1 - a * a) * 0.3 * gaussian(9, 0, 51, 17)]
    np.testing.assert_allclose(d, want, rtol=1e-15)


@pytest.mark.parametrize("key,value,allowed", [
    ("current.speed_std", -0.1, "a finite number >= 0 and <= 5"),
    ("current.direction_std", 11.0, "a finite number >= 0 and <= 10"),
    ("current.time_constant", 0.0, "a finite number > 0 and <= 1e+07"),
    ("current.seed", -1, "an integer >= 0 and <= 9.22337e+18"),
    ("actuator.time_constant", -0.1, "a finite number >= 0 and <= 10000"),
    ("actuator.time_constant", 0.005, "0 (no lag) or >= simulation.dt = 0.01 s (RK4 is "
     "unstable on the lag for time_constant < dt / 2.785)"),
    ("actuator.max_rate", [0.0, 1.0, 1.0], "an array of 3 numbers (inf: none), each > 0"),
    ("actuator.max_rate", [1000.0, math.inf, math.inf], "inf on every axis unless "
     "actuator.time_constant > 0 (a rate limit needs the thrusters' lag state)"),
    ("actuator.anti_windup", "auxilary", "one of 'none', 'auxiliary', 'chen' (did you mean "
     "'auxiliary'?)"),
    ("actuator.anti_windup_gain", 0.0, "a finite number > 0 and <= 10000"),
    ("actuator.anti_windup_threshold", -1.0, "a finite number > 0 and <= 1000"),
    ("sensors.bias_std", [0.1, 0.1, 0.1], "an array of 6 finite numbers, each >= 0 and <= 100"),
    ("sensors.bias_std", [0.1] * 5 + [-0.1], "an array of 6 finite numbers, each >= 0 and <= "
     "100"),
    ("sensors.bias_time_constant", 0.0, "a finite number > 0 and <= 1e+07"),
])
def test_bad_values_of_the_new_keys_are_refused(short_paper, key, value, allowed):
    with pytest.raises(ScenarioError) as exc:
        short_paper.with_value(key, value)
    assert str(exc.value).endswith(f": {allowed}"), str(exc.value)
    assert exc.value.key.startswith(key)
    assert "\n" not in str(exc.value)
