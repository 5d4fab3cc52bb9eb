"""report.md: the comparison table is generated from the metrics (change a metric, the table
changes), one row per number of the paper's section 6, the scenario and the figures."""

import copy

import pytest

from flotilla import report


@pytest.fixture(scope="module")
def metrics(paper_runs):
    return {m: r.metrics for m, r in paper_runs.items()}


def _row(rows, start):
    (row,) = [r for r in rows if r.quantity.startswith(start)]
    return row


def test_one_row_per_paper_number(metrics, paper_datasets):
    rows = report.comparison_rows(metrics, paper_datasets)
    # 3 min distances, windows, collisions, 2 x 3 error ranges, CNL-FC vs CNL, convergence,
    # 4 learning means, 2 orderings
    assert len(rows) == 3 + 1 + 1 + 6 + 1 + 1 + 4 + 2
    papers = [r.paper for r in rows]
    for value in ("42.46", "23.49", "13.63", "632.2", "55,210", "4.68", "666.1",
                  "[70, 170], [220, 380]", "[-0.5, 0.12]", "[-0.13, 0.09]"):
        assert any(value in p for p in papers), value
    assert all(r.ours for r in rows)


def test_table_follows_the_metrics(metrics, paper_datasets):
    base = report.comparison_rows(metrics, paper_datasets)
    changed = copy.deepcopy(metrics)
    changed["CNL-FC"]["min_distance_to_obstacle_centre"][0] = 43.25
    changed["NNL"]["learning_iae_mean"] = 1234.5
    changed["CNL"]["error_range"][0][1] = [-0.25, 0.5]
    rows = report.comparison_rows(changed, paper_datasets)
    assert _row(base, "min distance to O1").ours != "43.25"
    assert _row(rows, "min distance to O1").ours == "43.25"
    assert "differs by 0.79 m (AUV 1; above R_1 = 40 m by 3.25 m)" in _row(rows, "min distance to O1").reason
    assert _row(rows, "mean learning IAE J_f (NNL)").ours == "1234"
    assert _row(rows, "e_11 range, y [m] (CNL)").ours == "[-0.25, 0.5]"


def test_min_distance_rows_are_the_metrics(metrics, paper_datasets):
    rows = report.comparison_rows(metrics, paper_datasets)
    for k in range(3):
        ours = metrics["CNL-FC"]["min_distance_to_obstacle_centre"][k]
        assert _row(rows, f"min distance to O{k + 1}").ours == f"{ours:.2f}"


def test_a_contrary_ordering_is_said_plainly(metrics, paper_datasets):
    changed = copy.deepcopy(metrics)
    changed["CNL-FC"]["tracking_iae_mean"] = 1e6
    changed["CNL-FC"]["learning_iae_mean"] = 1e6
    rows = report.comparison_rows(changed, paper_datasets)
    assert "DISAGREES in kind" in _row(rows, "ordering of mean tracking").reason
    assert "DISAGREES in kind" in _row(rows, "ordering of mean learning").reason
    assert _row(rows, "ordering of mean tracking").ours.startswith("CNL")


def test_failed_method_rows(metrics, paper_datasets):
    changed = copy.deepcopy(metrics)
    changed["NNL"]["error_range"] = None
    changed["NNL"]["failure"] = {"kind": "left_funnel", "agent": 3, "axis": "y", "time": 7.5,
                                 "message": "agent 3 left the performance funnel"}
    rows = report.comparison_rows(changed, paper_datasets)
    row = _row(rows, "e_11 range, x [m] (NNL)")
    assert row.ours == "n/a" and "left_funnel at 7.5 s" in row.reason


def test_merge_windows():
    assert report.merge_windows([[1, 2], [5, 8], [30, 31]], gap=10) == [[1, 8], [30, 31]]
    assert report.merge_windows([]) == []


def test_render(paper, metrics, paper_datasets):
    figures = {n: f"figures/fig{n:02d}.png" for n in range(2, 14)}
    text = report.render(paper.with_value("simulation.duration", 20.0), metrics,
                         paper_datasets, figures)
    for n in range(2, 14):
        assert f"![Fig. {n}](figures/fig{n:02d}.png)" in text
    assert "7 x 7 x 3 = 147" in text and "tangential" in text
    assert "| 1 | 200.9569 | 131.5829 | -2.8841 | [30, 0] |" in text
    assert "## Comparison with the paper" in text
    text = report.render(paper, metrics, paper_datasets, None, "Figures not written: x.")
    assert "Figures not written: x." in text and "![Fig." not in text
