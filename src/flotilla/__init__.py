"""flotilla: finite-time formation control with obstacle avoidance for fleets of AUVs.

Quick use::

    import flotilla
    scenario = flotilla.load_scenario("paper")
    result = flotilla.simulate(scenario, method="CNL-FC")
    result.metrics["min_inter_agent_distance"]
    result.save("out/")            # metrics.json + result.nc
    ds = flotilla.load("out/result.nc")
    batch = flotilla.simulate_batch("paper", seeds=range(64))   # one compiled, parallel call
    batch.table                    # one row of metrics per scenario
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("flotilla")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

from .errors import (ArgumentError, CheckpointError, FailureEvent, FlotillaError,
                     IncompleteRunWarning, ScenarioError, SimulationFailure)
from .params import METHODS, Params, Watch, method_params
from .scenario import Scenario, load_scenario, parse_scenario

#: Names imported on first use (PEP 562), so that ``import flotilla`` does not pay for xarray,
#: pandas and the engine's modules until a run or a result needs them.
_LAZY = {"Result": "results", "load": "results", "simulate": "results", "resume": "results",
         "BatchResult": "batch", "simulate_batch": "batch",
         "fleet_scenario": "fleet", "lattice_offsets": "fleet"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flotilla' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


__all__ = ["__version__", "ArgumentError", "CheckpointError", "IncompleteRunWarning", "BatchResult", "simulate_batch", "fleet_scenario",
           "lattice_offsets", "resume", "FailureEvent", "FlotillaError", "ScenarioError", "SimulationFailure",
           "METHODS", "Params", "Watch", "method_params", "Result", "load", "simulate", "Scenario",
           "load_scenario", "parse_scenario"]
