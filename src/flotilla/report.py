"""``report.md`` of ``flotilla paper``: the scenario used, the outcome of each method, the
comparison with every number the paper reports in section 6, and the figures.

The comparison table is generated from ``metrics.json`` and the saved time series; the paper's
values are the constants below (docs/reading.md, "What the paper reports"). Each row is
judged by the criterion of its kind of number (:data:`CRITERIA`, printed in the report) and
says "agrees" or "DISAGREES"; the reason given is a measured fact of the run (when, where,
how much), never a guess.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .params import METHODS
from .plotting._common import variable  # either result layout; imports no matplotlib

#: The paper's section 6 numbers (docs/reading.md, "What the paper reports").
PAPER_MIN_DISTANCE = (42.46, 23.49, 13.63)  #: m, AUV to the centres of O1, O2, O3
PAPER_WINDOWS = ((70.0, 170.0), (220.0, 380.0))  #: s, avoidance manoeuvres (Fig. 3)
PAPER_ERROR_RANGE = {  #: e_11 ranges (Fig. 6): x [m], y [m], psi [rad]
    "NNL": ((-0.5, 0.12), (-0.3, 0.1), (-0.4, 0.15)),
    "CNL": ((-0.13, 0.09), (-0.04, 0.065), (-0.07, 0.045)),
}
PAPER_CONVERGENCE_TIME = 4.0  #: s, CNL-FC errors "converge near zero in 4 s"
PAPER_LEARNING = {  #: mean learning indexes (Fig. 11): IAE, ITAE
    "NNL": (632.2, 55210.0),
    "CNL-FC": (4.68, 666.1),
}
#: Independent readings of the printed law (docs/reading.md, "What no reading reproduces"),
#: min distances in m.
READING_MIN_DISTANCE = (41.0, 21.7, 12.6)
#: Windows of active repulsion separated by less than this are one manoeuvre, s.
WINDOW_GAP = 10.0
AXES = ("x", "y", "psi")
UNITS = ("m", "m", "rad")

#: Sections of the project's docs/reading.md that the report cites (their headings less the
#: number; a test checks that each still exists).
READING = {
    "reports": "What the paper reports",
    "unreproduced": "What no reading reproduces",
    "saddle": "The saddle in front of an obstacle",
    "misprints": "Misprints",
}

# Criteria of agreement, one per kind of number; each says why it is that size.
#: Distances [m]: |ours - paper| <= 5 % of the paper's value.
DISTANCE_TOLERANCE = 0.05
#: Times read off a figure [s]: each edge of an avoidance window within 10 s.
WINDOW_TOLERANCE = 10.0
#: Error ranges: each bound within 25 % of the paper's range width of the paper's bound.
RANGE_TOLERANCE = 0.25
#: Performance indexes and ratios of them: ours / paper between 1 / 2 and 2.
INDEX_FACTOR = 2.0
#: A convergence time: ours, held to the end of the run, at most 25 % above the paper's.
TIME_TOLERANCE = 0.25
#: (kind, rule, why it is that size), printed above the comparison table.
CRITERIA = (
    ("distance", f"|ours - paper| <= {100 * DISTANCE_TOLERANCE:g} % of the paper's value",
     "the paper's initial poses are not published, so its digits cannot be reproduced, only "
     "the clearance: 5 % of 13.63 m is 0.7 m, well under the 2.5-3.6 m by which the paper's "
     "AUVs clear the obstacle radii"),
    ("time window", f"as many windows, each edge within {WINDOW_TOLERANCE:g} s",
     "the paper reads its windows off Fig. 3; 10 s is 2 % of its 500 s axis"),
    ("error range", f"each bound within {100 * RANGE_TOLERANCE:g} % of the paper's range width "
     "of the paper's bound", "read off Fig. 6; a quarter of the range is a visible difference"),
    ("performance index or ratio", f"ours / paper between 1/{INDEX_FACTOR:g} and "
     f"{INDEX_FACTOR:g}", "integrals over the whole run that move with the unstated RBF "
     "centres and width (docs/rbf_study.md); within a factor 2 they are the same size"),
    ("convergence time", f"every |e_11| component inside the settling band from at most "
     f"{100 * TIME_TOLERANCE:g} % after the paper's time to the end of the run (every step)",
     "the paper's ~4 s is approximate; 'converge' means staying near zero"),
    ("qualitative claim", "holds as stated (an ordering, 'smaller' on every axis; 'never "
     "collide': no hull overlap recorded, vehicle.radius, every step)",
     "a claim has no size to be near"),
)


class Row(NamedTuple):
    quantity: str
    paper: str
    ours: str
    agreement: str  #: "agrees", "DISAGREES", "n/a" (no number) or "not run"
    reason: str


def verdict(ok: bool) -> str:
    return "agrees" if ok else "DISAGREES"


def reading(key: str) -> str:
    """Citation of a section of the project's docs/reading.md (:data:`READING`)."""
    return f'docs/reading.md, "{READING[key]}"'


def distance_agrees(ours: float, paper: float) -> bool:
    return abs(ours - paper) <= DISTANCE_TOLERANCE * abs(paper)


def windows_differ(ours, paper) -> float | None:
    """Largest difference [s] between the edges of ``ours`` and ``paper`` windows taken in
    order; None when their numbers differ."""
    if len(ours) != len(paper):
        return None
    return max((abs(a - b) for w, p in zip(ours, paper) for a, b in zip(w, p)), default=0.0)


def range_offsets(ours, paper) -> tuple[float, float]:
    """(lower, upper) bound of ``ours`` minus the paper's, in units of the paper's width."""
    width = paper[1] - paper[0]
    return (ours[0] - paper[0]) / width, (ours[1] - paper[1]) / width


def factor_agrees(ours: float, paper: float) -> bool:
    return 1.0 / INDEX_FACTOR <= ours / paper <= INDEX_FACTOR


def time_agrees(ours: float | None, paper: float) -> bool:
    return ours is not None and ours <= paper * (1.0 + TIME_TOLERANCE)


def _g(x, digits=4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _rng(lo, hi, digits=3) -> str:
    return f"[{lo:.{digits}g}, {hi:.{digits}g}]"


def _failed(m) -> str | None:
    f = m["failure"]
    return None if f is None else f"run failed: {f['kind']} at {f['time']:.1f} s"


def merge_windows(windows, gap: float = WINDOW_GAP) -> list[list[float]]:
    """Join [t0, t1] intervals separated by less than ``gap`` seconds."""
    out = []
    for t0, t1 in windows:
        if out and t0 - out[-1][1] < gap:
            out[-1][1] = max(out[-1][1], t1)
        else:
            out.append([t0, t1])
    return out


def _windows_text(windows) -> str:
    return ", ".join(f"[{a:.0f}, {b:.0f}]" for a, b in windows) or "none"


def _obstacle_windows(ds) -> list[list[list[float]]]:
    """Per obstacle, merged intervals (saved samples) with some VSP within R_s of it."""
    obs = np.array(json.loads(ds.attrs["obstacles"]), float).reshape(-1, 3)
    t = ds["time"].values
    q = ds["vsp_position"].values
    out = []
    for ox, oy, r in obs:
        d = np.hypot(q[..., 0] - ox, q[..., 1] - oy) - r
        act = (d <= float(ds.attrs["safety_radius"])).any(axis=1)
        a = np.concatenate([[False], act, [False]]).astype(np.int8)
        e = np.flatnonzero(np.diff(a))
        out.append(merge_windows([[float(t[i]), float(t[j - 1])]
                                  for i, j in zip(e[::2], e[1::2])]))
    return out


def _vsp_min_distance(ds) -> list[float]:
    obs = np.array(json.loads(ds.attrs["obstacles"]), float).reshape(-1, 3)
    q = ds["vsp_position"].values
    return [float(np.hypot(q[..., 0] - ox, q[..., 1] - oy).min()) for ox, oy, _ in obs]


def _extreme_times(ds, agent: int, t_from: float):
    """For each axis: (time of min, time of max) of e_1 of ``agent`` over t >= t_from."""
    t = ds["time"].values
    keep = t >= t_from
    e = variable(ds.sel(agent=agent), "tracking_error").values[keep]
    tt = t[keep]
    if tt.size == 0:
        return None
    return [(float(tt[np.argmin(e[:, j])]), float(tt[np.argmax(e[:, j])])) for j in range(3)]


def _in_windows(t, windows) -> bool:
    return any(a <= t <= b for a, b in windows)


def _first_settled(ds, agent: int, band: float):
    """First saved time at which every |e_1 component| of ``agent`` is <= band."""
    e = np.abs(variable(ds.sel(agent=agent), "tracking_error").values)
    ok = np.flatnonzero((e <= band).all(axis=1))
    return float(ds["time"].values[ok[0]]) if ok.size else None


def _share_by(ds, name: str, t_cut: float, final: float) -> float | None:
    """Mean over agents of the running integral ``name`` at the first saved sample at or after
    t_cut, divided by ``final``, the mean of its final values (metrics.json)."""
    t = ds["time"].values
    if t[-1] <= t_cut or not final > 0:
        return None
    k = int(np.searchsorted(t, t_cut))
    return float(ds[name].values[k].mean() / final)


def _min_distance_rows(m: dict, ds, main: str, horizon: float) -> list[Row]:
    """Rows of the minimum AUV distances to the obstacle centres (Fig. 3) of run ``main``."""
    rows: list[Row] = []
    vsp_min = _vsp_min_distance(ds) if ds is not None else [None] * len(PAPER_MIN_DISTANCE)
    obs = np.array(json.loads(ds.attrs["obstacles"]), float) if ds is not None else None
    ours_all = m["min_distance_to_obstacle_centre"]
    for k, paper in enumerate(PAPER_MIN_DISTANCE):
        q = f"min distance to O{k + 1} centre [m] ({main})"
        ours = ours_all[k] if k < len(ours_all) else None
        if ours is None:
            rows.append(Row(q, f"{paper:g}", "n/a", "n/a", "no such obstacle in this scenario"))
            continue
        who = m["min_distance_to_obstacle_centre_agent"][k]
        diff = ours - paper
        radius = obs[k, 2] if obs is not None else float("nan")
        reason = (f"{diff:+.2f} m = {100 * diff / paper:+.1f} % of the paper's value "
                  f"(criterion: within {100 * DISTANCE_TOLERANCE:g} %); AUV {who}, every step; "
                  f"above R_{k + 1} = {radius:g} m by {ours - radius:.2f} m, the paper's by "
                  f"{paper - radius:.2f} m. The VSPs themselves pass {_g(vsp_min[k])} m from "
                  "the centre (saved samples), so the gap is set by the planner's field, not by "
                  f"tracking; independent readings of the printed law give about "
                  f"{READING_MIN_DISTANCE[k]:g} m ({reading('unreproduced')}). The initial poses "
                  "are a seeded random draw (the paper's are not published).")
        if ours > 2 * paper:
            reason = (f"the {horizon:g} s horizon ends before the fleet passes O{k + 1} (closest "
                      f"AUV {who} at {ours:.1f} m)")
        rows.append(Row(q, f"{paper:g}", f"{ours:.2f}", verdict(distance_agrees(ours, paper)),
                        reason))
    return rows


def _window_row(m: dict, ds, main: str, horizon: float) -> Row:
    """Row of the avoidance windows (Fig. 3) of run ``main``, with the per-obstacle detail."""
    merged = merge_windows(m["obstacle_windows"])
    per_obs = _obstacle_windows(ds) if ds is not None else []
    detail = "; ".join(f"O{k + 1}: {_windows_text(w)}" for k, w in enumerate(per_obs))
    worst = windows_differ(merged, PAPER_WINDOWS)
    measured = (f"{len(merged)} windows, the paper {len(PAPER_WINDOWS)}" if worst is None else
                f"edges differ by up to {worst:.0f} s")
    ok = worst is not None and worst <= WINDOW_TOLERANCE
    return Row(f"avoidance windows [s] ({main})", _windows_text(PAPER_WINDOWS),
               _windows_text(merged), verdict(ok),
               f"{measured} (criterion: {WINDOW_TOLERANCE:g} s); ours: intervals with some VSP "
               f"within R_s of an obstacle boundary (repulsion acting, every step), gaps under "
               f"{WINDOW_GAP:g} s joined; per obstacle (saved samples) {detail}. The paper "
               "reads its windows off Fig. 3."
               + (f" Our horizon is {horizon:g} s." if horizon < PAPER_WINDOWS[-1][1]
                  else ""))


def _min_pair_after(ds, t_from: float) -> float | None:
    """Least distance [m] between two AUVs over the saved samples at t >= t_from."""
    from .plotting.neighbours import nearest_neighbours  # plain NumPy

    keep = ds["time"].values >= t_from
    if not keep.any() or ds.sizes["agent"] < 2:
        return None
    return float(nearest_neighbours(variable(ds, "pose").values[keep, :, :2])[0].min())


#: The hull radius the "never collide" row assumes for results written before the collision
#: check existed (m): the default of [vehicle] radius.
from .vehicles import HULL_RADIUS  # noqa: E402


def _collision_text(m: dict, radius: float) -> tuple[bool, str]:
    """(no collision, what happened) from metrics.json's collisions (or, for older results,
    the minimum distance against two hulls of ``radius``)."""
    if "collisions" not in m:
        ok = m["min_inter_agent_distance"] > 2 * radius
        return ok, ("no collision" if ok else "the hulls overlap") + (
            f" (criterion: centres more than 2 x {radius:g} m apart)")
    events = m["collisions"]
    if radius <= 0.0:
        return True, "collision check off (vehicle.radius = 0)"
    if not events:
        return True, f"no collision recorded (hull radius {radius:g} m, every step)"
    worst = min(events, key=lambda e: e["distance"])
    return False, (f"{len(events)} collision(s) recorded (hull radius {radius:g} m, every "
                   f"step); the closest: agents {worst['agents'][0]} and {worst['agents'][1]}, "
                   f"{worst['distance']:.3g} m at t = {worst['least_distance_time']:g} s")


def _inter_agent_rows(m: dict, ds, main: str) -> list[Row]:
    """Row of the minimum distance between AUVs ("never collide", Fig. 4), if it was recorded:
    it agrees when no hull overlap was recorded (``collisions`` of metrics.json)."""
    pair = m["min_inter_agent_distance"]
    if pair is None:
        return []
    t_pair = m["min_inter_agent_time"]
    after = _min_pair_after(ds, m["transient"]) if ds is not None else None
    r_s = float(ds.attrs["safety_radius"]) if ds is not None else float("nan")
    radius = max(m.get("hull_radius") or [HULL_RADIUS])
    ok, what = _collision_text(m, radius)
    when = (f", during the start-up (t < {m['transient']:g} s), while the VSPs head from the "
            "AUVs' starts to their slots" if t_pair < m["transient"] else "")
    return [Row(f"min distance between AUVs [m] ({main})", "> 0 (\"never collide\")",
                f"{pair:.4g} (AUVs {m['min_inter_agent_pair'][0]}, "
                f"{m['min_inter_agent_pair'][1]} at {t_pair:g} s)", verdict(ok),
                f"{what}; the paper gives no vehicle size; the minimum is "
                f"{'below' if pair < r_s else 'above'} R_s = {r_s:g} m at t = {t_pair:g} s"
                f"{when}; over t >= {m['transient']:g} s the minimum is {_g(after)} m "
                "(saved samples). The repulsion acts between the VSPs, which the AUVs lag.")]


def _error_range_row(q, paper, ours, mm, ext, j, windows) -> Row:
    """Row of one e_11 range ``ours`` = (lo, hi) of axis ``j`` against the paper's."""
    lo, hi = ours
    where = ""
    if ext is not None:
        tl, th = ext[j]
        where = (f"; min at {tl:.1f} s{' (avoidance)' if _in_windows(tl, windows) else ''}"
                 f", max at {th:.1f} s{' (avoidance)' if _in_windows(th, windows) else ''}"
                 " (saved samples)")
    d_lo, d_hi = range_offsets((lo, hi), paper)
    ok = max(abs(d_lo), abs(d_hi)) <= RANGE_TOLERANCE
    return Row(q, _rng(*paper), _rng(lo, hi), verdict(ok),
               f"bounds off by {d_lo:+.2f} and {d_hi:+.2f} of the paper's width (criterion: "
               f"{RANGE_TOLERANCE:g}); over t >= {mm['transient']:g} s, every step; our range "
               f"is {(hi - lo) / (paper[1] - paper[0]):.2g} x the paper's width{where}"
               + (f"; {_failed(mm)}" if _failed(mm) else ""))


def _error_range_rows(metrics: dict, datasets: dict, agent: int, windows) -> list[Row]:
    """Rows of the e_11 ranges per axis (Fig. 6) of the methods the paper gives them for."""
    rows: list[Row] = []
    for method, ranges in PAPER_ERROR_RANGE.items():
        mm = metrics.get(method)
        ext = None
        if mm is not None and mm["error_range"] is not None and method in datasets:
            ext = _extreme_times(datasets[method], agent, mm["transient"])
        for j, axis in enumerate(AXES):
            q = f"e_11 range, {axis} [{UNITS[j]}] ({method})"
            if mm is None:
                rows.append(Row(q, _rng(*ranges[j]), "not run", "not run", ""))
            elif mm["error_range"] is None:
                rows.append(Row(q, _rng(*ranges[j]), "n/a", "n/a",
                                _failed(mm) or "no samples after transient"))
            else:
                rows.append(_error_range_row(q, ranges[j], mm["error_range"][agent - 1][j], mm,
                                             ext, j, windows))
    return rows


def _amplitude_rows(metrics: dict, a0: int) -> list[Row]:
    """Row of the claim "CNL-FC errors smaller than CNL's": max |e_11| per axis of both."""
    fc, cnl = metrics.get("CNL-FC"), metrics.get("CNL")
    if fc is None or cnl is None or not fc["error_range"] or not cnl["error_range"]:
        return []
    amp = lambda mm, j: max(abs(mm["error_range"][a0][j][0]), abs(mm["error_range"][a0][j][1]))
    smaller = [amp(fc, j) < amp(cnl, j) for j in range(3)]
    reason = ("smaller on every axis" if all(smaller) else "not smaller on " +
              ", ".join(a for a, s in zip(AXES, smaller) if not s))
    return [Row("max |e_11| after transient, CNL-FC vs CNL (x, y, psi)",
                "CNL-FC smaller than CNL",
                "; ".join(f"{amp(fc, j):.3g} vs {amp(cnl, j):.3g}" for j in range(3)),
                verdict(all(smaller)), reason + " (criterion: the claim on every axis; every "
                f"step, over t >= {fc['transient']:g} s)")]


def _after_first(ds, agent: int, first: float, windows) -> str:
    """Where e_11 of ``agent`` goes farthest after it first entered the band (saved samples)."""
    t = ds["time"].values
    later = t > first
    if not later.any():
        return ""
    e = np.abs(variable(ds.sel(agent=agent), "tracking_error").values[later])
    k, j = np.unravel_index(np.argmax(e), e.shape)
    return (f"; after {first:g} s the largest component is {e[k, j]:.3g} {UNITS[j]} "
            f"({AXES[j]}, at {t[later][k]:.1f} s"
            f"{', avoidance' if _in_windows(t[later][k], windows) else ''}; saved samples)")


def _convergence_rows(metrics: dict, datasets: dict, agent: int, windows) -> list[Row]:
    """Row of the CNL-FC e_11 convergence time against the paper's ~4 s (none without CNL-FC)."""
    fc = metrics.get("CNL-FC")
    if fc is None:
        return []
    band = fc["settle_band"]
    ds_fc = datasets.get("CNL-FC")
    first = _first_settled(ds_fc, agent, band) if ds_fc is not None else None
    settle = fc["settling_time"][agent - 1]
    limit = PAPER_CONVERGENCE_TIME * (1.0 + TIME_TOLERANCE)
    held = ("never held to the end" if settle is None else
            f"inside for good from {settle:g} s (every step)")
    reason = (f"criterion: every |e_11| component <= {band:g} (m, m, rad) from at most "
              f"{limit:g} s to the end; first inside at {_g(first)} s (saved samples), {held}")
    if first is not None:
        reason += _after_first(ds_fc, agent, first, windows)
    return [Row("CNL-FC e_11 convergence [s]", f"near zero within ~{PAPER_CONVERGENCE_TIME:g}",
                f"{_g(first)} (first), {_g(settle)} (for good)",
                verdict(time_agrees(settle, PAPER_CONVERGENCE_TIME)), reason)]


def _learning_rows(metrics: dict, datasets: dict, horizon: float) -> list[Row]:
    """Rows of the mean learning indexes IAE and ITAE of J_f (Fig. 11)."""
    rows: list[Row] = []
    for method, (p_iae, p_itae) in PAPER_LEARNING.items():
        mm = metrics.get(method)
        for name, paper, key in (("IAE", p_iae, "learning_iae"), ("ITAE", p_itae, "learning_itae")):
            q = f"mean learning {name} J_f ({method})"
            if mm is None:
                rows.append(Row(q, f"{paper:,g}", "not run", "not run", ""))
                continue
            ours = mm[f"{key}_mean"]
            share = (_share_by(datasets[method], key, 10.0, ours) if method in datasets
                     else None)
            reason = (f"ours / paper = {ours / paper:.3g} (criterion: between "
                      f"{1 / INDEX_FACTOR:g} and {INDEX_FACTOR:g}); "
                      f"{_g(100 * share, 3) if share is not None else 'n/a'} % of it accrues "
                      "in the first 10 s (start-up, VSPs racing to their slots); velocities "
                      f"spent up to {max(mm['rbf_grid_exit_time']):.2f} s outside the RBF grid. "
                      "The paper gives no RBF centres or width: docs/rbf_study.md shows how "
                      "this index moves with the grid.")
            if horizon < 499.0:
                reason += f" Our horizon is {horizon:g} s (the paper's about 500 s)."
            if _failed(mm):
                reason += f" {_failed(mm)}."
            rows.append(Row(q, f"{paper:,g}", _g(ours), verdict(factor_agrees(ours, paper)),
                            reason))
    return rows


def _ordering_rows(metrics: dict) -> list[Row]:
    """Rows of the method orderings the paper claims: tracking IAE (Fig. 7), learning IAE
    (Fig. 11, with the ratio of the two, an index ratio)."""
    rows: list[Row] = []
    present = [k for k in METHODS if k in metrics]
    if len(present) >= 2:
        order = sorted(present, key=lambda k: metrics[k]["tracking_iae_mean"])
        claim = [k for k in ("CNL-FC", "CNL", "NNL") if k in present]
        rows.append(Row("ordering of mean tracking IAE J_e (Fig. 7)", " < ".join(claim),
                        " < ".join(f"{k} ({metrics[k]['tracking_iae_mean']:.3g})" for k in order),
                        verdict(order == claim), "criterion: the ordering as stated; "
                        + ("it holds" if order == claim else "DISAGREES in kind")))
    if "CNL-FC" in metrics and "NNL" in metrics:
        a, b = metrics["CNL-FC"]["learning_iae_mean"], metrics["NNL"]["learning_iae_mean"]
        p_ratio = PAPER_LEARNING["NNL"][0] / PAPER_LEARNING["CNL-FC"][0]
        ratio_ok = factor_agrees(b / a, p_ratio)
        rows.append(Row("ordering of mean learning IAE J_f (Fig. 11)",
                        f"CNL-FC < NNL (ratio {p_ratio:.3g})",
                        f"{'CNL-FC < NNL' if a < b else 'NNL <= CNL-FC'} (ratio {b / a:.3g})",
                        verdict(a < b and ratio_ok),
                        ("the ordering holds" if a < b else "DISAGREES in kind")
                        + f"; the ratio NNL / CNL-FC is {b / a / p_ratio:.3g} x the paper's "
                        f"(criterion: the ordering, and the ratio between {1 / INDEX_FACTOR:g} "
                        f"and {INDEX_FACTOR:g} x the paper's)"))
    return rows


def comparison_rows(metrics: dict, datasets: dict, agent: int = 1) -> list[Row]:
    """One :class:`Row` per number the paper reports in section 6 (docs/reading.md, "What
    the paper reports"), plus the method orderings the paper claims, each judged by
    :data:`CRITERIA`. ``metrics`` and ``datasets`` map method -> metrics dict / loaded
    Dataset (``datasets`` may lack any or all: the reasons then leave out what only the
    time series tell); missing methods give "not run"."""
    a0 = agent - 1
    main = "CNL-FC" if "CNL-FC" in metrics else next(iter(metrics))
    m, ds = metrics[main], datasets.get(main)
    horizon = m["simulated_time"]
    rows = _min_distance_rows(m, ds, main, horizon)
    rows.append(_window_row(m, ds, main, horizon))
    rows += _inter_agent_rows(m, ds, main)
    windows = merge_windows(m["obstacle_windows"])
    rows += _error_range_rows(metrics, datasets, agent, windows)
    rows += _amplitude_rows(metrics, a0)
    rows += _convergence_rows(metrics, datasets, agent, windows)
    rows += _learning_rows(metrics, datasets, horizon)
    rows += _ordering_rows(metrics)
    return rows


def markdown_table(rows: list[Row]) -> str:
    esc = lambda s: str(s).replace("|", "\\|")
    out = ["| quantity | paper | ours | agreement | measured reason |",
           "| --- | --- | --- | --- | --- |"]
    out += [f"| {esc(r.quantity)} | {esc(r.paper)} | {esc(r.ours)} | {esc(r.agreement)} | "
            f"{esc(r.reason)} |" for r in rows]
    return "\n".join(out)


def criteria_section() -> list[str]:
    """The criterion of agreement of each kind of number, as a list (lines of markdown)."""
    lines = ["A row \"agrees\" when our number meets the criterion of its kind, and says "
             "\"DISAGREES\" otherwise (\"n/a\": the run has no such number):", ""]
    lines += [f"- **{kind}**: {rule} ({why})." for kind, rule, why in CRITERIA]
    return lines + [""]


def scenario_origin(scenario, base=None) -> str:
    """Where report.md says the scenario came from: a bundled scenario by its name, a file by
    its path relative to the report's folder ``base`` (or as given when there is none), so
    that no path of this machine or of its virtual environment is written."""
    from .scenario import bundled

    src = str(scenario.source)
    path = Path(src)
    for name, shipped in bundled().items():
        if path.exists() and path.resolve() == shipped.resolve():
            return f"bundled scenario `{name}`"
    if base is not None and path.is_absolute() and path.exists():
        try:
            return os.path.relpath(path, Path(base).resolve())
        except ValueError:  # another drive (Windows): no relative path exists
            return src
    return src


def _scenario_section(scenario, base=None) -> list[str]:
    v = scenario.values
    sim, pl, rbf = v["simulation"], v["planner"], v["rbf"]
    ini = scenario.initial()
    nodes = rbf["nodes"]
    lines = [
        "## Scenario",
        "",
        f"Scenario `{scenario.name}` ({scenario_origin(scenario, base)}); every choice the paper "
        "leaves open is a scenario key (docs/scenario.md).",
        "",
        "| choice | value | why |",
        "| --- | --- | --- |",
        f"| horizon | {sim['duration']:g} s | not stated; the avoidance windows (up to 380 s) "
        "suggest about 500 s |",
        f"| integrator, step | fixed-step RK4, dt = {sim['dt']:g} s; samples every "
        f"{sim['save_interval']:g} s | not stated; minima in metrics.json are over every step |",
        f"| RBF network (eq. 7) | {nodes[0]} x {nodes[1]} x {nodes[2]} = "
        f"{nodes[0] * nodes[1] * nodes[2]} Gaussian nodes on a regular grid over u in "
        f"{rbf['u_range']} m/s, v in {rbf['v_range']} m/s, r in {rbf['r_range']} rad/s; width "
        f"J = {rbf['width']:g} | the paper gives 147 nodes, no centres or width; see "
        "docs/rbf_study.md |",
        f"| saddle remedy | `{pl['saddle_remedy']}` (gain {pl['saddle_gain']:g}, half-angle "
        f"{pl['saddle_angle']:g} rad) | departure from the paper: the printed field stalls VSP 1 "
        f"at a saddle in front of O1 ({reading('saddle')}; docs/model.md); `none` is the "
        "printed law |",
        "| initial poses | table below | the paper draws them at random and does not publish "
        "them; ours are one seeded draw (comment in the scenario file) |",
        "| initial velocities | " + ("AUVs at rest" if not np.any(ini["velocity"]) else
                                      "from the scenario") + " | not stated |",
        "| initial VSP state | at its AUV, with the reference velocity | not stated |",
        "| initial controller state | psi_d = heading of the VSP velocity; Levant nu_e = "
        "nu_c(0), nu_g = 0; nu_hat = nu(0); W = 0 | not stated |",
        f"| error ranges | over t >= {sim['transient']:g} s; settling band "
        f"{sim['settle_band']:g} (m, m, rad) | the paper's ranges exclude the start-up |",
        f"| misprints | read as in {reading('misprints')}: l_6 = [-10, 40], m(t) with t, + sign "
        "in eq. 49, R(psi)^T h z1 in eq. 50, element-wise Levant in eq. 51 | README, "
        "docs/reading.md |",
        "",
        "Initial poses:",
        "",
        "| agent | x [m] | y [m] | psi [rad] | slot offset l_i [m] |",
        "| ---: | ---: | ---: | ---: | --- |",
    ]
    for i, (pose, off) in enumerate(zip(ini["pose"], v["formation"]["offsets"])):
        lines.append(f"| {i + 1} | {pose[0]:.4f} | {pose[1]:.4f} | {pose[2]:.4f} | "
                     f"[{off[0]:g}, {off[1]:g}] |")
    return lines + [""]


def _outcome_section(metrics: dict) -> list[str]:
    lines = ["## Outcome of each method", "",
             "| method | status | simulated [s] | mean IAE e1 | mean ITAE e1 | mean IAE e_f | "
             "mean ITAE e_f | min d(i, j) [m] | warnings | wall [s] |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for method, m in metrics.items():
        status = m["status"] if m["failure"] is None else f"failed: {m['failure']['message']}"
        lines.append(f"| {method} | {status} | {m['simulated_time']:g} | "
                     f"{_g(m['tracking_iae_mean'])} | {_g(m['tracking_itae_mean'])} | "
                     f"{_g(m['learning_iae_mean'])} | {_g(m['learning_itae_mean'])} | "
                     f"{_g(m['min_inter_agent_distance'])} | "
                     f"{'; '.join(m['warnings']) or '-'} | {m['wall_time_s']:.1f} |")
    return lines + [""]


def render(scenario, metrics: dict, datasets: dict, figures: dict | None = None,
           figure_note: str | None = None, agent: int = 1, base=None) -> str:
    """The text of report.md. ``figures`` maps figure number -> path relative to the report
    (PNG); ``figure_note`` replaces the figure section when figures could not be made;
    ``base`` is the report's folder, against which a scenario file's path is written."""
    from . import __version__
    from .plotting.figures import CAPTIONS  # plain data; importing it needs no matplotlib

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    rows = comparison_rows(metrics, datasets, agent)
    off = sum(r.agreement == "DISAGREES" for r in rows)
    lines = [
        "# flotilla: reproduction of the paper's section 6",
        "",
        f"Generated by flotilla {__version__} on {now} from the runs in this folder "
        f"({', '.join(f'`{k}/`' for k in metrics)}). Every number below is read from those "
        "runs' `metrics.json` and `result.nc`; the paper's values are those listed in "
        f"{reading('reports')}. Figures show agent {agent}, as the paper does.",
        "",
    ]
    lines += _scenario_section(scenario, base)
    lines += _outcome_section(metrics)
    lines += ["## Comparison with the paper", "",
              "One row per number the paper reports in section 6, and the orderings it claims: "
              f"{len(rows) - off} of {len(rows)} rows agree, {off} DISAGREE.", ""]
    lines += criteria_section()
    lines += [markdown_table(rows), ""]
    lines += ["## Figures", ""]
    if figures:
        for num, rel in figures.items():
            lines += [f"**Fig. {num}.** {CAPTIONS[num]}. (PDF: `{Path(rel).with_suffix('.pdf')}`)",
                      "", f"![Fig. {num}]({rel})", ""]
    else:
        lines += [figure_note or "No figures were made.", ""]
    return "\n".join(lines)


def write_report(out_dir, scenario, metrics: dict, datasets: dict, figures: dict | None = None,
                 figure_note: str | None = None, agent: int = 1) -> Path:
    """Write ``out_dir/report.md`` (see :func:`render`) and return its path."""
    from .files import atomic_write as _atomic_write

    path = Path(out_dir) / "report.md"
    text = render(scenario, metrics, datasets, figures, figure_note, agent, base=out_dir)
    _atomic_write(path, lambda tmp: Path(tmp).write_text(text))
    return path
