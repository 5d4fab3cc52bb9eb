"""Numbers written on the figures are the run's every-step metrics (metrics.json), or say that
they are over the saved samples; fig. 2's time labels never overlap; a 1000-agent fleet is
drawn without a (time, N, N) array."""

import json
import tracemalloc

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import xarray as xr  # noqa: E402

import flotilla  # noqa: E402
from flotilla import plotting  # noqa: E402
from flotilla.plotting import _common, figures  # noqa: E402


def _text(fig):
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def _brute_min_pair(xy):
    d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
    n = xy.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min()


def test_fig04_minimum_is_the_every_step_monitor(paper_runs):
    result = paper_runs["CNL-FC"]
    m = result.metrics
    fig = plotting.fig04_inter_agent_distances(result)
    a, b = m["min_inter_agent_pair"]
    want = (f"min {m['min_inter_agent_distance']:.4g} m (AUVs {a}, {b}; "
            f"{m['min_inter_agent_time']:g} s; every step)")
    assert _text(fig) == [want]
    marker = fig.axes[1].lines[-1]
    assert marker.get_xdata()[0] == m["min_inter_agent_time"]
    assert marker.get_ydata()[0] == m["min_inter_agent_distance"]


def test_fig04_without_metrics_says_saved_samples(paper_datasets):
    ds = paper_datasets["CNL-FC"]
    (text,) = _text(plotting.fig04_inter_agent_distances(ds))
    sampled = _brute_min_pair(_common.values(ds, "pose")[:, :, :2])
    assert text.startswith(f"min over saved samples {sampled:.4g} m (AUVs ")


def test_metrics_json_beside_the_file_is_used(paper_runs, tmp_path):
    result = paper_runs["CNL-FC"]
    result.save(tmp_path / "run")
    ds = flotilla.load(tmp_path / "run")
    (text,) = _text(plotting.fig04_inter_agent_distances(ds))
    assert text.endswith("every step)")
    assert f"{result.metrics['min_inter_agent_distance']:.4g} m" in text
    # another run's metrics.json (other method) is not taken for this one's
    other = dict(result.metrics, method="NNL")
    (tmp_path / "run" / "metrics.json").write_text(json.dumps(other))
    (text,) = _text(plotting.fig04_inter_agent_distances(flotilla.load(tmp_path / "run")))
    assert text.startswith("min over saved samples ")


def test_given_metrics_are_written(paper_runs, paper_datasets):
    m = dict(paper_runs["CNL-FC"].metrics, min_inter_agent_distance=1.234,
             min_inter_agent_pair=[3, 7], min_inter_agent_time=4.5)
    fig = plotting.fig04_inter_agent_distances(paper_datasets, metrics={"CNL-FC": m})
    assert _text(fig) == ["min 1.234 m (AUVs 3, 7; 4.5 s; every step)"]
    # a dict of a run of another length is refused: the figure falls back to the samples
    stale = dict(m, simulated_time=500.0)
    fig = plotting.fig04_inter_agent_distances(paper_datasets, metrics={"CNL-FC": stale})
    assert _text(fig)[0].startswith("min over saved samples ")


def test_fig03_minima_are_the_every_step_monitors(paper_runs):
    result = paper_runs["CNL-FC"]
    m = result.metrics
    texts = _text(plotting.fig03_obstacle_distances(result))
    assert texts == [f"min {d:.4g} m (AUV {a}; every step)" for d, a in
                     zip(m["min_distance_to_obstacle_centre"],
                         m["min_distance_to_obstacle_centre_agent"])]


def test_index_legends_are_the_metrics(paper_runs):
    fig = plotting.fig11_learning_index(paper_runs)
    for ax, name in zip(fig.axes, ("learning_iae", "learning_itae")):
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        for method, text in zip(("CNL-FC", "NNL"), texts):
            m = paper_runs[method].metrics
            assert text == f"{method}: {m[name][0]:.4g} at {m['simulated_time']:g} s"


def test_save_figures_hands_the_metrics_on(paper_runs, tmp_path, monkeypatch):
    seen = {}
    real = plotting.FIGURES[4]

    def spy(runs, agent=1, metrics=None):
        seen.update(metrics)
        return real(runs, agent=agent, metrics=metrics)

    monkeypatch.setitem(plotting.FIGURES, 4, spy)
    plotting.save_figures(paper_runs["CNL-FC"], tmp_path, numbers=(4,), formats=("png",))
    assert seen == {"CNL-FC": paper_runs["CNL-FC"].metrics}


# --- fig. 2: outline labels -------------------------------------------------------------


def test_outline_instants_leave_out_crowded_labels():
    t = np.arange(0.0, 101.0)
    moving = np.stack([10.0 * t, np.zeros_like(t)], axis=1)  # anchors 10 data units per s
    np.testing.assert_array_equal(figures.outline_instants(t, moving, 50.0), [20, 40, 60, 80])
    # 200 units apart, 250 needed: every other one is left out
    np.testing.assert_array_equal(figures.outline_instants(t, moving, 250.0), [20, 60])
    still = np.zeros((t.size, 2))
    np.testing.assert_array_equal(figures.outline_instants(t, still, 1.0), [20])


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("duration, labels", [(50.0, None), (500.0, ["100 s", "200 s", "300 s",
                                                                      "400 s"])])
def test_fig02_time_labels_never_overlap(paper, duration, labels):
    """On a 50 s run the fleet moves about 50 m while the axes span about 400 m: four labels
    at 10 s spacing would overlap ("30 s40 s"); the labels kept are at least the stated
    separation apart and their drawn boxes do not intersect."""
    result = flotilla.simulate(paper.with_value("simulation.duration", duration))
    fig = plotting.fig02_trajectories(result)
    ax = fig.axes[0]
    texts = ax.texts
    assert texts
    if labels is not None:
        assert [t.get_text() for t in texts] == labels
    else:
        assert len(texts) < figures.OUTLINE_LABELS  # some were left out
    sep = figures.label_separation(ax)
    assert sep > 0
    xy = np.array([t.xy for t in texts])
    for i in range(len(xy)):
        for j in range(i):
            assert np.hypot(*(xy[i] - xy[j])) >= sep
    fig.canvas.draw()
    boxes = [t.get_window_extent() for t in texts]
    for i in range(len(boxes)):
        for j in range(i):
            assert not _overlap(boxes[i], boxes[j]), (texts[i].get_text(), texts[j].get_text())


# --- a large fleet ----------------------------------------------------------------------


def _fleet(n: int = 1000, steps: int = 30) -> xr.Dataset:
    """A synthetic result of ``n`` AUVs on a 20 m lattice drifting at 1 m/s with 0.5 m
    seeded jitter, in the layout of result formats 1-2 (``pose`` with an ``axis``)."""
    rng = np.random.default_rng(0)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 20.0
    t = np.arange(steps, dtype=float)
    xy = grid[None] + np.array([1.0, 0.0]) * t[:, None, None] + rng.normal(0, 0.5, (steps, n, 2))
    pose = np.concatenate([xy, np.zeros((steps, n, 1))], axis=2)
    return xr.Dataset(
        {"pose": (("time", "agent", "axis"), pose),
         "vsp_position": (("time", "agent", "xy"), xy)},
        coords={"time": t, "agent": np.arange(1, n + 1), "axis": ["x", "y", "psi"],
                "xy": ["x", "y"]},
        attrs={"method": "CNL-FC", "safety_radius": 5.0, "failure": "",
               "obstacles": json.dumps([[900.0, 300.0, 40.0]]),
               "offsets": json.dumps(grid.tolist())})


def test_fig04_of_a_large_fleet_draws_only_the_pairs_that_matter():
    ds = _fleet()
    n, steps = ds.sizes["agent"], ds.sizes["time"]
    tracemalloc.start()
    try:
        fig = plotting.fig04_inter_agent_distances(ds)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    full = steps * n * n * 8  # one float64 (time, N, N) array: 240 MB here
    assert peak < full / 4
    top, bottom = fig.axes
    assert len(top.lines) == figures.MAX_PAIR_LINES + 2  # the pairs, the closest pair, R_s
    assert "499,500" in top.get_title()
    assert len(bottom.lines) == 4  # median, agent 1, R_s, marker (the range is a band)
    (text,) = _text(fig)
    sampled = min(_brute_min_pair(_common.values(ds, "pose")[k:k + 1, :, :2])
                  for k in range(steps))
    assert text.startswith(f"min over saved samples {sampled:.4g} m")


@pytest.mark.parametrize("num", [2, 3])
def test_figs_2_3_of_a_large_fleet_have_short_legends(num):
    fig = plotting.FIGURES[num](_fleet(400, 10))
    entries = [t.get_text() for leg in fig.legends + [ax.get_legend() for ax in fig.axes]
               if leg is not None for t in leg.get_texts()]
    assert 1 <= len(entries) <= 4
    assert "AUV 1" in entries and not any(e == "AUV 2" for e in entries)
