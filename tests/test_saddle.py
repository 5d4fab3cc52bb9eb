"""The saddle of the printed potential field and the tangential remedy, at run level
(READING.md section 2, KNOWN LIMITATION)."""

import numpy as np

import flotilla

LINE = """
[simulation]
duration = {duration}
[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]
[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]
[initial]
pose = [[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0]]
[planner]
saddle_remedy = "{remedy}"
[[obstacle]]
center = {center}
radius = 10.0
"""


def run(remedy, center, duration):
    text = LINE.format(remedy=remedy, center=center, duration=duration)
    return flotilla.simulate(flotilla.parse_scenario(text, file=f"{remedy}.toml"))


def test_printed_law_stalls_on_the_saddle_and_the_remedy_passes():
    # Both slots run along y = 0 straight through the obstacle centre [60, 0]: with the
    # printed law the attraction and the repulsion are exactly anti-parallel and VSP 1 stops.
    printed = run("none", "[60.0, 0.0]", 120.0)
    assert printed.failure is not None and printed.failure.kind == "vsp_stalled"
    assert printed.failure.agent == 1
    remedied = run("tangential", "[60.0, 0.0]", 120.0)
    assert remedied.status == "completed", remedied.failure
    assert remedied.metrics["stalls"] == []
    # It went round: the VSPs are past the obstacle and the AUVs never touched it.
    assert float(remedied.dataset.vsp_position.sel(xy="x").isel(time=-1).min()) > 80.0
    assert min(remedied.metrics["min_distance_to_obstacle_centre"]) > 10.0


def test_remedy_changes_nothing_away_from_the_saddle():
    # An obstacle beside the path: VSP 1 passes within R_s of its boundary (the repulsion
    # acts) but never inside the saddle cone, so both laws give bit-identical runs.
    printed = run("none", "[40.0, 14.0]", 80.0)
    remedied = run("tangential", "[40.0, 14.0]", 80.0)
    assert printed.metrics["obstacle_windows"], "the obstacle must be active for this test"
    assert printed.metrics["obstacle_windows"] == remedied.metrics["obstacle_windows"]
    for name in printed.dataset.data_vars:
        np.testing.assert_array_equal(printed.dataset[name].values, remedied.dataset[name].values)
