"""A cold start on two cores: when Numba's cache has no compiled step, a helper process
compiles the step (:func:`~flotilla.engine.step.advance`, which holds most of the engine's
code) into the cache while this process compiles the first stage and the loop
(:func:`~flotilla.engine.loop.kernels_for`); the loop calls the step through its address
(:func:`flotilla.engine.calls.call_void_at`), so its compile does not wait for the step's.
This process then loads the step from the cache.

The helper is ``python -c`` of this module (not :mod:`multiprocessing`, which would import the
caller's main script again), with the parent's copy of flotilla first on its path and the
parent's Numba cache directory; it gets the engine's parameters in a temporary pickle and
exits when the step is compiled (seconds to a minute). Whatever happens to it, this process
compiles what it did not find in the cache, so results never depend on the helper.
``FLOTILLA_COMPILE_HELPER=0`` turns it off; it is off on one core.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

#: Environment variable: "0" turns the helper off.
ENV = "FLOTILLA_COMPILE_HELPER"
#: Seconds this process waits for the helper before compiling the step itself.
TIMEOUT = 900.0


def cached(function, argtypes) -> bool:
    """Whether ``function`` (a dispatcher) has code for ``argtypes`` in this process or any
    index in Numba's on-disk cache (Numba decides whether it is still valid)."""
    if tuple(argtypes) in function.overloads:
        return True
    try:
        return os.path.exists(function._cache._cache_file._index_path)
    except AttributeError:  # a Numba without these internals, or no cache: do not start one
        return True


class Helper:
    """A running helper process (:func:`start_step`)."""

    def __init__(self, proc: subprocess.Popen, path: str):
        self.proc, self.path = proc, path

    def wait(self) -> int | None:
        """Wait for the helper (at most TIMEOUT s, then stop it): its exit code, or None."""
        try:
            return self.proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            self.stop()
            return None
        finally:
            Path(self.path).unlink(missing_ok=True)

    def stop(self) -> None:
        """Stop the helper now (this process failed or was interrupted while compiling)."""
        self.proc.kill()
        self.proc.wait()
        Path(self.path).unlink(missing_ok=True)


def start_step(ep, function, argtypes) -> Helper | None:
    """Start a helper that compiles the step for EngineParams ``ep`` when ``function`` (the
    step's dispatcher) has nothing cached for ``argtypes``; None when not needed or off."""
    if os.environ.get(ENV, "1") == "0" or (os.cpu_count() or 1) < 2 or cached(function, argtypes):
        return None
    import numba

    package = Path(__file__).resolve().parents[2]  # the folder holding this flotilla
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(package)] + [p for p in
                                         env.get("PYTHONPATH", "").split(os.pathsep) if p])
    if numba.config.CACHE_DIR:
        env["NUMBA_CACHE_DIR"] = str(numba.config.CACHE_DIR)
    fd, path = tempfile.mkstemp(prefix="flotilla-warmup-", suffix=".pkl")
    with os.fdopen(fd, "wb") as f:
        pickle.dump(ep, f)
    try:
        proc = subprocess.Popen([sys.executable, "-c", f"import {__name__} as w; w.main()",
                                 path], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        Path(path).unlink(missing_ok=True)
        return None
    return Helper(proc, path)


def main() -> None:
    """The helper: compile the step for the pickled EngineParams in ``sys.argv[1]``."""
    from numba import typeof

    from .step import advance, step_signatures

    with open(sys.argv[1], "rb") as f:
        ep = pickle.load(f)
    advance.compile(step_signatures(typeof(ep))[0])


__all__ = ["start_step", "cached", "Helper", "main", "ENV", "TIMEOUT"]
