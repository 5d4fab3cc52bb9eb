"""Every bundled scenario loads, runs to completion without warnings (on a shortened
horizon), and is listed in README's table with what it shows."""

from pathlib import Path

import pytest

import flotilla
from flotilla.scenario import bundled

ROOT = Path(__file__).resolve().parent.parent


def test_the_bundled_scenarios_are_the_documented_ones():
    names = sorted(bundled())
    assert names == ["fleet100", "paper", "survey4"]
    readme = (ROOT / "README.md").read_text()
    for name in names:
        assert f"| `{name}` |" in readme, name


@pytest.mark.parametrize("name", ["paper", "survey4", "fleet100"])
def test_a_bundled_scenario_runs_quietly(name):
    s = flotilla.load_scenario(name)
    short = s.with_value("simulation.duration", min(40.0, s["simulation"]["duration"]))
    r = flotilla.simulate(short)
    assert r.status == "completed", r.failure
    assert r.metrics["warnings"] == []
    d = [x for x in r.metrics["min_distance_to_obstacle_centre"] if x is not None]
    assert all(x > o[2] for x, o in zip(d, s.obstacles))  # outside every disc
