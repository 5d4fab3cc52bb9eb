"""Property-based tests (hypothesis) of scenarios and runs.

Kept cheap: fleets of 2 or 3 agents, at most 60 RK4 steps, RBF grids of at most 4 x 4 x 4
nodes; ``derandomize=True`` so the suite runs the same examples every time (set
``HYPOTHESIS_PROFILE=thorough`` for 10x as many, freshly drawn). The example counts are in
``EXAMPLES`` and in ``docs/reliability.md``.
"""

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

import flotilla
from flotilla.dataset import stacked
from flotilla.errors import FAILURE_KINDS
from flotilla.scenario import SCHEMA, from_dict

#: max_examples of each property (docs/reliability.md is checked against these).
EXAMPLES = {"runs_or_records_a_failure": 40, "toml_round_trip": 50,
            "agent_permutation": 25, "translation": 25}
settings.register_profile("flotilla", deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow,
                                                 HealthCheck.filter_too_much])
settings.register_profile("thorough", deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "flotilla")
SCALE = 10 if PROFILE == "thorough" else 1


def prop(name):
    return settings(settings.get_profile(PROFILE), max_examples=EXAMPLES[name] * SCALE)


# -- strategies ---------------------------------------------------------------------------

#: Keys drawn from their schema range (the others keep the paper's values); unbounded ranges
#: are cut at 1e3 so that a run of 60 steps stays a run and not only an overflow.
VARIED = {"planner": ("c1", "c2", "potential_gain", "safety_radius", "saddle_remedy",
                      "saddle_gain", "saddle_angle"),
          "funnel": ("amplitude", "decay", "floor"),
          "controller": ("k1", "kc1", "kr", "k2", "kc2"),
          "differentiator": ("kappa1", "kappa2"),
          "learning": ("k3", "lambda_chi", "kc3", "rate", "leakage"),
          "vehicle": ("mass", "damping_linear", "damping_quadratic"),
          "rbf": ("width",),
          "simulation": ("method", "stall_speed", "stall_time", "stall_ends_run", "transient",
                         "settle_band")}


def _number(spec):
    lo = -1e3 if spec.lo is None else spec.lo
    hi = 1e3 if spec.hi is None else min(spec.hi, 1e3)
    return st.floats(lo, hi, exclude_min=spec.lo_open, exclude_max=spec.hi_open,
                     allow_nan=False, allow_infinity=False)


def schema_value(spec):
    if spec.kind == "float":
        return _number(spec)
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "str":
        return st.sampled_from(spec.choices)
    if spec.kind == "vec":
        return st.lists(_number(spec), min_size=spec.length, max_size=spec.length)
    raise AssertionError(spec.kind)


@st.composite
def geometry(draw, n_max=3, explicit_poses=None):
    """Reference, offsets, obstacles and (explicit or drawn) initial poses."""
    n = draw(st.integers(2, n_max))
    ref = [draw(st.floats(-1e3, 1e3)), draw(st.floats(-1e3, 1e3))]
    speed, course = draw(st.floats(0.2, 2.0)), draw(st.floats(-math.pi, math.pi))
    offsets = []
    for _ in range(n):
        r, a = draw(st.floats(6.0, 60.0)), draw(st.floats(-math.pi, math.pi))
        offsets.append([r * math.cos(a), r * math.sin(a)])
    data = {"reference": {"position": ref, "velocity": [speed * math.cos(course),
                                                        speed * math.sin(course)]},
            "formation": {"offsets": offsets}, "simulation": {}}
    obstacles = []
    for _ in range(draw(st.integers(0, 2))):
        obstacles.append({"center": [ref[0] + draw(st.floats(-200.0, 200.0)),
                                     ref[1] + draw(st.floats(-200.0, 200.0))],
                          "radius": draw(st.floats(1.0, 30.0))})
    data["obstacle"] = obstacles
    if explicit_poses if explicit_poses is not None else draw(st.booleans()):
        jitter = st.floats(-3.0, 3.0)
        data["initial"] = {"pose": [[ref[0] + lx + draw(jitter), ref[1] + ly + draw(jitter),
                                     course + 0.3 * draw(jitter)] for lx, ly in offsets]}
    else:
        data["initial"] = {"seed": draw(st.integers(0, 2**32)),
                           "spread": draw(st.floats(20.0, 80.0))}
    return data


@st.composite
def scenarios(draw, vary_gains=True, explicit_poses=None):
    """Scenario dictionaries as a user might write them (not all of them valid)."""
    data = draw(geometry(explicit_poses=explicit_poses))
    dt = draw(st.sampled_from([0.005, 0.01, 0.02, 0.05]))
    steps = draw(st.integers(1, 60))
    sim = data["simulation"]
    sim.update(dt=dt, duration=steps * dt, save_interval=dt * draw(st.integers(1, 5)))
    if vary_gains:
        for section, keys in VARIED.items():
            for key in keys:
                if draw(st.booleans()):
                    data.setdefault(section, {})[key] = draw(schema_value(SCHEMA[section][key]))
        nodes = [draw(st.integers(1, 4)) for _ in range(3)]
        data["rbf"] = dict(data.get("rbf", {}), nodes=nodes)
    return data


def accepted(data):
    try:
        return from_dict(data, file="hypothesis.toml")
    except flotilla.ScenarioError:
        reject()


# -- properties ---------------------------------------------------------------------------


@prop("runs_or_records_a_failure")
@given(scenarios())
def test_accepted_scenario_runs_or_records_a_failure(data):
    s = accepted(data)
    r = flotilla.simulate(s)  # never raises
    m = r.metrics
    assert m["status"] in ("completed", "failed")
    if r.failure is None:
        assert m["steps"] == round(s["simulation"]["duration"] / s["simulation"]["dt"])
    else:
        assert r.failure.kind in FAILURE_KINDS
        assert 1 <= r.failure.agent <= s.n_agents
        assert 0.0 <= r.failure.time <= s["simulation"]["duration"] + 1e-12
    with tempfile.TemporaryDirectory() as d:  # and what it recorded saves and loads
        r.save(d)
        assert json.loads((Path(d) / "metrics.json").read_text())["status"] == m["status"]
        ds = flotilla.load(d)
        assert ds.sizes["time"] == r.dataset.sizes["time"] >= 1
        np.testing.assert_array_equal(ds.position.values, r.dataset.position.values)
        np.testing.assert_array_equal(ds.heading.values, r.dataset.heading.values)


@prop("toml_round_trip")
@given(scenarios())
def test_load_save_load_is_the_identity(data):
    s = accepted(data)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "resolved.toml"
        path.write_text(s.to_toml(), encoding="utf-8")
        again = flotilla.load_scenario(path)
    assert again.values == s.values
    assert again.obstacles == s.obstacles
    # and writing it once more gives the same text, header line apart
    assert again.to_toml().splitlines()[1:] == s.to_toml().splitlines()[1:]


def _run(data):
    return flotilla.simulate(accepted(data))


#: Agent permutation: only the order of sums over agents changes (agent-agent repulsion,
#: means), each a rounding of ~1e-16 relative; 1e-9 leaves room for 60 steps of growth.
PERM_RTOL, PERM_ATOL = 1e-9, 1e-12
PER_AGENT = ("tracking_iae", "tracking_itae", "learning_iae", "learning_itae", "settling_time",
             "max_heading_rate_demand", "max_control", "error_range", "rbf_grid_exit_time")


def _close(a, b, rtol, atol):
    """Nested lists of numbers (None where a metric is undefined) equal to a tolerance."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, rtol, atol) for x, y in zip(a, b))
    if a is None or b is None:
        return a is b
    return math.isclose(a, b, rel_tol=rtol, abs_tol=atol)


@prop("agent_permutation")
@given(scenarios(vary_gains=False, explicit_poses=True), st.randoms(use_true_random=False))
def test_metrics_are_invariant_to_relabelling_agents(data, rnd):
    n = len(data["formation"]["offsets"])
    perm = list(range(n))
    rnd.shuffle(perm)  # agent i of the relabelled run is agent perm[i] of the original
    relabelled = json.loads(json.dumps(data))
    relabelled["formation"]["offsets"] = [data["formation"]["offsets"][j] for j in perm]
    relabelled["initial"]["pose"] = [data["initial"]["pose"][j] for j in perm]
    a, b = _run(data).metrics, _run(relabelled).metrics
    assert a["status"] == b["status"]
    for key in PER_AGENT:
        if a[key] is None:
            assert b[key] is None, key
            continue
        assert _close([a[key][j] for j in perm], b[key], PERM_RTOL, PERM_ATOL), key
    for key in ("min_inter_agent_distance", "funnel_margin", "tracking_iae_mean",
                "learning_iae_mean", "min_distance_to_obstacle_centre"):
        assert _close(a[key], b[key], PERM_RTOL, PERM_ATOL), key
    assert sorted(perm[i - 1] + 1 for i in b["min_inter_agent_pair"]) == \
        sorted(a["min_inter_agent_pair"])
    if a["failure"] is not None:
        assert a["failure"]["kind"] == b["failure"]["kind"]
        assert perm[b["failure"]["agent"] - 1] + 1 == a["failure"]["agent"]


#: Translation by up to 1e4 m: positions near 1e4 m are resolved to 1.8e-12 m in float64 and
#: the loop takes differences of them; 1e-7 m (or rad) leaves a factor 5e4 for the growth of
#: those roundings over 60 steps.
SHIFT_ATOL = 1e-7


@prop("translation")
@given(scenarios(vary_gains=False, explicit_poses=True),
       st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))
def test_translating_the_scene_leaves_errors_and_distances_unchanged(data, dx, dy):
    moved = json.loads(json.dumps(data))
    ref = moved["reference"]["position"]
    moved["reference"]["position"] = [ref[0] + dx, ref[1] + dy]
    for ob in moved["obstacle"]:
        ob["center"] = [ob["center"][0] + dx, ob["center"][1] + dy]
    moved["initial"]["pose"] = [[x + dx, y + dy, psi] for x, y, psi in moved["initial"]["pose"]]
    ra, rb = _run(data), _run(moved)
    a, b = ra.metrics, rb.metrics
    assert a["status"] == b["status"]
    if a["status"] != "completed":
        assert a["failure"]["kind"] == b["failure"]["kind"]
        return
    np.testing.assert_allclose(stacked(rb.dataset, 'tracking_error').values,
                               stacked(ra.dataset, 'tracking_error').values,
                               rtol=0, atol=SHIFT_ATOL)
    np.testing.assert_allclose(rb.dataset.position.values,
                               ra.dataset.position.values + [dx, dy],
                               rtol=0, atol=SHIFT_ATOL * 10)  # absolute positions: 1e4 m
    for key in ("min_inter_agent_distance", "min_distance_to_obstacle_centre", "funnel_margin"):
        assert _close(a[key], b[key], 0, SHIFT_ATOL), key
    for key in ("tracking_iae", "tracking_itae"):  # integrals of |e1| over <= 3 s
        assert _close(a[key], b[key], 0, SHIFT_ATOL * 10), key
