"""What a new user meets: quiet defaults, one overwrite policy, headline numbers, grouped batch
warnings, compile time apart from run time, progress=True/False, result format versions."""

import json

import numpy as np
import pytest

import flotilla
from flotilla.cli import main
from flotilla.errors import ArgumentError, ResultError


def test_the_bundled_paper_run_is_quiet(short_paper):
    """The start-up excursion beyond the RBF grid (every seed has one) does not warn; its time
    is still in metrics.json, and the time after the transient decides."""
    r = flotilla.simulate(short_paper.with_value("simulation.duration", 20.0))
    m = r.metrics
    # the only warnings are the recorded hull overlaps (docs/model.md, "Failure events")
    assert [w for w in m["warnings"] if not w.startswith("collision: ")] == []
    assert max(m["rbf_grid_exit_time"]) > 0.5  # the excursion is recorded ...
    # after the transient only brief excursions (agents 2 and 5 at their close pass, 13.7 s)
    assert max(m["rbf_grid_exit_time_after_transient"]) < 1.0


def test_a_sustained_grid_exit_after_the_transient_warns(short_paper):
    """A grid too narrow for cruising (u up to 0.5 m/s at a reference speed of 1 m/s)."""
    s = (short_paper.with_value("simulation.duration", 15.0)
         .with_value("simulation.transient", 2.0).with_value("rbf.u_range", [-0.5, 0.5]))
    m = flotilla.simulate(s).metrics
    assert max(m["rbf_grid_exit_time_after_transient"]) > 1.0
    assert any("after the transient" in w for w in m["warnings"])


def test_run_prints_the_headline_numbers(tmp_path, capsys):
    assert main(["run", "paper", "--duration", "15", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert "min d(O_k) [m]" in out and "IAE e1" in out
    i, j = m["min_inter_agent_pair"]
    assert (f"closest AUV pair: agents {i} and {j}, {m['min_inter_agent_distance']:.3f} m at "
            f"t = {m['min_inter_agent_time']:.2f} s") in out
    assert f"{m['tracking_iae_mean']:.4g}" in out


def test_batch_warnings_are_grouped_by_kind(tmp_path, capsys):
    argv = ["run", "paper", "--seeds", "0:3", "--duration", "12", "--quiet", "--out",
            str(tmp_path / "b")]
    from flotilla import cli

    metrics = [{"seed": 4, "warnings": ["velocities left the RBF grid for up to 1.50 s after "
                                        "the transient (t >= 10 s; agent 3); f is not learnt "
                                        "there", "VSP of agent 2 stalled from t = 5.00 s"]},
               {"seed": 9, "warnings": ["velocities left the RBF grid for up to 2.25 s after "
                                        "the transient (t >= 10 s; agent 7); f is not learnt "
                                        "there"]},
               {"seed": 11, "warnings": []}]
    cli._batch_warnings("paper x3", metrics, tmp_path / "b")
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"warning: paper x3: 2 of 3 runs: velocities left the RBF grid for up to 1.5-2.25 s "
        f"after the transient (seeds 4, 9; see {tmp_path / 'b' / 'metrics.json'})",
        f"warning: paper x3: 1 of 3 runs: VSP of agent 2 stalled from t = N s (seeds 4; "
        f"see {tmp_path / 'b' / 'metrics.json'})"]
    assert main(argv) == 0  # a real batch of the paper prints only its collisions, one line
    err = capsys.readouterr().err.splitlines()
    assert [w for w in err if w.startswith("warning")] == [w for w in err if "collision" in w]
    assert len([w for w in err if "collision" in w]) == 1
    assert " of 3 runs: collision" in err[0] and "10 of 3" not in err[0]


@pytest.mark.parametrize("argv,made", [
    (["fleet", "4", "--out", "{d}/f.toml", "--quiet"], "f.toml"),
    (["animate", "{r}", "--out", "{d}/a.gif", "--quiet", "--fps", "2", "--speed", "50"],
     "a.gif"),
    (["plot", "{r}", "--out", "{d}/fig", "--quiet", "--format", "png"], "fig/fig02.png"),
])
def test_one_overwrite_policy_everywhere(tmp_path, short_result, argv, made, capsys):
    short_result.save(tmp_path / "r")
    fill = [a.format(d=tmp_path, r=tmp_path / "r") for a in argv]
    assert main(fill) == 0
    before = (tmp_path / made).stat().st_mtime_ns
    assert main(fill) == 2  # exists: refused, one line, nothing written
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists; pass --force" in err[0]
    assert (tmp_path / made).stat().st_mtime_ns == before
    assert main(fill + ["--force"]) == 0


def test_compile_time_is_reported_apart(short_paper, tmp_path):
    """compile_time_s is 0 once the engine is loaded in the process, and > 0 for the first
    run of a fresh process (which loads or compiles it)."""
    m = flotilla.simulate(short_paper).metrics
    assert m["compile_time_s"] == 0.0 and m["wall_time_s"] > 0.0
    import subprocess
    import sys

    code = ("import flotilla, json; s = flotilla.load_scenario('paper').with_value("
            "'simulation.duration', 0.5); a = flotilla.simulate(s).metrics; "
            "b = flotilla.simulate(s).metrics; "
            "print(json.dumps([a['compile_time_s'], b['compile_time_s']]))")
    first, again = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                             text=True, check=True).stdout)
    # the first run of a process loads (or compiles) the engine and reports it; the second
    # finds it loaded (no timing compared: the machines are noisy)
    assert first > 0.0 and again == 0.0


def test_progress_accepts_true_false_or_a_callable(short_paper, capsys):
    flotilla.simulate(short_paper, progress=False)
    assert capsys.readouterr().err == ""
    flotilla.simulate(short_paper, progress=True)
    assert "100%" in capsys.readouterr().err
    seen = []
    flotilla.simulate(short_paper, progress=lambda t, total: seen.append((t, total)))
    assert seen and seen[-1][0] == pytest.approx(seen[-1][1])
    with pytest.raises(ArgumentError, match="progress = 'yes'"):
        flotilla.simulate(short_paper, progress="yes")


def test_results_carry_their_format(short_result, tmp_path):
    from flotilla.dataset import RESULT_FORMAT

    short_result.save(tmp_path)
    assert flotilla.load(tmp_path).attrs["result_format"] == RESULT_FORMAT
    assert json.loads((tmp_path / "metrics.json").read_text())["result_format"] == RESULT_FORMAT
    import netCDF4

    with netCDF4.Dataset(tmp_path / "result.nc", "a") as nc:  # no attribute: read as format 1
        nc.delncattr("result_format")
    old = flotilla.load(tmp_path)
    assert old.attrs["result_format_read"] == 1 and old.attrs["result_format"] == RESULT_FORMAT
    np.testing.assert_array_equal(old.position.values, short_result.dataset.position.values)
    # (files really written by format 2: tests/test_cf.py, tests/data/format2/)
    with netCDF4.Dataset(tmp_path / "result.nc", "a") as nc:  # from a future flotilla
        nc.setncattr("result_format", RESULT_FORMAT + 1)
    with pytest.raises(ResultError, match=f"result_format {RESULT_FORMAT + 1} .*reads formats "
                                          f"1-{RESULT_FORMAT}: upgrade"):
        flotilla.load(tmp_path)
