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


# -- reference paths and formation changes ------------------------------------------------------

CIRCLE = """
obstacle = []

[simulation]
duration = 300.0
save_interval = 0.5

[reference]
kind = "circle"
center = [0.0, 100.0]
radius = 100.0
start_angle = -1.5707963267948966
speed = 1.0

[formation]
offsets = [[10.0, 0.0], [-10.0, -10.0], [-10.0, 10.0]]

[initial]
seed = 3
spread = 15.0
"""


@pytest.fixture(scope="module")
def circle():
    s = flotilla.parse_scenario(CIRCLE, name="circle")
    return s, flotilla.simulate(s)


def test_on_a_circle_the_formation_keeps_its_shape(circle):
    """After the transient (t >= 100 s) the pairwise AUV distances match |l_i - l_j|: each AUV
    is inside its funnel (|e1| < m(t) per axis, m -> k_z = 1 m), so each distance is within
    2 sqrt(2) k_z = 2.83 m of the slots' (which are exactly |l_i - l_j| apart: the slots are
    a rigid rotation of the offsets). Measured: within 0.05 m (printed on failure)."""
    s, r = circle
    assert r.status == "completed", r.failure
    ds = r.dataset.sel(time=slice(100.0, None))
    pos = ds.position.values
    off = np.array(s["formation"]["offsets"])
    worst = 0.0
    for i in range(3):
        for j in range(i + 1, 3):
            d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
            worst = max(worst, float(np.max(np.abs(d - np.linalg.norm(off[i] - off[j])))))
    assert worst < 2 * np.sqrt(2) * 1.0, worst
    assert worst < 0.05, worst  # what the run achieves (well inside the funnel's bound)
    centre = np.linalg.norm(ds.desired_position.values.mean(axis=1) - [0.0, 100.0], axis=-1)
    np.testing.assert_allclose(centre, 100.0, atol=3.0)


def test_without_feedforward_the_circle_lags(circle):
    """eq. 44 as printed (feedforward = false) tracks a turning slot with a steady lag; the
    feed-forward of the slot's acceleration removes most of it."""
    s, r = circle
    r0 = flotilla.simulate(s.with_value("planner.feedforward", False))
    assert r0.metrics["tracking_iae_mean"] > r.metrics["tracking_iae_mean"]


def test_a_line_by_heading_and_speed_is_the_line_by_velocity(short_paper):
    a = flotilla.simulate(short_paper)
    b = flotilla.simulate(_with_ref(short_paper, {"heading": 0.0, "speed": 1.0}))
    for name in a.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)


def _with_ref(base, ref, formation=None):
    d = copy.deepcopy(base.given)
    d["reference"] = ref
    if formation is not None:
        d["formation"] = formation
    return from_dict(d, name="ref")


def test_a_heading_only_line_moves_along_it(short_paper):
    s = _with_ref(short_paper, {"heading": 0.5})
    assert s["reference"]["velocity"] == pytest.approx([np.cos(0.5), np.sin(0.5)])


def test_a_formation_change_blends_to_the_new_shape():
    """[[formation.change]]: after the blend the slots are the new offsets (a column), the
    AUVs follow them, and the slot velocity is continuous through the blend."""
    text = CIRCLE.replace('kind = "circle"\ncenter = [0.0, 100.0]\nradius = 100.0\n'
                          'start_angle = -1.5707963267948966\nspeed = 1.0\n',
                          'heading = 0.0\nspeed = 1.0\n') + (
        "\n[[formation.change]]\ntime = 60.0\noffsets = [[0.0, 0.0], [-12.0, 0.0], "
        "[-24.0, 0.0]]\nblend_time = 30.0\n")
    s = flotilla.parse_scenario(text.replace("duration = 300.0", "duration = 150.0"))
    r = flotilla.simulate(s)
    assert r.status == "completed", r.failure
    late = r.dataset.sel(time=slice(120.0, None)).position.values
    d01 = np.linalg.norm(late[:, 0] - late[:, 1], axis=-1)
    d02 = np.linalg.norm(late[:, 0] - late[:, 2], axis=-1)
    np.testing.assert_allclose(d01, 12.0, atol=0.1)
    np.testing.assert_allclose(d02, 24.0, atol=0.1)
    assert s.changes[0][0] == 60.0 and s.to_toml().count("[[formation.change]]") == 1


def test_a_tight_lawnmower_warns_that_slots_reverse(short_paper):
    from flotilla.errors import PathWarning

    ref = {"kind": "lawnmower", "origin": [200.0, 150.0], "leg_length": 400.0,
           "spacing": 100.0, "legs": 3}
    with pytest.warns(PathWarning, match="agents 7 .*turn radius"):
        _with_ref(short_paper, ref)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _with_ref(short_paper, dict(ref, spacing=130.0))


@pytest.mark.parametrize("ref,key,allowed", [
    ({"kind": "spiral"}, "reference.kind",
     "one of 'line', 'circle', 'waypoints', 'lawnmower'"),
    ({"kind": "circle", "center": [0.0, 0.0]}, "reference.radius",
     "required with kind = 'circle': a finite number > 0 and <= 1e+06"),
    ({"kind": "circle", "center": [0.0, 0.0], "radius": 10.0, "points": [[0.0, 0.0]]},
     "reference.points", "absent with kind = 'circle' (its keys: center, radius, turn, "
     "start_angle, speed)"),
    ({"velocity": [1.0, 0.0], "heading": 0.5}, "reference.velocity",
     "give heading and speed (the formation turns with the heading) or velocity alone"),
    ({"kind": "waypoints", "points": [[0.0, 0.0], [100.0, 0.0]], "fillet_radius": -1.0},
     "reference.fillet_radius", "a finite number > 0 and <= 1e+06"),
    ({"kind": "lawnmower", "origin": [0.0, 0.0], "leg_length": 100.0, "spacing": 50.0,
      "legs": 0}, "reference.legs", "an integer >= 1 and <= 10000"),
    ({"kind": "circle", "center": [0.0, 0.0], "radius": 10.0, "turn": "left"},
     "reference.turn", "one of 'ccw', 'cw'"),
])
def test_bad_reference_values_are_refused(short_paper, ref, key, allowed):
    with pytest.raises(ScenarioError) as exc:
        _with_ref(short_paper, ref)
    assert exc.value.key == key and allowed in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("change,key,allowed", [
    ({"time": 5.0, "offsets": [[0.0, 0.0]]}, "formation.change[0].blend_time", "required"),
    ({"time": 5.0, "offsets": [[0.0, 0.0]], "blend_time": 0.0}, "formation.change[0].blend_time",
     "a finite number > 0"),
    ({"time": 5.0, "offsets": [[0.0, 0.0]], "blend_time": 1.0}, "formation.change[0].offsets",
     "10 rows, one per agent of formation.offsets"),
    ({"time": 5.0, "offsets": [[0.0, 0.0]] * 10, "blend_time": 1.0, "blend": 2},
     "formation.change[0].blend", "not a key of [[formation.change]]"),
])
def test_bad_formation_changes_are_refused(short_paper, change, key, allowed):
    d = copy.deepcopy(short_paper.given)
    d["formation"]["change"] = [change]
    with pytest.raises(ScenarioError) as exc:
        from_dict(d)
    assert exc.value.key == key and allowed in str(exc.value), str(exc.value)


def test_changes_must_not_overlap(short_paper):
    d = copy.deepcopy(short_paper.given)
    rows = short_paper["formation"]["offsets"]
    d["formation"]["change"] = [{"time": 5.0, "offsets": rows, "blend_time": 10.0},
                                {"time": 10.0, "offsets": rows, "blend_time": 1.0}]
    with pytest.raises(ScenarioError, match=r"formation.change\[1\].time = 10.0: >= 15 s"):
        from_dict(d)
