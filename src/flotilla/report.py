"""``report.md`` of ``flotilla paper``: the scenario used, the outcome of each method, the
comparison with every number the paper reports in section 6, and the figures.

The comparison table is generated from ``metrics.json`` and the saved time series; the paper's
values are the constants below (``../shared/paper/READING.md`` section 5). The reason given
for a difference is a measured fact of the run (when, where, how much), never a guess.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .params import METHODS

#: The paper's section 6 numbers (READING.md section 5).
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
#: Independent readings of the printed law (READING.md section 5), min distances in m.
READING_MIN_DISTANCE = (41.0, 21.7, 12.6)
#: Windows of active repulsion separated by less than this are one manoeuvre, s.
WINDOW_GAP = 10.0
AXES = ("x", "y", "psi")
UNITS = ("m", "m", "rad")


class Row(NamedTuple):
    quantity: str
    paper: str
    ours: str
    reason: str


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
    e = ds["tracking_error"].sel(agent=agent).values[keep]
    tt = t[keep]
    if tt.size == 0:
        return None
    return [(float(tt[np.argmin(e[:, j])]), float(tt[np.argmax(e[:, j])])) for j in range(3)]


def _in_windows(t, windows) -> bool:
    return any(a <= t <= b for a, b in windows)


def _first_settled(ds, agent: int, band: float):
    """First saved time at which every |e_1 component| of ``agent`` is <= band."""
    e = np.abs(ds["tracking_error"].sel(agent=agent).values)
    ok = np.flatnonzero((e <= band).all(axis=1))
    return float(ds["time"].values[ok[0]]) if ok.size else None


def _share_by(ds, name: str, t_cut: float) -> float | None:
    """Mean over agents of the running integral ``name`` at t_cut divided by its final value."""
    t = ds["time"].values
    if t[-1] <= t_cut:
        return None
    k = int(np.searchsorted(t, t_cut))
    v = ds[name].values
    final = v[-1].mean()
    return float(v[k].mean() / final) if final > 0 else None


def _min_distance_rows(m: dict, ds, main: str, horizon: float) -> list[Row]:
    """Rows of the minimum AUV distances to the obstacle centres (Fig. 3) of run ``main``."""
    rows: list[Row] = []
    vsp_min = _vsp_min_distance(ds) if ds is not None else [None] * len(PAPER_MIN_DISTANCE)
    obs = np.array(json.loads(ds.attrs["obstacles"]), float) if ds is not None else None
    for k, paper in enumerate(PAPER_MIN_DISTANCE):
        ours = m["min_distance_to_obstacle_centre"][k] if k < len(
            m["min_distance_to_obstacle_centre"]) else None
        who = m["min_distance_to_obstacle_centre_agent"][k] if ours is not None else None
        if ours is None:
            rows.append(Row(f"min distance to O{k + 1} centre [m] ({main})", f"{paper:g}",
                            "n/a", "no such obstacle in this scenario"))
            continue
        diff = ours - paper
        radius = obs[k, 2] if obs is not None else float("nan")
        reason = (f"{'agrees within' if abs(diff) < 0.5 else 'differs by'} {abs(diff):.2f} m "
                  f"(AUV {who}; above R_{k + 1} = {radius:g} m by {ours - radius:.2f} m). "
                  f"The VSPs themselves pass {_g(vsp_min[k])} m from the centre (saved "
                  "samples), so the gap is set by the planner's field, not by tracking; "
                  f"independent readings of the printed law give about "
                  f"{READING_MIN_DISTANCE[k]:g} m (READING.md section 5). The initial poses are "
                  "a seeded random draw (the paper's are not published).")
        if ours > 2 * paper:
            reason = (f"the {horizon:g} s horizon ends before the fleet passes O{k + 1} (closest "
                      f"AUV {who} at {ours:.1f} m)")
        rows.append(Row(f"min distance to O{k + 1} centre [m] ({main})", f"{paper:g}",
                        f"{ours:.2f}", reason))
    return rows


def _window_row(m: dict, ds, main: str, horizon: float) -> Row:
    """Row of the avoidance windows (Fig. 3) of run ``main``, with the per-obstacle detail."""
    merged = merge_windows(m["obstacle_windows"])
    per_obs = _obstacle_windows(ds) if ds is not None else []
    detail = "; ".join(f"O{k + 1}: {_windows_text(w)}" for k, w in enumerate(per_obs))
    return Row(f"avoidance windows [s] ({main})", _windows_text(PAPER_WINDOWS),
               _windows_text(merged),
               f"ours: intervals with some VSP within R_s of an obstacle boundary "
               f"(repulsion acting), gaps under {WINDOW_GAP:g} s joined; per obstacle "
               f"{detail}. The paper reads its windows off Fig. 3."
               + (f" Our horizon is {horizon:g} s." if horizon < PAPER_WINDOWS[-1][1]
                  else ""))


def _inter_agent_rows(m: dict, ds, main: str) -> list[Row]:
    """Row of the minimum distance between AUVs ("never collide", Fig. 4), if it was recorded."""
    rows: list[Row] = []
    pair = m["min_inter_agent_distance"]
    if pair is not None:
        t_pair = m["min_inter_agent_time"]
        after = None
        r_s = float(ds.attrs["safety_radius"]) if ds is not None else float("nan")
        if ds is not None:
            t = ds["time"].values
            keep = t >= m["transient"]
            if keep.any():
                xy = ds["pose"].values[keep, :, :2]
                d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
                n = d.shape[1]
                d[:, np.arange(n), np.arange(n)] = np.inf
                after = float(d.min())
        rows.append(Row(f"min distance between AUVs [m] ({main})", "> 0 (\"never collide\")",
                        f"{pair:.2f} (AUVs {m['min_inter_agent_pair'][0]}, "
                        f"{m['min_inter_agent_pair'][1]} at {t_pair:.1f} s)",
                        f"{'agrees: > 0' if pair > 0 else 'collision'}; the minimum is "
                        f"{'below' if pair < r_s else 'above'} R_s = {r_s:g} m at "
                        f"t = {t_pair:.1f} s, while the VSPs still head from the AUVs' random "
                        f"starts to their slots; over t >= {m['transient']:g} s the minimum is "
                        f"{_g(after)} m (saved samples)."))
    return rows


def _error_range_rows(metrics: dict, datasets: dict, agent: int, windows) -> list[Row]:
    """Rows of the e_11 ranges per axis (Fig. 6) of the methods the paper gives them for."""
    rows: list[Row] = []
    a0 = agent - 1
    for method, ranges in PAPER_ERROR_RANGE.items():
        mm = metrics.get(method)
        for j, axis in enumerate(AXES):
            q = f"e_11 range, {axis} [{UNITS[j]}] ({method})"
            paper = _rng(*ranges[j])
            if mm is None:
                rows.append(Row(q, paper, "not run", ""))
                continue
            if mm["error_range"] is None:
                rows.append(Row(q, paper, "n/a", _failed(mm) or "no samples after transient"))
                continue
            lo, hi = mm["error_range"][a0][j]
            ext = _extreme_times(datasets[method], agent, mm["transient"]) if method in \
                datasets else None
            where = ""
            if ext is not None:
                tl, th = ext[j]
                where = (f"; min at {tl:.1f} s{' (avoidance)' if _in_windows(tl, windows) else ''}"
                         f", max at {th:.1f} s{' (avoidance)' if _in_windows(th, windows) else ''}"
                         " (saved samples)")
            width_ours, width_paper = hi - lo, ranges[j][1] - ranges[j][0]
            rows.append(Row(q, paper, _rng(lo, hi),
                            f"over t >= {mm['transient']:g} s; our range is "
                            f"{width_ours / width_paper:.2g} x the paper's width{where}"
                            + (f"; {_failed(mm)}" if _failed(mm) else "")))
    return rows


def _amplitude_rows(metrics: dict, a0: int) -> list[Row]:
    """Row of the claim "CNL-FC errors smaller than CNL's": max |e_11| per axis of both."""
    rows: list[Row] = []
    fc, cnl = metrics.get("CNL-FC"), metrics.get("CNL")
    if fc is not None and cnl is not None and fc["error_range"] and cnl["error_range"]:
        amp = lambda mm, j: max(abs(mm["error_range"][a0][j][0]), abs(mm["error_range"][a0][j][1]))
        smaller = [amp(fc, j) < amp(cnl, j) for j in range(3)]
        verdict = ("agrees on every axis" if all(smaller) else
                   "DISAGREES in kind on " + ", ".join(a for a, s in zip(AXES, smaller) if not s))
        rows.append(Row("max |e_11| after transient, CNL-FC vs CNL (x, y, psi)",
                        "CNL-FC smaller than CNL",
                        "; ".join(f"{amp(fc, j):.3g} vs {amp(cnl, j):.3g}" for j in range(3)),
                        verdict))
    return rows


def _convergence_rows(metrics: dict, datasets: dict, agent: int, windows) -> list[Row]:
    """Row of the CNL-FC e_11 convergence time against the paper's ~4 s (none without CNL-FC)."""
    rows: list[Row] = []
    a0 = agent - 1
    fc = metrics.get("CNL-FC")
    if fc is not None:
        band = fc["settle_band"]
        ds_fc = datasets.get("CNL-FC")
        first = _first_settled(ds_fc, agent, band) if ds_fc is not None else None
        settle = fc["settling_time"][a0]
        reason = (f"times at which every |e_11| component is <= {band:g} (m, m, rad): first "
                  "reached (saved samples) and held to the end (every step; n/a: never held)")
        if first is not None:
            reason += ("; agrees" if first <= PAPER_CONVERGENCE_TIME else
                       "; slower than the paper")
            t = ds_fc["time"].values
            later = t > first
            if later.any():
                e = np.abs(ds_fc["tracking_error"].sel(agent=agent).values[later])
                k, j = np.unravel_index(np.argmax(e), e.shape)
                reason += (f". After {first:g} s the largest component is {e[k, j]:.3g} "
                           f"{UNITS[j]} ({AXES[j]}, at {t[later][k]:.1f} s"
                           f"{', avoidance' if _in_windows(t[later][k], windows) else ''})")
        rows.append(Row("CNL-FC e_11 convergence [s]",
                        f"near zero within ~{PAPER_CONVERGENCE_TIME:g}",
                        f"{_g(first)} (first), {_g(settle)} (for good)", reason))
    return rows


def _learning_rows(metrics: dict, datasets: dict, horizon: float) -> list[Row]:
    """Rows of the mean learning indexes IAE and ITAE of J_f (Fig. 11)."""
    rows: list[Row] = []
    for method, (p_iae, p_itae) in PAPER_LEARNING.items():
        mm = metrics.get(method)
        for name, paper, key in (("IAE", p_iae, "learning_iae"), ("ITAE", p_itae, "learning_itae")):
            q = f"mean learning {name} J_f ({method})"
            if mm is None:
                rows.append(Row(q, f"{paper:,g}", "not run", ""))
                continue
            ours = mm[f"{key}_mean"]
            share = _share_by(datasets[method], key, 10.0) if method in datasets else None
            reason = (f"ours / paper = {ours / paper:.3g}; {_g(100 * share, 3) if share is not None else 'n/a'} % "
                      "of it accrues in the first 10 s (start-up, VSPs racing to their slots); "
                      f"velocities spent up to {max(mm['rbf_grid_exit_time']):.2f} s outside the "
                      "RBF grid. The paper gives no RBF centres or width: docs/rbf_study.md "
                      "shows how this index moves with the grid.")
            if horizon < 499.0:
                reason += f" Our horizon is {horizon:g} s (the paper's about 500 s)."
            rows.append(Row(q, f"{paper:,g}", _g(ours), reason + (f" {_failed(mm)}." if _failed(mm) else "")))
    return rows


def _ordering_rows(metrics: dict) -> list[Row]:
    """Rows of the method orderings the paper claims: tracking IAE (Fig. 7), learning IAE."""
    rows: list[Row] = []
    present = [k for k in METHODS if k in metrics]
    if len(present) >= 2:
        order = sorted(present, key=lambda k: metrics[k]["tracking_iae_mean"])
        claim = [k for k in ("CNL-FC", "CNL", "NNL") if k in present]
        agree = order == claim
        rows.append(Row("ordering of mean tracking IAE J_e (Fig. 7)", " < ".join(claim),
                        " < ".join(f"{k} ({metrics[k]['tracking_iae_mean']:.3g})" for k in order),
                        "agrees" if agree else "DISAGREES in kind with the paper's ordering"))
    if "CNL-FC" in metrics and "NNL" in metrics:
        a, b = metrics["CNL-FC"]["learning_iae_mean"], metrics["NNL"]["learning_iae_mean"]
        rows.append(Row("ordering of mean learning IAE J_f (Fig. 11)", "CNL-FC < NNL "
                        f"(ratio {PAPER_LEARNING['NNL'][0] / PAPER_LEARNING['CNL-FC'][0]:.3g})",
                        f"{'CNL-FC < NNL' if a < b else 'NNL <= CNL-FC'} (ratio {b / a:.3g})",
                        "agrees in kind" if a < b else "DISAGREES in kind"))
    return rows


def comparison_rows(metrics: dict, datasets: dict, agent: int = 1) -> list[Row]:
    """One :class:`Row` per number the paper reports in section 6 (READING.md section 5),
    plus the method orderings the paper claims. ``metrics`` and ``datasets`` map method ->
    metrics dict / loaded Dataset; missing methods give "not run"."""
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
    out = ["| quantity | paper | ours | agreement and measured reason |",
           "| --- | --- | --- | --- |"]
    out += [f"| {esc(r.quantity)} | {esc(r.paper)} | {esc(r.ours)} | {esc(r.reason)} |"
            for r in rows]
    return "\n".join(out)


def _scenario_section(scenario) -> list[str]:
    v = scenario.values
    sim, pl, rbf = v["simulation"], v["planner"], v["rbf"]
    ini = scenario.initial()
    nodes = rbf["nodes"]
    lines = [
        "## Scenario",
        "",
        f"Scenario `{scenario.name}` ({scenario.source}); every choice the paper leaves open is "
        "a scenario key (docs/scenario.md).",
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
        "at a saddle in front of O1 (READING.md section 2, docs/model.md); `none` is the "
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
        "| misprints | read as in READING.md: l_6 = [-10, 40], m(t) with t, + sign in eq. 49, "
        "R(psi)^T h z1 in eq. 50, element-wise Levant in eq. 51 | README, READING.md |",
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
           figure_note: str | None = None, agent: int = 1) -> str:
    """The text of report.md. ``figures`` maps figure number -> path relative to the report
    (PNG); ``figure_note`` replaces the figure section when figures could not be made."""
    from . import __version__
    from .plotting.figures import CAPTIONS  # plain data; importing it needs no matplotlib

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# flotilla: reproduction of the paper's section 6",
        "",
        f"Generated by flotilla {__version__} on {now} from the runs in this folder "
        f"({', '.join(f'`{k}/`' for k in metrics)}). Every number below is read from those "
        "runs' `metrics.json` and `result.nc`; the paper's values are those listed in "
        "READING.md section 5. Figures show agent "
        f"{agent}, as the paper does.",
        "",
    ]
    lines += _scenario_section(scenario)
    lines += _outcome_section(metrics)
    lines += ["## Comparison with the paper", "",
              "One row per number the paper reports in section 6, and the orderings it claims. "
              "\"DISAGREES in kind\" marks a claim our runs do not show.", "",
              markdown_table(comparison_rows(metrics, datasets, agent)), ""]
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
    text = render(scenario, metrics, datasets, figures, figure_note, agent)
    _atomic_write(path, lambda tmp: Path(tmp).write_text(text))
    return path
