"""The figures of a study: success rate and mean tracking IAE per method over the swept keys.

For every pair of swept keys one figure, ``figures/A--B.png``: two rows (success rate; mean
``tracking_iae_mean`` of the completed runs) and one column per method; a heatmap when both
keys are ``[vary]`` keys (a grid), a scatter of the points coloured by the value otherwise
(sampled keys). Values are taken over the seeds, then averaged over the other swept keys.
With one swept key, ``figures/A.png`` plots both against it, one line (or one set of
points) per method; with none, ``figures/methods.png`` compares the methods. Also the
tuning's figure of the objective over the generations (:func:`tune_figure`).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

LABELS = {"success_rate": "success rate", "iae": "mean tracking IAE (completed runs)"}


def _frame(ds):
    """One row per point and method: the swept values, method, success_rate, iae."""
    import pandas as pd

    from .tables import success

    ok = success(ds)
    rate = ok.mean("seed")
    iae = ds["tracking_iae_mean"].where(ds["status"] == "completed").mean("seed")
    frame = pd.DataFrame({"success_rate": rate.to_series(), "iae": iae.to_series()})
    frame = frame.reset_index()
    if "point" in ds.dims:
        for key in _sampled(ds):
            frame[key] = ds[key].values[frame["point"].to_numpy()]
    return frame


def _sampled(ds) -> list[str]:
    return [c for c in ds.coords if ds[c].dims == ("point",) and c != "point"]


def swept(ds) -> tuple[list[str], list[str]]:
    """(grid keys, sampled keys) of a study's Dataset."""
    grid = [d for d in ds["status"].dims if d not in ("method", "seed", "point")]
    return grid, _sampled(ds)


def study_figures(ds, out: Path) -> list[Path]:
    """Write the study's figures into ``out``; the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    frame = _frame(ds)
    grid, sampled = swept(ds)
    keys = grid + sampled
    methods = [str(m) for m in ds["method"].values]
    written = []
    if not keys:
        jobs = [("methods", None, None)]
    elif len(keys) == 1:
        jobs = [(keys[0], keys[0], None)]
    else:
        jobs = [(f"{a}--{b}", a, b) for a, b in itertools.combinations(keys, 2)]
    for name, a, b in jobs:
        fig = _figure(plt, frame, methods, a, b, grid, ds)
        path = out / f"{name}.png"
        from ..files import atomic_write

        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
        plt.close(fig)
        written.append(path)
    return written


def _figure(plt, frame, methods, a, b, grid, ds):
    fig, axes = plt.subplots(2, len(methods), figsize=(3.6 * len(methods) + 1, 6.4),
                             squeeze=False, constrained_layout=True)
    for j, method in enumerate(methods):
        rows = frame[frame["method"] == method]
        for i, what in enumerate(("success_rate", "iae")):
            ax = axes[i, j]
            if a is None:
                _methods_bar(ax, frame, methods, what)
            elif b is None:
                _line(ax, rows, a, what, a in grid, ds)
            else:
                _pair(fig, ax, rows, a, b, what, a in grid and b in grid, ds)
            ax.set_title(f"{method}: {LABELS[what]}", fontsize=9)
    return fig


def _methods_bar(ax, frame, methods, what):
    means = [frame[frame["method"] == m][what].mean() for m in methods]
    ax.bar(methods, means, color="tab:blue")
    ax.set_ylabel(LABELS[what])


def _line(ax, rows, a, what, is_grid, ds):
    agg = rows.groupby(a, sort=False)[what].mean()
    if is_grid:
        ticks = list(ds[a].values)
        ax.plot(range(len(ticks)), [agg.get(t, np.nan) for t in ticks], "o-")
        ax.set_xticks(range(len(ticks)), [_tick(t) for t in ticks], fontsize=8)
    else:
        ax.plot(agg.index, agg.values, "o", ms=4)
        _log_axes(ax, ds, a, None, list(agg.index), None)
    ax.set_xlabel(a)
    ax.set_ylabel(LABELS[what])
    if what == "success_rate":
        ax.set_ylim(-0.05, 1.05)


def _pair(fig, ax, rows, a, b, what, is_grid, ds):
    agg = rows.groupby([a, b], sort=False)[what].mean()
    vmin, vmax = (0.0, 1.0) if what == "success_rate" else (None, None)
    if is_grid:
        xs, ys = list(ds[a].values), list(ds[b].values)
        img = np.array([[agg.get((x, y), np.nan) for x in xs] for y in ys], dtype=float)
        im = ax.imshow(img, origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis")
        if img.size <= 64:  # small grids: the values written in
            for (r, c), v in np.ndenumerate(img):
                if np.isfinite(v):
                    ax.text(c, r, f"{v:.2g}", ha="center", va="center", fontsize=7,
                            color="white" if v < np.nanmean(img) else "black")
        ax.set_xticks(range(len(xs)), [_tick(x) for x in xs], fontsize=8)
        ax.set_yticks(range(len(ys)), [_tick(y) for y in ys], fontsize=8)
    else:
        x = [k[0] for k in agg.index]
        y = [k[1] for k in agg.index]
        values = np.asarray(agg.values, float)
        im = ax.scatter(x, y, c=values, vmin=vmin, vmax=vmax, cmap="viridis", s=28,
                        plotnonfinite=True)  # a point without a value is drawn grey
        _log_axes(ax, ds, a, b, x, y)
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    fig.colorbar(im, ax=ax, shrink=0.85)


def _log_axes(ax, ds, a, b, x, y) -> None:
    """Log scales for the keys sampled in log space (``x``, ``y``: their values; the limits
    are set from them, so that points without a value do not leave the axis empty)."""
    for key, values, set_lim, set_scale in ((a, x, ax.set_xlim, ax.set_xscale),
                                            (b, y, ax.set_ylim, ax.set_yscale)):
        if key is not None and ds[key].attrs.get("sampled") == "log-uniform" and values:
            lo, hi = min(values), max(values)
            set_lim(lo / 1.2, hi * 1.2)
            set_scale("log")


def _tick(v) -> str:
    return f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v)


def tune_figure(history, out: Path, objective: str) -> Path:
    """The objective of every candidate over the generations (failure-free candidates; the
    best so far as a line) and the fraction of training runs that failed, into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..files import atomic_write

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True, constrained_layout=True)
    ok = history[history["failed_runs"] == 0]
    ax.plot(ok["generation"], ok["objective"], "o", ms=3, alpha=0.6, label="candidates")
    best = ok.groupby("generation")["objective"].min().cummin()
    ax.plot(best.index, best.values, "-", color="tab:red", label="best so far")
    ax.set_ylabel(f"mean {objective}\n(training seeds)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    frac = history.groupby("generation").apply(
        lambda g: g["failed_runs"].sum() / g["runs"].sum(), include_groups=False)
    bx.bar(frac.index, frac.values, color="tab:gray")
    bx.set_ylim(0.0, max(0.05, 1.1 * float(frac.max())))
    bx.set_ylabel("failed or colliding runs")
    bx.set_xlabel("generation (0: the scenario's gains)")
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return out
