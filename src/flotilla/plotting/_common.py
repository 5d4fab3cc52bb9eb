"""Shared pieces of the plotting package: the lazy matplotlib import, the house style, the
per-method colours and the normalisation of the results a figure function accepts."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError, ResultError
from ..params import METHODS

#: One colour per method, the same in every figure (colour-blind safe Okabe-Ito hues).
METHOD_COLOURS = {"CNL-FC": "#D55E00", "CNL": "#0072B2", "NNL": "#009E73"}
#: Reference / desired signals and funnel bounds.
REFERENCE_COLOUR = "black"
#: Figure widths in inches: one journal column and a full page width (two columns).
COLUMN_WIDTH = 3.5
PAGE_WIDTH = 7.16
#: Text sizes chosen to stay readable when the figure is printed at its own width.
STYLE = {
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.framealpha": 0.85,
    "lines.linewidth": 1.0,
    "axes.grid": True,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.5,
    "savefig.dpi": 200,
    "pdf.fonttype": 42,
}
#: At most this many points per plotted series (long runs are decimated by a stride).
MAX_POINTS = 2500
#: Figs. 2-4 draw one line (and legend entry) per AUV up to this many AUVs; a larger fleet is
#: drawn as the range over its AUVs (figs. 3, 4) or as thin unlabelled paths (fig. 2), with
#: the chosen agent on top.
MAX_AGENT_LINES = 10


def mpl():
    """The matplotlib module, or :class:`MissingDependencyError` naming the ``plot`` extra."""
    try:
        import matplotlib
    except ImportError:
        raise MissingDependencyError("matplotlib", "plot", "plotting") from None
    return matplotlib


def new_figure(width: float, height: float, nrows: int = 1, ncols: int = 1, **kw):
    """(Figure, axes array) built without pyplot, so no global figure registry is touched.

    Call inside ``style()``: fonts and line widths are taken from the rcParams in effect.
    """
    mpl()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def style():
    """Context manager applying :data:`STYLE`."""
    return mpl().rc_context(STYLE)


def as_runs(results) -> dict:
    """{method: Dataset} in the paper's method order from a Dataset, a :class:`Result`, or a
    mapping of either (keys are replaced by each dataset's ``method`` attribute)."""
    single = hasattr(results, "data_vars") or hasattr(results, "dataset")  # a Dataset is a Mapping
    items = results.values() if isinstance(results, Mapping) and not single else [results]
    runs = {}
    for item in items:
        ds = getattr(item, "dataset", item)
        if not hasattr(ds, "data_vars") or not {"pose", "position"} & set(ds.data_vars):
            raise ResultError(type(item).__name__, "not a flotilla result: expected an xarray "
                              "Dataset from flotilla.load or a Result")
        method = str(ds.attrs.get("method", f"run {len(runs) + 1}"))
        if method in runs:
            raise ResultError(method, "two results for the same method; pass one per method")
        runs[method] = ds
    if not runs:
        raise ResultError("results", "no results given")
    order = {m: k for k, m in enumerate(METHODS)}
    return dict(sorted(runs.items(), key=lambda kv: order.get(kv[0], len(order))))


def run_metrics(results, runs: dict, metrics=None) -> dict:
    """{method: metrics dict or None} for ``runs`` (from :func:`as_runs`): the every-step
    monitors of each run, as in its ``metrics.json``.

    Looked for in ``metrics`` (a mapping method -> dict, or one run's dict), then in the
    :class:`~flotilla.results.Result` objects among ``results``, then in the ``metrics.json``
    beside the file the Dataset was read from. A dict that is not this run's (another
    method, fleet size or end time, or a run still going) is not used: the figure then says
    that its numbers are over the saved samples.
    """
    given = {}
    single = hasattr(results, "data_vars") or hasattr(results, "dataset")
    for item in (results.values() if isinstance(results, Mapping) and not single else [results]):
        if isinstance(getattr(item, "metrics", None), Mapping):
            given[str(item.metrics.get("method"))] = item.metrics
    if metrics is not None:
        given.update({str(metrics["method"]): metrics} if isinstance(metrics.get("method"), str)
                     else metrics)
    return {m: _this_runs(given.get(m) or _metrics_file(ds), ds) for m, ds in runs.items()}


def _metrics_file(ds) -> dict | None:
    source = ds.encoding.get("source")
    if not source:
        return None
    path = Path(source).parent / "metrics.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _this_runs(m, ds) -> dict | None:
    """``m`` if it is the final metrics of the run saved in ``ds``, else None."""
    if not isinstance(m, Mapping) or m.get("status") not in ("completed", "failed",
                                                            "interrupted"):
        return None
    t = ds["time"].values
    spacing = float(np.max(np.diff(t))) if t.size > 1 else np.inf
    same = (m.get("method") == ds.attrs.get("method")
            and m.get("n_agents") == ds.sizes["agent"]
            and t.size > 0 and -1e-9 <= m.get("simulated_time", -1.0) - t[-1] <= spacing + 1e-9)
    return m if same else None


def select(runs: dict, wanted) -> dict:
    """The runs of the methods in ``wanted`` that are present; all runs if none is."""
    chosen = {m: ds for m, ds in runs.items() if m in wanted}
    return chosen or runs


def main_run(runs: dict, method: str | None = None):
    """(method, Dataset) for single-run figures: ``method``, else CNL-FC (the paper's choice
    for figs. 2-4), else the first run."""
    if method is not None:
        if method not in runs:
            raise ResultError(method, f"no result for this method; have {', '.join(runs)}")
        return method, runs[method]
    m = "CNL-FC" if "CNL-FC" in runs else next(iter(runs))
    return m, runs[m]


def colour(method: str) -> str:
    return METHOD_COLOURS.get(method, "#555555")


def label(method: str, ds) -> str:
    """Legend label: the method, and the failure if the run ended early."""
    failure = ds.attrs.get("failure", "")
    if failure:
        f = json.loads(failure)
        return f"{method} (failed: {f['kind']} at {f['time']:.1f} s)"
    return method


def check_agent(ds, agent: int) -> None:
    agents = ds["agent"].values
    if agent not in agents:
        raise ResultError("agent", f"agent = {agent!r}: must be one of 1..{int(agents.max())}")


def stride(n: int, max_points: int = MAX_POINTS) -> int:
    return max(1, int(np.ceil(n / max_points)))


def variable(ds, name: str):
    """Variable ``name`` of a result as a DataArray; the three-component ones (``pose`` =
    [x, y, psi], ``velocity``, ``tracking_error``, ``control``, ...: dimension ``axis`` last)
    whether the file stores them whole (result formats 1-2) or split into a two-component
    and a heading part (format 3; :func:`flotilla.dataset.stacked` joins them)."""
    if name in ds.data_vars:
        return ds[name]
    from .. import dataset

    if name not in getattr(dataset, "COMBINED", {}):
        raise ResultError(name, "no such variable in this result; have "
                          + ", ".join(map(str, ds.data_vars)))
    return dataset.stacked(ds, name)


def values(ds, name: str) -> np.ndarray:
    """:func:`variable` as a NumPy array."""
    return variable(ds, name).values


def series(ds, name: str, t0: float | None = None, t1: float | None = None,
           max_points: int = MAX_POINTS, **sel):
    """(t, values) of variable ``name`` restricted to [t0, t1] and ``sel``, decimated."""
    if "agent" in sel:  # one agent first, so a split variable is joined for it alone
        ds = ds.sel(agent=sel.pop("agent"))
    da = variable(ds, name)
    if sel:
        da = da.sel(**sel)
    t = ds["time"].values
    mask = np.ones(t.size, bool)
    if t0 is not None:
        mask &= t >= t0
    if t1 is not None:
        mask &= t <= t1
    idx = np.flatnonzero(mask)
    if idx.size:
        keep = idx[::stride(idx.size, max_points)]
        if keep[-1] != idx[-1]:
            keep = np.append(keep, idx[-1])  # keep the last sample (a failure's last state)
        idx = keep
    return t[idx], da.values[idx]


def obstacles(ds) -> np.ndarray:
    """(K, 3) rows [x, y, R] from the dataset attributes."""
    return np.array(json.loads(ds.attrs["obstacles"]), float).reshape(-1, 3)


def offsets(ds) -> np.ndarray:
    return np.array(json.loads(ds.attrs["offsets"]), float).reshape(-1, 2)


def hull_order(points: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D ``points``, counter-clockwise (Andrew's monotone
    chain); collinear points on an edge are left out."""
    idx = sorted(range(len(points)), key=lambda k: (points[k, 0], points[k, 1]))
    if len(idx) < 3:
        return np.array(idx)

    def cross(o, a, b):
        return ((points[a, 0] - points[o, 0]) * (points[b, 1] - points[o, 1])
                - (points[a, 1] - points[o, 1]) * (points[b, 0] - points[o, 0]))

    lower, upper = [], []
    for k in idx:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], k) <= 0:
            lower.pop()
        lower.append(k)
    for k in reversed(idx):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], k) <= 0:
            upper.pop()
        upper.append(k)
    return np.array(lower[:-1] + upper[:-1])


TIME_LABEL = "time $t$ [s]"
AXIS_SYMBOLS = {"x": "x", "y": "y", "psi": r"\psi"}
AXIS_UNITS = {"x": "m", "y": "m", "psi": "rad"}
BODY_SYMBOLS = ("u", "v", "r")
BODY_UNITS = ("m/s", "m/s", "rad/s")
