"""Labelled results: :func:`simulate` runs a scenario and returns a :class:`Result` holding an
xarray Dataset (dims ``time``, ``agent``, ``axis``, ``xy``) and the metrics; :meth:`Result.save`
writes ``metrics.json`` and ``result.nc`` (NetCDF4) atomically; :func:`load` reads a result back.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np
import xarray as xr

from .errors import FailureEvent, SimulationFailure
from .faults import describe
from .scenario import Scenario, load_scenario
from .engine.loop import initial_state, integrate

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
        _atomic_write(out / "result.nc", lambda path: self.dataset.to_netcdf(
            path, engine="netcdf4", format="NETCDF4"))
        text = json.dumps(self.metrics, indent=2, allow_nan=False)
        _atomic_write(out / "metrics.json", lambda path: Path(path).write_text(text + "\n"))
        return out

    def __repr__(self) -> str:
        m = self.metrics
        return (f"Result(method={m['method']!r}, status={m['status']!r}, "
                f"agents={m['n_agents']}, simulated_time={m['simulated_time']:g} s)")


def _umask() -> int:
    """The process's file-mode creation mask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Write ``path`` through ``write(tmp)`` into a temporary file beside it, then rename: a
    crash of the process never leaves a truncated file. The file gets the mode a new file
    gets under the umask (0644 under 022; ``mkstemp`` alone would leave 0600), and the file
    and its folder are fsynced before and after the rename, so a crash of the machine does
    not lose it either."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fsync_dir(folder: Path) -> None:
    """fsync a folder (its entry of a renamed file); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def simulate(scenario: Scenario | str | Path, method: str | None = None,
             progress: Callable[[float, float], None] | None = None,
             chunk_steps: int = 2000, *, faults=(),
             stop: Callable[[], bool] | None = None) -> Result:
    """Run a scenario (a :class:`Scenario`, a TOML path or a bundled name).

    ``method`` overrides ``simulation.method``. Failures during the run
    are results: the returned :class:`Result` has ``status == "failed"`` and keeps everything
    up to the event. ``faults`` are injected faults (:mod:`flotilla.faults`). ``stop()`` is
    asked at every chunk boundary; True ends the run there with ``status == "interrupted"``.
    """
    from . import __version__
    from .metrics import compute

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if method is not None:
        scenario = scenario.with_method(method)
    p, w = scenario.params()
    ini = scenario.initial()
    x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"], ini["vsp_velocity"])
    sim = scenario["simulation"]
    raw = integrate(p, w, x0, sim["dt"], sim["duration"], sim["save_interval"], progress,
                    chunk_steps, faults=faults, stop=stop)
    status = ("failed" if raw.failure is not None else "interrupted" if raw.interrupted
              else "completed")
    metrics = compute(raw, scenario, raw.params or p, sim["dt"], status)
    metrics["faults"] = [describe(f) for f in faults]
    metrics["flotilla_version"] = __version__
    ds = to_dataset(raw.record, scenario, metrics, __version__)
    return Result(ds, metrics, raw.failure)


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


def load(path: str | Path) -> xr.Dataset:
    """Read a ``result.nc`` (or a folder holding one) back as an xarray Dataset."""
    path = Path(path)
    if path.is_dir():
        path = path / "result.nc"
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()
