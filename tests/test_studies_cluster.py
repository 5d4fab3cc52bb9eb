"""Sweeps and tunings on a Dask distributed cluster give the numbers of this machine, bit
for bit: a real ``LocalCluster`` of two single-thread worker processes (shared by the
module), and a scheduler and a worker started with Dask's own command-line tools on
127.0.0.1. Workers import flotilla from the same environment (and load the compiled code
from the same on-disk cache), so the CPU is the same."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flotilla.cli import main
from flotilla.studies import load_study_result, sweep, tune

distributed = pytest.importorskip("distributed")
sys.path.insert(0, os.path.dirname(__file__))
from killing import child_env  # noqa: E402

DATA = Path(__file__).parent / "data" / "studies"


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, env=_worker_env()) as c:
        yield c


def _worker_env() -> dict:
    """PYTHONPATH for worker processes when flotilla runs from a source tree."""
    env = child_env()
    return {"PYTHONPATH": env["PYTHONPATH"]} if "PYTHONPATH" in env else {}


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    return sweep(DATA / "grid.toml", tmp_path_factory.mktemp("local") / "grid", figures=False)


def test_a_sweep_on_a_local_cluster_equals_the_local_sweep(cluster, local_grid, tmp_path):
    result = sweep(DATA / "grid.toml", tmp_path / "dask", scheduler=cluster.scheduler_address,
                   chunk=3, figures=False)
    assert result.where == f"the Dask cluster at {cluster.scheduler_address}"
    assert result.dataset.identical(local_grid.dataset)
    assert load_study_result(tmp_path / "dask").identical(local_grid.dataset)
    hosts = {json.loads(p.read_text())["host"] for p in (tmp_path / "dask" / "points").iterdir()}
    assert len(hosts) == 1  # the workers run on this machine


def test_scheduler_from_the_environment(cluster, local_grid, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
    assert main(["sweep", str(DATA / "grid.toml"), "--out", str(tmp_path / "env"),
                 "--no-figures"]) == 0
    assert f"on the Dask cluster at {cluster.scheduler_address}" in capsys.readouterr().out
    assert load_study_result(tmp_path / "env").identical(local_grid.dataset)


def test_a_tuning_on_the_cluster_equals_the_local_tuning(cluster, tmp_path):
    a = tune(DATA / "tune.toml", tmp_path / "local", figures=False)
    b = tune(DATA / "tune.toml", tmp_path / "dask", scheduler=cluster.scheduler_address,
             figures=False)
    assert a.tuned == b.tuned and a.comparison == b.comparison
    assert (tmp_path / "local" / "history.csv").read_text() == \
        (tmp_path / "dask" / "history.csv").read_text()


def test_no_scheduler_there_is_one_line(tmp_path, capsys, monkeypatch):
    """A scheduler address where none listens: one line, exit 2, nothing written."""
    import flotilla.studies.cluster as cluster_module

    monkeypatch.setattr(cluster_module, "CONNECT_TIMEOUT", 1.0)
    out = tmp_path / "x"
    assert main(["sweep", str(DATA / "grid.toml"), "--out", str(out), "--scheduler",
                 "tcp://127.0.0.1:9", "--quiet"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("flotilla: error: --scheduler = "
                                               "'tcp://127.0.0.1:9': the address of a running")
    assert not out.exists()


def test_dask_command_line_scheduler_and_worker(local_grid, tmp_path):
    """`dask scheduler` and `dask worker` processes on 127.0.0.1 (the port from the scheduler
    file): the sweep through `flotilla sweep --scheduler ADDRESS` equals the local one."""
    dask = _dask_command()
    file = tmp_path / "scheduler.json"
    env = child_env()
    procs = []
    try:
        procs.append(subprocess.Popen(
            dask + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                    str(file)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            dask + ["worker", "--scheduler-file", str(file),
             "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "cli"
        assert main(["sweep", str(DATA / "grid.toml"), "--out", str(out), "--scheduler",
                     address, "--no-figures", "--quiet"]) == 0
        assert load_study_result(out).identical(local_grid.dataset)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _dask_command() -> list[str]:
    """Dask's command-line tool `dask` of this environment (beside the Python running)."""
    script = Path(sys.executable).parent / "dask"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from dask.__main__ import main; "
            "sys.argv[0] = 'dask'; sys.exit(main())"]
