"""The labelled Dataset of a run (``result.nc``): its variables, their units and the
global attributes that describe the scenario."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from .scenario import Scenario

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


__all__ = ["VARIABLES", "INTEGRAL_COLUMNS", "to_dataset", "scenario_attrs"]
