"""The results of a study: ``study.nc`` (one labelled xarray Dataset), ``summary.csv`` (one
row per point and method) and ``runs.csv`` (one row per run), assembled from the point files
of its folder (so a resumed sweep gives the same files as one that never stopped)."""

from __future__ import annotations

import json
import math

import numpy as np

#: The variables of study.nc: name -> (kind, units, description). Every one but the last two
#: is in every study; ``collisions`` and ``first_collision_time`` where the runs' metrics
#: have ``collisions``.
VARIABLES = {
    "status": ("str", "", "completed or failed (metrics.json status; interrupted runs are "
               "not kept: they run again on resume)"),
    "failure_kind": ("str", "", "kind of the event that ended the run ('' if none)"),
    "failure_time": ("float", "s", "time of that event (NaN if none)"),
    "failure_agent": ("int", "", "agent (1-based) of that event (-1 if none or no agent)"),
    "simulated_time": ("float", "s", "how far the run got"),
    "steps": ("int", "", "integration steps done"),
    "min_inter_agent_distance": ("float", "m", "min over every step and pair of the AUV "
                                 "positions' distance"),
    "min_inter_agent_time": ("float", "s", "the time of that minimum"),
    "min_inter_agent_pair": ("pair", "", "the pair [i, j] of that minimum (1-based; -1 if "
                             "none)"),
    "min_distance_to_obstacle_centre": ("obstacle", "m", "min over every step and AUV of the "
                                        "distance to each obstacle's centre"),
    "tracking_iae_mean": ("float", "m s", "mean over agents of int ||e1|| dt"),
    "tracking_itae_mean": ("float", "m s2", "mean over agents of int t ||e1|| dt"),
    "learning_iae_mean": ("float", "m s-1", "mean over agents of int ||f - W^T phi|| dt"),
    "learning_itae_mean": ("float", "m", "mean over agents of int t ||f - W^T phi|| dt"),
    "funnel_margin": ("float", "1", "min over time, agents and axes of (m - |e1|)/m"),
    "saturated_fraction": ("float", "1", "the fleet's largest saturated_fraction: max over "
                           "agents of the fraction of steps with the applied force at a limit"),
    "control_energy_mean": ("float", "J", "mean over agents of control_energy, sum of "
                            "|tau . nu| dt"),
    "collisions": ("int", "", "number of collisions (where the metrics count them)"),
    "first_collision_time": ("float", "s", "time of the first collision (NaN if none)"),
}
OPTIONAL = ("collisions", "first_collision_time")


def _coordinate(values: list):
    """A coordinate's values: as they are when all are numbers, booleans or strings, else
    their JSON text (a vector key such as actuator.max_force)."""
    if all(isinstance(v, (bool, int, float, str)) for v in values) and len(
            {type(v) is str for v in values}) == 1:
        return values
    return [json.dumps(v) for v in values]


def coordinates(study) -> dict:
    """The coordinates of study.nc: the swept keys, ``point`` (with the sampled keys along
    it), ``method``, ``seed``."""
    coords = {}
    for key, values in study.vary.items():
        coords[key] = (key, _coordinate(list(values)), {"long_name": f"scenario key {key}"})
    if study.sample:
        n = len(study.samples)
        coords["point"] = ("point", np.arange(n, dtype=np.int64),
                           {"long_name": "index of the sampled point"})
        for j, key in enumerate(study.sample):
            kind = "int" if isinstance(study.overrides(0)[key], int) else "float"
            values = [row[j] for row in study.samples]
            values = [int(round(v)) for v in values] if kind == "int" else values
            coords[key] = ("point", np.asarray(values), {"long_name": f"scenario key {key}",
                                                         "sampled": "log-uniform" if key in
                                                         study.log else "uniform"})
    coords["method"] = ("method", np.array(study.methods, dtype=object),
                        {"long_name": "controller variant"})
    coords["seed"] = ("seed", np.array(study.seeds, dtype=np.int64),
                      {"long_name": "initial.seed of the drawn initial poses"})
    return coords


def _empty(kind: str, shape: tuple, k_obstacles: int) -> np.ndarray:
    if kind == "str":
        return np.full(shape, "", dtype=object)
    if kind == "int":
        return np.full(shape, -1, dtype=np.int64)
    if kind == "pair":
        return np.full(shape + (2,), -1, dtype=np.int64)
    if kind == "obstacle":
        return np.full(shape + (k_obstacles,), np.nan)
    return np.full(shape, np.nan)


def _value(kind: str, v):
    if v is None:
        return {"str": "", "int": -1, "pair": [-1, -1]}.get(kind, math.nan)
    return v


def assemble(study, folder):
    """study.nc's Dataset from the point files of ``folder`` (every point must be there)."""
    import xarray as xr

    shape = study.shape + (len(study.methods), len(study.seeds))
    k_obstacles = len(study.base.obstacles)
    records = [folder.read_point(p) for p in range(study.n_points)]
    present = {k for rec in records for run in rec["runs"] for k in run}
    kinds = {n: VARIABLES[n] for n in VARIABLES if n not in OPTIONAL or n in present}
    kinds.update(_other_scalars(records, present))
    names = list(kinds)
    arrays = {n: _empty(kinds[n][0], shape, k_obstacles) for n in names}
    m_index = {m: i for i, m in enumerate(study.methods)}
    s_index = {s: i for i, s in enumerate(study.seeds)}
    for p, rec in enumerate(records):
        at = np.unravel_index(p, study.shape) if study.shape else ()
        for run in rec["runs"]:
            where = tuple(int(i) for i in at) + (m_index[run["method"]], s_index[run["seed"]])
            for n in names:
                arrays[n][where] = _value(kinds[n][0], run.get(n))
    dims = tuple(name for name, _ in study.dims) + ("method", "seed")
    data = {}
    for n in names:
        kind, units, doc = kinds[n]
        extra = {"pair": ("pair_member",), "obstacle": ("obstacle",)}.get(kind, ())
        attrs = {"long_name": doc} | ({"units": units} if units else {})
        data[n] = (dims + extra, arrays[n], attrs)
    coords = coordinates(study)
    coords["obstacle"] = ("obstacle", np.arange(1, k_obstacles + 1, dtype=np.int64),
                          {"long_name": "obstacle (1-based, in the scenario's order)"})
    coords["pair_member"] = ("pair_member", np.array(["i", "j"], dtype=object), {})
    return xr.Dataset(data, coords=coords, attrs=_attrs(study))


def _other_scalars(records: list, present: set) -> dict:
    """Variables for the scalar metrics the runs carry beyond :data:`VARIABLES` (a metric a
    later flotilla adds): int64 when every value is an integer, else float64."""
    out = {}
    for n in sorted(present - set(VARIABLES) - {"method", "seed", "flotilla_version"}):
        values = [run.get(n) for rec in records for run in rec["runs"]]
        whole = all(isinstance(v, int) for v in values if v is not None)
        out[n] = ("int" if whole else "float", "", f"metrics.json {n}")
    return out


def _attrs(study) -> dict:
    from .. import __version__

    s = study.scenario
    return {"title": "flotilla study", "flotilla_version": __version__,
            "study_file": study.file, "study": study.text, "description": study.description,
            "fingerprint": study.fingerprint(), "scenario_name": s.name,
            "scenario_source": s.source, "scenario": s.text,
            "scenario_given": json.dumps(s.given, sort_keys=True),
            "set": json.dumps(study.fixed, sort_keys=True),
            "methods": json.dumps(list(study.methods)), "seeds": json.dumps(list(study.seeds)),
            "swept": json.dumps([name for name, _ in study.dims]),
            "sample_seed": study.sample_seed,
            "note": "one run per point, method and seed; metrics of metrics.json "
                    "(docs/results.md, docs/studies.md)"}


def success(ds):
    """Whether each run completed (and, where collisions are counted, had none)."""
    ok = ds["status"] == "completed"
    if "collisions" in ds:
        ok = ok & (ds["collisions"] <= 0)
    return ok


def summary(ds):
    """summary.csv: one row per point and method, aggregated over the seeds (pandas):
    ``success_rate`` counts the runs that completed without a collision, the ``_avg``
    columns are means over the runs that completed."""
    import pandas as pd

    ok = success(ds)
    completed = ds.where(ds["status"] == "completed")  # a brief hull overlap still tracks
    agg = {"n_runs": ok.count("seed"), "success_rate": ok.mean("seed"),
           "n_failed": (ds["status"] == "failed").sum("seed")}
    for n in ("tracking_iae_mean", "tracking_itae_mean", "learning_iae_mean",
              "learning_itae_mean", "control_energy_mean"):
        if n in ds:
            agg[f"{n}_avg"] = completed[n].mean("seed")
    agg["min_inter_agent_distance_worst"] = ds["min_inter_agent_distance"].min("seed")
    agg["funnel_margin_worst"] = ds["funnel_margin"].min("seed")
    if "saturated_fraction" in ds:
        agg["saturated_fraction_worst"] = ds["saturated_fraction"].max("seed")
    if "collisions" in ds:
        agg["collisions_total"] = ds["collisions"].where(ds["collisions"] > 0, 0).sum("seed")
    frame = pd.DataFrame({k: v.to_series() for k, v in agg.items()})
    kinds = _failure_kinds(ds)
    frame["failure_kinds"] = kinds.to_series()
    return _swept_first(frame.reset_index(), ds)


def _swept_first(frame, ds):
    """``frame`` with the sampled keys' values beside ``point``, the swept columns first."""
    sampled = [c for c in ds.coords if ds[c].dims == ("point",) and c != "point"]
    for key in sampled:
        frame[key] = ds[key].values[frame["point"].to_numpy()]
    lead = [d for d in ds["status"].dims if d not in ("method", "seed")] + sampled
    lead += [c for c in ("method", "seed") if c in frame.columns]
    return frame[lead + [c for c in frame.columns if c not in lead]]


def _failure_kinds(ds):
    """'kind:count;...' over the seeds, per point and method (a DataArray of strings)."""
    import xarray as xr

    kinds = ds["failure_kind"].transpose(..., "seed")
    flat = kinds.values.reshape(-1, kinds.shape[-1])
    out = []
    for row in flat:
        counts: dict = {}
        for k in row:
            if k:
                counts[k] = counts.get(k, 0) + 1
        out.append(";".join(f"{k}:{v}" for k, v in sorted(counts.items())))
    dims = kinds.dims[:-1]
    return xr.DataArray(np.array(out, dtype=object).reshape(kinds.shape[:-1]), dims=dims,
                        coords={d: kinds[d] for d in dims})


def runs_table(ds):
    """runs.csv: one row per run, the scalar variables (pandas)."""
    scalar = [n for n in ds.data_vars if set(ds[n].dims) <= set(ds["status"].dims)]
    frame = ds[scalar].to_dataframe()
    pair = ds["min_inter_agent_pair"]
    frame["min_inter_agent_pair_i"] = pair.sel(pair_member="i").to_series()
    frame["min_inter_agent_pair_j"] = pair.sel(pair_member="j").to_series()
    for k in ds["obstacle"].values:
        frame[f"min_distance_to_obstacle_centre_{k}"] = \
            ds["min_distance_to_obstacle_centre"].sel(obstacle=k).to_series()
    frame = frame.reset_index()
    return _swept_first(frame.drop(columns=[c for c in frame.columns if c in ds.coords
                                            and ds[c].dims == ("point",) and c != "point"]), ds)
