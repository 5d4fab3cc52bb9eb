"""The labelled result of a run: :class:`Result` (the Dataset of ``result.nc`` and the
metrics), the variables with their units and the global attributes that describe the
scenario."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from .errors import FailureEvent, SimulationFailure
from .files import HDF5_LOCK, atomic_write
from .scenario import Scenario

if TYPE_CHECKING:  # xarray is imported where a Dataset is made (0.5 s): not for a metrics run
    import xarray as xr

class Result:
    """One run: ``dataset`` (xarray), ``metrics`` (dict as in metrics.json), ``failure``.

    ``dataset`` may be given as ``None`` with ``read``, a function that returns it: then it
    is read on first use (a streamed run's ``result.nc``: a caller that needs only the
    metrics, ``flotilla run`` say, never imports xarray)."""

    def __init__(self, dataset: xr.Dataset | None, metrics: dict,
                 failure: FailureEvent | None, read: Callable[[], xr.Dataset] | None = None):
        if dataset is None and read is None:
            raise TypeError("Result: give a dataset or a function that reads it")
        self._dataset = dataset
        self._read = read
        self.metrics = metrics
        self.failure = failure

    @property
    def dataset(self) -> xr.Dataset:
        if self._dataset is None:
            self._dataset = self._read()
        return self._dataset

    @dataset.setter
    def dataset(self, value: xr.Dataset) -> None:
        self._dataset = value

    def close(self) -> None:
        """Close the file a lazily read dataset keeps open (a no-op for one in memory or one
        not read yet)."""
        if self._dataset is not None:
            self._dataset.close()

    def __enter__(self) -> "Result":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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
        with HDF5_LOCK:  # flotilla.files: one HDF5 access at a time in this process
            atomic_write(out / "result.nc", lambda path: for_file(self.dataset).to_netcdf(
                path, engine="netcdf4", format="NETCDF4", encoding=encoding(self.dataset)))
        text = json.dumps(self.metrics, indent=2, allow_nan=False)
        atomic_write(out / "metrics.json", lambda path: Path(path).write_text(text + "\n"))
        return out

    def __repr__(self) -> str:
        m = self.metrics
        return (f"Result(method={m['method']!r}, status={m['status']!r}, "
                f"agents={m['n_agents']}, simulated_time={m['simulated_time']:g} s)")


#: The layout version of result.nc and metrics.json (attribute / key ``result_format``):
#: 1 = flotilla 0.1 (no attribute); 2 = flotilla 0.2 before the CF layout (compile_time_s,
#: run folders); 3 = the CF layout below: every variable has one unit, so the mixed
#: [x, y, psi] and [u, v, r] variables of formats 1-2 are split into a two-component part
#: (dimension ``xy`` in the earth frame, ``uv`` in the body frame) and a heading or yaw part.
#: :func:`upgrade` turns a dataset of format 1 or 2 into this layout (``flotilla.load`` does),
#: :func:`stacked` gives the old three-component arrays back. CHANGELOG.md lists the changes.
RESULT_FORMAT = 3

#: The variables of formats 1-2 that mixed units -> (two-component part, third part).
COMBINED = {
    "pose": ("position", "heading"),
    "velocity": ("linear_velocity", "yaw_rate"),
    "desired_pose": ("desired_position", "desired_heading"),
    "tracking_error": ("tracking_error_position", "tracking_error_heading"),
    "control": ("control_force", "control_moment"),
    "virtual_control": ("virtual_control_linear", "virtual_control_yaw_rate"),
    "f": ("f_linear", "f_yaw"),
    "f_estimate": ("f_estimate_linear", "f_estimate_yaw"),
    "prediction_error": ("prediction_error_linear", "prediction_error_yaw_rate"),
    "applied_control": ("applied_control_force", "applied_control_moment"),
    "measured_pose": ("measured_position", "measured_heading"),
}

#: Variables of result.nc: name -> (dims after time, UDUNITS unit, long_name, description).
#: The record field each comes from is its COMBINED name (components 0-1 or 2), the
#: integral column, or the name itself.
VARIABLES = {
    "position": (("agent", "xy"), "m", "AUV position", "[x, y] of eta (earth frame)"),
    "heading": (("agent",), "rad", "AUV heading", "psi of eta"),
    "linear_velocity": (("agent", "uv"), "m s-1", "AUV body velocity",
                        "[u, v] of nu (surge, sway; body frame)"),
    "yaw_rate": (("agent",), "rad s-1", "AUV yaw rate", "r of nu"),
    "desired_position": (("agent", "xy"), "m", "desired position",
                         "[q_x, q_y] of eta_d (the VSP position)"),
    "desired_heading": (("agent",), "rad", "desired heading", "psi_d of eta_d"),
    "tracking_error_position": (("agent", "xy"), "m", "position tracking error",
                                "[x, y] of e1 = eta - eta_d (eq. 18)"),
    "tracking_error_heading": (("agent",), "rad", "heading tracking error",
                               "psi of e1, wrapped into (-pi, pi] (eq. 18)"),
    "funnel": ((), "m", "prescribed-performance bound",
               "m(t) of eq. 48; the same number bounds the heading error, in rad"),
    "control_force": (("agent", "uv"), "N", "control force", "[X, Y] of mu (eq. 50)"),
    "control_moment": (("agent",), "N m", "control yaw moment", "N of mu (eq. 50)"),
    "applied_control_force": (("agent", "uv"), "N", "applied force",
                              "[X, Y] of tau = sat(mu), what the thrusters apply "
                              "(= control_force without [actuator] limits)"),
    "applied_control_moment": (("agent",), "N m", "applied yaw moment",
                               "N of tau = sat(mu) (= control_moment without limits)"),
    "measured_position": (("agent", "xy"), "m", "measured position",
                          "[x, y] of eta_m = eta + noise, what the controller sees (= position "
                          "without [sensors])"),
    "measured_heading": (("agent",), "rad", "measured heading", "psi of eta_m"),
    "virtual_control_linear": (("agent", "uv"), "m s-1", "virtual control velocity",
                               "[u, v] of nu_c (eq. 49)"),
    "virtual_control_yaw_rate": (("agent",), "rad s-1", "virtual control yaw rate",
                                 "r of nu_c (eq. 49)"),
    "vsp_position": (("agent", "xy"), "m", "VSP position", "virtual structure point q"),
    "vsp_velocity": (("agent", "xy"), "m s-1", "VSP velocity", "virtual structure point p"),
    "f_linear": (("agent", "uv"), "m s-2", "true dynamics, surge and sway",
                 "[u, v] components of f(nu) (eq. 41)"),
    "f_yaw": (("agent",), "rad s-2", "true dynamics, yaw", "r component of f(nu) (eq. 41)"),
    "f_estimate_linear": (("agent", "uv"), "m s-2", "network estimate, surge and sway",
                          "[u, v] components of W^T phi(nu)"),
    "f_estimate_yaw": (("agent",), "rad s-2", "network estimate, yaw",
                       "r component of W^T phi(nu)"),
    "prediction_error_linear": (("agent", "uv"), "m s-1", "prediction error, surge and sway",
                                "[u, v] of chi = nu - nu_hat (eq. 52)"),
    "prediction_error_yaw_rate": (("agent",), "rad s-1", "prediction error, yaw",
                                  "r of chi = nu - nu_hat (eq. 52)"),
    "weight_norm": (("agent",), "m s-2", "norm of the RBF weights",
                    "Frobenius norm ||W|| (eq. 54); the yaw row is in rad s-2, counted as m s-2"),
    "tracking_iae": (("agent",), "m s", "tracking IAE",
                     "running int_0^t ||e1|| dt; the norm adds the heading error in rad to the "
                     "position error in m, as the paper's index does"),
    "tracking_itae": (("agent",), "m s2", "tracking ITAE", "running int_0^t t ||e1|| dt "
                      "(the same mixed norm)"),
    "learning_iae": (("agent",), "m s-1", "learning IAE", "running int_0^t ||f - W^T phi|| dt; "
                     "the norm adds the yaw part in rad s-2 to the linear part in m s-2"),
    "learning_itae": (("agent",), "m", "learning ITAE", "running int_0^t t ||f - W^T phi|| dt "
                      "(the same mixed norm)"),
}
INTEGRAL_COLUMNS = ("tracking_iae", "tracking_itae", "learning_iae", "learning_itae")
_PARTS = {part: (whole, k) for whole, parts in COMBINED.items() for k, part in enumerate(parts)}


#: The units of the time coordinate: seconds since the start of the run, written with the
#: epoch CF requires (a placeholder: xarray's ``open_dataset`` turns them into dates unless
#: ``decode_times=False``, which ``flotilla.load`` passes).
TIME_UNITS = "seconds since 1970-01-01 00:00:00"


def record_values(rec, name: str) -> np.ndarray:
    """The values of result.nc variable ``name`` from a Record (time first; a batch record's
    leading scenario axis is kept)."""
    if name in INTEGRAL_COLUMNS:
        return rec.integrals[..., INTEGRAL_COLUMNS.index(name)]
    if name in _PARTS:
        whole, k = _PARTS[name]
        values = getattr(rec, whole)
        return values[..., :2] if k == 0 else values[..., 2]
    return getattr(rec, name)


def coordinates(time: np.ndarray, n: int) -> dict:
    """The coordinates of a result: time (CF), agent, xy (earth frame), uv (body frame)."""
    return {"time": ("time", time, {"units": TIME_UNITS, "calendar": "standard",
                                    "standard_name": "time", "axis": "T",
                                    "long_name": "time since the start of the run",
                                    "comment": "seconds since the start of the run; CF needs "
                                    "an epoch, and the run has no date: the epoch is a "
                                    "placeholder (flotilla.load reads seconds)"}),
            "agent": ("agent", np.arange(1, n + 1, dtype=np.int32),
                      {"long_name": "agent number (1-based)"}),
            "xy": ("xy", ["x", "y"], {"long_name": "earth-frame axis"}),
            "uv": ("uv", ["u", "v"], {"long_name": "body-frame axis (surge, sway)"})}


def variable_attrs(name: str) -> dict:
    _, units, long_name, desc = VARIABLES[name]
    return {"units": units, "long_name": long_name, "description": desc}


def layout(rec, scenario: Scenario, metrics: dict, version: str) -> tuple[dict, dict, dict]:
    """(data variables, coordinates, global attributes) of a result, as plain dicts
    ``name -> (dims, values, attrs)``: the one statement of the layout, which
    :func:`to_dataset` makes a Dataset of and :func:`write_file` writes directly."""
    data = {name: (("time",) + spec[0], record_values(rec, name), variable_attrs(name))
            for name, spec in VARIABLES.items()}
    failure = metrics["failure"]
    attrs = {
        "title": "flotilla formation-control run",
        "flotilla_version": version,
        "method": scenario.method,
        "status": metrics["status"],
        "failure": json.dumps(failure) if failure else "",
        **scenario_attrs(scenario),
        "faults": json.dumps(metrics.get("faults", [])),
        "Conventions": "CF-1.10",
        "history": f"written by flotilla {version}",
        "result_format": RESULT_FORMAT,
    }
    return data, coordinates(rec.time, scenario.n_agents), attrs


def to_dataset(rec, scenario: Scenario, metrics: dict, version: str) -> xr.Dataset:
    """Labelled xarray Dataset of the saved samples (the CF layout of RESULT_FORMAT)."""
    import xarray as xr

    data, coords, attrs = layout(rec, scenario, metrics, version)
    return xr.Dataset(data, coords=coords, attrs=attrs)


#: The component dimensions and their labels. In memory (and from ``flotilla.load``) they
#: are string coordinates (``ds.position.sel(xy="x")``); in the file they are int32
#: coordinate variables 0, 1 with ``flag_values`` / ``flag_meanings``, since CF wants
#: coordinate variables numeric.
LABELS = {"xy": ["x", "y"], "uv": ["u", "v"]}


def flag_coordinates(coords: dict) -> dict:
    """The string component coordinates of ``coords`` (``name -> (dims, values, attrs)``) as
    CF flag coordinates: int32 codes 0, 1 with ``flag_values`` and ``flag_meanings``."""
    out = {}
    for dim, labels in LABELS.items():
        if dim in coords:
            codes = np.arange(len(labels), dtype=np.int32)
            out[dim] = (dim, codes, {"long_name": coords[dim][2].get("long_name", dim),
                                     "flag_values": codes, "flag_meanings": " ".join(labels)})
    return out


def for_file(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with the string component coordinates written as CF flag coordinates."""
    coords = flag_coordinates({dim: (dim, None, dict(ds[dim].attrs)) for dim in LABELS
                               if dim in ds.coords})
    return ds.assign_coords(coords) if coords else ds


def write_file(path, rec, scenario: Scenario, metrics: dict, version: str,
               chunk: int) -> None:
    """Write the samples of ``rec`` as a new ``result.nc`` at ``path`` with netCDF4 alone:
    the file :func:`to_dataset` + :func:`for_file` + ``to_netcdf(encoding=encoding(ds))``
    would write (the same dimensions, variables in the same order, attributes, fill values;
    tests/test_result_file.py compares the two), with ``time`` unlimited and the variables
    chunked by ``chunk`` samples along it, so more samples can be appended."""
    import netCDF4

    from .files import hdf5_lock

    data, coords, attrs = layout(rec, scenario, metrics, version)
    coords.update(flag_coordinates(coords))
    with hdf5_lock(), netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        for dim, (_, values, _) in coords.items():
            nc.createDimension(dim, None if dim == "time" else len(values))
        for name, (dims, values, var_attrs) in {**data, **coords}.items():
            values = np.asarray(values)
            dims = (dims,) if isinstance(dims, str) else dims
            fill = values.dtype.kind == "f" and name not in coords  # encoding(): CF 2.5.1
            chunks = (chunk,) + values.shape[1:] if dims[0] == "time" else None
            var = nc.createVariable(name, values.dtype, dims, fill_value=np.nan if fill
                                    else None, chunksizes=chunks,
                                    contiguous=chunks is None)
            var.setncatts(var_attrs)
            var[:] = values
        nc.setncatts(attrs)


def from_file(ds: xr.Dataset) -> xr.Dataset:
    """The string component coordinates back from their CF flag form."""
    coords = {dim: (dim, labels, {k: v for k, v in ds[dim].attrs.items()
                                  if k not in ("flag_values", "flag_meanings")})
              for dim, labels in LABELS.items()
              if dim in ds.coords and ds[dim].dtype.kind in "iu"}
    return ds.assign_coords(coords) if coords else ds


def encoding(ds: xr.Dataset) -> dict:
    """NetCDF encoding of a result: no fill value on the coordinates (CF 2.5.1)."""
    return {name: {"_FillValue": None} for name in ds.coords if ds[name].dtype.kind == "f"}


def stacked(ds: xr.Dataset, name: str) -> xr.DataArray:
    """One of the three-component variables of formats 1-2 (``pose``, ``velocity``,
    ``tracking_error``, ... : the keys of COMBINED) from its two parts, with an ``axis``
    dimension ["x", "y", "psi"] last, as those formats stored it."""
    import xarray as xr

    two, one = (ds[part] for part in COMBINED[name])
    two = two.rename({two.dims[-1]: "axis"}).assign_coords(axis=["x", "y"])
    one = one.expand_dims({"axis": ["psi"]}, axis=one.ndim)
    return xr.concat([two, one], dim="axis").drop_vars(["xy", "uv"], errors="ignore")


def upgrade(ds: xr.Dataset) -> xr.Dataset:
    """A dataset of result format 1 or 2 in the layout of RESULT_FORMAT (format 3: the split
    variables; the old ones dropped); a dataset already in it is returned as is."""
    if int(ds.attrs.get("result_format", 1)) >= 3:
        return ds
    out = ds.copy()
    old_parts = {**{whole: (two, one, VARIABLES[two][0][-1]) for whole, (two, one) in
                    COMBINED.items()},
                 "initial_pose": ("initial_position", "initial_heading", "xy")}  # a batch's
    for whole, (two, one, dim) in old_parts.items():
        if whole not in out.data_vars:
            continue
        old = out[whole]
        part = old.isel(axis=[0, 1]).rename({"axis": dim}).drop_vars("axis", errors="ignore")
        out[two] = part.assign_coords({dim: LABELS[dim]})
        out[one] = old.isel(axis=2).drop_vars("axis", errors="ignore")
        out = out.drop_vars(whole)
    if "initial_position" in out.data_vars:
        out["initial_position"].attrs = {"units": "m", "long_name": "initial AUV position"}
        out["initial_heading"].attrs = {"units": "rad", "long_name": "initial AUV heading"}
    out = out.drop_vars("axis", errors="ignore")
    if "applied_control_force" not in out and "control_force" in out:  # no limits before
        out["applied_control_force"] = out["control_force"]
        out["applied_control_moment"] = out["control_moment"]
    if "measured_position" not in out and "position" in out:  # nor sensors
        out["measured_position"] = out["position"]
        out["measured_heading"] = out["heading"]
    if "uv" not in out.coords and any("uv" in out[v].dims for v in out.data_vars):
        out = out.assign_coords(uv=["u", "v"])
    for name in VARIABLES:
        if name in out.data_vars:
            out[name].attrs = variable_attrs(name)
    out.attrs["result_format_read"] = int(ds.attrs.get("result_format", 1))
    out.attrs["result_format"] = RESULT_FORMAT
    return out


def scenario_attrs(scenario: Scenario) -> dict:
    """The global attributes of a ``result.nc`` that describe its scenario (also used by
    :mod:`flotilla.batch`)."""
    return {
        "scenario_name": scenario.name,
        "scenario_source": scenario.source,
        "scenario": scenario.text or json.dumps(scenario.given),
        "obstacles": json.dumps([list(o) for o in scenario.obstacles]),
        **({"obstacle_motions": json.dumps(list(scenario.motions))} if scenario.motions else {}),
        "safety_radius": scenario["planner"]["safety_radius"],
        "offsets": json.dumps(scenario["formation"]["offsets"]),
    }


__all__ = ["Result", "RESULT_FORMAT", "COMBINED", "LABELS", "for_file", "from_file", "flag_coordinates",
           "layout", "write_file", "VARIABLES", "INTEGRAL_COLUMNS", "check_format",
           "coordinates", "encoding", "record_values", "stacked", "to_dataset", "upgrade",
           "scenario_attrs", "obstacle_centres"]


def obstacle_centres(ds: xr.Dataset) -> np.ndarray:
    """(time, obstacle, 2) centres of the obstacles at the saved times of a result: the
    fixed centres repeated, or, for moving obstacles (attribute ``obstacle_motions``), their
    tracks evaluated at ``ds.time`` (flotilla.formation.obstacles)."""
    obs = [tuple(o) for o in json.loads(ds.attrs.get("obstacles", "[]"))]
    t = np.asarray(ds["time"].values, float)
    if "obstacle_motions" not in ds.attrs:
        xy = np.array([o[:2] for o in obs], float).reshape(-1, 2)
        return np.broadcast_to(xy, (t.size,) + xy.shape).copy()
    from .formation.obstacles import positions_at, tracks

    return positions_at(t, obs, tracks(obs, json.loads(ds.attrs["obstacle_motions"])))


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

