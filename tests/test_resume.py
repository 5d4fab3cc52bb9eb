"""Nothing lost: streamed part files, checkpoints, resume bit for bit, bounded memory.

The kill tests start real ``flotilla run`` processes and SIGKILL or SIGTERM them at random
moments (a fixed seed, so a failure can be replayed); tests/killing.py has the helpers."""

import json
import os
import shutil
import signal
import sys

import numpy as np
import pytest

import flotilla
from flotilla.cli import main
from flotilla.errors import CheckpointError, IncompleteRunWarning

sys.path.insert(0, os.path.dirname(__file__))
from killing import differences, kill_run, load_quietly, resume  # noqa: E402

#: One streamed paper run: 200 s (20,000 steps, about 0.5 s of computing), checkpoints every
#: 20 s of simulated time.
RUN = ["paper", "--duration", "200", "--checkpoint-every", "20"]
BATCH = ["paper", "--seeds", "0:3", "--duration", "60", "--checkpoint-every", "10"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run of RUN, written by the CLI as a user would."""
    out = tmp_path_factory.mktemp("reference") / "run"
    assert main(["run", *RUN, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def batch_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "batch"
    assert main(["run", *BATCH, "--out", str(out), "--quiet"]) == 0
    return out


def _short(duration=20.0, every=3.0):
    return (flotilla.load_scenario("paper").with_value("simulation.duration", duration)
            .with_value("simulation.checkpoint_interval", every))


# -- the library ------------------------------------------------------------------------------


def test_a_streamed_run_equals_the_run_in_memory(tmp_path):
    """simulate(out=...) writes parts and checkpoints as it goes; the files it leaves are those
    of Result.save of the same run in memory (every variable, every metric but wall time)."""
    s = _short()
    flotilla.simulate(s).save(tmp_path / "memory")
    r = flotilla.simulate(s, out=tmp_path / "streamed", chunk_steps=170)
    assert r.status == "completed" and r.metrics["saved_samples"] == 201
    assert differences(tmp_path / "memory", tmp_path / "streamed") == []
    assert sorted(p.name for p in (tmp_path / "streamed").iterdir()) == ["metrics.json",
                                                                          "result.nc"]


def test_an_interrupted_run_resumes_bit_for_bit(tmp_path):
    """stop() after a few chunks: the folder holds result.nc (status interrupted), the parts
    and a checkpoint at the stopping step; resume() ends where an uninterrupted run ends."""
    s = _short()
    flotilla.simulate(s, out=tmp_path / "full")
    calls = []
    r = flotilla.simulate(s, out=tmp_path / "cut", chunk_steps=300,
                          stop=lambda: calls.append(1) or len(calls) > 5)
    assert r.status == "interrupted" and r.metrics["steps"] == 1500
    assert {"checkpoint.npz", "parts", "result.nc", "metrics.json"} == {
        p.name for p in (tmp_path / "cut").iterdir()}
    assert json.loads((tmp_path / "cut" / "metrics.json").read_text())["resume"]["method"] \
        == "CNL-FC"
    done = flotilla.resume(tmp_path / "cut")
    assert done.status == "completed"
    assert differences(tmp_path / "full", tmp_path / "cut") == []


def test_the_checkpoint_carries_the_ocean_thrusters_and_sensors(tmp_path):
    """With a varying current, lagging rate-limited thrusters, anti-windup and biased sampled
    sensors, an interrupted run resumes bit for bit: the checkpoint holds the thrusters' and
    the auxiliary state (integrated) and the bias and current offsets (discrete)."""
    s = _short()
    for key, value in [("current.speed", 0.4), ("current.speed_std", 0.1),
                       ("current.direction_std", 0.3), ("current.time_constant", 5.0),
                       ("actuator.max_force", [5000.0, 5000.0, 3000.0]),
                       ("actuator.time_constant", 0.05), ("actuator.max_rate", [5e5, 5e5, 2e5]),
                       ("actuator.anti_windup", "auxiliary"),
                       ("sensors.pose_std", [0.2, 0.2, 0.01]), ("sensors.rate", 20.0),
                       ("sensors.bias_std", [0.3, 0.3, 0.01, 0.02, 0.02, 0.002]),
                       ("sensors.bias_time_constant", 4.0)]:
        s = s.with_value(key, value)
    flotilla.simulate(s, out=tmp_path / "full")
    calls = []
    r = flotilla.simulate(s, out=tmp_path / "cut", chunk_steps=300,
                          stop=lambda: calls.append(1) or len(calls) > 5)
    assert r.status == "interrupted"
    assert flotilla.resume(tmp_path / "cut").status == "completed"
    assert differences(tmp_path / "full", tmp_path / "cut") == []


def test_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path):
    """No checkpoint yet: resume() drops the parts and runs from t = 0."""
    s = _short(every=0.0)  # no checkpoints at all
    flotilla.simulate(s, out=tmp_path / "full")
    calls = []
    flotilla.simulate(s, out=tmp_path / "cut", chunk_steps=300,
                      stop=lambda: calls.append(1) or len(calls) > 2)
    (tmp_path / "cut" / "checkpoint.npz").unlink()  # as if killed before it was written
    flotilla.resume(tmp_path / "cut")
    assert differences(tmp_path / "full", tmp_path / "cut") == []


def test_faults_are_part_of_the_checkpoint(tmp_path):
    """A fault before the checkpoint is not applied again by the resumed run, and the one
    after it is applied; the faults are part of what the checkpoint must match."""
    from flotilla.faults import ThrustSpike

    faults = [ThrustSpike(time=2.0, agent=1, impulse=(20.0, 0.0, 0.0)),
              ThrustSpike(time=9.0, agent=2, impulse=(5.0, 0.0, 0.0))]
    s = _short(duration=12.0, every=4.0)
    assert flotilla.simulate(s, faults=faults, out=tmp_path / "full").status == "completed"
    calls = []
    flotilla.simulate(s, faults=faults, out=tmp_path / "cut", chunk_steps=250,
                      stop=lambda: calls.append(1) or len(calls) > 3)
    with pytest.raises(CheckpointError, match="faults"):
        flotilla.resume(tmp_path / "cut")  # without the faults it was started with
    flotilla.resume(tmp_path / "cut", faults=faults)
    assert differences(tmp_path / "full", tmp_path / "cut") == []


def test_a_batch_interrupted_and_resumed_equals_one_uninterrupted(tmp_path):
    from flotilla.batch import resume_batch, simulate_batch

    s = _short()
    simulate_batch(s, seeds=range(3), chunk_steps=170, out=tmp_path / "full")
    calls = []
    cut = simulate_batch(s, seeds=range(3), chunk_steps=170, out=tmp_path / "cut",
                         stop=lambda: calls.append(1) or len(calls) > 4)
    assert {m["status"] for m in cut.metrics} == {"interrupted"}
    resume_batch(tmp_path / "cut", chunk_steps=170, threads=1)
    assert differences(tmp_path / "full", tmp_path / "cut") == []
    assert (tmp_path / "cut" / "metrics.csv").exists()


# -- refusals ---------------------------------------------------------------------------------


def test_resume_refuses_what_it_cannot_continue(tmp_path, capsys, reference):
    # a finished run
    assert main(["run", "--resume", str(reference)]) == 2
    assert "only an unfinished run can be resumed" in capsys.readouterr().err
    # options that would change the run
    assert main(["run", "--resume", str(reference), "--duration", "5"]) == 2
    assert "--duration = 5.0: not with --resume" in capsys.readouterr().err
    # a folder that is not a run
    assert main(["run", "--resume", str(tmp_path)]) == 2
    assert "metrics.json: missing" in capsys.readouterr().err
    s = _short()
    for name in ("a", "b"):
        calls = []
        flotilla.simulate(s.with_value("initial.seed", 7 if name == "b" else 1),
                          out=tmp_path / name, chunk_steps=300,
                          stop=lambda: calls.append(1) or len(calls) > 3)
    # another run's checkpoint
    shutil.copy(tmp_path / "b" / "checkpoint.npz", tmp_path / "a" / "checkpoint.npz")
    with pytest.raises(CheckpointError, match="fingerprint .*belongs to another run"):
        flotilla.resume(tmp_path / "a")
    # another scenario named on the command line
    assert main(["run", "paper", "--resume", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "scenario = " in err and "the scenario the run was started with" in err
    # another flotilla version
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    m["resume"]["flotilla_version"] = "0.0.1"
    (tmp_path / "b" / "metrics.json").write_text(json.dumps(m))
    assert main(["run", "--resume", str(tmp_path / "b")]) == 2
    assert "flotilla_version = '0.0.1'" in capsys.readouterr().err
    # a new run into the folder of an unfinished one
    assert main(["run", "paper", "--out", str(tmp_path / "a"), "--duration", "1"]) == 2
    assert "--resume" in capsys.readouterr().err


def test_checkpoint_interval_is_checked():
    with pytest.raises(flotilla.ScenarioError, match="checkpoint_interval = -1.0"):
        _short(every=-1.0)
    with pytest.raises(flotilla.ScenarioError, match=r"checkpoint_interval = 0.001: 0 \(no "
                                                     r"checkpoints\) or >= simulation.dt"):
        _short(every=0.001)  # would round to 0 steps
    assert main(["run", "paper", "--checkpoint-every", "-3"]) == 2


def test_damaged_files_give_one_line_not_a_traceback(tmp_path, capsys):
    """A truncated checkpoint or part (a crash of the machine can leave one), a stray file in
    parts/, the temporary files a killed write leaves: refused or skipped with a message."""
    s = _short()
    calls = []
    flotilla.simulate(s, out=tmp_path / "a", chunk_steps=300,
                      stop=lambda: calls.append(1) or len(calls) > 3)
    good = (tmp_path / "a" / "checkpoint.npz").read_bytes()
    (tmp_path / "a" / "checkpoint.npz").write_bytes(good[:100])
    assert main(["run", "--resume", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checkpoint.npz: <file> = '<unreadable>': a readable checkpoint" \
        in err[0] and "delete it to run again from the start" in err[0]
    (tmp_path / "a" / "checkpoint.npz").write_bytes(good)
    (tmp_path / "a" / "parts" / "part-abc.npz").write_bytes(b"not a part")
    (tmp_path / "a" / ".result.nc.x1y2.tmp").write_bytes(b"left by a kill")
    (tmp_path / "a" / "parts" / ".part-0000000999.npz.tmp").write_bytes(b"left by a kill")
    assert main(["run", "--resume", str(tmp_path / "a"), "--quiet"]) == 0
    assert not list((tmp_path / "a").glob(".*.tmp"))
    # a truncated last part of a killed run: load keeps what comes before it, and says so
    calls.clear()
    flotilla.simulate(s, out=tmp_path / "b", chunk_steps=300,
                      stop=lambda: calls.append(1) or len(calls) > 3)
    (tmp_path / "b" / "result.nc").unlink()
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    (tmp_path / "b" / "metrics.json").write_text(json.dumps(
        {**m["resume"], "status": "running", "pid": 2**22 + 1, "host": "elsewhere"}))
    last = sorted((tmp_path / "b" / "parts").glob("part-*.npz"))[-1]
    last.write_bytes(last.read_bytes()[:50])
    with pytest.warns(IncompleteRunWarning, match=f"{last.name}: unreadable"):
        ds = flotilla.load(tmp_path / "b")
    assert 0 < ds.sizes["time"] < 91


def test_a_batch_resume_takes_no_scenario(tmp_path, capsys):
    from flotilla.batch import simulate_batch

    calls = []
    simulate_batch(_short(), seeds=range(2), chunk_steps=300, out=tmp_path / "b",
                   stop=lambda: calls.append(1) or len(calls) > 2)
    assert main(["run", "paper", "--resume", str(tmp_path / "b")]) == 2
    assert "not with --resume of a --seeds batch" in capsys.readouterr().err


# -- killed processes -------------------------------------------------------------------------


def test_sigkill_at_ten_random_moments_loses_nothing_flushed(tmp_path, reference):
    """Kill a real `flotilla run` with SIGKILL at 10 random moments: every time the folder
    loads (with a warning, status killed) and holds at least the samples of the part files
    present before the kill; `flotilla run --resume` then ends with the uninterrupted
    result, bit for bit. The resumes run the command in this process (``cli.main``, warm:
    ten new processes cost 20-30 s here); the next tests resume in a new process."""
    rng = np.random.default_rng(2026)
    delays = rng.uniform(0.0, 0.6, 10)
    killed = 0
    for i, delay in enumerate(delays):
        out = tmp_path / f"kill{i}"
        k = kill_run(RUN, out, float(delay))
        if k.finished:
            assert differences(reference, out) == []
            continue
        killed += 1
        assert k.rc == -signal.SIGKILL
        if (out / "parts").is_dir() and any((out / "parts").glob("part-*.npz")):
            ds, said = load_quietly(out)
            assert ds.attrs["status"] == "killed" and ds.time.size >= k.listed_samples
            assert any("did not finish" in w for w in said)
            ref = flotilla.load(reference)
            np.testing.assert_array_equal(ds.position.values, ref.position.values[:ds.time.size])
        assert main(["run", "--resume", str(out), "--quiet"]) == 0
        assert differences(reference, out) == []
    assert killed >= 8  # the delays fall inside the run


def test_sigterm_then_resume_is_bit_identical(tmp_path, reference):
    out = tmp_path / "term"
    k = kill_run(RUN, out, 0.25, signal.SIGTERM)
    assert k.finished or k.rc == 143
    if not k.finished:
        assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
        assert resume(out).returncode == 0
    assert differences(reference, out) == []


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_seeds_batch_resumes_bit_for_bit(tmp_path, batch_reference, signum):
    out = tmp_path / "batch"
    # after its first checkpoint (so that the resume starts from one, not from t = 0)
    k = kill_run(BATCH, out, 0.02, signum, axis=1, wait_for="checkpoint.npz")
    assert not k.finished
    assert k.rc in (-signal.SIGKILL, 143)
    if signum == signal.SIGKILL:
        assert any((out / "parts").glob("part-*.npz"))  # flushed with the checkpoint
        ds, said = load_quietly(out)
        assert ds.attrs["status"] == "killed" and ds.sizes["time"] >= k.listed_samples
        assert any("did not finish" in w for w in said)
    assert (out / "checkpoint.npz").exists()
    done = resume(out, "--threads", "1")
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert differences(batch_reference, out) == []


def test_an_unfinished_folder_plots(tmp_path, capsys):
    """flotilla plot on a killed run's folder: the figures of what was flushed, a warning
    line, no traceback."""
    pytest.importorskip("matplotlib")
    s = _short()
    calls = []
    flotilla.simulate(s, out=tmp_path / "run", chunk_steps=300,
                      stop=lambda: calls.append(1) or len(calls) > 3)
    for name in ("result.nc", "metrics.json"):  # as the folder is while running
        (tmp_path / "run" / name).unlink()
    with pytest.raises(flotilla.errors.ResultError, match="metrics.json: missing"):
        flotilla.load(tmp_path / "run")
    header = {"status": "running", "format": "flotilla-run", "flotilla_version":
              flotilla.__version__, "duration": 20.0, "scenario_given": s.given,
              "scenario_source": s.source, "scenario_text": s.text, "scenario_name": s.name,
              "faults": [], "pid": 2**22 + 12345, "host": "elsewhere"}
    (tmp_path / "run" / "metrics.json").write_text(json.dumps(header))
    with pytest.warns(IncompleteRunWarning, match="status 'killed'"):
        ds = flotilla.load(tmp_path / "run")
    assert ds.time.size == 91 and ds.attrs["status"] == "killed"
    assert main(["plot", str(tmp_path / "run"), "--out", str(tmp_path / "fig")]) == 0
    err = capsys.readouterr().err
    assert "warning: " in err and "did not finish" in err and "Traceback" not in err
    assert (tmp_path / "fig" / "fig05.png").exists()


def test_samples_wait_in_memory_at_most_one_flush(tmp_path, monkeypatch):
    """What a run holds in memory is bounded by the flush rule (FLUSH_BYTES, plus the chunk
    that crosses it), not by its duration: with a 100 kB limit and no wall-time flushes,
    every part stays under 100 kB + one chunk; with FLUSH_SECONDS = 0 every chunk is
    flushed as it comes."""
    import flotilla.stream as stream

    s = _short(duration=20.0, every=0.0)
    chunk_bytes = 50 * 10 * 36 * 8 + 2 * 50 * 8  # 50 steps of samples saved every step
    monkeypatch.setattr(stream, "FLUSH_SECONDS", 1e9)
    monkeypatch.setattr(stream, "FLUSH_BYTES", 100_000)
    s1 = s.with_value("simulation.save_interval", 0.01)
    calls = []
    flotilla.simulate(s1, out=tmp_path / "cut", chunk_steps=50,
                      stop=lambda: calls.append(1) or len(calls) > 30)
    sizes = [p.stat().st_size for p in (tmp_path / "cut" / "parts").glob("part-*.npz")]
    assert len(sizes) >= 3 and max(sizes) < 100_000 + chunk_bytes + 4096
    monkeypatch.setattr(stream, "FLUSH_SECONDS", 0.0)
    calls.clear()
    flotilla.simulate(s1, out=tmp_path / "each", chunk_steps=50,
                      stop=lambda: calls.append(1) or len(calls) > 10)
    # the initial sample, then one part per chunk of 50 steps (the last chunk and the
    # checkpoint at the stop flush nothing new)
    assert len(list((tmp_path / "each" / "parts").glob("part-*.npz"))) == 1 + 10


def test_a_killed_batch_folder_loads(tmp_path):
    """A --seeds batch killed before it ends: flotilla.load gives the batch Dataset of what
    was flushed (status killed, with a warning), equal to the finished batch's samples."""
    from flotilla.batch import simulate_batch

    s = _short()
    full = simulate_batch(s, seeds=range(3), chunk_steps=170)
    calls = []
    simulate_batch(s, seeds=range(3), chunk_steps=170, out=tmp_path / "cut",
                   stop=lambda: calls.append(1) or len(calls) > 4)
    for name in ("result.nc", "metrics.csv"):
        (tmp_path / "cut" / name).unlink()
    m = json.loads((tmp_path / "cut" / "metrics.json").read_text())
    header = {**m["resume"], "status": "running", "pid": 2**22 + 12345, "host": "elsewhere"}
    (tmp_path / "cut" / "metrics.json").write_text(json.dumps(header))
    with pytest.warns(IncompleteRunWarning, match="status 'killed'"):
        ds = flotilla.load(tmp_path / "cut")
    j = ds.sizes["time"]
    assert ds.attrs["status"] == "killed" and j == 61 and list(ds.seed.values) == [0, 1, 2]
    assert set(ds.status.values) == {"killed"}
    np.testing.assert_array_equal(ds.position.values, full.dataset.position.values[:, :j])
