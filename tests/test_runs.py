"""Runs of the compiled loop: failure kinds from crafted scenarios, results and metrics,
determinism, the CLI."""

import json
import math

import numpy as np
import pytest

import flotilla
from flotilla.cli import main

SMALL = """
[simulation]
duration = {duration}
dt = 0.01
{sim}
[reference]
position = [0.0, 0.0]
velocity = {vel}
[formation]
offsets = [[10.0, 0.0], [-10.0, 0.0]]
[initial]
pose = [[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0]]
{extra}
"""


def small(duration=5.0, sim="", vel="[1.0, 0.0]", extra="", obstacles="obstacle = []"):
    text = obstacles + "\n" + SMALL.format(duration=duration, sim=sim, vel=vel, extra=extra)
    return flotilla.parse_scenario(text, file="small.toml")


def test_bundled_scenario_short_run_completes(short_result):
    m = short_result.metrics
    assert m["status"] == "completed" and m["failure"] is None
    assert m["n_agents"] == 10 and m["steps"] == 200
    ds = short_result.dataset
    assert ds.sizes == {"time": 21, "agent": 10, "xy": 2, "uv": 2}
    # Funnel at the saved times is m(t) = 10 exp(-0.07 t) + 1; rtol 1e-14 allows the few ulps
    # by which the compiled and NumPy exp may differ.
    assert np.allclose(ds.funnel, 10 * np.exp(-0.07 * ds.time) + 1, rtol=1e-14)
    # Every error stays inside the funnel.
    worst = max(float(abs(ds.tracking_error_position).max()),
                float(abs(ds.tracking_error_heading).max()))
    assert worst < float(ds.funnel.min())


def test_no_obstacles_means_no_windows_and_null_distances():
    r = flotilla.simulate(small(duration=1.0))
    assert r.metrics["obstacle_windows"] == []
    assert r.metrics["min_distance_to_obstacle_centre"] == []


def test_metrics_minimum_over_every_step_not_only_samples(short_paper):
    # Save every 1 s, but the minimum distance is monitored every 0.01 s: it is <= the
    # minimum over the saved samples and equal to that of a run saving every step.
    coarse = flotilla.simulate(short_paper.with_value("simulation.save_interval", 1.0))
    fine = flotilla.simulate(short_paper.with_value("simulation.save_interval", 0.01))
    assert coarse.metrics["min_inter_agent_distance"] == fine.metrics["min_inter_agent_distance"]
    pos = fine.dataset.position.values
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    d[:, np.arange(10), np.arange(10)] = np.inf
    # Same positions, distance computed by NumPy's norm vs the loop's sqrt: a few ulps.
    assert math.isclose(d.min(), fine.metrics["min_inter_agent_distance"], rel_tol=1e-12)


def test_entered_obstacle_is_recorded():
    # No repulsion (potential_gain = 0) and an obstacle on agent 1's path.
    s = small(duration=20.0, extra="[planner]\npotential_gain = 0.0",
              obstacles="[[obstacle]]\ncenter = [20.0, 0.0]\nradius = 2.0")
    r = flotilla.simulate(s)
    f = r.failure
    assert r.status == "failed" and f.kind == "entered_obstacle" and f.agent == 1
    # VSP 1 starts at x = 10 moving at 1 m/s: it reaches the disc edge x = 18 at t = 8 s.
    assert 7.9 < f.time < 8.1
    assert r.metrics["failure"]["kind"] == "entered_obstacle"
    assert float(r.dataset.time[-1]) == pytest.approx(f.time - 0.01)


def test_stall_is_detected_and_optionally_ends_the_run():
    sim = "stall_time = 0.5"
    r = flotilla.simulate(small(duration=2.0, sim=sim, vel="[0.001, 0.0]"))
    assert r.failure.kind == "vsp_stalled" and r.failure.agent == 1
    # The stall timer sums dt = 0.01 per step: the event lands within one step of 0.5 s.
    assert r.failure.time == pytest.approx(0.5, abs=0.011)
    go_on = flotilla.simulate(small(duration=2.0, sim=sim + "\nstall_ends_run = false",
                                    vel="[0.001, 0.0]"))
    assert go_on.status == "completed"
    assert [s["agent"] for s in go_on.metrics["stalls"]] == [1, 2]
    assert any("stalled" in w for w in go_on.metrics["warnings"])


def test_start_up_reversal_is_not_a_stall(short_result):
    # In the bundled scenario VSPs whose slot lies behind them reverse in the first second.
    assert short_result.metrics["stalls"] == []


def test_diverged_is_recorded():
    r = flotilla.simulate(small(duration=1.0, extra="velocity = [[1e300, 0.0, 0.0], [0.0, 0.0, 0.0]]"))
    assert r.failure.kind == "diverged" and r.failure.agent == 1
    # The failed first step is re-integrated in 16 sub-steps: the first one already overflows.
    assert r.failure.time == pytest.approx(0.01 / 16)


def test_left_funnel_is_recorded():
    # Agent 1 starts 3 rad off its desired heading inside a funnel that shrinks at 5 1/s to
    # 0.01 rad: faster than the yaw loop (k1 = 5) can follow at dt = 0.01 s.
    text = "obstacle = []\n" + SMALL.format(
        duration=3.0, sim="", vel="[1.0, 0.0]",
        extra="[funnel]\namplitude = 10.0\ndecay = 5.0\nfloor = 0.01").replace(
        "pose = [[10.0, 0.0, 0.0]", "pose = [[10.0, 0.0, 3.0]")
    r = flotilla.simulate(flotilla.parse_scenario(text, file="funnel.toml"))
    f = r.failure
    assert f is not None and f.kind == "left_funnel", f
    assert (f.agent, f.axis) == (1, "psi") and 0.0 < f.time < 1.0
    assert "left the performance funnel on axis psi" in f.message


def test_save_and_load_round_trip(short_result, tmp_path):
    short_result.save(tmp_path)
    ds = flotilla.load(tmp_path / "result.nc")
    from flotilla.dataset import VARIABLES

    assert set(VARIABLES) <= set(ds.data_vars)
    for name in VARIABLES:
        assert ds[name].attrs["units"] and ds[name].attrs["description"], name
        np.testing.assert_array_equal(ds[name].values, short_result.dataset[name].values)
    assert ds.attrs["flotilla_version"] == flotilla.__version__
    assert "[formation]" in ds.attrs["scenario"]
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("status", "failure", "method", "duration", "dt", "n_agents",
                "min_distance_to_obstacle_centre", "min_distance_to_obstacle_centre_agent",
                "min_inter_agent_distance", "min_inter_agent_pair", "obstacle_windows",
                "tracking_iae", "tracking_itae", "learning_iae", "learning_itae", "error_range",
                "transient", "settling_time", "funnel_margin", "wall_time_s", "compile_time_s"):
        assert key in m
    # The running integrals end where the metrics say.
    assert m["tracking_iae"] == pytest.approx(ds.tracking_iae.isel(time=-1).values.tolist(),
                                              rel=1e-12)


def test_seeded_runs_are_bit_identical(short_paper):
    s = short_paper.with_value("simulation.duration", 1.0)
    a = flotilla.simulate(s).dataset
    b = flotilla.simulate(s).dataset
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_methods_are_parameter_settings(paper):
    p, _ = paper.params()
    cnl, _ = paper.with_method("CNL").params()
    nnl, _ = paper.with_method("NNL").params()
    assert (cnl.kc1, cnl.kc2, cnl.kc3, cnl.composite) == (0.0, 0.0, 0.0, 1.0)
    assert (nnl.kc1, nnl.kc2, nnl.kc3, nnl.composite) == (p.kc1, p.kc2, p.kc3, 0.0)


def test_cli_check_and_run(tmp_path, capsys):
    assert main(["check", "paper"]) == 0
    assert "ok (10 agents, 3 obstacles" in capsys.readouterr().out
    out = tmp_path / "run"
    assert main(["run", "paper", "--duration", "0.5", "--method", "NNL", "--out", str(out),
                 "--quiet"]) == 0
    assert json.loads((out / "metrics.json").read_text())["method"] == "NNL"
    assert (out / "result.nc").is_file()


def test_cli_bad_scenario_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\ndt = -1.0\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"flotilla: invalid scenario: {bad}: simulation.dt = -1.0: a finite number "
                   "> 0 and <= 1"]
    assert main(["run", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_failed_run_exits_3_and_keeps_results(tmp_path, capsys):
    scen = tmp_path / "stall.toml"
    scen.write_text("obstacle = []\n" + SMALL.format(duration=2.0, sim="stall_time = 0.5",
                                                      vel="[0.001, 0.0]", extra=""))
    out = tmp_path / "o"
    assert main(["run", str(scen), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "run failed: vsp_stalled" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["failure"]["kind"] == "vsp_stalled"
    assert flotilla.load(out).sizes["time"] > 1


def test_cli_paper_writes_three_methods(tmp_path, capsys):
    assert main(["paper", "--duration", "0.3", "--out", str(tmp_path), "--quiet"]) == 0
    text = capsys.readouterr().out
    for method in ("CNL-FC", "CNL", "NNL"):
        assert (tmp_path / method / "metrics.json").is_file()
        assert (tmp_path / method / "result.nc").is_file()
        assert method in text


def test_cli_help_on_every_command(capsys):
    for cmd in ([], ["run"], ["paper"], ["check"]):
        with pytest.raises(SystemExit) as exc:
            main(cmd + ["--help"])
        assert exc.value.code == 0
