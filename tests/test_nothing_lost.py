"""Nothing lost: interrupted runs keep their results, writes are atomic, output folders are
not silently overwritten."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import flotilla
from flotilla import cli
from flotilla.cli import main
from flotilla.interrupts import StopRequest
from killing import child_env



# -- stop requests ------------------------------------------------------------------------


def test_stop_request_turns_a_signal_into_a_flag_and_restores_handlers():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with StopRequest() as stop:
        assert not stop()
        os.kill(os.getpid(), signal.SIGTERM)  # delivered before kill() returns to Python code
        assert stop() and stop.name == "SIGTERM" and stop.exit_code == 143
        with pytest.raises(KeyboardInterrupt):  # asked twice: stop at once
            os.kill(os.getpid(), signal.SIGINT)
    assert {s: signal.getsignal(s) for s in before} == before


def test_stop_at_a_chunk_boundary_keeps_everything_so_far(short_paper, tmp_path):
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 2  # two chunks of 50 steps, then stop

    r = flotilla.simulate(short_paper, chunk_steps=50, stop=stop)
    assert r.status == "interrupted" and r.failure is None
    assert r.metrics["steps"] == 100 and r.metrics["simulated_time"] == pytest.approx(1.0)
    assert float(r.dataset.time[-1]) == pytest.approx(1.0)
    # The first second is the same as in an uninterrupted run (bit for bit).
    full = flotilla.simulate(short_paper.with_value("simulation.duration", 1.0))
    np.testing.assert_array_equal(r.dataset.position.values, full.dataset.position.values)
    r.save(tmp_path)
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "interrupted"
    assert flotilla.load(tmp_path).attrs["status"] == "interrupted"


def _signal_after_first_progress(monkeypatch, signum):
    """Make the CLI's progress callback send ``signum`` to this process on its first call."""

    def fake_progress(quiet, total, label):
        def update(t, total):
            if not sent:
                sent.append(t)
                os.kill(os.getpid(), signum)
        return update, lambda: None

    sent = []
    monkeypatch.setattr(cli, "_progress", fake_progress)
    return sent


def test_paper_interrupted_keeps_the_method_it_was_in_and_skips_the_rest(tmp_path, capsys,
                                                                         monkeypatch):
    """--threads 1: the methods one after another; a signal stops the one running."""
    sent = _signal_after_first_progress(monkeypatch, signal.SIGTERM)
    assert main(["paper", "--duration", "30", "--out", str(tmp_path), "--threads", "1"]) == 143
    assert sent == [20.0]  # after the first chunk of 2000 steps
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("flotilla: interrupted by SIGTERM during CNL-FC at t = 20 s (saved, "
                       "status 'interrupted'); not run: CNL, NNL")
    assert all(line.startswith("warning: paper CNL-FC: ") for line in err[:-1])
    m = json.loads((tmp_path / "CNL-FC" / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["simulated_time"] == 20.0
    assert float(flotilla.load(tmp_path / "CNL-FC").time[-1]) == pytest.approx(20.0)
    assert not (tmp_path / "CNL").exists() and not (tmp_path / "NNL").exists()


def test_paper_methods_in_threads_are_interrupted_together(tmp_path, capsys, monkeypatch):
    """--threads 3: the three methods at once under one progress bar; a signal stops every
    run at one of its next chunk boundaries (2000 steps = 20 s; a run is 100 s), each saved as
    interrupted and loadable, and the line names each with the time it reached."""
    sent = _signal_after_first_progress(monkeypatch, signal.SIGTERM)
    assert main(["paper", "--duration", "100", "--out", str(tmp_path), "--threads", "3"]) == 143
    assert len(sent) == 1
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if not line.startswith("flotilla: compiling")]
    reached = {}
    for method in flotilla.METHODS:
        m = json.loads((tmp_path / method / "metrics.json").read_text())
        assert m["status"] == "interrupted", method
        reached[method] = m["simulated_time"]
        assert reached[method] < 100.0
        assert reached[method] == pytest.approx(20.0 * round(reached[method] / 20.0))
        assert flotilla.load(tmp_path / method).time.size == m["saved_samples"]
    assert err[-1] == ("flotilla: interrupted by SIGTERM during " + ", ".join(
        f"{m} at t = {t:g} s" for m, t in reached.items())
        + " (saved, status 'interrupted'); not run: none")
    assert all(line.startswith("warning: paper ") for line in err[:-1])


def test_paper_methods_in_threads_equal_one_after_another(tmp_path, capsys):
    """The results of flotilla paper do not depend on --threads, bit for bit; the warnings
    come in the methods' order either way."""
    from killing import differences

    runs = {}
    for n in ("1", "3"):
        assert main(["paper", "--duration", "12", "--out", str(tmp_path / n), "--threads", n,
                     "--no-figures", "--quiet"]) == 0
        runs[n] = [w for w in capsys.readouterr().err.splitlines() if w.startswith("warning")]
    for method in flotilla.METHODS:
        assert differences(tmp_path / "1" / method, tmp_path / "3" / method) == []
    assert runs["1"] == runs["3"] and runs["1"]
    # a bad --threads is refused before --force clears anything
    assert main(["paper", "--out", str(tmp_path / "1"), "--threads", "0", "--force"]) == 2
    assert "--threads = 0" in capsys.readouterr().err
    assert all((tmp_path / "1" / m / "result.nc").exists() for m in flotilla.METHODS)


def test_paper_interrupted_before_any_method_names_them_all():
    """A signal before the first method started: an empty table, and the line says so."""
    assert cli.metrics_table({}).splitlines()[0].startswith("method  status")
    assert cli._interrupted_line("SIGINT", {}) == (
        "flotilla: interrupted by SIGINT before any method started; not run: CNL-FC, CNL, NNL")


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_signal_during_the_progress_bar_leaves_a_loadable_partial_result(signum, code,
                                                                          tmp_path):
    out = tmp_path / "out"
    # 2000 s of the paper's scenario: long enough to be interrupted (minutes to finish).
    proc = subprocess.Popen([sys.executable, "-m", "flotilla.cli", "run", "paper", "--duration",
                             "2000", "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=child_env())
    err = []
    reader = threading.Thread(target=lambda: err.extend(iter(lambda: proc.stderr.read(1), b"")))
    reader.start()
    deadline = time.monotonic() + 400  # a cold Numba cache compiles first
    while b"%|" not in b"".join(err) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert b"%|" in b"".join(err), b"".join(err)[-2000:]  # the progress bar is up
    proc.send_signal(signum)
    rc = proc.wait(timeout=120)
    reader.join()
    text = b"".join(err).decode()
    assert rc == code
    assert "Traceback" not in text
    last = text.replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith(f"flotilla: interrupted by {signal.Signals(signum).name} at t = ")
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["failure"] is None
    assert 0 < m["simulated_time"] < 2000
    ds = flotilla.load(out)
    assert ds.attrs["status"] == "interrupted"
    assert float(ds.time[-1]) == pytest.approx(m["simulated_time"])
    assert np.all(np.isfinite(ds.position.values))
    # the checkpoint and the part files stay for `flotilla run --resume`; no temporary files
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.npz", "metrics.json", "parts",
                                                     "result.nc"]
    assert all(p.name.startswith("part-") for p in (out / "parts").iterdir())
    assert m["resume"]["fingerprint"]


# -- atomic writes ----------------------------------------------------------------------------


def test_a_crash_while_saving_leaves_the_previous_file_whole(short_result, tmp_path,
                                                             monkeypatch):
    short_result.save(tmp_path)
    good = (tmp_path / "result.nc").read_bytes()
    good_metrics = (tmp_path / "metrics.json").read_text()

    def crash(self, path, **kwargs):
        Path(path).write_bytes(good[: len(good) // 3])  # a truncated file, then the crash
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(type(short_result.dataset), "to_netcdf", crash)
    with pytest.raises(OSError):
        short_result.save(tmp_path)
    assert (tmp_path / "result.nc").read_bytes() == good
    assert (tmp_path / "metrics.json").read_text() == good_metrics
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "result.nc"]
    flotilla.load(tmp_path)


# -- no silent overwrite ----------------------------------------------------------------------


def test_run_refuses_a_folder_with_results_unless_forced(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "paper", "--duration", "0.2", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    first = (out / "metrics.json").read_text()
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"flotilla: error: --out {out}: already holds results (metrics.json, "
                   "result.nc); pass --force to overwrite them, or choose another folder"]
    assert (out / "metrics.json").read_text() == first
    assert main(argv + ["--force"]) == 0
    assert json.loads((out / "metrics.json").read_text())["status"] == "completed"


def test_paper_refuses_a_folder_with_results_unless_forced(tmp_path, capsys):
    (tmp_path / "NNL").mkdir()
    (tmp_path / "NNL" / "result.nc").write_bytes(b"old")
    (tmp_path / "notes.txt").write_text("mine")
    argv = ["paper", "--duration", "0.1", "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == (
        f"flotilla: error: --out {tmp_path / 'NNL'}: already holds results (result.nc); pass "
        "--force to overwrite them, or choose another folder")
    assert not (tmp_path / "CNL-FC").exists()  # refused before anything ran
    assert main(argv + ["--force"]) == 0
    assert (tmp_path / "NNL" / "result.nc").read_bytes() != b"old"
    assert (tmp_path / "notes.txt").read_text() == "mine"  # only result files are replaced


def test_an_empty_or_new_folder_is_fine_and_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["run", "paper", "--duration", "0.1", "--out", str(tmp_path / "empty"),
                 "--quiet"]) == 0
    capsys.readouterr()
    (tmp_path / "file").write_text("x")
    assert main(["run", "paper", "--duration", "0.1", "--out", str(tmp_path / "file"),
                 "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"flotilla: error: --out {tmp_path / 'file'}: exists and is not a folder")


def test_a_result_that_would_not_fit_is_refused_with_the_numbers(tmp_path, capsys, monkeypatch):
    """Before anything runs: the expected size of result.nc against the free space of the
    output's disk (here made tiny); the message names both, and no folder is written."""
    import shutil
    from collections import namedtuple

    from flotilla.cli import result_bytes

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 0, 10**6))
    out = tmp_path / "big"
    assert main(["run", "paper", "--duration", "100", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    # a streamed run needs its result twice for a moment (the part files and result.nc)
    need = 2 * result_bytes(flotilla.load_scenario("paper").with_value("simulation.duration",
                                                                       100.0))
    assert f"about {need / 2**20:,.0f} MiB" in err and "1 MiB free" in err
    assert not out.exists()
    # the estimate is the size of the file a run writes (uncompressed NetCDF4), to 5 %
    main(["run", "paper", "--duration", "2", "--out", str(tmp_path / "small"), "--quiet"])
    monkeypatch.undo()
    size = (tmp_path / "small" / "result.nc").stat().st_size
    want = result_bytes(flotilla.load_scenario("paper").with_value("simulation.duration", 2.0))
    assert abs(size - want) < 0.05 * want + 64 * 1024, (size, want)  # + headers and attributes
