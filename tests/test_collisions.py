"""Vehicle collisions are recorded: [vehicle] radius, the every-step overlap check, metrics.json
``collisions``, ``[simulation] collision_ends_run``."""

import numpy as np
import pytest

import flotilla
from flotilla.errors import ScenarioError

#: Two AUVs whose slots are each other's start, with the repulsion off: they pass through
#: each other head-on near x = 10 m.
HEAD_ON = """
obstacle = []

[simulation]
duration = 20.0
save_interval = 0.01

[reference]
position = [10.0, 0.0]
velocity = [0.01, 0.0]

[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]

[initial]
pose = [[0.0, 0.0, 0.0], [20.0, 0.0, 3.14159]]

[planner]
potential_gain = 0.0
"""


@pytest.fixture(scope="module")
def head_on():
    s = flotilla.parse_scenario(HEAD_ON, name="head-on")
    return s, flotilla.simulate(s)


def _overlaps(pos, radius, times):
    """[(onset, least distance, its time, end)] of the saved samples where the two centres are
    closer than 2 radius, by NumPy."""
    d = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)
    inside = d < 2 * radius
    out, k = [], 0
    while k < len(d):
        if inside[k]:
            e = k
            while e < len(d) and inside[e]:
                e += 1
            j = k + int(np.argmin(d[k:e]))
            out.append((times[k], d[j], times[j], times[e] if e < len(d) else None))
            k = e
        else:
            k += 1
    return out


def test_a_head_on_pair_is_one_collision_with_both_agents_and_the_time(head_on):
    s, r = head_on
    events = r.metrics["collisions"]
    assert r.status == "completed" and r.metrics["collision_count"] == len(events) >= 1
    first = events[0]
    assert first["agents"] == [1, 2]
    assert 0.0 < first["time"] < first["least_distance_time"] < s["simulation"]["duration"]
    assert first["distance"] < 2 * 1.6 and first["distance"] == pytest.approx(
        r.metrics["min_inter_agent_distance"])
    assert any(w.startswith("collision: the hulls of agents 1 and 2") for w in
               r.metrics["warnings"])


def test_the_events_are_the_overlaps_of_the_saved_steps(head_on):
    """Saved at every step, the NumPy overlaps of the positions are the monitor's events
    (onset, least distance and its time, end) exactly."""
    s, r = head_on
    ds = r.dataset
    want = _overlaps(ds.position.values, 1.6, ds.time.values)
    got = [(e["time"], e["distance"], e["least_distance_time"], e["end_time"])
           for e in r.metrics["collisions"]]
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g[0] == pytest.approx(w[0], abs=1e-9) and g[2] == pytest.approx(w[2], abs=1e-9)
        assert g[1] == pytest.approx(w[1], rel=1e-12)
        assert (g[3] is None and w[3] is None) or g[3] == pytest.approx(w[3], abs=1e-9)


def test_collision_ends_run_makes_it_a_failure_naming_both_agents(head_on):
    s, r = head_on
    f = flotilla.simulate(s.with_value("simulation.collision_ends_run", True))
    assert f.status == "failed" and f.failure.kind == "collision"
    assert (f.failure.agent, f.failure.other_agent) == (1, 2)
    assert f.failure.time == pytest.approx(r.metrics["collisions"][0]["time"], abs=1e-9)
    assert f.metrics["failure"]["other_agent"] == 2


def test_the_check_changes_no_number_of_the_run(head_on):
    """radius 0 switches the check off; the run's arrays are the same bit for bit (a monitor
    only), and smaller hulls record fewer overlaps."""
    s, r = head_on
    off = flotilla.simulate(s.with_value("vehicle.radius", 0.0))
    assert off.metrics["collisions"] == [] and off.metrics["collision_count"] == 0
    for name in r.dataset.data_vars:
        np.testing.assert_array_equal(r.dataset[name].values, off.dataset[name].values)
    small = flotilla.simulate(s.with_value("vehicle.radius", [0.01, 0.01]))
    assert small.metrics["collision_count"] <= r.metrics["collision_count"]


def test_per_agent_radii(head_on):
    s, _ = head_on
    r = flotilla.simulate(s.with_value("vehicle.radius", [3.0, 0.5]))
    e = r.metrics["collisions"][0]
    assert r.metrics["hull_radius"] == [3.0, 0.5]
    assert e["distance"] < 3.5


def test_a_batch_records_the_same_collisions_as_the_runs_alone():
    s = flotilla.load_scenario("paper").with_value("simulation.duration", 20.0)
    b = flotilla.simulate_batch(s, seeds=[1, 3], record=False)
    for k, seed in enumerate([1, 3]):
        alone = flotilla.simulate(flotilla.batch.with_seed(s, seed))
        assert b.metrics[k]["collisions"] == alone.metrics["collisions"]


@pytest.mark.parametrize("value,key,allowed", [
    (-1.0, "vehicle.radius", "a finite number >= 0 and <= 1000, or one such number per agent"),
    ([1.0, 1.0, 1.0], "vehicle.radius", "a number, or one per agent (2, as formation.offsets)"),
    ([1.0, -1.0], "vehicle.radius[1]",
     "a finite number >= 0 and <= 1000, or one such number per agent"),
    ("big", "vehicle.radius", "a finite number >= 0 and <= 1000, or one such number per agent"),
])
def test_bad_radii_are_refused(head_on, value, key, allowed):
    s, _ = head_on
    with pytest.raises(ScenarioError) as exc:
        s.with_value("vehicle.radius", value)
    assert exc.value.key == key and str(exc.value).endswith(allowed)


def test_collision_ends_run_must_be_a_bool(head_on):
    s, _ = head_on
    with pytest.raises(ScenarioError, match="simulation.collision_ends_run = 1: true or false"):
        s.with_value("simulation.collision_ends_run", 1)
