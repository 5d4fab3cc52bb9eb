"""The batch API (flotilla.simulate_batch) against single runs, failure isolation, threads,
and ``flotilla run --seeds``.

A scenario of a batch runs through the same compiled chunk function as a single run, with
its own Params views, so the batch must reproduce single runs *bit for bit* (no tolerance):
every saved sample and every metric but the wall time.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import xarray as xr

import flotilla
from flotilla.batch import parse_seeds, set_threads, simulate_batch, with_seed
from flotilla.cli import main
from flotilla.dataset import stacked
from flotilla.errors import ArgumentError, ScenarioError


#: m(t) = 4 exp(-5 t) + 0.05 starts wide enough for any heading error (< pi < m(0) = 4.05)
#: and closes within a second, so the AUV, at rest while its VSP moves, leaves it.
TIGHT_FUNNEL = {"funnel.amplitude": 4.0, "funnel.decay": 5.0, "funnel.floor": 0.05}


def _tight(s):
    for k, v in TIGHT_FUNNEL.items():
        s = s.with_value(k, v)
    return s


@pytest.fixture(scope="module")
def one_second(paper):
    return paper.with_value("simulation.duration", 1.0)


@pytest.fixture(scope="module")
def mixed(one_second):
    """Four scenarios of one shape: seeds 0 and 2, seed 1 under NNL, and one that fails."""
    return [with_seed(one_second, 0), with_seed(one_second, 1).with_method("NNL"),
            _tight(one_second), with_seed(one_second, 2)]


@pytest.fixture(scope="module")
def mixed_batch(mixed):
    return simulate_batch(mixed, chunk_steps=37)  # chunk boundaries off the save grid


def test_batch_equals_single_runs_bit_for_bit(mixed, mixed_batch):
    ds_b = mixed_batch.dataset
    assert ds_b.sizes["scenario"] == 4
    statuses = []
    for b, sc in enumerate(mixed):
        single = flotilla.simulate(sc)
        statuses.append(single.status)
        ds = single.dataset
        on_grid = np.isin(ds.time.values, ds_b.time.values)
        k = int(on_grid.sum())
        # A failed single run appends its last good state off the save grid; nothing else.
        assert on_grid.all() or (single.failure is not None and not on_grid[-1]
                                 and on_grid[:-1].all())
        assert int(ds_b.saved_samples[b]) == k
        np.testing.assert_array_equal(ds.time.values[on_grid], ds_b.time.values[:k])
        for name in ds.data_vars:
            np.testing.assert_array_equal(ds[name].values[on_grid], ds_b[name].values[b, :k],
                                          err_msg=f"scenario {b}, {name}")
            assert np.all(np.isnan(ds_b[name].values[b, k:])), (b, name)
        mb = mixed_batch.metrics[b]
        for key, value in single.metrics.items():
            if key in ("wall_time_s", "compile_time_s", "saved_samples"):
                continue
            assert mb[key] == value, (b, key)
        assert mb["saved_samples"] == k
        assert ds_b.status.values[b] == single.status
        # the same scenario handed back as a single-run Result
        one = mixed_batch.result(b)
        xr.testing.assert_identical(one.dataset, ds.isel(time=np.flatnonzero(on_grid)))
        assert one.failure == single.failure
        assert ds_b.method.values[b] == sc.method
    assert statuses == ["completed", "completed", "failed", "completed"]
    assert mixed_batch.failures[2].kind == "left_funnel"
    assert ds_b.failure_kind.values.tolist() == ["", "", "left_funnel", ""]
    assert mixed_batch.n_failed == 1


def test_batch_result_labels(mixed_batch, one_second):
    ds = mixed_batch.dataset
    # seeds 0, 1, 2 drawn; the tight scenario keeps the file's poses (-1)
    assert ds.seed.values.tolist() == [0, 1, -1, 2]
    assert mixed_batch.seeds == [0, 1, -1, 2]
    assert ds.position.dims == ("scenario", "time", "agent", "xy")
    assert ds.heading.dims == ("scenario", "time", "agent")
    np.testing.assert_array_equal(stacked_initial(ds)[2],
                                  np.array(one_second["initial"]["pose"]))
    np.testing.assert_array_equal(stacked(ds, "pose").values[:, 0], stacked_initial(ds))
    table = mixed_batch.table
    assert list(table.index) == [0, 1, 2, 3]
    assert table.loc[2, "failure_kind"] == "left_funnel"
    assert table.loc[1, "method"] == "NNL"
    assert table.loc[0, "min_inter_agent_distance"] == \
        mixed_batch.metrics[0]["min_inter_agent_distance"]


def test_seeded_draw_reproduces_the_bundled_paper_poses(paper):
    # paper.toml documents its poses as random_initial_poses(..., seed=0, spread=40, ...)
    # rounded to 1e-4.
    drawn = with_seed(paper, 0).initial()["pose"]
    np.testing.assert_allclose(drawn, np.array(paper["initial"]["pose"]), rtol=0, atol=5e-5)
    assert not np.allclose(with_seed(paper, 1).initial()["pose"], drawn)


def test_metrics_only_and_save_interval(mixed, mixed_batch):
    pick = [mixed[0], mixed[2]]
    lean = simulate_batch(pick, record=False)
    thin = simulate_batch(pick, save_interval=0.5)
    assert "position" not in lean.dataset and lean.dataset.sizes["time"] == 0
    with pytest.raises(ArgumentError, match="record"):
        lean.result(0)
    assert stacked_initial(lean.dataset).shape == (2, 10, 3)
    np.testing.assert_array_equal(thin.dataset.time.values, [0.0, 0.5, 1.0])
    for m_lean, m_thin, m_full in zip(lean.metrics, thin.metrics,
                                      [mixed_batch.metrics[0], mixed_batch.metrics[2]]):
        for key in m_full:
            if key not in ("wall_time_s", "compile_time_s", "saved_samples"):
                assert m_lean[key] == m_full[key] and m_thin[key] == m_full[key], key
        assert m_lean["saved_samples"] == 0
    np.testing.assert_array_equal(stacked(thin.dataset, "pose").values[0, 1],
                                  stacked(mixed_batch.dataset, "pose").sel(time=0.5).values[0])


def test_batch_of_seeds_from_one_scenario(one_second):
    br = simulate_batch(one_second.with_value("simulation.duration", 0.2), seeds=[3, 7],
                        method="CNL")
    assert br.seeds == [3, 7]
    assert set(br.dataset.method.values) == {"CNL"}
    assert all(m["seed"] == s for m, s in zip(br.metrics, [3, 7]))


def test_batch_refuses_mixed_shapes(one_second):
    small = flotilla.fleet_scenario(4, duration=1.0)
    with pytest.raises(ScenarioError, match="formation.offsets"):
        simulate_batch([one_second, small.with_value("simulation.save_interval", 0.1)])
    with pytest.raises(ScenarioError, match="simulation.dt"):
        simulate_batch([one_second, one_second.with_value("simulation.dt", 0.02)])
    with pytest.raises(ScenarioError, match="simulation.duration"):
        simulate_batch([one_second, one_second.with_value("simulation.duration", 2.0)])
    with pytest.raises(ArgumentError, match="seeds"):
        simulate_batch(one_second)
    with pytest.raises(ArgumentError, match="one seed per scenario"):
        simulate_batch([one_second, one_second], seeds=[1])
    with pytest.raises(ArgumentError, match="save_interval"):
        simulate_batch([one_second], save_interval=-1.0)


def test_parse_seeds():
    assert parse_seeds("0:4") == [0, 1, 2, 3]
    assert parse_seeds("2:11:4") == [2, 6, 10]
    assert parse_seeds("1,5,9") == [1, 5, 9]
    assert parse_seeds("7") == [7]
    for bad in ("4:2", "a:b", "-1:3", "1,1", "0:4:0", "1:2:3:4", ""):
        with pytest.raises(ArgumentError, match="--seeds"):
            parse_seeds(bad)


def test_thread_count_is_validated():
    import numba

    for bad in (0, numba.config.NUMBA_NUM_THREADS + 1, 1.5, True):
        with pytest.raises(ArgumentError, match="NUMBA_NUM_THREADS"):
            set_threads(bad)
    assert set_threads(None) == numba.get_num_threads()


THREADS_SCRIPT = textwrap.dedent("""
    import json, numpy as np, flotilla
    from flotilla.batch import simulate_batch
    base = flotilla.load_scenario("paper").with_value("simulation.duration", 0.5)
    one = simulate_batch(base, seeds=range(5), threads=1, chunk_steps=20)
    two = simulate_batch(base, seeds=range(5), threads=2, chunk_steps=20)
    same = all(np.array_equal(one.dataset[v].values, two.dataset[v].values, equal_nan=True)
               for v in one.dataset.data_vars if one.dataset[v].dtype.kind == "f")
    strip = lambda ms: [{k: v for k, v in m.items() if k not in ("wall_time_s", "compile_time_s")}
                        for m in ms]
    print(json.dumps({"threads": [one.info["threads"], two.info["threads"]], "same": same,
                      "metrics_same": strip(one.metrics) == strip(two.metrics)}))
""")


def test_one_and_two_threads_give_identical_batches():
    from killing import child_env

    env = child_env(NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", THREADS_SCRIPT], capture_output=True, text=True,
                          env=env, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {"threads": [1, 2], "same": True, "metrics_same": True}


def test_cli_run_seeds_writes_one_labelled_result(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = main(["run", "paper", "--seeds", "0:3", "--duration", "0.3", "--out", str(out),
               "--threads", "1", "--quiet"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.csv", "metrics.json", "result.nc"]
    data = json.loads((out / "metrics.json").read_text())
    assert data["format"] == "flotilla-batch"
    assert data["n_scenarios"] == 3 and data["seeds"] == [0, 1, 2]
    assert data["completed"] == 3 and data["failed"] == 0 and data["threads"] == 1
    assert [m["seed"] for m in data["scenarios"]] == [0, 1, 2]
    assert set(flotilla.simulate(flotilla.load_scenario("paper")
                                 .with_value("simulation.duration", 0.01)).metrics) \
        <= set(data["scenarios"][0])
    csv = (out / "metrics.csv").read_text().splitlines()
    assert csv[0].startswith("scenario,seed,status,")
    assert len(csv) == 4
    ds = flotilla.load(out)
    assert ds.sizes["scenario"] == 3 and ds.seed.values.tolist() == [0, 1, 2]
    assert ds.position.dims == ("scenario", "time", "agent", "xy")
    assert ds.attrs["title"].startswith("flotilla batch")


def test_cli_run_seeds_metrics_only_and_failures(tmp_path, capsys):
    toml = tmp_path / "tight.toml"
    paper_text = flotilla.load_scenario("paper").text
    toml.write_text(paper_text + "\n[funnel]\namplitude = 4.0\ndecay = 5.0\nfloor = 0.05\n")
    out = tmp_path / "tight"
    rc = main(["run", str(toml), "--seeds", "1,4", "--duration", "2", "--out", str(out),
               "--metrics-only", "--quiet"])
    assert rc == 3
    assert "2 of 2 runs failed (left_funnel 2)" in capsys.readouterr().err
    data = json.loads((out / "metrics.json").read_text())
    assert data["failed"] == 2 and data["failure_kinds"] == {"left_funnel": 2}
    assert data["record"] is False
    assert "position" not in flotilla.load(out)


def test_cli_rejects_bad_batch_arguments(tmp_path, capsys):
    assert main(["run", "paper", "--seeds", "3:1", "--out", str(tmp_path)]) == 2
    assert "--seeds = '3:1'" in capsys.readouterr().err
    assert main(["run", "paper", "--seeds", "0:2", "--threads", "0",
                 "--out", str(tmp_path)]) == 2
    assert "threads = 0" in capsys.readouterr().err
    assert main(["run", "paper", "--metrics-only", "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())


def test_stop_ends_the_batch_at_a_chunk_boundary_with_status_interrupted(one_second):
    calls = []

    def stop():  # asked before every chunk: let two chunks run, then stop
        calls.append(1)
        return len(calls) > 2

    scs = [with_seed(one_second, 0), with_seed(one_second, 1)]
    batch = simulate_batch(scs, chunk_steps=20, stop=stop)
    assert [m["status"] for m in batch.metrics] == ["interrupted", "interrupted"]
    assert [m["simulated_time"] for m in batch.metrics] == pytest.approx([0.4, 0.4])
    full = simulate_batch(scs, chunk_steps=20)
    assert [m["status"] for m in full.metrics] == ["completed", "completed"]
    # Up to the stop, the interrupted batch is the full one.
    n = batch.dataset.sizes["time"]
    a = stacked(batch.dataset, "pose").isel(time=slice(0, 5)).values
    b = stacked(full.dataset, "pose").isel(time=slice(0, 5)).values
    assert n >= 5 and np.array_equal(a, b)


def stacked_initial(ds):
    """The batch's initial poses [x, y, psi] (scenario, agent, 3) from their two parts."""
    return np.concatenate([ds.initial_position.values, ds.initial_heading.values[..., None]],
                          axis=-1)

