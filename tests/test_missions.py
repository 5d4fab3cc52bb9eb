"""Missions: moving obstacles (constant velocity, waypoints, Ge and Cui's braking term)."""

import copy
import json

import numpy as np
import pytest

import flotilla
from flotilla.errors import ScenarioError
from flotilla.scenario import from_dict


def _with_obstacles(base, obstacles, planner=None):
    d = copy.deepcopy(base.given)
    d["obstacle"] = obstacles
    if planner:
        d.setdefault("planner", {}).update(planner)
    return from_dict(d, name="moving")


@pytest.fixture(scope="module")
def base():
    return (flotilla.load_scenario("paper").with_value("simulation.duration", 120.0)
            .with_value("simulation.save_interval", 0.01))


#: The paper's three discs, O3 crossing the fleet's path at 1 m/s, and a vessel on waypoints.
MOVING = [{"center": [280.0, 190.0], "radius": 10.0},
          {"center": [280.0, 110.0], "radius": 10.0, "velocity": [0.0, 0.5]},
          {"path": [[330.0, 260.0], [330.0, 150.0], [300.0, 100.0]], "speed": 2.0, "radius": 6.0}]


@pytest.fixture(scope="module")
def moving(base):
    s = _with_obstacles(base, MOVING)
    return s, flotilla.simulate(s)


def test_an_obstacle_with_zero_velocity_is_the_fixed_one(base):
    fixed = flotilla.simulate(_with_obstacles(base, [{"center": [250.0, 160.0], "radius": 8.0}]))
    still = flotilla.simulate(_with_obstacles(base, [{"center": [250.0, 160.0], "radius": 8.0,
                                                      "velocity": [0.0, 0.0]}]))
    for name in fixed.dataset.data_vars:
        np.testing.assert_array_equal(fixed.dataset[name].values, still.dataset[name].values)
    assert {k: v for k, v in fixed.metrics.items() if k not in ("wall_time_s", "compile_time_s")} == \
        {k: v for k, v in still.metrics.items() if k not in ("wall_time_s", "compile_time_s")}


def test_the_centres_follow_their_tracks(moving):
    s, r = moving
    from flotilla.dataset import obstacle_centres

    c = obstacle_centres(r.dataset)
    t = r.dataset.time.values
    np.testing.assert_allclose(c[:, 0], np.broadcast_to([280.0, 190.0], c[:, 0].shape))
    np.testing.assert_allclose(c[:, 1, 1], 110.0 + 0.5 * t, rtol=1e-14)
    first_leg = t <= 55.0  # 110 m at 2 m/s
    np.testing.assert_allclose(c[first_leg, 2, 1], 260.0 - 2.0 * t[first_leg], rtol=1e-14)
    assert json.loads(r.dataset.attrs["obstacle_motions"])[1] == {"velocity": [0.0, 0.5]}


def test_the_distance_monitor_follows_the_moving_discs(moving):
    """Saved at every step, the NumPy minimum distance of the AUVs to each moving centre is
    the monitor's (every step)."""
    s, r = moving
    from flotilla.dataset import obstacle_centres

    pos = r.dataset.position.values  # (T, N, 2)
    c = obstacle_centres(r.dataset)  # (T, K, 2)
    d = np.linalg.norm(pos[:, :, None, :] - c[:, None, :, :], axis=-1).min(axis=(0, 1))
    np.testing.assert_allclose(r.metrics["min_distance_to_obstacle_centre"], d, rtol=1e-12)


def test_the_braking_term_changes_only_runs_near_a_moving_obstacle(base, moving):
    s, r = moving
    braked = flotilla.simulate(_with_obstacles(base, MOVING, {"moving_obstacle_term": "ge_cui"}))
    assert not np.array_equal(braked.dataset.vsp_position.values,
                              r.dataset.vsp_position.values)
    fixed = [{"center": [250.0, 160.0], "radius": 8.0}]
    a = flotilla.simulate(_with_obstacles(base, fixed))
    b = flotilla.simulate(_with_obstacles(base, fixed, {"moving_obstacle_term": "ge_cui"}))
    np.testing.assert_array_equal(a.dataset.vsp_position.values, b.dataset.vsp_position.values)


def test_a_moving_obstacle_round_trips_through_toml(moving, tmp_path):
    s, _ = moving
    path = tmp_path / "m.toml"
    path.write_text(s.to_toml())
    again = flotilla.load_scenario(path)
    assert again.motions == s.motions and again.obstacles == s.obstacles


def test_the_figures_and_the_animation_draw_moving_discs(moving, tmp_path):
    from flotilla.plotting import figures

    s, r = moving
    fig = figures.fig02_trajectories({"CNL-FC": r.dataset})
    figures.fig03_obstacle_distances({"CNL-FC": r.dataset}).savefig(tmp_path / "f3.png")
    fig.savefig(tmp_path / "f2.png")
    from flotilla.plotting.animation import animate

    out = animate({"CNL-FC": r.dataset}, tmp_path / "a.gif", fps=2, speed=20.0)
    assert out.exists() and out.stat().st_size > 0


@pytest.mark.parametrize("ob,key,allowed", [
    ({"center": [1.0, 2.0], "radius": 3.0, "velocity": [1.0]}, "obstacle[0].velocity",
     "an array of 2 finite numbers, each >= -100 and <= 100"),
    ({"radius": 3.0, "path": [[0.0, 0.0]], "speed": 1.0}, "obstacle[0].path",
     "at least 2 waypoints [[x, y], ...]"),
    ({"radius": 3.0, "path": [[0.0, 0.0], [0.0, 0.0]], "speed": 1.0}, "obstacle[0].path[1]",
     "a waypoint other than the one before"),
    ({"radius": 3.0, "path": [[0.0, 0.0], [5.0, 0.0]]}, "obstacle[0].speed",
     "required with path: a finite number > 0 and <= 100"),
    ({"radius": 3.0, "path": [[0.0, 0.0], [5.0, 0.0]], "speed": 0.0}, "obstacle[0].speed",
     "a finite number > 0 and <= 100"),
    ({"radius": 3.0, "path": [[0.0, 0.0], [5.0, 0.0]], "speed": 1.0, "velocity": [1.0, 0.0]},
     "obstacle[0].velocity", "absent when path is given (the path and speed set the motion)"),
    ({"radius": 3.0, "center": [1.0, 0.0], "path": [[0.0, 0.0], [5.0, 0.0]], "speed": 1.0},
     "obstacle[0].center", "absent, or the first waypoint [0.0, 0.0]"),
    ({"center": [1.0, 2.0], "radius": 3.0, "speed": 1.0}, "obstacle[0].speed",
     "only with path (a constant velocity is velocity = [vx, vy])"),
    ({"radius": 3.0}, "obstacle[0].center", "required: an array of 2 finite numbers"),
])
def test_bad_obstacle_motions_are_refused(base, ob, key, allowed):
    with pytest.raises(ScenarioError) as exc:
        _with_obstacles(base, [ob])
    assert exc.value.key == key and str(exc.value).endswith(allowed), str(exc.value)


def test_bad_planner_keys_are_refused(base):
    with pytest.raises(ScenarioError, match="planner.moving_obstacle_term = 'gecui': one of "
                                            "'none', 'ge_cui' \\(did you mean 'ge_cui'\\?\\)"):
        base.with_value("planner.moving_obstacle_term", "gecui")
    with pytest.raises(ScenarioError, match="planner.max_deceleration = 0.0: a finite number > 0"):
        base.with_value("planner.max_deceleration", 0.0)
