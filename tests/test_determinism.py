"""Determinism: the same scenario gives bit-identical result.nc data, run after run and with
1 or 2 Numba threads (docs/reliability.md says what may change across Numba/NumPy versions)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import flotilla

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from killing import child_env  # noqa: E402


def assert_same_data(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    np.testing.assert_array_equal(a.time.values, b.time.values)
    volatile = {"scenario_source"}  # where the file was; everything else must match
    assert {k: v for k, v in a.attrs.items() if k not in volatile} == \
        {k: v for k, v in b.attrs.items() if k not in volatile}


def test_repeated_runs_save_bit_identical_results(short_paper, tmp_path):
    s = short_paper.with_value("simulation.duration", 1.0)
    for d in ("a", "b"):
        flotilla.simulate(s).save(tmp_path / d)
    assert_same_data(flotilla.load(tmp_path / "a"), flotilla.load(tmp_path / "b"))
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("a", "b"))
    for key in ("wall_time_s", "compile_time_s"):
        ma.pop(key), mb.pop(key)
    assert ma == mb


def test_one_and_two_threads_give_bit_identical_results(tmp_path):
    """A --seeds batch runs its scenarios on a pool of threads (a single run has no parallel
    loop, so only a batch can show a thread-count dependence): 1 and 2 threads give the same
    data, and the batch really used that many threads."""
    for threads in ("1", "2"):
        env = child_env(NUMBA_NUM_THREADS=threads)
        proc = subprocess.run([sys.executable, "-m", "flotilla.cli", "run", "paper",
                               "--seeds", "0:4", "--duration", "1", "--out",
                               str(tmp_path / threads), "--quiet"],
                              capture_output=True, text=True, timeout=600, env=env)
        assert proc.returncode == 0, proc.stderr
        used = json.loads((tmp_path / threads / "metrics.json").read_text())["threads"]
        assert used == int(threads)
    a, b = flotilla.load(tmp_path / "1"), flotilla.load(tmp_path / "2")
    assert a.sizes["scenario"] == 4
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        same = np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else (x == y).all()
        assert same, name
