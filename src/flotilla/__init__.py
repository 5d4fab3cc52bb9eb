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

from .errors import ArgumentError, FailureEvent, FlotillaError, ScenarioError, SimulationFailure
from .params import METHODS, Params, Watch, method_params
from .results import Result, load, simulate
from .scenario import Scenario, load_scenario, parse_scenario
from .batch import BatchResult, simulate_batch
from .fleet import fleet_scenario, lattice_offsets

__all__ = ["__version__", "ArgumentError", "BatchResult", "simulate_batch", "fleet_scenario",
           "lattice_offsets", "FailureEvent", "FlotillaError", "ScenarioError", "SimulationFailure",
           "METHODS", "Params", "Watch", "method_params", "Result", "load", "simulate", "Scenario",
           "load_scenario", "parse_scenario"]
