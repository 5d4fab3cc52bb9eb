"""The safety-barrier filter in the closed loop ([safety] filter = "barrier")."""

import numpy as np
import pytest

import flotilla
from flotilla.errors import ScenarioError

HEAD_ON = """
obstacle = []

[simulation]
duration = 30.0
save_interval = 0.01

[reference]
position = [10.0, 0.0]
velocity = [0.01, 0.0]

[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]

[initial]
pose = [[0.0, 0.0, 0.0], [20.0, 0.3, 3.14159]]

[planner]
potential_gain = 0.0
"""

#: Four AUVs swapping places through the centre, and one aimed through an obstacle.
SWAP = """
[simulation]
duration = 40.0
save_interval = 0.01

[reference]
position = [0.0, 0.0]
velocity = [0.01, 0.0]

[formation]
offsets = [[15.0, 0.0], [-15.0, 0.0], [0.0, 15.0], [0.0, -15.0]]

[initial]
pose = [[-15.0, 0.0, 0.0], [15.0, 0.0, 3.14], [0.0, -15.0, 1.57], [0.0, 15.0, -1.57]]

[planner]
potential_gain = 0.0

[[obstacle]]
center = [40.0, 40.0]
radius = 3.0
"""


def _gaps(ds, radius, margin):
    """(T, pairs) centre distance minus r_i + r_j + margin at every saved step."""
    pos = ds.position.values
    n = pos.shape[1]
    out = [np.linalg.norm(pos[:, i] - pos[:, j], axis=-1) - (2 * radius + margin)
           for i in range(n) for j in range(i + 1, n)]
    return np.stack(out, axis=1)


@pytest.mark.parametrize("text", [HEAD_ON, SWAP], ids=["head-on", "swap"])
@pytest.mark.parametrize("gains,robust", [(None, 2.0), ((10.0, 25.0), 1.0)],
                         ids=["default-gains", "k1-10-k0-25"])
def test_crafted_crossings_keep_every_barrier(text, gains, robust):
    """Without the filter the hulls overlap; with it and a robust margin that bounds what the
    filter's prediction of the acceleration misses here, every pair keeps h_ij >= 0 at every
    step, and no collision is recorded. Measured without a margin: at the default gains
    (k1 = 40, k0 = 400) the pairs come 8 mm (head-on) and 3 mm (swap) inside
    r_i + r_j + margin, at k1 = 10, k0 = 25 7.7 cm and 0.9 cm, still without an overlap; the
    stiffer barrier brakes harder, so the SPEM's lagging estimate of the drag misses more
    (1 m/s^2 still leaves the head-on 3 mm inside at the default gains, 2 m/s^2 none). Safety
    wins over the funnel: the swap's AUVs, held apart, leave it (a recorded left_funnel)."""
    s = flotilla.parse_scenario(text, name="crossing")
    if gains is not None:
        s = s.with_value("safety.k0", gains[1]).with_value("safety.k1", gains[0])
    plain = flotilla.simulate(s)
    assert plain.metrics["collision_count"] > 0
    safe = flotilla.simulate(s.with_value("safety.filter", "barrier")
                             .with_value("safety.robust_margin", robust))
    assert safe.metrics["collision_count"] == 0 and safe.metrics["collisions"] == []
    assert safe.status == "completed" or safe.failure.kind == "left_funnel"
    gaps = _gaps(safe.dataset, 1.6, 0.5)
    assert gaps.min() >= 0.0, gaps.min()
    loose = flotilla.simulate(s.with_value("safety.filter", "barrier"))
    assert loose.metrics["collision_count"] == 0
    assert max(safe.metrics["safety_active_fraction"]) > 0.0
    assert max(safe.metrics["safety_infeasible_time"]) == 0.0


def test_the_filter_is_off_by_default_and_idle_far_apart(short_paper):
    """[safety] absent is filter 'none'; an idle filter (every agent far from every barrier)
    changes nothing bit for bit."""
    assert short_paper["safety"]["filter"] == "none"
    far = flotilla.parse_scenario(HEAD_ON.replace("[[10.0, 0.0], [-10.0, 0.0]]",
                                                  "[[10.0, 0.0], [10.0, 200.0]]")
                                  .replace("[20.0, 0.3, 3.14159]", "[20.0, 200.0, 0.0]"),
                                  name="far")
    a = flotilla.simulate(far.with_value("simulation.duration", 5.0))
    b = flotilla.simulate(far.with_value("simulation.duration", 5.0)
                          .with_value("safety.filter", "barrier"))
    for name in a.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values)
    assert b.metrics["safety_active_fraction"] == [0.0, 0.0]


@pytest.mark.parametrize("key,value,allowed", [
    ("safety.filter", "cbf", "one of 'none', 'barrier'"),
    ("safety.margin", -0.1, "a finite number >= 0 and <= 1000"),
    ("safety.k0", 0.0, "a finite number > 0 and <= 10000"),
    ("safety.k1", 1.0, ">= 2 sqrt(safety.k0) = 40 1/s (real roots of s^2 + k1 s + k0: the "
     "barrier's guarantee needs them)"),
    ("safety.robust_margin", -1.0, "a finite number >= 0 and <= 1000"),
    ("safety.prediction", "exact", "one of 'spem', 'network'"),
    ("safety.include_obstacles", "yes", "true or false"),
])
def test_bad_safety_values_are_refused(short_paper, key, value, allowed):
    with pytest.raises(ScenarioError) as exc:
        short_paper.with_value(key, value)
    assert exc.value.key == key and str(exc.value).endswith(allowed), str(exc.value)
