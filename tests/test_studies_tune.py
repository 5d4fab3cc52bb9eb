"""``flotilla tune``: the penalty rule, the files, reproducibility with ``seed``.

The tuning of the test is tiny (2 generations of 4 candidates on 2 training seeds of the
paper's fleet for 1.5 s); the documented tuning is a command (docs/studies.md)."""

import json
from pathlib import Path

import pandas as pd
import pytest

import flotilla
from flotilla.cli import main
from flotilla.studies import load_tune, tune
from flotilla.studies.tuning import objectives, run_cost

DATA = Path(__file__).parent / "data" / "studies"


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "out"
    assert main(["tune", str(DATA / "tune.toml"), "--out", str(out), "--quiet"]) == 0
    return out


def _run(status="completed", itae=1.0, t=None, energy=0.0, **extra):
    return {"status": status, "tracking_itae_mean": itae, "failure_time": t,
            "control_energy_mean": energy, **extra}


def test_a_failed_run_costs_more_than_any_completed_one():
    spec = load_tune(DATA / "tune.toml")
    T = 100.0
    good = [[run_cost(_run(itae=x), spec, T) for x in (1.0, 2.0)],
            [run_cost(_run(itae=x), spec, T) for x in (5.0, 9.0)]]
    late = [run_cost(_run(itae=0.1), spec, T), run_cost(_run("failed", itae=0.01, t=90.0), spec, T)]
    early = [run_cost(_run(itae=0.1), spec, T), run_cost(_run("failed", itae=0.01, t=1.0), spec, T)]
    objs, j_max = objectives(good + [late, early], 2, T, 1.0)
    assert j_max == 9.0
    assert max(objs[:2]) < min(objs[2:])  # any failure ranks below every failure-free one
    assert objs[2] < objs[3]  # failing later costs less than failing sooner
    assert objs[3] <= 3 * j_max * 2  # the stated bound: P (2 - t/T), P = (n + 1) J_max
    collided = run_cost(_run(itae=0.1, collisions=2, first_collision_time=30.0), spec, T)
    assert collided == (None, 30.0)  # a collision counts as a failure at its time
    assert run_cost(_run(itae=0.1, collisions=0), spec, T) == (0.1, None)


def test_energy_weight_adds_to_the_cost():
    spec = load_tune(DATA / "tune.toml")
    from dataclasses import replace

    weighted = replace(spec, energy_weight=0.5)
    assert run_cost(_run(itae=2.0, energy=10.0), weighted, 10.0) == (7.0, None)


def test_files_of_a_tuning(tuned):
    history = pd.read_csv(tuned / "history.csv")
    assert len(history) == 1 + 2 * 4
    assert list(history.columns[:4]) == ["generation", "candidate", "controller.k1",
                                         "controller.kc1"]
    start = history.iloc[0]
    assert start["generation"] == 0 and start["controller.k1"] == 5.0
    assert history["controller.k1"].between(0.5, 50.0).all()
    assert history["controller.kc1"].between(0.0, 2.0).all()
    comparison = json.loads((tuned / "comparison.json").read_text())
    assert comparison["test_seeds"] == [10, 11] and comparison["method"] == "CNL-FC"
    rows = {r["gains"]: r for r in comparison["rows"]}
    ok = history[history["failed_runs"] == 0]
    best = ok.loc[ok["objective"].idxmin()]
    assert rows["tuned"]["controller.k1"] == best["controller.k1"]
    assert rows["scenario"]["controller.k1"] == 5.0
    pair = [(a, b) for a, b in zip(comparison["per_seed"]["scenario"],
                                   comparison["per_seed"]["tuned"]) if a and b]
    assert comparison["improvement"] == pytest.approx(
        1 - sum(b for _, b in pair) / sum(a for a, _ in pair), rel=1e-12)
    scenario = flotilla.load_scenario(tuned / "tuned.toml")
    assert scenario["controller"]["k1"] == best["controller.k1"]
    assert scenario["simulation"]["duration"] == 1.5 and scenario.method == "CNL-FC"
    assert (tuned / "objective.png").stat().st_size > 5_000
    assert (tuned / "tune.toml").read_text() == (DATA / "tune.toml").read_text()
    assert pd.read_csv(tuned / "comparison.csv")["gains"].tolist() == ["scenario", "tuned"]


def test_the_same_seed_gives_the_same_tuning(tuned, tmp_path, capsys):
    again = tune(DATA / "tune.toml", tmp_path / "again", figures=False, chunk=1, threads=1)
    assert (tmp_path / "again" / "history.csv").read_text() == \
        (tuned / "history.csv").read_text()
    assert json.loads((tmp_path / "again" / "comparison.json").read_text()) == \
        json.loads((tuned / "comparison.json").read_text())
    assert again.tuned == {k: v for k, v in json.loads(
        (tuned / "comparison.json").read_text())["rows"][1].items() if k.startswith("controller")}
    assert main(["tune", str(DATA / "tune.toml"), "--out", str(tuned)]) == 2  # no overwrite
    assert "pass --force" in capsys.readouterr().err


def test_cmaes_missing_is_one_line(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "cmaes", None)
    assert main(["tune", str(DATA / "tune.toml"), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "flotilla: error: flotilla tune needs cmaes, which is not installed: "
        "pip install 'flotilla[tune]'"]
    assert not (tmp_path / "o").exists()
