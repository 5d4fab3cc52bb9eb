"""Killing real ``flotilla run`` processes and comparing folders (used by test_resume.py and by
tools/kill_report.py, which prints the figures of docs/reliability.md)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def child_env(**extra: str) -> dict:
    """The environment of a child `flotilla` process (with ``extra`` variables): it imports
    the flotilla this process imported (the source tree, or the installed package in CI), so
    that the scenario's path recorded in result.nc is the same in both, and so that it uses
    the same compiled code in Numba's cache (a child that imported the other copy would
    compile the whole engine again: a minute or more per copy). Every test that starts a
    flotilla process takes its environment from here."""
    import flotilla

    env = dict(os.environ, **extra)
    src = Path(flotilla.__file__).resolve().parent.parent
    if src == (ROOT / "src").resolve():
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def cli(*argv) -> list[str]:
    return [sys.executable, "-m", "flotilla.cli", *map(str, argv)]


def part_samples(folder: Path, names: list[str], axis: int = 0) -> int:
    """Samples in the part files ``names`` (those already deleted, by a run that ended and
    consolidated them, count 0)."""
    total = 0
    for name in names:
        try:
            with np.load(folder / "parts" / name) as z:
                total += z["time"].shape[axis]
        except FileNotFoundError:
            pass
    return total


class Kill(NamedTuple):
    rc: int  #: exit status of the killed process (-9 for SIGKILL, 143 for SIGTERM)
    listed_samples: int  #: samples in the part files present just before the signal
    lost_wall_s: float  #: wall time from the newest part file to the signal (computing lost)
    finished: bool  #: the run had ended before the signal came


def kill_run(argv: list, out: Path, delay: float, signum: int = signal.SIGKILL,
             axis: int = 0, timeout: float = 300.0, wait_for: str = "metrics.json") -> Kill:
    """Start ``flotilla run *argv --out out --quiet``, wait until ``out/wait_for`` exists
    (the folder's metrics.json: the run has started; checkpoint.npz: it has checkpointed),
    then ``delay`` seconds more, and send ``signum``."""
    proc = subprocess.Popen(cli("run", *argv, "--out", out, "--quiet"), env=child_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout  # a cold Numba cache compiles first
    while not (out / wait_for).exists() and proc.poll() is None:
        if time.monotonic() > deadline:
            proc.kill()
            raise TimeoutError(f"{out}: the run did not start")
        time.sleep(0.002)
    time.sleep(delay)
    names = sorted(p.name for p in (out / "parts").glob("part-*.npz")) \
        if (out / "parts").is_dir() else []
    newest = time.time()
    if names:
        try:
            newest = (out / "parts" / names[-1]).stat().st_mtime
        except FileNotFoundError:
            pass
    sent = time.time()
    finished = proc.poll() is not None
    if not finished:
        proc.send_signal(signum)
    _, err = proc.communicate(timeout=timeout)
    assert b"Traceback" not in err, err.decode()[-2000:]
    # the parts listed before the signal are whole files (renamed into place); count them now
    listed = part_samples(out, names, axis)
    finished = finished or (proc.returncode == 0)
    return Kill(proc.returncode, listed, sent - newest, finished)


def load_quietly(folder: Path):
    import flotilla

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = flotilla.load(folder)
    return ds, [str(w.message) for w in caught]


def resume(out: Path, *extra) -> subprocess.CompletedProcess:
    return subprocess.run(cli("run", "--resume", out, "--quiet", *extra), env=child_env(),
                          capture_output=True, timeout=600)


def _strip(value):
    """metrics.json content without wall times (the run's and the compile's) and thread
    counts."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items()
                if k not in ("wall_time_s", "compile_time_s", "threads")}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def differences(a: Path, b: Path) -> list[str]:
    """What differs between two finished result folders: every variable and attribute of
    result.nc, and every metric but the wall times (empty when they are equal bit for bit)."""
    da, _ = load_quietly(a)
    db, _ = load_quietly(b)
    out = []
    for name in sorted(set(da.variables) | set(db.variables)):
        if name not in da.variables or name not in db.variables:
            out.append(f"variable {name}: only in one")
            continue
        x, y = da[name].values, db[name].values
        same = (x.shape == y.shape and (np.array_equal(x, y, equal_nan=True)
                                        if x.dtype.kind == "f" else bool(np.all(x == y))))
        if not same:
            out.append(f"variable {name}")
    if da.attrs != db.attrs:
        out.append("attributes: " + ", ".join(k for k in set(da.attrs) | set(db.attrs)
                                              if da.attrs.get(k) != db.attrs.get(k)))
    ma = _strip(json.loads((a / "metrics.json").read_text()))
    mb = _strip(json.loads((b / "metrics.json").read_text()))
    if ma != mb:
        out.append("metrics: " + ", ".join(k for k in set(ma) | set(mb) if ma.get(k) != mb.get(k)))
    return out
