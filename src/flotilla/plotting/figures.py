"""The paper's figures 2-13, one function each.

Every function takes loaded results (``results``: one xarray Dataset from
:func:`flotilla.load`, a :class:`~flotilla.results.Result`, or a mapping of them, one per
method), the agent to show (``agent``, 1-based; the paper shows agent 1) and returns a
:class:`matplotlib.figure.Figure` built without pyplot. Methods keep one colour everywhere
(:data:`~flotilla.plotting._common.METHOD_COLOURS`); a run that failed is plotted up to its
failure and says so in the legend. Figures meant for a single method (2-4, the paper shows
CNL-FC) take ``method``; figures comparing two methods fall back to whatever ran.
"""

from __future__ import annotations

import numpy as np

from ..errors import ResultError
from . import _common as c
from ._common import TIME_LABEL

#: Zoom window of fig. 6 (the issue's [0, 20] s; the paper's caption says [0, 50] s).
ERROR_ZOOM = (0.0, 20.0)
#: Inset window of fig. 12 (the paper's caption: [0, 50] s).
CHI_ZOOM = (0.0, 50.0)
#: Start-up window shown beside the full horizon in figs. 5 and 9.
STARTUP = (0.0, 20.0)


def _time_axis(ax, ds, window=None):
    t = ds["time"].values
    ax.set_xlim(*(window if window is not None else (0.0, float(t[-1]) if t.size else 1.0)))


def _duration(runs) -> float:
    return max(float(ds["time"].values[-1]) for ds in runs.values())


def fig02_trajectories(results, agent: int = 1, method: str | None = None,
                       instants=None):
    """Fig. 2: trajectories of all AUVs in the plane, obstacles to scale, the formation
    outline (convex hull of the slots, through the AUVs' actual positions) at a few
    ``instants`` (s; default five evenly spaced times), start (circle) and end (square).
    ``agent`` is drawn thicker."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)
    from matplotlib.patches import Circle, Polygon

    with c.style():
        fig, axes = c.new_figure(c.PAGE_WIDTH, 3.3)
        ax = axes[0, 0]
        t = ds["time"].values
        pose = ds["pose"].values
        n = pose.shape[1]
        cmap = c.mpl().colormaps["tab10"]
        s = c.stride(t.size)
        for i in range(n):
            a = int(ds["agent"].values[i])
            col = cmap(i % 10)
            ax.plot(pose[::s, i, 0], pose[::s, i, 1], color=col, lw=1.6 if a == agent else 0.8,
                    label=f"AUV {a}")
            ax.plot(pose[0, i, 0], pose[0, i, 1], "o", color=col, ms=3.5, mfc="none")
            ax.plot(pose[-1, i, 0], pose[-1, i, 1], "s", color=col, ms=3.5)
        for x, y, r in c.obstacles(ds):
            ax.add_patch(Circle((x, y), r, fc="0.75", ec="0.2", lw=0.8, zorder=3))
            ax.add_patch(Circle((x, y), r + float(ds.attrs["safety_radius"]), fill=False,
                                ec="0.4", lw=0.5, ls=":", zorder=3))
        hull = c.hull_order(c.offsets(ds))
        if instants is None:
            instants = np.linspace(t[0], t[-1], 6)[1:-1]
        for ti in instants:
            k = int(np.argmin(np.abs(t - ti)))
            ax.add_patch(Polygon(pose[k, hull, :2], closed=True, fill=False, ec="0.3", lw=0.6,
                                 ls="--", zorder=4))
            top = pose[k, :, 1].max()
            ax.annotate(f"{t[k]:.0f} s", (pose[k, :, 0].mean(), top), textcoords="offset points",
                        xytext=(0, 3), ha="center", fontsize=6.5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("$x$ [m]")
        ax.set_ylabel("$y$ [m]")
        ax.set_title(f"{c.label(method, ds)}: AUV trajectories (o start, \u25a0 end, dashed: "
                     "formation outline)")
        ax.legend(ncol=5, loc="lower right", fontsize=6.0, handlelength=1.5)
    return fig


def _obstacle_active(ds, k: int) -> np.ndarray:
    """Per saved sample: some VSP within R_s of obstacle k's boundary (its repulsion acts)."""
    ox, oy, r = c.obstacles(ds)[k]
    q = ds["vsp_position"].values
    d = np.hypot(q[..., 0] - ox, q[..., 1] - oy) - r
    return (d <= float(ds.attrs["safety_radius"])).any(axis=1)


def _shade(ax, t, active, colour="0.85"):
    if not active.any():
        return
    a = np.concatenate([[False], active, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(a))
    for i0, i1 in zip(edges[::2], edges[1::2]):
        ax.axvspan(t[i0], t[i1 - 1], color=colour, lw=0, zorder=0)


def fig03_obstacle_distances(results, agent: int = 1, method: str | None = None):
    """Fig. 3: distance |q_i - O_k| of every AUV to every obstacle centre over time, one
    panel per obstacle, with the radius R_k (solid) and R_k + R_s (dotted); grey bands are
    the times some VSP feels that obstacle's repulsion (within R_s of its boundary)."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)
    obs = c.obstacles(ds)
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 1.45 * len(obs) + 0.5, len(obs), 1,
                                 sharex=True)
        t = ds["time"].values
        s = c.stride(t.size)
        pose = ds["pose"].values
        cmap = c.mpl().colormaps["tab10"]
        for k, (ox, oy, r) in enumerate(obs):
            ax = axes[k, 0]
            d = np.hypot(pose[:, :, 0] - ox, pose[:, :, 1] - oy)
            for i in range(d.shape[1]):
                a = int(ds["agent"].values[i])
                ax.plot(t[::s], d[::s, i], color=cmap(i % 10), lw=1.3 if a == agent else 0.7,
                        label=f"AUV {a}")
            ax.axhline(r, color=REF, lw=1.0, label="$R_k$" if k == 0 else None)
            ax.axhline(r + float(ds.attrs["safety_radius"]), color=REF, lw=0.6, ls=":")
            _shade(ax, t, _obstacle_active(ds, k))
            j = np.unravel_index(np.argmin(d), d.shape)
            ax.plot(t[j[0]], d[j], "v", color=REF, ms=3.5)
            ax.text(0.99, 0.96, f"min {d[j]:.2f} m (AUV {int(ds['agent'].values[j[1]])}, "
                    f"{t[j[0]]:.1f} s)", transform=ax.transAxes, ha="right", va="top",
                    fontsize=6.5, bbox=dict(fc="white", ec="none", alpha=0.8, pad=1.0))
            ax.set_ylim(0.0, float(d.max()) * 1.05)
            ax.set_ylabel(f"$\\|q_i - O_{k + 1}\\|$ [m]")
            _time_axis(ax, ds)
        axes[-1, 0].set_xlabel(TIME_LABEL)
        axes[0, 0].set_title(f"{c.label(method, ds)}: distance of each AUV to each obstacle")
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=6,
                   fontsize=5.5, handlelength=1.2, columnspacing=0.8)
    return fig


REF = c.REFERENCE_COLOUR


def fig04_inter_agent_distances(results, agent: int = 1, method: str | None = None):
    """Fig. 4: (top) |q_i - q_j| of every pair of AUVs; (bottom) each AUV's distance to its
    nearest neighbour, log scale, with the safety radius R_s of the potential field."""
    runs = c.as_runs(results)
    method, ds = c.main_run(runs, method)
    c.check_agent(ds, agent)
    if ds.sizes["agent"] < 2:
        raise ResultError(method, "fig. 4 needs at least two agents")
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 3.6, 2, 1, sharex=True)
        t = ds["time"].values
        s = c.stride(t.size)
        xy = ds["pose"].values[::s, :, :2]
        n = xy.shape[1]
        d = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
        iu, ju = np.triu_indices(n, 1)
        ax = axes[0, 0]
        for i, j in zip(iu, ju):
            ax.plot(t[::s], d[:, i, j], color="0.45", lw=0.4)
        r_s = float(ds.attrs["safety_radius"])
        ax.axhline(r_s, color=c.METHOD_COLOURS["CNL-FC"], lw=1.0, ls="--")
        ax.set_ylabel("$\\|q_i - q_j\\|$ [m]")
        ax.set_title(f"{c.label(method, ds)}: distances between AUVs ({len(iu)} pairs)")
        ax = axes[1, 0]
        d[:, np.arange(n), np.arange(n)] = np.inf
        nearest = d.min(axis=2)
        cmap = c.mpl().colormaps["tab10"]
        for i in range(n):
            a = int(ds["agent"].values[i])
            ax.plot(t[::s], nearest[:, i], color=cmap(i % 10), lw=1.3 if a == agent else 0.7,
                    label=f"AUV {a}")
        ax.axhline(r_s, color=c.METHOD_COLOURS["CNL-FC"], lw=1.0, ls="--", label="$R_s$")
        ax.set_yscale("log")
        ax.set_ylabel("nearest neighbour [m]")
        k = np.unravel_index(np.argmin(nearest), nearest.shape)
        ax.plot(t[::s][k[0]], nearest[k], "v", color=REF, ms=3.5)
        ax.text(0.99, 0.04, f"min {nearest[k]:.2f} m (AUVs {int(ds['agent'].values[k[1]])}, "
                f"{int(ds['agent'].values[np.argmin(d[k[0], k[1]])])}; {t[::s][k[0]]:.1f} s)",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=6.5,
                bbox=dict(fc="white", ec="none", alpha=0.8, pad=1.0))
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=6,
                   fontsize=5.5, handlelength=1.2, columnspacing=0.8)
        ax.set_xlabel(TIME_LABEL)
        for a in axes[:, 0]:
            _time_axis(a, ds)
    return fig


def _desired_heading(ds, agent):
    """psi_d shifted by whole turns to the AUV's heading branch (psi - wrapped e_psi), so a
    2 pi offset between the two continuous angles does not look like an error."""
    return ds["pose"].sel(agent=agent, axis="psi") - ds["tracking_error"].sel(agent=agent,
                                                                               axis="psi")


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


def _index_figure(runs, agent, names, title, ylabels):
    with c.style():
        fig, axes = c.new_figure(c.COLUMN_WIDTH, 3.2, 2, 1, sharex=True)
        for ax, name, ylab in zip(axes[:, 0], names, ylabels):
            for m, ds in runs.items():
                c.check_agent(ds, agent)
                tt, y = c.series(ds, name, agent=agent)
                final = f": {y[-1]:.4g} at {tt[-1]:.0f} s" if tt.size else ""
                ax.plot(tt, y, color=c.colour(m), label=c.label(m, ds) + final)
            ax.set_ylabel(ylab)
            ax.set_yscale("log")
            ax.set_xlim(0.0, _duration(runs))
        axes[0, 0].set_title(title)
        for ax in axes[:, 0]:
            ax.legend(loc="lower right", fontsize=6.0)
        axes[-1, 0].set_xlabel(TIME_LABEL)
    return fig


def fig07_tracking_index(results, agent: int = 1):
    """Fig. 7: tracking indexes J_e (IAE) = int |e_1| dt and J_e (ITAE) = int t |e_1| dt of
    the agent over time (log scale; e_1 mixes m and rad, as in the paper)."""
    runs = c.as_runs(results)
    return _index_figure(runs, agent, ("tracking_iae", "tracking_itae"),
                         f"agent {agent}: tracking performance indexes",
                         (f"$J_{{e{agent}}}$ (IAE) [m s]", f"$J_{{e{agent}}}$ (ITAE) [m s$^2$]"))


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


def fig11_learning_index(results, agent: int = 1):
    """Fig. 11: learning indexes J_f (IAE) and (ITAE) on e_f = f - W^T phi of the agent,
    CNL-FC vs NNL (log scale)."""
    runs = c.select(c.as_runs(results), ("CNL-FC", "NNL"))
    return _index_figure(runs, agent, ("learning_iae", "learning_itae"),
                         f"agent {agent}: learning performance indexes",
                         (f"$J_{{f{agent}}}$ (IAE) [m/s]", f"$J_{{f{agent}}}$ (ITAE) [m]"))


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

#: One-line captions (the paper's figure captions, adapted), used by the report.
CAPTIONS = {
    2: "Trajectories of the AUVs around the obstacles, with the formation outline at a few "
       "instants (paper Fig. 2)",
    3: "Distance of each AUV to each obstacle centre, with the radii (paper Fig. 3)",
    4: "Distances between the AUVs and each AUV's nearest neighbour, with R_s (paper Fig. 4)",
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
