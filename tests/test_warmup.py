"""The compile helper of a cold start (flotilla.engine.warmup): when it starts, and that its
process loads the step from the cache the tests' process uses."""

import os
import pickle
import subprocess
import sys

import pytest
from numba import typeof

from flotilla.engine import warmup
from flotilla.engine.layout import prepare
from flotilla.engine.step import advance, step_signatures

from killing import child_env


@pytest.fixture
def step(short_paper):
    ep = prepare(short_paper.params()[0])
    return ep, step_signatures(typeof(ep))[0]


def test_no_helper_when_the_step_is_compiled_switched_off_or_on_one_core(step, monkeypatch):
    ep, sig = step
    advance.compile(sig)
    assert warmup.cached(advance, sig)
    assert warmup.start_step(ep, advance, sig) is None  # compiled in this process
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    monkeypatch.setenv(warmup.ENV, "0")
    assert warmup.start_step(ep, advance, sig) is None
    monkeypatch.delenv(warmup.ENV)
    monkeypatch.setattr(warmup.os, "cpu_count", lambda: 1)
    assert warmup.start_step(ep, advance, sig) is None


def test_the_helper_process_compiles_or_loads_the_step(step, monkeypatch):
    """The helper as flotilla starts it (its command line, environment and pickle): with the
    step cached it loads it and exits 0; its temporary file is gone after wait()."""
    ep, sig = step
    advance.compile(sig)  # cached on disk too: the helper only loads it
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    helper = warmup.start_step(ep, advance, sig)
    assert helper is not None
    path = helper.path
    with open(path, "rb") as f:
        assert typeof(pickle.load(f)) == typeof(ep)
    assert helper.wait() == 0
    assert not os.path.exists(path)


def test_a_stopped_helper_leaves_nothing(step, monkeypatch):
    ep, sig = step
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    helper = warmup.start_step(ep, advance, sig)
    helper.stop()
    assert helper.proc.poll() is not None
    assert not os.path.exists(helper.path)


def test_the_helper_refuses_to_run_without_its_file():
    r = subprocess.run([sys.executable, "-c", "import flotilla.engine.warmup as w; w.main()",
                        "/nonexistent/flotilla-warmup.pkl"], env=child_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "FileNotFoundError" in r.stderr
