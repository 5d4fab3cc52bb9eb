"""Fault injection (flotilla.faults): each fault gives its documented failure kind, for the
agent it hit, at the right time, and the result up to then is saved, loadable and identical to
the fault-free run's."""

import json
import math

import numpy as np
import pytest

import flotilla
from flotilla import ScenarioError
from flotilla.faults import NonFinite, ObstacleAppears, ThrustSpike

THREE = """obstacle = []
[simulation]
duration = 30.0
[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]
[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0], [0.0, 10.0]]
[initial]
pose = [[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0], [0.0, 10.0, 0.0]]
"""
DT = 0.01
#: A surge impulse of 3e4 N s (du = M^-1 J = 140 m/s) throws the AUV out of the funnel
#: (m(20 s) = 3.47 m) before the controller can brake it; 1e4 N s (46 m/s) is still absorbed.
SPIKE = 3e4

#: (id, fault, kind, agent, axis or None, earliest time, latest time): the fault's outcome.
CASES = [
    ("nan-velocity", NonFinite(5.0, 2), "diverged", 2, None, 5.0, 5.0),
    ("inf-position", NonFinite(5.0, 3, "pose", 1, math.inf), "diverged", 3, None, 5.0, 5.0),
    ("nan-weights", NonFinite(7.5, 1, "weights", 7), "diverged", 1, None, 7.5, 7.5),
    ("nan-desired-heading", NonFinite(5.0, 3, "psi_d"), "diverged", 3, None, 5.0, 5.0),
    ("obstacle-on-vsp", ObstacleAppears(12.0, 2, 3.0), "entered_obstacle", 2, None, 12.0, 12.0),
    ("thrust-spike-surge", ThrustSpike(20.0, 2, (SPIKE, 0.0, 0.0)), "left_funnel", 2, "x",
     20.0 + DT / 16, 21.0),
    # So large (du = 465 m/s) that the first step after it overflows, away from the wall.
    ("thrust-spike-overflow", ThrustSpike(20.0, 2, (1e5, 0.0, 0.0)), "diverged", 2, None,
     20.0 + DT / 16, 20.0 + DT),
]


@pytest.fixture(scope="module")
def three():
    return flotilla.parse_scenario(THREE, file="three.toml")


@pytest.fixture(scope="module")
def clean(three):
    return flotilla.simulate(three)


def test_the_fault_free_run_completes(clean):
    assert clean.status == "completed"


@pytest.mark.parametrize("fault, kind, agent, axis, t_lo, t_hi", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_fault_gives_its_failure(three, clean, fault, kind, agent, axis, t_lo, t_hi, tmp_path):
    r = flotilla.simulate(three, faults=[fault])
    f = r.failure
    assert r.status == "failed"
    assert (f.kind, f.agent, f.axis) == (kind, agent, axis), f
    assert t_lo <= f.time <= t_hi, f
    # Saved, loadable, and up to the fault the same numbers as without it.
    r.save(tmp_path)
    ds = flotilla.load(tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["failure"]["kind"] == kind and m["failure"]["agent"] == agent
    assert m["faults"][0]["fault"] == type(fault).__name__
    assert json.loads(ds.attrs["faults"]) == m["faults"]
    before = ds.time.values <= fault.time
    assert before.sum() == round(fault.time / 0.1) + 1  # every sample up to the fault
    for name in ("position", "heading", "linear_velocity", "yaw_rate", "tracking_error_position",
                 "tracking_error_heading", "control_force", "control_moment", "vsp_position"):
        np.testing.assert_array_equal(ds[name].values[before],
                                      clean.dataset[name].values[:before.sum()], err_msg=name)
    assert ds.time.values[-1] <= f.time


def test_obstacle_that_appears_is_monitored_like_the_others(three):
    r = flotilla.simulate(three, faults=[ObstacleAppears(12.0, 2, 3.0)])
    assert "obstacle 1 at t = 12.000 s" in r.failure.message
    assert len(r.metrics["min_distance_to_obstacle_centre"]) == 1


def test_a_harmless_fault_splits_chunks_without_changing_a_bit(three, clean):
    r = flotilla.simulate(three, faults=[ThrustSpike(3.33, 1, (0.0, 0.0, 0.0)),
                                         ThrustSpike(17.0, 2, (0.0, 0.0, 0.0))])
    assert r.status == "completed"
    for name in r.dataset.data_vars:
        np.testing.assert_array_equal(r.dataset[name].values, clean.dataset[name].values)
    assert r.metrics["funnel_margin"] == clean.metrics["funnel_margin"]


def test_a_small_thrust_spike_is_absorbed(three):
    r = flotilla.simulate(three, faults=[ThrustSpike(20.0, 2, (200.0, 0.0, 0.0))])
    assert r.status == "completed" and r.metrics["funnel_margin"] > 0


@pytest.mark.parametrize("fault, key", [
    (NonFinite(0.0, 1), "faults[0].time"), (NonFinite(30.0, 1), "faults[0].time"),
    (NonFinite(math.nan, 1), "faults[0].time"), (NonFinite(1.0, 4), "faults[0].agent"),
    (NonFinite(1.0, 1, value=1.0), "faults[0]"), (NonFinite(1.0, 1, "speed"), "faults[0]"),
    (ThrustSpike(1.0, 1, (1.0, math.inf, 0.0)), "faults[0].impulse"),
    (ObstacleAppears(1.0, 1, -2.0), "faults[0].radius"), ("boom", "faults[0]")])
def test_bad_faults_are_refused_before_the_run(three, fault, key):
    with pytest.raises(ScenarioError) as exc:
        flotilla.simulate(three, faults=[fault])
    assert exc.value.key == key and exc.value.file == "<faults>"
