"""Scenario validation: one crafted scenario per rule, with the exact one-line message.

Every ``ScenarioError`` reads ``FILE: KEY = VALUE: ALLOWED`` and carries the same four parts
as attributes; each case below checks both. No simulation is run.
"""

import math

import numpy as np
import pytest

import flotilla
from flotilla import FlotillaError, ScenarioError
from flotilla.scenario import PAPER_OFFSETS, SCHEMA, from_dict, random_initial_poses

SECTIONS = ("simulation, reference, formation, initial, vehicle, planner, funnel, controller, "
            "differentiator, learning, current, actuator, sensors, safety, rbf, obstacle")
SIM_KEYS = ("duration, dt, method, save_interval, transient, settle_band, stall_speed, "
            "stall_time, stall_ends_run, checkpoint_interval, collision_ends_run")
#: Two agents and no obstacles: small scenarios whose initial state is easy to place.
TWO = "[formation]\noffsets = [[30.0, 0.0], [10.0, -20.0]]\n"
TWO_FREE = "obstacle = []\n" + TWO
NAN = float("nan")


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def parse_error(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.parse_scenario(text, file="bad.toml")
    return excinfo.value


def check(exc: ScenarioError, message: str, file: str, key: str, value, allowed: str):
    assert str(exc) == message
    assert "\n" not in str(exc)
    assert exc.file == file
    assert exc.key == key
    assert _same(exc.value, value), (exc.value, value)
    assert exc.allowed == allowed
    assert isinstance(exc, FlotillaError) and isinstance(exc, ValueError)


# (id, TOML text, key, value, allowed, message without the "bad.toml: " prefix)
CASES = [
    # -- unknown names, with suggestions --------------------------------------------------
    ("unknown-section", "[simulaton]\ndt = 0.01\n", "simulaton", "[...]",
     f"not a section; sections are {SECTIONS} (did you mean 'simulation'?)",
     f"simulaton = '[...]': not a section; sections are {SECTIONS} (did you mean 'simulation'?)"),
    ("unknown-top-level-value", "simulaton = 3\n", "simulaton", 3,
     f"not a section; sections are {SECTIONS} (did you mean 'simulation'?)",
     f"simulaton = 3: not a section; sections are {SECTIONS} (did you mean 'simulation'?)"),
    ("unknown-key", "[simulation]\nmethdo = 'CNL'\n", "simulation.methdo", "CNL",
     f"not a key of [simulation]; keys are {SIM_KEYS} (did you mean 'method'?)",
     f"simulation.methdo = 'CNL': not a key of [simulation]; keys are {SIM_KEYS} "
     "(did you mean 'method'?)"),
    ("unknown-key-no-suggestion", "[funnel]\nzzz = 1\n", "funnel.zzz", 1,
     "not a key of [funnel]; keys are amplitude, decay, floor",
     "funnel.zzz = 1: not a key of [funnel]; keys are amplitude, decay, floor"),
    # -- wrong types ------------------------------------------------------------------------
    ("string-for-number", "[simulation]\ndt = '0.01'\n", "simulation.dt", "0.01",
     "a finite number > 0 and <= 1", "simulation.dt = '0.01': a finite number > 0 and <= 1"),
    ("bool-for-number", "[controller]\nk1 = true\n", "controller.k1", True,
     "a finite number > 0", "controller.k1 = True: a finite number > 0"),
    ("bool-for-integer", "[initial]\nseed = true\n", "initial.seed", True,
     "an integer >= 0 and <= 9.22337e+18",
     "initial.seed = True: an integer >= 0 and <= 9.22337e+18"),
    ("float-for-integer", "[initial]\nseed = 1.0\n", "initial.seed", 1.0,
     "an integer >= 0 and <= 9.22337e+18",
     "initial.seed = 1.0: an integer >= 0 and <= 9.22337e+18"),
    ("float-for-integer-array", "[rbf]\nnodes = [7.0, 7, 3]\n", "rbf.nodes[0]", 7.0,
     "an array of 3 integers, each >= 1 and <= 64",
     "rbf.nodes[0] = 7.0: an array of 3 integers, each >= 1 and <= 64"),
    ("value-for-section", "simulation = 3\n", "simulation", 3, "a table [simulation]",
     "simulation = 3: a table [simulation]"),
    ("string-for-bool", "[simulation]\nstall_ends_run = 'yes'\n", "simulation.stall_ends_run",
     "yes", "true or false", "simulation.stall_ends_run = 'yes': true or false"),
    ("number-for-string", "[simulation]\nmethod = 3\n", "simulation.method", 3,
     "one of 'CNL-FC', 'CNL', 'NNL'", "simulation.method = 3: one of 'CNL-FC', 'CNL', 'NNL'"),
    ("number-for-vector", "[reference]\nvelocity = 1.0\n", "reference.velocity", 1.0,
     "an array of 2 finite numbers", "reference.velocity = 1.0: an array of 2 finite numbers"),
    ("vector-of-wrong-length", "[reference]\nposition = [1.0, 2.0, 3.0]\n",
     "reference.position", [1.0, 2.0, 3.0], "an array of 2 finite numbers",
     "reference.position = [1.0, 2.0, 3.0]: an array of 2 finite numbers"),
    ("integer-too-large-for-float", "[simulation]\nduration = 1" + "0" * 400 + "\n",
     "simulation.duration", 10**400, "a finite number > 0 and <= 1e+07",
     "simulation.duration = " + "1" + "0" * 76 + "...: a finite number > 0 and <= 1e+07"),
    # -- non-finite numbers -----------------------------------------------------------------
    ("nan", "[simulation]\ndt = nan\n", "simulation.dt", NAN, "a finite number > 0 and <= 1",
     "simulation.dt = nan: a finite number > 0 and <= 1"),
    ("inf", "[simulation]\nduration = inf\n", "simulation.duration", math.inf,
     "a finite number > 0 and <= 1e+07",
     "simulation.duration = inf: a finite number > 0 and <= 1e+07"),
    ("inf-without-bound", "[planner]\nc1 = inf\n", "planner.c1", math.inf,
     "a finite number > 0", "planner.c1 = inf: a finite number > 0"),
    ("minus-inf-in-vector", "[reference]\nposition = [-inf, 0.0]\n", "reference.position[0]",
     -math.inf, "an array of 2 finite numbers",
     "reference.position[0] = -inf: an array of 2 finite numbers"),
    ("nan-in-row", "[formation]\noffsets = [[30.0, nan]]\n", "formation.offsets[0][1]", NAN,
     "a finite number", "formation.offsets[0][1] = nan: a finite number"),
    # -- ranges of single keys ----------------------------------------------------------------
    ("dt-zero", "[simulation]\ndt = 0.0\n", "simulation.dt", 0.0, "a finite number > 0 and <= 1",
     "simulation.dt = 0.0: a finite number > 0 and <= 1"),
    ("dt-negative", "[simulation]\ndt = -0.01\n", "simulation.dt", -0.01,
     "a finite number > 0 and <= 1", "simulation.dt = -0.01: a finite number > 0 and <= 1"),
    ("duration-zero", "[simulation]\nduration = 0\n", "simulation.duration", 0.0,
     "a finite number > 0 and <= 1e+07",
     "simulation.duration = 0.0: a finite number > 0 and <= 1e+07"),
    ("duration-negative", "[simulation]\nduration = -5.0\n", "simulation.duration", -5.0,
     "a finite number > 0 and <= 1e+07",
     "simulation.duration = -5.0: a finite number > 0 and <= 1e+07"),
    ("obstacle-radius-zero", "[[obstacle]]\ncenter = [0.0, 0.0]\nradius = 0.0\n",
     "obstacle[0].radius", 0.0, "a finite number > 0 and <= 1e+07",
     "obstacle[0].radius = 0.0: a finite number > 0 and <= 1e+07"),
    ("second-obstacle-radius-negative",
     "[[obstacle]]\ncenter = [500.0, 150.0]\nradius = 40.0\n"
     "[[obstacle]]\ncenter = [300.0, 100.0]\nradius = -1.0\n",
     "obstacle[1].radius", -1.0, "a finite number > 0 and <= 1e+07",
     "obstacle[1].radius = -1.0: a finite number > 0 and <= 1e+07"),
    ("safety-radius-zero", "[planner]\nsafety_radius = 0.0\n", "planner.safety_radius", 0.0,
     "a finite number > 0", "planner.safety_radius = 0.0: a finite number > 0"),
    ("kr-zero", "[controller]\nkr = 0.0\n", "controller.kr", 0.0, "a finite number > 0 and < 1",
     "controller.kr = 0.0: a finite number > 0 and < 1"),
    ("kr-one", "[controller]\nkr = 1.0\n", "controller.kr", 1.0, "a finite number > 0 and < 1",
     "controller.kr = 1.0: a finite number > 0 and < 1"),
    ("kr-above-one", "[controller]\nkr = 1.5\n", "controller.kr", 1.5,
     "a finite number > 0 and < 1", "controller.kr = 1.5: a finite number > 0 and < 1"),
    ("kr-negative", "[controller]\nkr = -0.6\n", "controller.kr", -0.6,
     "a finite number > 0 and < 1", "controller.kr = -0.6: a finite number > 0 and < 1"),
    ("gain-negative", "[learning]\nrate = -0.1\n", "learning.rate", -0.1, "a finite number >= 0",
     "learning.rate = -0.1: a finite number >= 0"),
    ("heading-out-of-range", "[reference]\nheading = 11.0\n", "reference.heading", 11.0,
     "a finite number >= -10 and <= 10",
     "reference.heading = 11.0: a finite number >= -10 and <= 10"),
    ("saddle-angle-above-pi/2", "[planner]\nsaddle_angle = 2.0\n", "planner.saddle_angle", 2.0,
     "a finite number > 0 and <= 1.5708",
     "planner.saddle_angle = 2.0: a finite number > 0 and <= 1.5708"),
    ("mass-zero", "[vehicle]\nmass = [215.0, 0.0, 80.0]\n", "vehicle.mass[1]", 0.0,
     "an array of 3 finite numbers, each > 0, or one such row per agent",
     "vehicle.mass[1] = 0.0: an array of 3 finite numbers, each > 0, or one such row per "
     "agent"),
    ("rbf-nodes-zero", "[rbf]\nnodes = [7, 0, 3]\n", "rbf.nodes[1]", 0,
     "an array of 3 integers, each >= 1 and <= 64",
     "rbf.nodes[1] = 0: an array of 3 integers, each >= 1 and <= 64"),
    ("seed-negative", "[initial]\nseed = -1\n", "initial.seed", -1,
     "an integer >= 0 and <= 9.22337e+18", "initial.seed = -1: an integer >= 0 and <= 9.22337e+18"),
    # -- choices -----------------------------------------------------------------------------
    ("bad-method", "[simulation]\nmethod = 'CNL-F'\n", "simulation.method", "CNL-F",
     "one of 'CNL-FC', 'CNL', 'NNL' (did you mean 'CNL-FC'?)",
     "simulation.method = 'CNL-F': one of 'CNL-FC', 'CNL', 'NNL' (did you mean 'CNL-FC'?)"),
    ("bad-saddle-remedy", "[planner]\nsaddle_remedy = 'tangental'\n", "planner.saddle_remedy",
     "tangental", "one of 'none', 'tangential' (did you mean 'tangential'?)",
     "planner.saddle_remedy = 'tangental': one of 'none', 'tangential' "
     "(did you mean 'tangential'?)"),
    # -- rows --------------------------------------------------------------------------------
    ("row-of-wrong-length", "[formation]\noffsets = [[30.0, 0.0], [10.0]]\n",
     "formation.offsets[1]", [10.0], "a row of 2 finite numbers",
     "formation.offsets[1] = [10.0]: a row of 2 finite numbers"),
    ("row-not-an-array", "[formation]\noffsets = [[30.0, 0.0], 5]\n", "formation.offsets[1]", 5,
     "a row of 2 finite numbers", "formation.offsets[1] = 5: a row of 2 finite numbers"),
    ("pose-row-of-wrong-length", "[initial]\npose = [[1.0, 2.0]]\n", "initial.pose[0]",
     [1.0, 2.0], "a row of 3 finite numbers",
     "initial.pose[0] = [1.0, 2.0]: a row of 3 finite numbers"),
    ("empty-rows", "[formation]\noffsets = []\n", "formation.offsets", [],
     "a non-empty array of rows of 2 finite numbers",
     "formation.offsets = []: a non-empty array of rows of 2 finite numbers"),
    # -- obstacles ---------------------------------------------------------------------------
    ("obstacle-missing-radius", "[[obstacle]]\ncenter = [500.0, 150.0]\n", "obstacle[0].radius",
     None, "required: a finite number > 0 and <= 1e+07",
     "obstacle[0].radius = None: required: a finite number > 0 and <= 1e+07"),
    ("obstacle-missing-center", "[[obstacle]]\nradius = 4.0\n", "obstacle[0].center", None,
     "required: an array of 2 finite numbers",
     "obstacle[0].center = None: required: an array of 2 finite numbers"),
    ("obstacle-unknown-key", "[[obstacle]]\ncentre = [500.0, 150.0]\nradius = 40.0\n",
     "obstacle[0].centre", [500.0, 150.0],
     "not a key of [[obstacle]]; keys are center, velocity, path, speed, radius (did you mean 'center'?)",
     "obstacle[0].centre = [500.0, 150.0]: not a key of [[obstacle]]; keys are center, velocity, path, speed, radius "
     "(did you mean 'center'?)"),
    ("obstacle-as-single-table", "[obstacle]\ncenter = [500.0, 150.0]\nradius = 40.0\n",
     "obstacle", {"center": [500.0, 150.0], "radius": 40.0},
     "an array of tables [[obstacle]] with center and radius",
     "obstacle = {'center': [500.0, 150.0], 'radius': 40.0}: an array of tables [[obstacle]] "
     "with center and radius"),
    ("obstacle-not-a-table", "obstacle = [1]\n", "obstacle[0]", 1,
     "a table with center = [x, y] and radius",
     "obstacle[0] = 1: a table with center = [x, y] and radius"),
    # -- cross-field rules -------------------------------------------------------------------
    ("dt-above-duration", "[simulation]\nduration = 0.5\ndt = 0.6\n", "simulation.dt", 0.6,
     "<= simulation.duration = 0.5", "simulation.dt = 0.6: <= simulation.duration = 0.5"),
    ("too-many-steps", "[simulation]\nduration = 1e7\ndt = 0.001\n", "simulation.duration", 1e7,
     "at most 1e+09 steps of dt = 0.001 s",
     "simulation.duration = 10000000.0: at most 1e+09 steps of dt = 0.001 s"),
    ("save-interval-below-dt", "[simulation]\ndt = 0.5\n", "simulation.save_interval", 0.1,
     ">= simulation.dt = 0.5", "simulation.save_interval = 0.1: >= simulation.dt = 0.5"),
    ("rbf-range-reversed", "[rbf]\nu_range = [8.0, -2.0]\n", "rbf.u_range", [8.0, -2.0],
     "[lo, hi] with lo < hi", "rbf.u_range = [8.0, -2.0]: [lo, hi] with lo < hi"),
    ("rbf-range-empty", "[rbf]\nr_range = [1.0, 1.0]\n", "rbf.r_range", [1.0, 1.0],
     "[lo, hi] with lo < hi", "rbf.r_range = [1.0, 1.0]: [lo, hi] with lo < hi"),
    ("offset-inside-safety-radius", "[formation]\noffsets = [[30.0, 0.0], [3.0, 4.0]]\n",
     "formation.offsets[1]", [3.0, 4.0], "|l_i| > planner.safety_radius = 5 m (paper remark 3)",
     "formation.offsets[1] = [3.0, 4.0]: |l_i| > planner.safety_radius = 5 m (paper remark 3)"),
    ("offset-vs-larger-safety-radius", "[planner]\nsafety_radius = 30.0\n",
     "formation.offsets[0]", [30.0, 0.0], "|l_i| > planner.safety_radius = 30 m (paper remark 3)",
     "formation.offsets[0] = [30.0, 0.0]: |l_i| > planner.safety_radius = 30 m (paper remark 3)"),
    ("duplicate-offsets", "[formation]\noffsets = [[30.0, 0.0], [10.0, -20.0], [30.0, 0.0]]\n",
     "formation.offsets[2]", [30.0, 0.0], "distinct slots (same as formation.offsets[0])",
     "formation.offsets[2] = [30.0, 0.0]: distinct slots (same as formation.offsets[0])"),
    ("pose-count-mismatch", TWO + "[initial]\npose = [[200.0, 150.0, 0.0]]\n", "initial.pose",
     "<1 rows>", "2 rows, one per agent of formation.offsets",
     "initial.pose = '<1 rows>': 2 rows, one per agent of formation.offsets"),
    ("pose-count-mismatch-paper-offsets",
     "[initial]\npose = [[200.0, 150.0, 0.0], [210.0, 150.0, 0.0]]\n", "initial.pose",
     "<2 rows>", "10 rows, one per agent of formation.offsets",
     "initial.pose = '<2 rows>': 10 rows, one per agent of formation.offsets"),
    ("velocity-count-mismatch", TWO + "[initial]\nvelocity = [[0.0, 0.0, 0.0]]\n",
     "initial.velocity", "<1 rows>", "2 rows, one per agent of formation.offsets",
     "initial.velocity = '<1 rows>': 2 rows, one per agent of formation.offsets"),
    ("vsp-position-count-mismatch", TWO + "[initial]\nvsp_position = [[0.0, 0.0]]\n",
     "initial.vsp_position", "<1 rows>", "2 rows, one per agent of formation.offsets",
     "initial.vsp_position = '<1 rows>': 2 rows, one per agent of formation.offsets"),
    ("vsp-velocity-count-mismatch",
     TWO + "[initial]\nvsp_velocity = [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]\n",
     "initial.vsp_velocity", "<3 rows>", "2 rows, one per agent of formation.offsets",
     "initial.vsp_velocity = '<3 rows>': 2 rows, one per agent of formation.offsets"),
    ("duplicate-initial-positions",
     TWO_FREE + "[initial]\npose = [[200.0, 150.0, 0.0], [200.0, 150.0, 1.0]]\n",
     "initial.pose[1]", [200.0, 150.0, 1.0], "distinct positions (same as initial.pose[0])",
     "initial.pose[1] = [200.0, 150.0, 1.0]: distinct positions (same as initial.pose[0])"),
    ("duplicate-vsp-positions",
     TWO_FREE + "[initial]\npose = [[200.0, 150.0, 0.0], [201.0, 150.0, 0.0]]\n"
     "vsp_position = [[200.0, 150.0], [200.0, 150.0]]\n",
     "initial.vsp_position[1]", [200.0, 150.0], "distinct VSP positions (same as row 0)",
     "initial.vsp_position[1] = [200.0, 150.0]: distinct VSP positions (same as row 0)"),
    ("pose-inside-obstacle",
     TWO + "[initial]\npose = [[200.0, 150.0, 0.0], [300.0, 105.0, 0.0]]\n", "initial.pose[1]",
     [300.0, 105.0, 0.0], "outside obstacle[1] (centre [300, 100], radius 20 m)",
     "initial.pose[1] = [300.0, 105.0, 0.0]: outside obstacle[1] (centre [300, 100], "
     "radius 20 m)"),
    ("pose-on-obstacle-boundary",
     "[[obstacle]]\ncenter = [0.0, 0.0]\nradius = 5.0\n" + TWO
     + "[initial]\npose = [[200.0, 150.0, 0.0], [3.0, 4.0, 0.0]]\n", "initial.pose[1]",
     [3.0, 4.0, 0.0], "outside obstacle[0] (centre [0, 0], radius 5 m)",
     "initial.pose[1] = [3.0, 4.0, 0.0]: outside obstacle[0] (centre [0, 0], radius 5 m)"),
    ("vsp-inside-obstacle",
     TWO + "[initial]\npose = [[200.0, 150.0, 0.0], [278.0, 100.0, 0.0]]\n"
     "vsp_position = [[200.0, 150.0], [285.0, 100.0]]\n", "initial.vsp_position[1]",
     [285.0, 100.0], "a VSP outside obstacle[1] (centre [300, 100], radius 20 m)",
     "initial.vsp_position[1] = [285.0, 100.0]: a VSP outside obstacle[1] (centre [300, 100], "
     "radius 20 m)"),
    ("reference-velocity-zero", "[reference]\nvelocity = [0.0, 0.0]\n", "reference.velocity",
     [0.0, 0.0], "a non-zero VSP velocity (psi_d = atan2(p_y, p_x) is undefined at 0)",
     "reference.velocity = [0.0, 0.0]: a non-zero VSP velocity (psi_d = atan2(p_y, p_x) is "
     "undefined at 0)"),
    ("initial-vsp-velocity-zero",
     TWO + "[initial]\npose = [[200.0, 150.0, 0.0], [210.0, 150.0, 0.0]]\n"
     "vsp_velocity = [[1.0, 0.0], [0.0, 0.0]]\n", "initial.vsp_velocity[1]", [0.0, 0.0],
     "a non-zero VSP velocity (psi_d = atan2(p_y, p_x) is undefined at 0)",
     "initial.vsp_velocity[1] = [0.0, 0.0]: a non-zero VSP velocity (psi_d = atan2(p_y, p_x) is "
     "undefined at 0)"),
    ("outside-funnel-position",
     TWO + "[initial]\npose = [[200.0, 150.0, 0.0], [210.0, 150.0, 0.0]]\n"
     "vsp_position = [[200.0, 150.0], [250.0, 150.0]]\n", "initial.pose[1]", [210.0, 150.0, 0.0],
     "inside the funnel at t = 0: |e1_x| = 40 must be < m(0) = 11 (the AUV must start near "
     "its VSP)",
     "initial.pose[1] = [210.0, 150.0, 0.0]: inside the funnel at t = 0: |e1_x| = 40 must be "
     "< m(0) = 11 (the AUV must start near its VSP)"),
    ("outside-funnel-heading",
     TWO + "[funnel]\namplitude = 1.0\nfloor = 1.0\n"
     "[initial]\npose = [[200.0, 150.0, 0.0], [210.0, 150.0, 3.0]]\n", "initial.pose[1]",
     [210.0, 150.0, 3.0],
     "inside the funnel at t = 0: |e1_psi| = 3 must be < m(0) = 2 (the AUV must start near "
     "its VSP)",
     "initial.pose[1] = [210.0, 150.0, 3.0]: inside the funnel at t = 0: |e1_psi| = 3 must be "
     "< m(0) = 2 (the AUV must start near its VSP)"),
    ("spread-too-small-to-draw", TWO_FREE + "[initial]\nspread = 1.0\n", "initial.spread", 1.0,
     "too small to place 2 agents 10 m apart",
     "initial.spread = 1.0: too small to place 2 agents 10 m apart"),
    # -- TOML itself -------------------------------------------------------------------------
    ("deep-nesting", "x = " + "[" * 100_000 + "\n", "<syntax>", "deep nesting",
     "valid TOML of sane depth", "<syntax> = 'deep nesting': valid TOML of sane depth"),
]


@pytest.mark.parametrize("text, key, value, allowed, message", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_rule(text, key, value, allowed, message):
    check(parse_error(text), "bad.toml: " + message, "bad.toml", key, value, allowed)


def test_syntax_error():
    import tomllib

    text = "[simulation\ndt = 0.01\n"
    with pytest.raises(tomllib.TOMLDecodeError) as ref:
        tomllib.loads(text)
    first = str(ref.value).split("\n")[0]
    assert "line 1" in first
    check(parse_error(text), f"bad.toml: <syntax> = {first!r}: valid TOML", "bad.toml",
          "<syntax>", first, "valid TOML")


def test_integer_with_too_many_digits_is_a_scenario_error():
    exc = parse_error("[simulation]\nduration = 1" + "0" * 5000 + "\n")
    assert exc.key == "<syntax>" and exc.allowed == "valid TOML"
    assert str(exc).startswith("bad.toml: <syntax> = 'Exceeds the limit (4300 digits)")


def test_top_level_not_a_table():
    with pytest.raises(ScenarioError) as excinfo:
        from_dict([1, 2], file="x.toml")
    check(excinfo.value, "x.toml: <top level> = [1, 2]: a table of sections", "x.toml",
          "<top level>", [1, 2], "a table of sections")


def test_with_method_validates():
    s = flotilla.parse_scenario("", file="ok.toml")
    with pytest.raises(ScenarioError) as excinfo:
        s.with_method("CNL_FC")
    check(excinfo.value,
          "ok.toml: simulation.method = 'CNL_FC': one of 'CNL-FC', 'CNL', 'NNL' "
          "(did you mean 'CNL-FC'?)", "ok.toml", "simulation.method", "CNL_FC",
          "one of 'CNL-FC', 'CNL', 'NNL' (did you mean 'CNL-FC'?)")
    assert s.with_method("NNL").method == "NNL"


def test_error_value_is_shortened():
    exc = parse_error("[simulation]\nmethod = '" + "x" * 200 + "'\n")
    assert exc.value == "x" * 200  # the attribute keeps it whole
    assert str(exc) == ("bad.toml: simulation.method = '" + "x" * 76
                        + "...: one of 'CNL-FC', 'CNL', 'NNL'")


# -- files ------------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.load_scenario(path)
    allowed = "an existing TOML file or a bundled scenario (fleet100, paper, survey4)"
    check(excinfo.value, f"{path}: <file> = {str(path)!r}: {allowed}", str(path), "<file>",
          str(path), allowed)


def test_missing_bundled_name_suggests():
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.load_scenario("papr")
    allowed = "an existing TOML file or a bundled scenario (fleet100, paper, survey4) (did you mean 'paper'?)"
    check(excinfo.value, f"papr: <file> = 'papr': {allowed}", "papr", "<file>", "papr", allowed)


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.load_scenario(tmp_path)
    check(excinfo.value, f"{tmp_path}: <file> = {str(tmp_path)!r}: a file, not a directory",
          str(tmp_path), "<file>", str(tmp_path), "a file, not a directory")


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes("# caf\u00e9\n[simulation]\ndt = 0.01\n".encode("latin-1"))
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.load_scenario(path)
    check(excinfo.value, f"{path}: <file> = 'byte 5': UTF-8 text", str(path), "<file>",
          "byte 5", "UTF-8 text")


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[controller]\nkr = 1.0\n", encoding="utf-8")
    with pytest.raises(ScenarioError) as excinfo:
        flotilla.load_scenario(str(path))
    check(excinfo.value, f"{path}: controller.kr = 1.0: a finite number > 0 and < 1", str(path),
          "controller.kr", 1.0, "a finite number > 0 and < 1")


def test_file_is_loaded(tmp_path):
    path = tmp_path / "short.toml"
    text = "[simulation]\nduration = 20.0\nmethod = 'NNL'\n"
    path.write_text(text, encoding="utf-8")
    s = flotilla.load_scenario(path)
    assert s.source == str(path) and s.name == "short" and s.text == text
    assert s["simulation"]["duration"] == 20.0 and s.method == "NNL"
    assert s.given == {"simulation": {"duration": 20.0, "method": "NNL"}}


def test_bundled_paper_by_name():
    s = flotilla.load_scenario("paper")
    assert s.name == "paper"
    assert s.source.endswith("paper.toml")
    assert s.n_agents == 10
    assert s.method == "CNL-FC"
    assert "[[obstacle]]" in s.text


# -- defaults ---------------------------------------------------------------------------------

#: The paper's values, written out here (READING.md sections 1-3) rather than read from SCHEMA.
PAPER = {
    "reference": {"position": [200.0, 150.0], "velocity": [1.0, 0.0], "heading": 0.0},
    "vehicle": {"mass": [215.0, 215.0, 80.0], "damping_linear": [100.0, 200.0, 50.0],
                "damping_quadratic": [100.0, 300.0, 50.0]},
    "planner": {"c1": 0.05, "c2": 0.5, "potential_gain": 4.0, "safety_radius": 5.0},
    "funnel": {"amplitude": 10.0, "decay": 0.07, "floor": 1.0},
    "controller": {"k1": 5.0, "kc1": 0.5, "kr": 0.6, "k2": 5.0, "kc2": 0.5},
    "differentiator": {"kappa1": 100.0, "kappa2": 1e-4},
    "learning": {"k3": 0.1, "lambda_chi": 200.0, "kc3": 0.1, "rate": 0.1, "leakage": 0.01},
}
OFFSETS = [[30, 0], [10, -20], [10, 20], [-10, -40], [-10, 0], [-10, 40], [-30, -60], [-30, -30],
           [-30, 30], [-30, 60]]
OBSTACLES = ((500.0, 150.0, 40.0), (300.0, 100.0, 20.0), (300.0, 200.0, 10.0))


def test_empty_scenario_is_the_paper():
    s = flotilla.parse_scenario("")
    assert s["formation"]["offsets"] == OFFSETS
    assert s.obstacles == OBSTACLES
    for section, values in PAPER.items():
        for key, value in values.items():
            assert s[section][key] == value, f"{section}.{key}"
    assert s.method == "CNL-FC"
    assert s["planner"]["saddle_remedy"] == "tangential"
    assert s["rbf"]["nodes"] == [7, 7, 3]
    assert s.n_agents == 10
    # every schema key is filled in
    for section, keys in SCHEMA.items():
        assert set(s[section]) == set(keys)


def test_defaults_are_not_shared_between_scenarios():
    a = flotilla.parse_scenario("")
    a["formation"]["offsets"][0][0] = 99.0
    a["vehicle"]["mass"][0] = 1.0
    b = flotilla.parse_scenario("")
    assert b["formation"]["offsets"][0] == [30.0, 0.0]
    assert b["vehicle"]["mass"] == [215.0, 215.0, 80.0]
    assert PAPER_OFFSETS[0] == [30.0, 0.0]


def test_no_obstacle_key_gives_paper_obstacles_and_empty_list_gives_none():
    assert flotilla.parse_scenario("").obstacles == OBSTACLES
    assert flotilla.parse_scenario("obstacle = []\n").obstacles == ()
    one = flotilla.parse_scenario("[[obstacle]]\ncenter = [900.0, 0.0]\nradius = 3.0\n")
    assert one.obstacles == ((900.0, 0.0, 3.0),)


def test_method_overrides_gains():
    text = "[controller]\nkc1 = 0.9\nkc2 = 0.8\n[learning]\nkc3 = 0.7\n"
    full, _ = flotilla.parse_scenario(text).params()
    assert (full.kc1, full.kc2, full.kc3, full.composite) == (0.9, 0.8, 0.7, 1.0)
    cnl, _ = flotilla.parse_scenario("[simulation]\nmethod = 'CNL'\n" + text).params()
    assert (cnl.kc1, cnl.kc2, cnl.kc3, cnl.composite) == (0.0, 0.0, 0.0, 1.0)
    nnl, _ = flotilla.parse_scenario("[simulation]\nmethod = 'NNL'\n" + text).params()
    assert (nnl.kc1, nnl.kc2, nnl.kc3, nnl.composite) == (0.9, 0.8, 0.7, 0.0)


# -- drawn initial poses ----------------------------------------------------------------------


def test_drawn_poses_are_deterministic_and_valid():
    a = flotilla.parse_scenario("[initial]\nseed = 3\n")
    b = flotilla.parse_scenario("[initial]\nseed = 3\n")
    c = flotilla.parse_scenario("[initial]\nseed = 4\n")
    pa = np.array(a["initial"]["pose"])
    assert pa.shape == (10, 3)
    assert a["initial"]["pose"] == b["initial"]["pose"]
    assert not np.allclose(pa, np.array(c["initial"]["pose"]))
    expected = random_initial_poses(OFFSETS, [200.0, 150.0], seed=3, spread=40.0,
                                    min_separation=10.0, obstacles=OBSTACLES)
    np.testing.assert_array_equal(pa, expected)
    # inside the square, at least 2 R_s apart, clear of the obstacles, headings in [-pi, pi)
    centre = np.array([200.0, 150.0]) + np.mean(OFFSETS, axis=0)
    assert np.all(np.abs(pa[:, :2] - centre) <= 40.0)
    d = np.hypot(*(pa[:, None, :2] - pa[None, :, :2]).transpose(2, 0, 1))
    assert d[~np.eye(10, dtype=bool)].min() >= 10.0
    for ox, oy, r in OBSTACLES:
        assert np.all(np.hypot(pa[:, 0] - ox, pa[:, 1] - oy) > r + 10.0)
    assert np.all((pa[:, 2] >= -math.pi) & (pa[:, 2] < math.pi))
    # written back as an explicit pose, the draw passes validation unchanged
    rows = ", ".join("[" + ", ".join(repr(x) for x in row) + "]" for row in pa.tolist())
    again = flotilla.parse_scenario(f"[initial]\npose = [{rows}]\n")
    assert again["initial"]["pose"] == a["initial"]["pose"]


def test_drawn_poses_follow_spread_and_offsets():
    s = flotilla.parse_scenario(TWO_FREE + "[initial]\nseed = 1\nspread = 100.0\n")
    expected = random_initial_poses([[30.0, 0.0], [10.0, -20.0]], [200.0, 150.0], seed=1,
                                    spread=100.0, min_separation=10.0, obstacles=())
    np.testing.assert_array_equal(np.array(s["initial"]["pose"]), expected)


def test_bundled_paper_poses_are_the_documented_draw():
    s = flotilla.load_scenario("paper")
    drawn = random_initial_poses(PAPER_OFFSETS, [200, 150], seed=0, spread=40.0,
                                 min_separation=10.0, obstacles=OBSTACLES)
    assert s["initial"]["pose"] == [[round(float(x), 4) for x in row] for row in drawn]
    # the bundled file is the paper's scenario apart from that rounding
    d = flotilla.parse_scenario("")
    assert s["formation"]["offsets"] == d["formation"]["offsets"]
    assert s.obstacles == d.obstacles
    np.testing.assert_allclose(s["initial"]["pose"], d["initial"]["pose"], rtol=0, atol=5e-5)
    for section in SCHEMA:
        if section != "initial":
            assert s[section] == d[section], section
