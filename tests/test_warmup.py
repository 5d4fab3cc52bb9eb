"""The compile helper of a cold start (flotilla.engine.warmup): when it starts, that its
process loads the step from the cache this process uses, and that it refuses another cache."""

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
def step(short_paper, monkeypatch):
    """EngineParams of the short paper run and the step's argument types, the step compiled
    (in this process and in the cache); a helper is allowed (two cores, not switched off)."""
    ep = prepare(short_paper.params()[0])
    sig = step_signatures(typeof(ep))[0]
    advance.compile(sig)
    monkeypatch.delenv(warmup.ENV, raising=False)
    monkeypatch.setattr(warmup, "_cores", lambda: 2)
    return ep, sig


def test_no_helper_when_the_step_is_compiled_switched_off_or_on_one_core(step, monkeypatch):
    ep, sig = step
    assert warmup.cached(advance, sig)
    assert warmup.start_step(ep, advance, sig) is None  # compiled in this process
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    monkeypatch.setenv(warmup.ENV, "0")
    assert warmup.start_step(ep, advance, sig) is None
    monkeypatch.delenv(warmup.ENV)
    monkeypatch.setattr(warmup, "_cores", lambda: 1)
    assert warmup.start_step(ep, advance, sig) is None


_CACHED = """
import sys
from numba import typeof
import flotilla
from flotilla.engine import warmup
from flotilla.engine.layout import prepare
from flotilla.engine.step import advance, step_signatures
ep = prepare(flotilla.load_scenario("paper").params()[0])
sig = step_signatures(typeof(ep))[0]
print(warmup.cached(advance, sig), advance.signatures == [])
"""


def test_the_disk_cache_is_read_for_the_signature(step, tmp_path):
    """In a fresh process: the step is found in the cache this process wrote (nothing
    compiled, nothing loaded); with an empty cache directory it is not."""
    for env, want in [(child_env(), "True True"),
                      (child_env(NUMBA_CACHE_DIR=str(tmp_path)), "False True")]:
        r = subprocess.run([sys.executable, "-c", _CACHED], env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert r.stdout.split() == want.split()


def test_the_helper_process_loads_the_step_from_this_cache(step, monkeypatch):
    """The helper as flotilla starts it (its command line, environment and pickle): with the
    step cached it loads it and exits 0; its temporary file is gone after wait()."""
    ep, sig = step
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    helper = warmup.start_step(ep, advance, sig)
    assert helper is not None
    with open(helper.path, "rb") as f:
        assert typeof(pickle.load(f)) == typeof(ep)
    assert helper.wait() == 0
    assert not os.path.exists(helper.path)


def test_a_helper_with_another_cache_does_nothing(step, monkeypatch, tmp_path):
    ep, sig = step
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    monkeypatch.setattr(warmup, "_environment",
                        lambda f: child_env(NUMBA_CACHE_DIR=str(tmp_path)))
    helper = warmup.start_step(ep, advance, sig)
    assert helper.wait() == warmup.OTHER_CACHE
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []  # it compiled nothing there


def test_a_stopped_helper_leaves_nothing(step, monkeypatch):
    ep, sig = step
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)
    helper = warmup.start_step(ep, advance, sig)
    helper.stop()
    assert helper.proc.poll() is not None
    assert not os.path.exists(helper.path)


def test_a_helper_that_cannot_start_is_no_error(step, monkeypatch):
    ep, sig = step
    monkeypatch.setattr(warmup, "cached", lambda f, a: False)

    def no_temp(*a, **k):
        raise OSError("no space left on device")

    monkeypatch.setattr(warmup.tempfile, "mkstemp", no_temp)
    assert warmup.start_step(ep, advance, sig) is None
