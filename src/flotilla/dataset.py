"""The labelled result of a run: :class:`Result` (the Dataset of ``result.nc`` and the
metrics), the variables with their units and the global attributes that describe the
scenario."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from .errors import FailureEvent, SimulationFailure
from .files import atomic_write
from .scenario import Scenario

class Result:
    """One run: ``dataset`` (xarray), ``metrics`` (dict as in metrics.json), ``failure``."""

    def __init__(self, dataset: xr.Dataset, metrics: dict, failure: FailureEvent | None):
        self.dataset = dataset
        self.metrics = metrics
        self.failure = failure

    @property
    def status(self) -> str:
        return self.metrics["status"]

    def raise_for_status(self) -> "Result":
        """Raise :class:`SimulationFailure` if the run ended early; else return self."""
        if self.failure is not None:
            raise SimulationFailure(self.failure)
        return self

    def save(self, out_dir: str | Path) -> Path:
        """Write ``metrics.json`` and ``result.nc`` into ``out_dir`` (created if needed), each
        through a temporary file and a rename, so a crash never leaves a truncated file."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "result.nc", lambda path: self.dataset.to_netcdf(
            path, engine="netcdf4", format="NETCDF4"))
        text = json.dumps(self.metrics, indent=2, allow_nan=False)
        atomic_write(out / "metrics.json", lambda path: Path(path).write_text(text + "\n"))
        return out

    def __repr__(self) -> str:
        m = self.metrics
        return (f"Result(method={m['method']!r}, status={m['status']!r}, "
                f"agents={m['n_agents']}, simulated_time={m['simulated_time']:g} s)")


#: The layout version of result.nc and metrics.json (attribute / key ``result_format``):
#: 1 = flotilla 0.1 (no attribute), 2 = flotilla 0.2 (compile_time_s,
#: rbf_grid_exit_time_after_transient; run folders with parts and checkpoints). Readers of
#: this version read every format up to it; CHANGELOG.md lists what changed.
RESULT_FORMAT = 2


#: Variables of result.nc: name -> (dims after time, units, description).
VARIABLES = {
    "pose": (("agent", "axis"), "m, m, rad", "AUV pose eta = [x, y, psi] (earth frame)"),
    "velocity": (("agent", "axis"), "m/s, m/s, rad/s",
                 "AUV body velocity nu = [u, v, r] (axis index = degree of freedom)"),
    "desired_pose": (("agent", "axis"), "m, m, rad", "desired pose eta_d = [q_x, q_y, psi_d]"),
    "tracking_error": (("agent", "axis"), "m, m, rad",
                       "tracking error e1 = eta - eta_d, heading wrapped into (-pi, pi] (eq. 18)"),
    "funnel": ((), "m (and rad for psi)", "prescribed-performance bound m(t), all axes (eq. 48)"),
    "control": (("agent", "axis"), "N, N, N m", "control input mu (eq. 50)"),
    "virtual_control": (("agent", "axis"), "m/s, m/s, rad/s", "virtual control nu_c (eq. 49)"),
    "vsp_position": (("agent", "xy"), "m", "virtual structure point position q"),
    "vsp_velocity": (("agent", "xy"), "m/s", "virtual structure point velocity p"),
    "f": (("agent", "axis"), "m/s^2, m/s^2, rad/s^2", "true dynamics f(nu) (eq. 41)"),
    "f_estimate": (("agent", "axis"), "m/s^2, m/s^2, rad/s^2", "network estimate W^T phi(nu)"),
    "prediction_error": (("agent", "axis"), "m/s, m/s, rad/s",
                         "prediction error chi = nu - nu_hat (eq. 52)"),
    "weight_norm": (("agent",), "m/s^2", "Frobenius norm of the weights ||W|| (eq. 54)"),
    "tracking_iae": (("agent",), "m s (mixed)", "running int_0^t ||e1|| dt"),
    "tracking_itae": (("agent",), "m s^2 (mixed)", "running int_0^t t ||e1|| dt"),
    "learning_iae": (("agent",), "m/s (mixed)", "running int_0^t ||f - W^T phi|| dt"),
    "learning_itae": (("agent",), "m (mixed)", "running int_0^t t ||f - W^T phi|| dt"),
}
INTEGRAL_COLUMNS = ("tracking_iae", "tracking_itae", "learning_iae", "learning_itae")


def to_dataset(rec, scenario: Scenario, metrics: dict, version: str) -> xr.Dataset:
    """Labelled xarray Dataset of the saved samples."""
    n = scenario.n_agents
    coords = {"time": ("time", rec.time, {"units": "s", "long_name": "time"}),
              "agent": ("agent", np.arange(1, n + 1), {"long_name": "agent number (1-based)"}),
              "axis": ("axis", ["x", "y", "psi"]), "xy": ("xy", ["x", "y"])}
    data = {}
    for name, (dims, units, desc) in VARIABLES.items():
        if name in INTEGRAL_COLUMNS:
            values = rec.integrals[:, :, INTEGRAL_COLUMNS.index(name)]
        else:
            values = getattr(rec, name)
        data[name] = (("time",) + dims, values, {"units": units, "description": desc})
    failure = metrics["failure"]
    attrs = {
        "title": "flotilla formation-control run",
        "flotilla_version": version,
        "method": scenario.method,
        "status": metrics["status"],
        "failure": json.dumps(failure) if failure else "",
        **scenario_attrs(scenario),
        "faults": json.dumps(metrics.get("faults", [])),
        "Conventions": "CF-1.8",
        "result_format": RESULT_FORMAT,
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def scenario_attrs(scenario: Scenario) -> dict:
    """The global attributes of a ``result.nc`` that describe its scenario (also used by
    :mod:`flotilla.batch`)."""
    return {
        "scenario_name": scenario.name,
        "scenario_source": scenario.source,
        "scenario": scenario.text or json.dumps(scenario.given),
        "obstacles": json.dumps([list(o) for o in scenario.obstacles]),
        "safety_radius": scenario["planner"]["safety_radius"],
        "offsets": json.dumps(scenario["formation"]["offsets"]),
    }


__all__ = ["Result", "RESULT_FORMAT", "check_format", "VARIABLES", "INTEGRAL_COLUMNS", "to_dataset", "scenario_attrs"]


def check_format(attrs: dict, source) -> int:
    """The result format of a file's attributes (1 when absent: flotilla 0.1); a format newer
    than this flotilla reads is refused with the version that wrote it."""
    from .errors import ResultError

    fmt = int(attrs.get("result_format", 1))
    if fmt > RESULT_FORMAT:
        raise ResultError(source, f"result_format {fmt} (written by flotilla "
                          f"{attrs.get('flotilla_version', '?')}); this flotilla reads formats "
                          f"1-{RESULT_FORMAT}: upgrade flotilla to read it")
    return fmt

