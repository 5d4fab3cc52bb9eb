"""report.md: the comparison table is generated from the metrics (change a metric, the table
changes), one row per number of the paper's section 6, each judged by the stated criterion of
its kind (crafted metrics on both sides of each tolerance), the scenario and the figures."""

import copy

import pytest

import flotilla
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
    assert ("+0.79 m = +1.9 % of the paper's value (criterion: within 5 %); AUV 1, every step; "
            "above R_1 = 40 m by 3.25 m") in _row(rows, "min distance to O1").reason
    assert _row(rows, "min distance to O1").agreement == "agrees"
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


def test_cited_reading_sections_exist():
    """The report cites the project's docs/reading.md by section title: each must exist."""
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "reading.md").read_text()
    headings = {line.lstrip("#").strip().split(" ", 1)[1] for line in text.splitlines()
                if line.startswith("## ")}
    for title in report.READING.values():
        assert any(h == title or h.startswith(title + " (") for h in headings), title


def test_render_names_no_machine_path(paper, metrics, paper_datasets, tmp_path):
    text = report.render(paper, metrics, paper_datasets, base=tmp_path)
    assert "../shared" not in text and "READING.md" not in text
    assert "docs/reading.md" in text
    assert "Scenario `paper` (bundled scenario `paper`)" in text
    assert str(paper.source) not in text and ".venv" not in text and "site-packages" not in text
    # a scenario file of the user's is named relative to the report's folder
    own = tmp_path / "mine.toml"
    own.write_text(paper.text)
    mine = flotilla.load_scenario(own)
    assert report.scenario_origin(mine, base=tmp_path / "out") == "../mine.toml"


def test_render_states_the_criteria(paper, metrics, paper_datasets):
    text = report.render(paper, metrics, paper_datasets)
    for kind, rule, _ in report.CRITERIA:
        assert f"- **{kind}**: {rule}" in text
    rows = report.comparison_rows(metrics, paper_datasets)
    off = sum(r.agreement == "DISAGREES" for r in rows)
    assert f"{len(rows) - off} of {len(rows)} rows agree, {off} DISAGREE." in text
    assert "| quantity | paper | ours | agreement | measured reason |" in text


# --- criteria of agreement on crafted metrics -------------------------------------------

N = 10


def _crafted() -> dict:
    """Metrics of three runs whose every number meets the paper's within its criterion."""
    def one(method, ranges, iae, learning):
        return {
            "method": method, "status": "completed", "failure": None, "simulated_time": 500.0,
            "transient": 10.0, "settle_band": 0.05, "settling_time": [3.0] * N,
            "min_distance_to_obstacle_centre": list(report.PAPER_MIN_DISTANCE),
            "min_distance_to_obstacle_centre_agent": [1, 4, 10],
            "obstacle_windows": [list(w) for w in report.PAPER_WINDOWS],
            "min_inter_agent_distance": 6.0, "min_inter_agent_pair": [2, 5],
            "min_inter_agent_time": 13.71,
            "error_range": [[list(r) for r in ranges] for _ in range(N)],
            "tracking_iae_mean": iae, "learning_iae_mean": learning[0],
            "learning_itae_mean": learning[1], "rbf_grid_exit_time": [0.0] * N,
        }
    p = report.PAPER_ERROR_RANGE
    small = [(0.5 * lo, 0.5 * hi) for lo, hi in p["CNL"]]
    return {"CNL-FC": one("CNL-FC", small, 1.0, report.PAPER_LEARNING["CNL-FC"]),
            "CNL": one("CNL", p["CNL"], 2.0, (100.0, 1000.0)),
            "NNL": one("NNL", p["NNL"], 3.0, report.PAPER_LEARNING["NNL"])}


def _agreement(metrics, start):
    return _row(report.comparison_rows(metrics, {}), start).agreement


def test_two_hull_radii_apart_agrees():
    """Results without ``collisions`` (written before the check existed) are judged by the
    minimum distance against two default hull radii (2 x 1.6 m)."""
    metrics = _crafted()
    metrics["CNL-FC"].pop("collisions", None)
    metrics["CNL-FC"]["min_inter_agent_distance"] = 3.21
    assert _agreement(metrics, "min distance between AUVs") == "agrees"
    metrics["CNL-FC"]["min_inter_agent_distance"] = 3.19
    assert _agreement(metrics, "min distance between AUVs") == "DISAGREES"


def test_recorded_collisions_disagree_with_never_collide():
    metrics = _crafted()
    metrics["CNL-FC"]["hull_radius"] = [1.6] * N
    metrics["CNL-FC"]["collisions"] = []
    assert _agreement(metrics, "min distance between AUVs") == "agrees"
    metrics["CNL-FC"]["collisions"] = [{"agents": [2, 5], "time": 12.9, "distance": 0.35,
                                        "least_distance_time": 13.7, "end_time": 14.9}]
    assert _agreement(metrics, "min distance between AUVs") == "DISAGREES"


def test_numbers_at_the_paper_values_all_agree():
    rows = report.comparison_rows(_crafted(), {})
    assert len(rows) == 19
    assert [r.quantity for r in rows if r.agreement != "agrees"] == []


@pytest.mark.parametrize("key, value, start", [
    ("learning_iae_mean", 37.91, "mean learning IAE J_f (CNL-FC)"),  # 8.1 x the paper's
    ("learning_itae_mean", 4235.0, "mean learning ITAE J_f (CNL-FC)"),  # 6.4 x
    ("learning_iae_mean", 37.91, "ordering of mean learning"),  # ratio 16.7, the paper's 135
    ("settling_time", [312.8] * N, "CNL-FC e_11 convergence"),  # the issue's 1.2 / 312.8
    ("settling_time", [None] * N, "CNL-FC e_11 convergence"),  # never held
    ("min_inter_agent_distance", 0.0, "min distance between AUVs"),
    ("min_inter_agent_distance", 0.35, "min distance between AUVs"),  # the bundled run's
    ("min_inter_agent_distance", 1.99, "min distance between AUVs"),  # hulls of 1 m touch
    ("tracking_iae_mean", 2.5, "ordering of mean tracking"),  # CNL < CNL-FC
    ("obstacle_windows", [[87.0, 149.0], [225.0, 357.0]], "avoidance windows"),
    ("obstacle_windows", [[70.0, 170.0]], "avoidance windows"),  # one window, the paper two
])
def test_numbers_outside_their_criterion_disagree(key, value, start):
    metrics = _crafted()
    metrics["CNL-FC"][key] = value
    assert _agreement(metrics, start) == "DISAGREES"


def test_the_issues_learning_row_gives_the_measured_ratio():
    metrics = _crafted()
    metrics["CNL-FC"]["learning_iae_mean"] = 37.91
    row = _row(report.comparison_rows(metrics, {}), "mean learning IAE J_f (CNL-FC)")
    assert row.ours == "37.91" and "ours / paper = 8.1 (criterion: between 0.5 and 2)" in row.reason


@pytest.mark.parametrize("factor, verdict", [(1.99, "agrees"), (2.01, "DISAGREES"),
                                             (0.51, "agrees"), (0.49, "DISAGREES")])
def test_index_criterion_edges(factor, verdict):
    metrics = _crafted()
    metrics["NNL"]["learning_itae_mean"] = factor * report.PAPER_LEARNING["NNL"][1]
    assert _agreement(metrics, "mean learning ITAE J_f (NNL)") == verdict


@pytest.mark.parametrize("k", range(3))
@pytest.mark.parametrize("rel, verdict", [(-0.049, "agrees"), (-0.051, "DISAGREES"),
                                          (0.049, "agrees"), (0.051, "DISAGREES")])
def test_distance_criterion_edges(k, rel, verdict):
    metrics = _crafted()
    metrics["CNL-FC"]["min_distance_to_obstacle_centre"][k] *= 1.0 + rel
    assert _agreement(metrics, f"min distance to O{k + 1}") == verdict


@pytest.mark.parametrize("shift, verdict", [(9.9, "agrees"), (10.1, "DISAGREES")])
def test_window_criterion_edges(shift, verdict):
    metrics = _crafted()
    metrics["CNL-FC"]["obstacle_windows"][1][1] += shift
    assert _agreement(metrics, "avoidance windows") == verdict


@pytest.mark.parametrize("settle, verdict", [(4.99, "agrees"), (5.01, "DISAGREES")])
def test_convergence_criterion_edges(settle, verdict):
    metrics = _crafted()
    metrics["CNL-FC"]["settling_time"][0] = settle
    assert _agreement(metrics, "CNL-FC e_11 convergence") == verdict


@pytest.mark.parametrize("frac, verdict", [(0.24, "agrees"), (0.26, "DISAGREES"),
                                           (-0.26, "DISAGREES")])
def test_range_criterion_edges(frac, verdict):
    metrics = _crafted()
    lo, hi = report.PAPER_ERROR_RANGE["CNL"][1]
    metrics["CNL"]["error_range"][0][1] = [lo, hi + frac * (hi - lo)]
    assert _agreement(metrics, "e_11 range, y [m] (CNL)") == verdict


def test_larger_cnl_fc_error_on_one_axis_disagrees():
    metrics = _crafted()
    metrics["CNL-FC"]["error_range"][0][2] = [-1.0, 1.0]
    row = _row(report.comparison_rows(metrics, {}), "max |e_11| after transient")
    assert row.agreement == "DISAGREES" and "not smaller on psi" in row.reason


def test_real_run_rows_follow_the_criteria(metrics, paper_datasets):
    """On the 20 s runs, each learning row and the convergence row say what the criterion,
    computed here from the metrics, says."""
    rows = report.comparison_rows(metrics, paper_datasets)
    for method, (iae, itae) in report.PAPER_LEARNING.items():
        for name, paper in (("IAE", iae), ("ITAE", itae)):
            ratio = metrics[method][f"learning_{name.lower()}_mean"] / paper
            want = "agrees" if 0.5 <= ratio <= 2.0 else "DISAGREES"
            assert _row(rows, f"mean learning {name} J_f ({method})").agreement == want
    settle = metrics["CNL-FC"]["settling_time"][0]
    want = "agrees" if settle is not None and settle <= 5.0 else "DISAGREES"
    assert _row(rows, "CNL-FC e_11 convergence").agreement == want
    assert {r.agreement for r in rows} <= {"agrees", "DISAGREES", "n/a", "not run"}
