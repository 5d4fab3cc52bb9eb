"""Figures 2-13 on a short real run: axes, labels with units, number of lines; the lazy
matplotlib import; single-method fallbacks."""

import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from flotilla import plotting  # noqa: E402
from flotilla.errors import MissingDependencyError, ResultError  # noqa: E402
from flotilla.plotting import _common  # noqa: E402
from flotilla.plotting.figures import FIGURES  # noqa: E402

N_AGENTS, N_PAIRS, N_OBSTACLES = 10, 45, 3


def _units(label: str) -> bool:
    return "[" in label and label.rstrip().endswith("]")


def _axes(fig):
    """The figure's grid of axes (insets are children of an axes, not listed here)."""
    return list(fig.axes)


def _check_labels(fig):
    for ax in _axes(fig):
        if ax.get_xlabel():
            assert _units(ax.get_xlabel()), ax.get_xlabel()
        assert _units(ax.get_ylabel()), ax.get_ylabel()
    # the bottom row carries the time or x label
    assert any(ax.get_xlabel() for ax in _axes(fig))


def test_every_paper_figure_has_a_function():
    assert sorted(FIGURES) == list(range(2, 14))
    assert set(plotting.CAPTIONS) == set(FIGURES)


def test_fig02_trajectories(paper_datasets):
    fig = plotting.fig02_trajectories(paper_datasets)
    (ax,) = _axes(fig)
    _check_labels(fig)
    # one trajectory, one start and one end marker per agent
    assert len(ax.lines) == 3 * N_AGENTS
    circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
    polygons = [p for p in ax.patches if type(p).__name__ == "Polygon"]
    assert len(circles) == 2 * N_OBSTACLES  # disc and R_s ring
    # one formation outline per time label; on this 20 s run the fleet moves too little for
    # four labels to fit (tests/test_figures_numbers.py checks that they never overlap)
    assert 1 <= len(polygons) == len(ax.texts) <= 4
    assert all(t.get_text().endswith(" s") for t in ax.texts)
    # obstacles to scale: the patch radius is the scenario's
    assert sorted(c.radius for c in circles)[:3] == [10.0, 15.0, 20.0]
    assert ax.get_aspect() == 1.0
    assert "CNL-FC" in ax.get_title()


def test_fig02_given_instants(paper_datasets):
    fig = plotting.fig02_trajectories(paper_datasets, instants=(5.0, 10.0, 15.0))
    (ax,) = _axes(fig)
    assert [t.get_text() for t in ax.texts] == ["5 s", "10 s", "15 s"]


def test_fig03_obstacle_distances(paper_datasets):
    fig = plotting.fig03_obstacle_distances(paper_datasets)
    axes = _axes(fig)
    assert len(axes) == N_OBSTACLES
    _check_labels(fig)
    for k, ax in enumerate(axes):
        # one line per AUV, plus R_k and R_k + R_s
        assert len(ax.lines) == N_AGENTS + 2 + 1  # + the marker of the minimum
        assert f"O_{k + 1}" in ax.get_ylabel()
        radius = [line for line in ax.lines if np.ptp(line.get_ydata()) == 0][0].get_ydata()[0]
        assert radius == (40.0, 20.0, 10.0)[k]
    # in-memory datasets carry no metrics: the minimum says it is over the saved samples
    text = axes[0].texts[0].get_text()
    assert text.startswith("min over saved samples ")
    # ... and it is that minimum, recomputed here from the saved positions of every run
    import re

    shown = float(re.search(r"min over saved samples ([0-9.]+) m", text).group(1))
    o1 = np.array([500.0, 150.0])
    want = min(float(np.linalg.norm(ds.position.values - o1, axis=-1).min())
               for ds in paper_datasets.values())
    assert abs(shown - want) <= 5e-3 * want  # shown to 3 significant digits


def test_fig04_inter_agent_distances(paper_datasets):
    fig = plotting.fig04_inter_agent_distances(paper_datasets)
    top, bottom = _axes(fig)
    _check_labels(fig)
    assert len(top.lines) == N_PAIRS + 1 + 1  # all pairs, the closest pair per sample, R_s
    assert "all 45 pairs" in top.get_title()
    assert len(bottom.lines) == N_AGENTS + 1 + 1  # nearest neighbour per AUV, R_s, marker
    assert bottom.get_yscale() == "log"
    # the closest-pair line is the lower envelope of the pair lines
    pairs = np.array([line.get_ydata() for line in top.lines[:N_PAIRS]])
    np.testing.assert_allclose(top.lines[N_PAIRS].get_ydata(), pairs.min(axis=0))


@pytest.mark.parametrize("func, extra, n_axes", [(plotting.fig05_tracking, 1, 6),
                                                 (plotting.fig06_error_funnel, 2, 9)])
def test_fig05_fig06_three_methods_full_and_zoom(paper_datasets, func, extra, n_axes):
    fig = func(paper_datasets)
    axes = _axes(fig)
    assert len(axes) == n_axes  # x, y, psi by (full, zoom[, after the zoom])
    _check_labels(fig)
    for ax in axes:
        assert len(ax.lines) == 3 + extra  # three methods + eta_d, or + the two funnel bounds
    legend = axes[0].get_legend() or fig.legends[0]
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:3] == ["CNL-FC", "CNL", "NNL"]
    colours = [line.get_color() for line in axes[0].lines[:3]]
    assert colours == [_common.METHOD_COLOURS[m] for m in ("CNL-FC", "CNL", "NNL")]
    assert axes[1].get_xlim() == (0.0, 20.0)


def test_fig06_funnel_is_the_saved_bound(paper_datasets):
    ds = paper_datasets["CNL-FC"]
    fig = plotting.fig06_error_funnel(paper_datasets)
    bound = _axes(fig)[0].lines[3]
    np.testing.assert_allclose(bound.get_ydata(), ds["funnel"].values)


@pytest.mark.parametrize("num, n_axes, n_lines", [(7, 2, 3), (8, 6, 3), (9, 6, 3), (10, 3, 4),
                                                  (11, 2, 2), (12, 6, 2), (13, 1, 2)])
def test_method_figures(paper_datasets, num, n_axes, n_lines):
    fig = FIGURES[num](paper_datasets)
    axes = _axes(fig)
    assert len(axes) == n_axes
    _check_labels(fig)
    for ax in axes:
        assert len(ax.lines) == n_lines
    methods = {10: ("CNL-FC", "NNL"), 11: ("CNL-FC", "NNL"), 12: ("CNL-FC", "CNL"),
               13: ("CNL-FC", "NNL")}.get(num, ("CNL-FC", "CNL", "NNL"))
    colours = {line.get_color() for line in axes[0].lines}
    assert colours == {_common.METHOD_COLOURS[m] for m in methods}


def test_fig12_has_the_zoom(paper_datasets):
    fig = plotting.fig12_prediction_error(paper_datasets)
    axes = _axes(fig)
    assert [ax.get_xlim() for ax in axes[1::2]] == [(0.0, 50.0)] * 3


def test_agent_parameter(paper_datasets):
    fig = plotting.fig13_weight_norm(paper_datasets, agent=4)
    ax = _axes(fig)[0]
    np.testing.assert_allclose(ax.lines[0].get_ydata(),
                               paper_datasets["CNL-FC"]["weight_norm"].sel(agent=4).values)
    assert "W_{4}" in ax.get_ylabel()
    with pytest.raises(ResultError, match="agent = 11"):
        plotting.fig13_weight_norm(paper_datasets, agent=11)


def test_single_method_figures(paper_runs):
    """Only CNL ran: every figure still draws it (figs. 10, 11, 13 fall back to CNL)."""
    result = paper_runs["CNL"]
    for num, func in FIGURES.items():
        fig = func(result)
        colours = {line.get_color() for ax in _axes(fig) for line in ax.lines}
        if num >= 5:
            assert _common.METHOD_COLOURS["CNL"] in colours, num
            assert _common.METHOD_COLOURS["CNL-FC"] not in colours, num


def test_as_runs_rejects_non_results():
    with pytest.raises(ResultError, match="not a flotilla result"):
        _common.as_runs({"x": np.zeros(3)})


def test_failed_run_is_named_in_the_legend(paper_datasets):
    ds = paper_datasets["CNL"].copy()
    ds.attrs["failure"] = ('{"kind": "left_funnel", "agent": 1, "axis": "x", "time": 12.5, '
                           '"message": "m"}')
    fig = plotting.fig13_weight_norm({"CNL-FC": paper_datasets["CNL-FC"], "CNL": ds})
    # fig 13 compares CNL-FC and NNL; CNL-FC only here, so the failed CNL run is left out
    assert [t.get_text() for t in _axes(fig)[0].get_legend().get_texts()] == ["CNL-FC"]
    fig = plotting.fig07_tracking_index({"CNL-FC": paper_datasets["CNL-FC"], "CNL": ds})
    texts = [t.get_text() for t in _axes(fig)[0].get_legend().get_texts()]
    assert texts[0].startswith("CNL-FC: ") and texts[0].endswith(" at 20 s")
    assert texts[1].startswith("CNL (failed: left_funnel at 12.5 s): ")


def test_hull_of_the_paper_triangle(paper):
    offsets = np.array(paper["formation"]["offsets"])
    assert set(_common.hull_order(offsets).tolist()) == {0, 6, 9}  # l1, l7, l10


def test_series_decimates_and_keeps_the_last_sample(paper_datasets):
    ds = paper_datasets["CNL-FC"]
    t, y = _common.series(ds, "weight_norm", max_points=50, agent=1)
    assert t.size <= 51 and t[-1] == ds["time"].values[-1]
    t, _ = _common.series(ds, "weight_norm", 5.0, 10.0, agent=1)
    assert t[0] >= 5.0 and t[-1] <= 10.0


def test_missing_matplotlib_is_a_typed_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'flotilla\[plot\]'"):
        _common.mpl()


def test_save_figures(paper_datasets, tmp_path):
    paths = plotting.save_figures(paper_datasets, tmp_path, numbers=(2, 13), formats=("png", "pdf"))
    assert [p.name for p in paths] == ["fig02.png", "fig02.pdf", "fig13.png", "fig13.pdf"]
    assert all(p.stat().st_size > 1000 for p in paths)
    assert paths[0].read_bytes()[:4] == b"\x89PNG" and paths[1].read_bytes()[:4] == b"%PDF"


def test_one_agent_scenario(paper, tmp_path):
    """A one-agent run: every figure but fig. 4 (no pairs), which says why."""
    import flotilla

    one = flotilla.parse_scenario(
        '[simulation]\nduration = 3.0\n[formation]\noffsets = [[30.0, 0.0]]\n'
        '[initial]\npose = [[200.0, 140.0, 0.0]]\n')
    ds = flotilla.simulate(one).dataset
    with pytest.raises(ResultError, match="at least two agents"):
        plotting.fig04_inter_agent_distances(ds)
    paths = plotting.save_figures(ds, tmp_path, formats=("png",))
    assert [p.stem for p in paths] == [f"fig{n:02d}" for n in range(2, 14) if n != 4]
