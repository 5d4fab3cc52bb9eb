"""Shared fixtures: short runs of the bundled scenario, computed once per session."""

import pytest

import flotilla


#: Two AUVs with every optional stage of the step on (engine.step.OPTIONAL) but the blocked
#: step's (a fleet in blocks of agents: tests/test_blocks.py): the safety filter, thrusters
#: with a lag and anti-windup, biased sensors, a varying current.
EVERY_OPTIONAL_STAGE = """
obstacle = []
[simulation]
duration = 0.02
[reference]
position = [10.0, 0.0]
velocity = [0.5, 0.0]
[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]
[initial]
pose = [[0.0, 0.0, 0.0], [-20.0, 0.0, 0.0]]
[safety]
filter = "barrier"
[actuator]
max_force = [30000.0, 20000.0, 4000.0]
time_constant = 0.05
anti_windup = "auxiliary"
[sensors]
pose_std = [0.05, 0.04, 0.005]
rate = 50.0
seed = 11
bias_std = [0.03, 0.02, 0.002, 0.005, 0.004, 0.001]
bias_time_constant = 10.0
[current]
speed = 0.3
direction = 2.0
speed_std = 0.1
direction_std = 0.1
time_constant = 5.0
seed = 5
"""


def pytest_configure(config):
    """With xdist workers, compile (or load) the engine once here, before they start, instead
    of in every worker at the same moment: on a cold cache flotilla compiles on two cores
    (flotilla.engine.warmup), and the workers then load what this process cached; the step's
    optional stages too (one short run with all of them)."""
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", default=None):
        return
    short = flotilla.load_scenario("paper").with_value("simulation.duration", 0.02)
    try:
        flotilla.simulate(short)
        flotilla.simulate_batch([short, short])
        flotilla.simulate(flotilla.parse_scenario(EVERY_OPTIONAL_STAGE, name="warm-up"))
    except Exception as e:  # the tests will show what is wrong; do not stop the session here
        config.issue_config_time_warning(
            pytest.PytestWarning(f"the engine's warm-up failed: {e!r}"), stacklevel=1)


@pytest.fixture(scope="session")
def paper():
    return flotilla.load_scenario("paper")


@pytest.fixture(scope="session")
def short_paper(paper):
    """The bundled scenario cut to 2 s (the compiled core is the same as for 500 s)."""
    return paper.with_value("simulation.duration", 2.0)


@pytest.fixture(scope="session")
def short_result(short_paper):
    return flotilla.simulate(short_paper)


@pytest.fixture(scope="session")
def paper_runs(paper):
    """The bundled scenario cut to 20 s, once per method: {method: Result}."""
    short = paper.with_value("simulation.duration", 20.0)
    return {m: flotilla.simulate(short, method=m) for m in flotilla.METHODS}


@pytest.fixture(scope="session")
def paper_datasets(paper_runs):
    return {m: r.dataset for m, r in paper_runs.items()}
