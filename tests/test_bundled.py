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


#: Long enough to pass an obstacle: the paper's fleet passes O2 and O3 by 160 s, survey4's
#: passes both of its obstacles (the whole run), fleet100's front rank meets O1 at 60 s.
HORIZON = {"paper": 160.0, "survey4": 500.0, "fleet100": 100.0}


@pytest.mark.parametrize("name", ["paper", "survey4", "fleet100"])
def test_a_bundled_scenario_runs_quietly(name):
    """Each runs to its horizon without a warning but the recorded collisions, the
    formation's repulsion acts (some VSP comes within R_s of an obstacle), and no AUV enters
    a disc. The paper's printed planner lets hulls overlap at start-up (the AUVs lag their
    VSPs; docs/model.md, "Failure events"): each overlap is one warning line."""
    s = flotilla.load_scenario(name)
    r = flotilla.simulate(s.with_value("simulation.duration", HORIZON[name]))
    assert r.status == "completed", r.failure
    others = [w for w in r.metrics["warnings"] if not w.startswith("collision: ")]
    assert others == []
    assert len(r.metrics["warnings"]) == len(r.metrics["collisions"])
    assert r.metrics["obstacle_windows"]  # it did meet an obstacle
    d = r.metrics["min_distance_to_obstacle_centre"]
    passed = [k for k, (x, o) in enumerate(zip(d, s.obstacles)) if x < o[2] + 10.0]
    assert passed, d  # some AUV came within 2 R_s of some obstacle's boundary ...
    assert all(x > o[2] for x, o in zip(d, s.obstacles))  # ... and none entered a disc
