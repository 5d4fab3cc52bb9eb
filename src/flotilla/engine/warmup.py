"""A cold start on two cores: when Numba's cache has no compiled step, a helper process
compiles the step (:func:`~flotilla.engine.step.advance`, which holds most of the engine's
code) into the cache while this process compiles the loop and the first stage
(:func:`~flotilla.engine.loop.kernels_for`); the loop calls the step through its address
(:func:`flotilla.engine.calls.call_void_at`), so its compile does not wait for the step's.
This process then loads the step from the cache.

The helper is ``python -P -c`` of this module (not :mod:`multiprocessing`, which would import
the caller's main script again; ``-P``: not the current directory first on its path), with
the parent's copy of flotilla on its path, and the parent's Numba cache directory, which it
checks against its own (it exits with status 2 if they differ); it gets the engine's
parameters in a temporary pickle and exits when the step is compiled, or when this process
goes (the end of its stdin). It runs in a session of its own, so a Ctrl-C meant for the run
does not kill a compile this process will need. Whatever happens to it, this process compiles
what it did not find in the cache, so results never depend on the helper; an error or an
interrupt in this process stops it. ``FLOTILLA_COMPILE_HELPER=0`` turns it off; it is off on
one core.
"""

from __future__ import annotations

import os
import pickle
import site
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

#: Environment variable: "0" turns the helper off.
ENV = "FLOTILLA_COMPILE_HELPER"
#: Seconds this process waits for the helper before stopping it and compiling the step itself.
TIMEOUT = 600.0
#: The helper's exit status when its Numba cache is not this process's.
OTHER_CACHE = 2


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may use
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _index_path(function) -> str:
    return str(function._cache._cache_file._index_path)


def cached(function, argtypes) -> bool:
    """Whether ``function`` (a dispatcher) has code for ``argtypes`` in this process or a valid
    entry for them in Numba's on-disk cache index (for the current source and machine)."""
    argtypes = tuple(argtypes)
    if argtypes in function.overloads:
        return True
    try:
        cache = function._cache
        key = cache._index_key(argtypes, function.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # a Numba without these internals, or no cache: do not start one
        return True


class Helper:
    """A running helper process (:func:`start_step`)."""

    def __init__(self, proc: subprocess.Popen, path: str):
        self.proc, self.path = proc, path

    def wait(self) -> int | None:
        """Wait for the helper (at most TIMEOUT s, then stop it): its exit status, or None."""
        try:
            return self.proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            self.stop()
            return None
        finally:
            self._close()

    def stop(self) -> None:
        """Stop the helper now (this process failed or was interrupted while compiling)."""
        self.proc.kill()
        self.proc.wait()
        self._close()

    def _close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        Path(self.path).unlink(missing_ok=True)


def _environment(function) -> dict:
    import numba

    env = dict(os.environ)
    package = Path(__file__).resolve().parents[2]  # the folder holding this flotilla
    sites = {Path(p).resolve() for p in site.getsitepackages() + [site.getusersitepackages()]}
    if package not in sites:  # a source tree: put this copy first
        env["PYTHONPATH"] = os.pathsep.join([str(package)] + [
            p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    if numba.config.CACHE_DIR:
        env["NUMBA_CACHE_DIR"] = str(numba.config.CACHE_DIR)
    return env


def start_step(ep, function, argtypes) -> Helper | None:
    """Start a helper that compiles the step for EngineParams ``ep`` when ``function`` (the
    step's dispatcher) has nothing cached for ``argtypes``; None when not needed, off, or
    when it cannot be started (a run never fails for want of a helper)."""
    if os.environ.get(ENV, "1") == "0" or _cores() < 2 or cached(function, argtypes):
        return None
    path = None
    try:
        fd, path = tempfile.mkstemp(prefix="flotilla-warmup-", suffix=".pkl")
        with os.fdopen(fd, "wb") as f:
            pickle.dump(ep, f)
        proc = subprocess.Popen(
            [sys.executable, "-P", "-c", f"import {__name__} as w; w.main()", path,
             _index_path(function)], env=_environment(function), stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    except Exception:
        if path is not None:
            Path(path).unlink(missing_ok=True)
        return None
    return Helper(proc, path)


def _exit_with_parent() -> None:
    """End this helper when its parent goes (its stdin closes) before the step is compiled."""
    while os.read(0, 4096):  # the raw descriptor: a buffered read would hold a lock that
        pass  # the interpreter's shutdown waits for (a fatal error at a normal exit)
    os._exit(3)


def main() -> None:
    """The helper: compile the step for the pickled EngineParams in ``sys.argv[1]`` into the
    cache whose index for the step is ``sys.argv[2]``."""
    threading.Thread(target=_exit_with_parent, daemon=True).start()
    from numba import typeof

    from .step import advance, step_signatures

    if _index_path(advance) != sys.argv[2]:
        sys.exit(OTHER_CACHE)
    with open(sys.argv[1], "rb") as f:
        ep = pickle.load(f)
    advance.compile(step_signatures(typeof(ep))[0])


__all__ = ["start_step", "cached", "Helper", "main", "ENV", "TIMEOUT", "OTHER_CACHE"]
