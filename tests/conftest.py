"""Shared fixtures: short runs of the bundled scenario, computed once per session."""

import pytest

import flotilla


def pytest_configure(config):
    """With xdist workers, compile (or load) the engine once here, before they start, instead
    of in every worker at the same moment: on a cold cache flotilla compiles on two cores
    (flotilla.engine.warmup), and the workers then load what this process cached."""
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", default=None):
        return
    short = flotilla.load_scenario("paper").with_value("simulation.duration", 0.02)
    try:
        flotilla.simulate(short)
        flotilla.simulate_batch([short, short])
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
