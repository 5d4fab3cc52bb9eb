"""The paper's figures 2-13, one function each.

Every function takes loaded results (``results``: one xarray Dataset from
:func:`flotilla.load`, a :class:`~flotilla.results.Result`, or a mapping of them, one per
method), the agent to show (``agent``, 1-based; the paper shows agent 1) and returns a
:class:`matplotlib.figure.Figure` built without pyplot. Methods keep one colour everywhere
(:data:`~flotilla.plotting._common.METHOD_COLOURS`); a run that failed is plotted up to its
failure and says so in the legend. Figures meant for a single method (2-4, the paper shows
CNL-FC) take ``method``; figures comparing two methods fall back to whatever ran.

Numbers written on a figure (figs. 3, 4, 7, 11: :data:`USES_METRICS`) are the run's
every-step monitors of metrics.json, found by :func:`~flotilla.plotting._common.run_metrics`
or given as ``metrics=``; without them a minimum says that it is over the saved samples.
Figs. 2-4 draw a fleet of more than ``MAX_AGENT_LINES`` AUVs without a line and legend entry
per AUV, and fig. 4 never builds the (time, N, N) distance array.
"""

from __future__ import annotations

import numpy as np

from ..errors import ResultError
from . import _common as c
from . import neighbours as nb
from ._common import TIME_LABEL

#: Zoom window of fig. 6 (the issue's [0, 20] s; the paper's caption says [0, 50] s).
ERROR_ZOOM = (0.0, 20.0)
#: Inset window of fig. 12 (the paper's caption: [0, 50] s).
CHI_ZOOM = (0.0, 50.0)
#: Start-up window shown beside the full horizon in figs. 5 and 9.
STARTUP = (0.0, 20.0)
REF = c.REFERENCE_COLOUR


def _time_axis(ax, ds, window=None):
    t = ds["time"].values
    ax.set_xlim(*(window if window is not None else (0.0, float(t[-1]) if t.size else 1.0)))


def _duration(runs) -> float:
    return max(float(ds["time"].values[-1]) for ds in runs.values())


#: Formation outlines of fig. 2: how many are wanted (evenly spaced inside the run).
OUTLINE_LABELS = 4
#: Box [in] that one outline time label ("480 s" at 6.5 pt, with its padding) needs.
LABEL_BOX_IN = (0.36, 0.13)
#: Axes area [in] of fig. 2: the 7.16 x 3.3 in figure less its title, axis labels and ticks
#: (a little small, so that the label separation errs on the safe side).
FIG02_AXES_IN = (6.2, 2.5)
#: A large fleet's paths in fig. 2 are thinned to at most this many points in all.
MAX_PATH_POINTS = 500_000
#: Fig. 4 draws every pair up to this many; a larger fleet, the nearest-neighbour pairs that
#: come closest, this many of them.
MAX_PAIR_LINES = 45


def label_separation(ax, axes_in=FIG02_AXES_IN, box_in=LABEL_BOX_IN) -> float:
    """Least distance [data units] between two label anchors of fig. 2 for their boxes not to
    overlap: the label box's diagonal at the scale of the equal-aspect axes ``ax``, whose
    data limits (all artists added) fill ``axes_in`` [in] in one direction."""
    (x0, y0), (x1, y1) = ax.dataLim.get_points()
    scale = max((x1 - x0) / axes_in[0], (y1 - y0) / axes_in[1])  # data units per inch
    return float(np.hypot(*box_in) * scale)


def outline_instants(t, anchors, min_sep: float, count: int = OUTLINE_LABELS) -> np.ndarray:
    """Sample indices of the formation outlines of fig. 2: of ``count`` instants evenly spaced
    strictly inside the run ``t`` [s], those whose label anchor (``anchors``, (T, 2), data
    units) lies at least ``min_sep`` from the anchor of every instant kept before it."""
    kept: list[int] = []
    if t.size == 0:
        return np.array(kept, int)
    for ti in np.linspace(t[0], t[-1], count + 2)[1:-1]:
        k = int(np.argmin(np.abs(t - ti)))
        if all(k != j and np.hypot(*(anchors[k] - anchors[j])) >= min_sep for j in kept):
            kept.append(k)
    return np.array(kept, int)


def _paths(ax, ds, agent: int, pose: np.ndarray, s: int) -> None:
    """AUV paths of fig. 2 with start (o) and end markers: one labelled line each, or, for a
    large fleet, thin unlabelled paths under the chosen agent's."""
    n = pose.shape[1]
    agents = ds["agent"].values
    cmap = c.mpl().colormaps["tab10"]
    if n <= c.MAX_AGENT_LINES:
        for i in range(n):
            a, col = int(agents[i]), cmap(i % 10)
            ax.plot(pose[::s, i, 0], pose[::s, i, 1], color=col, lw=1.6 if a == agent else 0.8,
                    label=f"AUV {a}")
            ax.plot(pose[0, i, 0], pose[0, i, 1], "o", color=col, ms=3.5, mfc="none")
            ax.plot(pose[-1, i, 0], pose[-1, i, 1], "s", color=col, ms=3.5)
        return
    from matplotlib.collections import LineCollection

    s = max(s, c.stride(pose.shape[0] * n, MAX_PATH_POINTS))
    cols = [cmap(i % 10) for i in range(n)]
    ax.add_collection(LineCollection(np.swapaxes(pose[::s, :, :2], 0, 1), colors=cols, lw=0.3,
                                     alpha=0.6, label=f"{n} AUVs"))
    ax.scatter(pose[0, :, 0], pose[0, :, 1], s=3, marker="o", facecolors="none",
               edgecolors=cols, lw=0.3)
    ax.scatter(pose[-1, :, 0], pose[-1, :, 1], s=3, marker="s", c=cols, lw=0)
    i = int(np.flatnonzero(agents == agent)[0])
    ax.plot(pose[::s, i, 0], pose[::s, i, 1], color="black", lw=1.2, label=f"AUV {agent}")
    ax.autoscale_view()


def _outlines(ax, ds, t, pose, instants) -> None:
    """Formation outline (hull of the slots, through the AUVs) and its time at each instant:
    ``instants`` [s] as given, else :func:`outline_instants` (labels that cannot overlap)."""
    from matplotlib.patches import Polygon

    hull = c.hull_order(c.offsets(ds))
    anchors = np.stack([pose[:, :, 0].mean(axis=1), pose[:, :, 1].max(axis=1)], axis=1)
    if instants is None:
        ks = outline_instants(t, anchors, label_separation(ax))
    else:
        ks = [int(np.argmin(np.abs(t - ti))) for ti in instants]
    for k in ks:
        ax.add_patch(Polygon(pose[k, hull, :2], closed=True, fill=False, ec="0.3", lw=0.6,
                             ls="--", zorder=4))
        ax.annotate(f"{t[k]:.0f} s", tuple(anchors[k]), textcoords="offset points",
                    xytext=(0, 3), ha="center", fontsize=6.5)


def fig02_trajectories(results, agent: int = 1, method: str | None = None,
                       instants=None):
    """Fig. 2: trajectories of all AUVs in the plane, obstacles to scale, the formation
    outline (convex hull of the slots, through the AUVs' actual positions) at a few
    ``instants`` (s; default up to four evenly spaced times, fewer where their time labels
    would overlap: :func:`outline_instants`), start (circle) and end (square). ``agent`` is
    drawn thicker; a fleet of more than ``MAX_AGENT_LINES`` AUVs is drawn thin and
    unlabelled, with ``agent`` in black on top."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)

    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 3.3)
        ax = axes[0, 0]
        t = ds["time"].values
        pose = c.values(ds, "pose")
        _paths(ax, ds, agent, pose, c.stride(t.size))
        _obstacles(ax, ds)
        _outlines(ax, ds, t, pose, instants)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("$x$ [m]")
        ax.set_ylabel("$y$ [m]")
        ax.set_title(f"{c.label(method, ds)}: AUV trajectories (o start, \u25a0 end, dashed: "
                     "formation outline)")
        ax.legend(ncol=5, loc="lower right", fontsize=6.0, handlelength=1.5)
    return fig


def _obstacles(ax, ds) -> None:
    """The obstacles to scale with their R_s reach dotted; a moving one at its start (light)
    and its end, its centre's track dashed (dataset.obstacle_centres)."""
    from matplotlib.patches import Circle

    from ..dataset import obstacle_centres

    track = obstacle_centres(ds)
    r_s = float(ds.attrs["safety_radius"])
    for k, (_, _, r) in enumerate(c.obstacles(ds)):
        path = track[:, k]
        moving = bool(np.any(path != path[:1]))
        if moving:
            ax.plot(path[:, 0], path[:, 1], "--", color="0.35", lw=0.7, zorder=3)
            ax.add_patch(Circle(tuple(path[0]), r, fc="0.9", ec="0.5", lw=0.5, zorder=3))
        x, y = path[-1]
        ax.add_patch(Circle((x, y), r, fc="0.75", ec="0.2", lw=0.8, zorder=3))
        ax.add_patch(Circle((x, y), r + r_s, fill=False, ec="0.4", lw=0.5, ls=":", zorder=3))


def _obstacle_active(ds, k: int) -> np.ndarray:
    """Per saved sample: some VSP within R_s of obstacle k's boundary (its repulsion acts),
    with the obstacle where it was at that sample."""
    from ..dataset import obstacle_centres

    r = c.obstacles(ds)[k][2]
    centre = obstacle_centres(ds)[:, k]
    q = ds["vsp_position"].values
    d = np.hypot(q[..., 0] - centre[:, None, 0], q[..., 1] - centre[:, None, 1]) - r
    return (d <= float(ds.attrs["safety_radius"])).any(axis=1)


def _shade(ax, t, active, colour="0.85"):
    if not active.any():
        return
    a = np.concatenate([[False], active, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(a))
    for i0, i1 in zip(edges[::2], edges[1::2]):
        ax.axvspan(t[i0], t[i1 - 1], color=colour, lw=0, zorder=0)


def _per_agent(ax, t, y, ds, agent: int) -> None:
    """One line per AUV of ``y`` (T, N) over ``t``; for more than ``MAX_AGENT_LINES`` AUVs the
    range over them (band), their median and the chosen agent's line."""
    agents = ds["agent"].values
    n = y.shape[1]
    cmap = c.mpl().colormaps["tab10"]
    if n <= c.MAX_AGENT_LINES:
        for i in range(n):
            a = int(agents[i])
            ax.plot(t, y[:, i], color=cmap(i % 10), lw=1.3 if a == agent else 0.7,
                    label=f"AUV {a}")
        return
    ax.fill_between(t, y.min(axis=1), y.max(axis=1), color="0.8", lw=0,
                    label=f"range over the {n} AUVs")
    ax.plot(t, np.median(y, axis=1), color="0.45", lw=0.7, label="median")
    i = int(np.flatnonzero(agents == agent)[0])
    ax.plot(t, y[:, i], color="black", lw=1.2, label=f"AUV {agent}")


def minimum_note(value: float, who: str, when: float | None, every_step: bool) -> str:
    """Text of a marked minimum [m]: one of the run's every-step monitors (metrics.json), or,
    without them, a minimum over the saved samples, which the text then says."""
    at = f"; {when:g} s" if when is not None else ""
    if every_step:
        return f"min {value:.4g} m ({who}{at}; every step)"
    return f"min over saved samples {value:.4g} m ({who}{at})"


def _note(ax, x, y, text, va="top"):
    ax.plot(x, y, "v", color=REF, ms=3.5)
    ax.text(0.99, 0.96 if va == "top" else 0.04, text, transform=ax.transAxes, ha="right",
            va=va, fontsize=6.5, bbox=dict(fc="white", ec="none", alpha=0.8, pad=1.0))


def _obstacle_minimum(ds, d, k: int, m) -> tuple[float, float, str]:
    """(time [s] to mark, distance [m], text) of the closest approach to obstacle k: the
    every-step monitor when the run's metrics are known, else the saved samples' minimum."""
    t, agents = ds["time"].values, ds["agent"].values
    if m is not None and m["min_distance_to_obstacle_centre"][k] is not None:
        value = m["min_distance_to_obstacle_centre"][k]
        a = int(m["min_distance_to_obstacle_centre_agent"][k])
        when = (m.get("min_distance_to_obstacle_centre_time") or [None] * (k + 1))[k]
        i = int(np.flatnonzero(agents == a)[0])
        t_mark = when if when is not None else t[np.argmin(d[:, i])]
        return t_mark, value, minimum_note(value, f"AUV {a}", when, True)
    j = np.unravel_index(np.argmin(d), d.shape)
    return t[j[0]], d[j], minimum_note(d[j], f"AUV {int(agents[j[1]])}", t[j[0]], False)


def fig03_obstacle_distances(results, agent: int = 1, method: str | None = None,
                             metrics=None):
    """Fig. 3: distance |q_i - O_k| of every AUV to every obstacle centre over time, one
    panel per obstacle, with the radius R_k (solid) and R_k + R_s (dotted); grey bands are
    the times some VSP feels that obstacle's repulsion (within R_s of its boundary). The
    minimum written on each panel is the run's every-step monitor (``metrics``, or the
    metrics.json beside the result; :func:`~flotilla.plotting._common.run_metrics`), else it
    says it is over the saved samples."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)
    m = c.run_metrics(results, runs, metrics)[method]
    obs = c.obstacles(ds)
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 1.45 * len(obs) + 0.5, len(obs), 1,
                                 sharex=True)
        t = ds["time"].values
        s = c.stride(t.size)
        pose = c.values(ds, "pose")
        from ..dataset import obstacle_centres

        centres = obstacle_centres(ds)  # (T, K, 2): moving obstacles where they were
        for k, (_, _, r) in enumerate(obs):
            ax = axes[k, 0]
            d = np.hypot(pose[:, :, 0] - centres[:, k, None, 0],
                         pose[:, :, 1] - centres[:, k, None, 1])
            _per_agent(ax, t[::s], d[::s], ds, agent)
            ax.axhline(r, color=REF, lw=1.0, label="$R_k$" if k == 0 else None)
            ax.axhline(r + float(ds.attrs["safety_radius"]), color=REF, lw=0.6, ls=":")
            _shade(ax, t, _obstacle_active(ds, k))
            _note(ax, *_obstacle_minimum(ds, d, k, m))
            ax.set_ylim(0.0, float(d.max()) * 1.05)
            ax.set_ylabel(f"$\\|q_i - O_{k + 1}\\|$ [m]")
            _time_axis(ax, ds)
        axes[-1, 0].set_xlabel(TIME_LABEL)
        axes[0, 0].set_title(f"{c.label(method, ds)}: distance of each AUV to each obstacle")
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=6,
                   fontsize=5.5, handlelength=1.2, columnspacing=0.8)
    return fig



def _pair_panel(ax, t, xy, near, who, title) -> None:
    """Top of fig. 4: pair distances (every pair of a small fleet, else the nearest-neighbour
    pairs that come closest) and the closest pair at each sample."""
    n = xy.shape[1]
    total = n * (n - 1) // 2
    if total <= MAX_PAIR_LINES:
        pairs, which = np.stack(np.triu_indices(n, 1), axis=1), f"all {total} pairs"
    else:
        pairs = nb.pairs_that_matter(near, who, MAX_PAIR_LINES)
        which = f"the {len(pairs)} closest nearest-neighbour pairs of {total:,}"
    for line in nb.pair_distances(xy, pairs).T:
        ax.plot(t, line, color="0.65", lw=0.4)
    ax.plot(t, nb.closest_pair(near, who)[0], color=REF, lw=0.8, label="closest pair")
    ax.set_ylabel("$\\|q_i - q_j\\|$ [m]")
    ax.set_title(f"{title}: distances between AUVs\n({which})")


def _pair_minimum(ds, m) -> tuple[float, float, str]:
    """(time [s], distance [m], text) of the closest approach of two AUVs: the every-step
    monitor when the run's metrics are known, else the minimum over all saved samples."""
    agents = ds["agent"].values
    if m is not None and m.get("min_inter_agent_distance") is not None:
        value, (a, b) = m["min_inter_agent_distance"], m["min_inter_agent_pair"]
        when = m["min_inter_agent_time"]
        return when, value, minimum_note(value, f"AUVs {a}, {b}", when, True)
    near, who = nb.nearest_neighbours(c.values(ds, "pose")[:, :, :2])
    d, pair = nb.closest_pair(near, who)
    k = int(np.argmin(d))
    a, b = (int(agents[i]) for i in pair[k])
    t = ds["time"].values
    return t[k], d[k], minimum_note(d[k], f"AUVs {a}, {b}", t[k], False)


def fig04_inter_agent_distances(results, agent: int = 1, method: str | None = None,
                                metrics=None):
    """Fig. 4: (top) |q_i - q_j| of every pair of AUVs (a fleet of more than 10: the
    ``MAX_PAIR_LINES`` nearest-neighbour pairs that come closest) and the closest pair at
    each sample; (bottom) each AUV's distance to its nearest neighbour, log scale (a large
    fleet: their range and median), with the safety radius R_s of the potential field. The
    minimum written is the run's every-step monitor (see :func:`fig03_obstacle_distances`),
    else it says it is over the saved samples. No (time, N, N) array is built
    (:mod:`~flotilla.plotting.neighbours`)."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)
    if ds.sizes["agent"] < 2:
        raise ResultError(method, "fig. 4 needs at least two agents")
    m = c.run_metrics(results, runs, metrics)[method]
    t = ds["time"].values
    s = c.stride(t.size)
    xy = c.values(ds, "pose")[::s, :, :2]
    near, who = nb.nearest_neighbours(xy)
    r_s = float(ds.attrs["safety_radius"])
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 3.8, 2, 1, sharex=True)
        ax = axes[0, 0]
        _pair_panel(ax, t[::s], xy, near, who, c.label(method, ds))
        ax.axhline(r_s, color=c.METHOD_COLOURS["CNL-FC"], lw=1.0, ls="--", label="$R_s$")
        ax.legend(loc="upper right", fontsize=5.5)
        ax = axes[1, 0]
        _per_agent(ax, t[::s], near, ds, agent)
        ax.axhline(r_s, color=c.METHOD_COLOURS["CNL-FC"], lw=1.0, ls="--", label="$R_s$")
        ax.set_yscale("log")
        ax.set_ylabel("nearest neighbour [m]")
        _note(ax, *_pair_minimum(ds, m), va="bottom")
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=6,
                   fontsize=5.5, handlelength=1.2, columnspacing=0.8)
        ax.set_xlabel(TIME_LABEL)
        for a in axes[:, 0]:
            _time_axis(a, ds)
    return fig


def _desired_heading(ds, agent):
    """psi_d shifted by whole turns to the AUV's heading branch (psi - wrapped e_psi), so a
    2 pi offset between the two continuous angles does not look like an error."""
    one = ds.sel(agent=agent)
    return (c.variable(one, "pose").sel(axis="psi")
            - c.variable(one, "tracking_error").sel(axis="psi"))


def fig05_tracking(results, agent: int = 1, window=STARTUP):
    """Fig. 5: eta_1 = [x, y, psi] of the agent under each method against eta_1d (the VSP,
    dashed black), full horizon (left) and the start-up ``window`` (right)."""
    runs = c.as_runs(results)
    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 4.6, 3, 2, sharex="col")
        for row, ax_name in enumerate(("x", "y", "psi")):
            sym, unit = c.AXIS_SYMBOLS[ax_name], c.AXIS_UNITS[ax_name]
            for col, win in enumerate((None, window)):
                ax = axes[row, col]
                t0, t1 = (None, None) if win is None else win
                for m, ds in runs.items():
                    c.check_agent(ds, agent)
                    tt, y = c.series(ds, "pose", t0, t1, agent=agent, axis=ax_name)
                    ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds))
                ref_m, ref = next(iter(runs.items()))
                if ax_name == "psi":
                    da = _desired_heading(ref, agent)
                    tt = ref["time"].values
                    keep = np.ones(tt.size, bool) if win is None else (tt >= t0) & (tt <= t1)
                    idx = np.flatnonzero(keep)[::c.stride(keep.sum())]
                    tt, y = tt[idx], da.values[idx]
                else:
                    tt, y = c.series(ref, "desired_pose", t0, t1, agent=agent, axis=ax_name)
                ax.plot(tt, y, color=REF, ls="--", lw=0.9, label=f"${sym}_{{{agent}d}}$")
                ax.set_ylabel(f"${sym}_{{{agent}}}$ [{unit}]")
                if win is None:
                    _time_axis(ax, ref)
                else:
                    ax.set_xlim(*win)
        axes[0, 0].set_title(f"agent {agent}: output $\\eta_{{{agent}}}$ vs "
                             f"$\\eta_{{{agent}d}}$")
        axes[0, 1].set_title(f"start-up, {window[0]:g}-{window[1]:g} s")
        axes[0, 0].legend(loc="best", fontsize=6.5)
        for col in range(2):
            axes[-1, col].set_xlabel(TIME_LABEL)
    return fig


def fig06_error_funnel(results, agent: int = 1, zoom=ERROR_ZOOM):
    """Fig. 6: tracking error e_1 of the agent (x, y, psi) inside the funnel +-m(t) (black):
    full horizon (left), ``zoom`` (middle) and the rest of the run after it (right); the
    middle and right panels are scaled to the errors, so the funnel may lie off-scale."""
    runs = c.as_runs(results)
    end = _duration(runs)
    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 4.6, 3, 3, sharex="col")
        for row, ax_name in enumerate(("x", "y", "psi")):
            sym, unit = c.AXIS_SYMBOLS[ax_name], c.AXIS_UNITS[ax_name]
            for col, win in enumerate((None, zoom, (zoom[1], end))):
                ax = axes[row, col]
                t0, t1 = (None, None) if win is None else win
                lo, hi = np.inf, -np.inf
                for m, ds in runs.items():
                    c.check_agent(ds, agent)
                    tt, e = c.series(ds, "tracking_error", t0, t1, agent=agent, axis=ax_name)
                    ax.plot(tt, e, color=c.colour(m), label=c.label(m, ds))
                    if e.size:
                        lo, hi = min(lo, e.min()), max(hi, e.max())
                ref = max(runs.values(), key=lambda d: d["time"].size)
                tt, mm = c.series(ref, "funnel", t0, t1)
                ax.plot(tt, mm, color=REF, lw=0.9, label="$\\pm m(t)$")
                ax.plot(tt, -mm, color=REF, lw=0.9)
                if win is not None:
                    if np.isfinite(lo):
                        pad = 0.1 * max(hi - lo, 1e-6)
                        ax.set_ylim(lo - pad, hi + pad)
                    ax.set_xlim(win[0], max(win[1], win[0] + 1e-9))
                else:
                    _time_axis(ax, ref)
                ax.set_ylabel(f"$e_{{1{agent},{sym}}}$ [{unit}]")
        axes[0, 0].set_title(f"agent {agent}: error $e_{{1{agent}}}$ in the funnel")
        axes[0, 1].set_title(f"zoom {zoom[0]:g}-{zoom[1]:g} s")
        axes[0, 2].set_title(f"{zoom[1]:g}-{end:g} s (funnel off-scale)")
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=4)
        for col in range(3):
            axes[-1, col].set_xlabel(TIME_LABEL)
    return fig


def final_value_note(name: str, agent: int, m, t, y) -> str:
    """Legend suffix of figs. 7 and 11: the index ``name`` of ``agent`` at the end of the run,
    from the run's metrics ``m`` (at ``simulated_time``) or, without them, at the last saved
    sample ``t``, ``y``."""
    if m is not None and name in m:
        return f": {m[name][agent - 1]:.4g} at {m['simulated_time']:g} s"
    return f": {y[-1]:.4g} at {t[-1]:g} s" if t.size else ""


def _index_figure(runs, agent, names, title, ylabels, metrics):
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 3.2, 2, 1, sharex=True)
        for ax, name, ylab in zip(axes[:, 0], names, ylabels):
            for m, ds in runs.items():
                c.check_agent(ds, agent)
                tt, y = c.series(ds, name, agent=agent)
                final = final_value_note(name, agent, metrics[m], tt, y)
                ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds) + final)
            ax.set_ylabel(ylab)
            ax.set_yscale("log")
            ax.set_xlim(0.0, _duration(runs))
        axes[0, 0].set_title(title)
        for ax in axes[:, 0]:
            ax.legend(loc="lower right", fontsize=6.0)
        axes[-1, 0].set_xlabel(TIME_LABEL)
    return fig


def fig07_tracking_index(results, agent: int = 1, metrics=None):
    """Fig. 7: tracking indexes J_e (IAE) = int |e_1| dt and J_e (ITAE) = int t |e_1| dt of
    the agent over time (log scale; e_1 mixes m and rad, as in the paper); the legend gives
    each run's final value (from its metrics when known: :func:`final_value_note`)."""
    runs = c.as_runs(results)
    return _index_figure(runs, agent, ("tracking_iae", "tracking_itae"),
                         f"agent {agent}: tracking performance indexes",
                         (f"$J_{{e{agent}}}$ (IAE) [m s]", f"$J_{{e{agent}}}$ (ITAE) [m s$^2$]"),
                         c.run_metrics(results, runs, metrics))


def _three_rows(runs, agent, name, symbols, units, title, height=4.0, window=None,
                dashed_name=None, methods_note=""):
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, height, 3, 1, sharex=True)
        for j, ax in enumerate(axes[:, 0]):
            axis = ("x", "y", "psi")[j]
            for m, ds in runs.items():
                c.check_agent(ds, agent)
                t0, t1 = (None, None) if window is None else window
                tt, y = c.series(ds, name, t0, t1, agent=agent, axis=axis)
                ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds))
                if dashed_name is not None:
                    tt, y = c.series(ds, dashed_name, t0, t1, agent=agent, axis=axis)
                    ax.plot(tt, y, color=c.colour(m), ls="--", lw=0.8,
                            label=f"{m}: $\\hat W^T\\phi$")
            ax.set_ylabel(f"${symbols[j]}$ [{units[j]}]")
            ax.set_xlim(*(window if window is not None else (0.0, _duration(runs))))
        axes[0, 0].set_title(title + methods_note)
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center",
                   ncol=2, fontsize=6.5)
        axes[-1, 0].set_xlabel(TIME_LABEL)
    return fig, axes


def _startup_and_rest(runs, agent, name, symbols, units, title, window=STARTUP):
    """3 x 2 grid: start-up window (left) and the rest of the run (right, own y scale), so a
    start-up peak does not flatten the rest."""
    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 4.4, 3, 2, sharex="col")
        end = _duration(runs)
        for j in range(3):
            axis = ("x", "y", "psi")[j]
            for col, (t0, t1) in enumerate((window, (window[1], end))):
                ax = axes[j, col]
                for m, ds in runs.items():
                    c.check_agent(ds, agent)
                    tt, y = c.series(ds, name, t0, t1, agent=agent, axis=axis)
                    ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds))
                ax.set_xlim(t0, max(t1, t0 + 1e-9))
                ax.set_ylabel(f"${symbols[j]}$ [{units[j]}]")
        axes[0, 0].set_title(f"{title}: start-up {window[0]:g}-{window[1]:g} s")
        axes[0, 1].set_title(f"{window[1]:g}-{end:g} s")
        axes[0, 0].legend(loc="upper right", fontsize=6.5)
        for col in range(2):
            axes[-1, col].set_xlabel(TIME_LABEL)
    return fig


def fig08_velocity(results, agent: int = 1, window=STARTUP):
    """Fig. 8: body velocity nu_1 = [u, v, r] of the agent under each method; start-up
    ``window`` (left) and the rest (right)."""
    runs = c.as_runs(results)
    sym = [f"{s}_{{{agent}}}" for s in c.BODY_SYMBOLS]
    return _startup_and_rest(runs, agent, "velocity", sym, c.BODY_UNITS,
                             f"agent {agent}: velocity $\\nu_{{{agent}}}$", window)


def fig09_control(results, agent: int = 1, window=STARTUP):
    """Fig. 9: control input mu_1 (surge and sway force, yaw moment) of the agent under each
    method; start-up ``window`` (left) and the rest (right, where the start-up peaks would
    otherwise hide it)."""
    runs = c.as_runs(results)
    sym = [f"\\mu_{{{agent},{k}}}" for k in ("u", "v", "r")]
    return _startup_and_rest(runs, agent, "control", sym, ("N", "N", "N m"),
                             f"agent {agent}: control $\\mu_{{{agent}}}$", window)


def fig10_f_estimate(results, agent: int = 1):
    """Fig. 10: the unknown dynamics f_1(nu_1) (solid) and the network's estimate
    W^T phi(nu_1) (dashed), CNL-FC and NNL (whatever of them ran)."""
    runs = c.select(c.as_runs(results), ("CNL-FC", "NNL"))
    sym = [f"f_{{{agent},{k}}}" for k in ("u", "v", "r")]
    fig, _ = _three_rows(runs, agent, "f", sym, ("m/s$^2$", "m/s$^2$", "rad/s$^2$"),
                         f"agent {agent}: $f_{{{agent}}}$ (solid) and estimate (dashed)",
                         dashed_name="f_estimate")
    return fig


def fig11_learning_index(results, agent: int = 1, metrics=None):
    """Fig. 11: learning indexes J_f (IAE) and (ITAE) on e_f = f - W^T phi of the agent,
    CNL-FC vs NNL (log scale); final values in the legend as in fig. 7."""
    runs = c.select(c.as_runs(results), ("CNL-FC", "NNL"))
    return _index_figure(runs, agent, ("learning_iae", "learning_itae"),
                         f"agent {agent}: learning performance indexes",
                         (f"$J_{{f{agent}}}$ (IAE) [m/s]", f"$J_{{f{agent}}}$ (ITAE) [m]"),
                         c.run_metrics(results, runs, metrics))


def fig12_prediction_error(results, agent: int = 1, zoom=CHI_ZOOM):
    """Fig. 12: prediction error chi_1 = nu_1 - nu_hat_1 of the agent, CNL-FC vs CNL (the
    paper's caption): full horizon (left) and ``zoom`` (right; the paper's inset, placed
    beside the axes so that it hides no data)."""
    runs = c.select(c.as_runs(results), ("CNL-FC", "CNL"))
    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 4.0, 3, 2, sharex="col")
        for j in range(3):
            axis = ("x", "y", "psi")[j]
            for col, win in enumerate((None, zoom)):
                ax = axes[j, col]
                t0, t1 = (None, None) if win is None else win
                for m, ds in runs.items():
                    c.check_agent(ds, agent)
                    tt, y = c.series(ds, "prediction_error", t0, t1, agent=agent, axis=axis)
                    ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds))
                ax.set_xlim(*(win if win is not None else (0.0, _duration(runs))))
                ax.set_ylabel(f"$\\chi_{{{agent},{c.BODY_SYMBOLS[j]}}}$ [{c.BODY_UNITS[j]}]")
        axes[0, 0].set_title(f"agent {agent}: prediction error $\\chi_{{{agent}}}$")
        axes[0, 1].set_title(f"{zoom[0]:g}-{zoom[1]:g} s")
        axes[0, 0].legend(loc="lower right", fontsize=6.5)
        for col in range(2):
            axes[-1, col].set_xlabel(TIME_LABEL)
    return fig


def fig13_weight_norm(results, agent: int = 1):
    """Fig. 13: Frobenius norm ||W_1|| of the agent's weights, CNL-FC vs NNL."""
    runs = c.select(c.as_runs(results), ("CNL-FC", "NNL"))
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 2.0)
        ax = axes[0, 0]
        for m, ds in runs.items():
            c.check_agent(ds, agent)
            tt, y = c.series(ds, "weight_norm", agent=agent)
            ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds))
        ax.set_xlim(0.0, _duration(runs))
        ax.set_xlabel(TIME_LABEL)
        ax.set_ylabel(f"$\\|\\hat W_{{{agent}}}\\|$ [m/s$^2$]")
        ax.set_title(f"agent {agent}: norm of the network weights")
        ax.legend(loc="best", fontsize=6.5)
    return fig


#: Figure number -> function, in the paper's order.
FIGURES = {
    2: fig02_trajectories,
    3: fig03_obstacle_distances,
    4: fig04_inter_agent_distances,
    5: fig05_tracking,
    6: fig06_error_funnel,
    7: fig07_tracking_index,
    8: fig08_velocity,
    9: fig09_control,
    10: fig10_f_estimate,
    11: fig11_learning_index,
    12: fig12_prediction_error,
    13: fig13_weight_norm,
}

#: Figures that write numbers of the run's metrics on them (they take ``metrics=``).
USES_METRICS = frozenset({3, 4, 7, 11})

#: One-line captions (the paper's figure captions, adapted), used by the report.
CAPTIONS = {
    2: "Trajectories of the AUVs around the obstacles, with the formation outline at a few "
       "instants (paper Fig. 2)",
    3: "Distance of each AUV to each obstacle centre, with the radii (paper Fig. 3)",
    4: "Distances between the AUVs (the closest pairs) and each AUV's nearest neighbour, with "
       "R_s (paper Fig. 4)",
    5: "Output eta_1 against eta_1d under the three methods (paper Fig. 5)",
    6: "Tracking error e_11 inside the funnel m(t) under the three methods (paper Fig. 6)",
    7: "Tracking performance indexes J_e1 (IAE, ITAE) under the three methods (paper Fig. 7)",
    8: "Velocity nu_1 under the three methods (paper Fig. 8)",
    9: "Control input mu_1 under the three methods (paper Fig. 9)",
    10: "f_1 and its estimate W^T phi under CNL-FC and NNL (paper Fig. 10)",
    11: "Learning performance indexes J_f1 (IAE, ITAE) under CNL-FC and NNL (paper Fig. 11)",
    12: "Prediction error chi_1 under CNL-FC and CNL, with the first 50 s beside it (paper "
        "Fig. 12)",
    13: "Norm of the NN weights ||W_1|| under CNL-FC and NNL (paper Fig. 13)",
}
