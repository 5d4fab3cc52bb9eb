"""``flotilla sweep`` on this machine: the layout of study.nc, its numbers against the raw
batch (bit for bit), independence of the chunking, points of several shapes, durability
(a SIGKILL in the middle, then ``--resume``), interruption, refusals and the progress bar.

The studies are the paper's fleet for 1-1.5 s (a run is a few milliseconds), except the
kill test's, whose 8 points of 60 s take about a second on two cores.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flotilla.batch import simulate_batch
from flotilla.cli import main
from flotilla.studies import StudyError, load_study, load_study_result, resume_sweep, sweep
from flotilla.studies.runner import SCALARS, reduce_metrics

sys.path.insert(0, os.path.dirname(__file__))
from killing import child_env, cli  # noqa: E402

DATA = Path(__file__).parent / "data" / "studies"


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """The grid study run once through the command line (with its figures)."""
    out = tmp_path_factory.mktemp("grid") / "out"
    assert main(["sweep", str(DATA / "grid.toml"), "--out", str(out), "--quiet"]) == 0
    return out


def test_layout_of_a_grid_study(grid):
    ds = load_study_result(grid)
    assert ds["status"].dims == ("funnel.floor", "controller.k1", "method", "seed")
    assert ds["status"].shape == (2, 3, 2, 2)
    assert list(ds["funnel.floor"].values) == [1.0, 0.05]
    assert list(ds["controller.k1"].values) == [2.0, 5.0, 10.0]
    assert list(ds["method"].values) == ["CNL-FC", "NNL"] and list(ds["seed"].values) == [0, 1]
    for name in ("status", "failure_kind", "failure_time", "min_inter_agent_distance",
                 "min_inter_agent_time", "tracking_iae_mean", "tracking_itae_mean",
                 "learning_iae_mean", "learning_itae_mean", "funnel_margin",
                 "saturated_fraction", "control_energy_mean"):
        assert name in ds, name
    assert ds["min_inter_agent_pair"].dims[-1] == "pair_member"
    assert ds["min_distance_to_obstacle_centre"].sizes["obstacle"] == 3
    failed = ds["status"] == "failed"
    assert bool((ds["failure_kind"].where(failed, "x") != "").all())
    assert bool(np.isnan(ds["failure_time"].where(~failed)).all())
    assert ds.attrs["description"] == "test grid"
    assert ds.attrs["study"] == (DATA / "grid.toml").read_text()
    assert (grid / "study.toml").read_text() == (DATA / "grid.toml").read_text()
    assert sorted(p.name for p in (grid / "points").iterdir()) == [
        f"{p:06d}.json" for p in range(6)]
    assert (grid / "figures" / "funnel.floor--controller.k1.png").stat().st_size > 10_000


def test_summary_and_runs_tables(grid):
    ds = load_study_result(grid)
    summary = pd.read_csv(grid / "summary.csv")
    assert len(summary) == 6 * 2
    row = summary[(summary["funnel.floor"] == 0.05) & (summary["controller.k1"] == 2.0)
                  & (summary["method"] == "CNL-FC")].iloc[0]
    cell = ds.sel({"funnel.floor": 0.05, "controller.k1": 2.0, "method": "CNL-FC"})
    ok = cell["status"] == "completed"
    assert row["success_rate"] == float(ok.mean())
    assert row["n_failed"] == int((cell["status"] == "failed").sum())
    runs = pd.read_csv(grid / "runs.csv")
    assert len(runs) == 24
    assert list(runs["tracking_iae_mean"]) == list(ds["tracking_iae_mean"].values.ravel())


def test_metrics_equal_the_raw_batch_bit_for_bit(grid):
    """Every run of the study is the run that simulate_batch gives for the point's scenario,
    method and seed: every kept metric exactly equal (no tolerance)."""
    study = load_study(DATA / "grid.toml")
    ds = load_study_result(grid)
    for p in range(study.n_points):
        i, j = np.unravel_index(p, study.shape)
        for k, method in enumerate(study.methods):
            batch = simulate_batch(study.scenarios[p], seeds=list(study.seeds), method=method,
                                   record=False)
            for s, m in enumerate(batch.metrics):
                want = reduce_metrics(m)
                cell = ds.isel({"funnel.floor": i, "controller.k1": j, "method": k, "seed": s})
                assert cell["status"].item() == want["status"]
                for name in SCALARS + ("saturated_fraction", "control_energy_mean",
                                       "failure_time"):
                    got, exp = cell[name].item(), want[name]
                    assert (got == exp) or (exp is None and np.isnan(got)), (p, method, name)
                assert list(cell["min_inter_agent_pair"].values) == want["min_inter_agent_pair"]
                assert list(cell["min_distance_to_obstacle_centre"].values) == \
                    want["min_distance_to_obstacle_centre"]


def test_chunking_does_not_change_the_result(grid, tmp_path):
    """One run per task, and all runs in few tasks on one thread: the same study.nc."""
    a = sweep(DATA / "grid.toml", tmp_path / "a", chunk=1, figures=False)
    b = sweep(DATA / "grid.toml", tmp_path / "b", chunk=24, threads=1, figures=False)
    ref = load_study_result(grid)
    assert a.dataset.identical(ref) and b.dataset.identical(ref)
    assert load_study_result(tmp_path / "a").identical(ref)


def test_sampled_study(tmp_path):
    result = sweep(DATA / "sample.toml", tmp_path / "s")
    ds = load_study_result(tmp_path / "s")
    study = load_study(DATA / "sample.toml")
    assert ds["status"].dims == ("point", "method", "seed") and ds.sizes["point"] == 5
    assert list(ds["controller.k1"].values) == [r[0] for r in study.samples]
    assert ds["controller.k1"].attrs["sampled"] == "log-uniform"
    assert ds["planner.c2"].dims == ("point",)
    assert result.complete and result.runs_computed == 10
    assert (tmp_path / "s" / "figures" / "controller.k1--planner.c2.png").exists()


def test_points_of_several_shapes(tmp_path):
    """Durations and RBF grids that differ run in separate batches, each as alone."""
    result = sweep(DATA / "shapes.toml", tmp_path / "x", figures=False)
    ds = result.dataset
    assert ds["rbf.nodes"].values.tolist() == ["[7, 7, 3]", "[5, 5, 3]"]
    study = load_study(DATA / "shapes.toml")
    for p in range(4):
        i, j = np.unravel_index(p, study.shape)
        batch = simulate_batch(study.scenarios[p], seeds=[0, 1, 2], record=False)
        got = ds["tracking_itae_mean"].isel({"simulation.duration": i, "rbf.nodes": j}).values
        assert list(got.ravel()) == [m["tracking_itae_mean"] for m in batch.metrics]
    assert list(ds["simulated_time"].isel({"rbf.nodes": 0}).values.ravel()) == [0.5] * 3 + [1.0] * 3


def test_a_killed_sweep_resumes_to_the_same_result(tmp_path):
    """SIGKILL a `flotilla sweep` process once some points are written; `--resume` computes
    only the missing points and the result equals an uninterrupted sweep's."""
    ref = sweep(DATA / "kill.toml", tmp_path / "ref", figures=False)
    out = tmp_path / "killed"
    proc = subprocess.Popen(cli("sweep", DATA / "kill.toml", "--out", out, "--quiet"),
                            env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300  # a cold Numba cache compiles first (as killing.py)
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if (out / "points").is_dir() and len(list((out / "points").glob("*.json"))) >= 2:
                break
            time.sleep(0.002)
    finally:
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, err.decode()
    written = sorted(p.name for p in (out / "points").glob("*.json"))
    assert 2 <= len(written) < 8 and not (out / "study.nc").exists()
    assert main(["sweep", str(DATA / "kill.toml"), "--out", str(out)]) == 2  # points to resume
    result = resume_sweep(out, figures=False)
    assert result.complete and result.runs_computed == 2 * (8 - len(written))
    assert result.dataset.identical(ref.dataset)
    assert load_study_result(out).identical(load_study_result(tmp_path / "ref"))
    for name in ("summary.csv", "runs.csv"):
        assert (out / name).read_text() == (tmp_path / "ref" / name).read_text()
    again = resume_sweep(out, DATA / "kill.toml", figures=False)  # finished: nothing to run
    assert again.runs_computed == 0 and again.dataset.identical(ref.dataset)


def test_an_interrupted_sweep_keeps_its_points_and_resumes(tmp_path, capsys):
    calls = []
    cut = sweep(DATA / "grid.toml", tmp_path / "cut", chunk=4, threads=1, figures=False,
                stop=lambda: calls.append(1) or len(calls) > 3)
    assert cut.interrupted and 0 < cut.n_done < 6 and cut.dataset is None
    assert not (tmp_path / "cut" / "study.nc").exists()
    assert main(["sweep", "--resume", str(tmp_path / "cut"), "--quiet", "--no-figures"]) == 0
    full = sweep(DATA / "grid.toml", tmp_path / "full", figures=False)
    assert load_study_result(tmp_path / "cut").identical(full.dataset)


def test_resume_refuses_another_study(tmp_path, capsys):
    sweep(DATA / "sample.toml", tmp_path / "s", figures=False)
    other = tmp_path / "other.toml"
    other.write_text((DATA / "sample.toml").read_text().replace("seeds = [3, 7]",
                                                                "seeds = [3, 8]"))
    assert main(["sweep", "--resume", str(tmp_path / "s"), str(other), "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"flotilla: invalid study: {other}: seeds = [3, 8]: the seeds of the study "
        f"{tmp_path / 's'} was started with (resume with that study, or start a new --out)")
    tampered = tmp_path / "s" / "study.toml"
    tampered.write_text(tampered.read_text().replace("count = 5", "count = 6"))
    with pytest.raises(StudyError, match="samples"):
        resume_sweep(tmp_path / "s")
    assert main(["sweep", "--resume", str(tmp_path)]) == 2  # not a study folder
    assert "the folder of a flotilla sweep" in capsys.readouterr().err


def test_refusals_of_the_command(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s"
    assert main(["sweep", str(DATA / "sample.toml"), "--out", str(out), "--quiet",
                 "--no-figures"]) == 0
    capsys.readouterr()
    assert main(["sweep", str(DATA / "sample.toml"), "--out", str(out)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["sweep", "--resume", str(out), "--out", str(out)]) == 2
    assert main(["sweep", str(DATA / "sample.toml"), "--out", str(tmp_path / "c"),
                 "--chunk", "0"]) == 2
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    target = tmp_path / "d"
    for command in (["sweep", str(DATA / "sample.toml")], ["tune", str(DATA / "tune.toml")]):
        capsys.readouterr()
        assert main(command + ["--out", str(target), "--scheduler", "tcp://127.0.0.1:1"]) == 2
        err = capsys.readouterr().err.splitlines()
        assert err == ["flotilla: error: --scheduler = 'tcp://127.0.0.1:1': a Dask cluster needs "
                       "the distributed package, which is not installed here: pip install "
                       "'flotilla[distributed]'"]
        assert not target.exists()


def test_progress_bar_shows_points_and_time_left(tmp_path, capsys, monkeypatch):
    import flotilla.studies.sweeps as sweep_module

    monkeypatch.setattr(sweep_module, "PROGRESS_DELAY", 0.0)
    assert main(["sweep", str(DATA / "sample.toml"), "--out", str(tmp_path / "p"),
                 "--no-figures", "--chunk", "1"]) == 0
    captured = capsys.readouterr()
    assert "5/5 points" in captured.err and " left]" in captured.err
    assert captured.out.startswith("sweep: 5 points x 1 method x 2 seeds = 10 runs (10 "
                                   "computed now, on this machine)")
    head = json.loads((tmp_path / "p" / "study.json").read_text())
    assert head["format"] == "flotilla-study" and head["n_points"] == 5
