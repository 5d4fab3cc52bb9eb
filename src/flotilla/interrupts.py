"""Stopping a run cleanly on SIGINT (Ctrl-C) or SIGTERM.

The compiled loop cannot be interrupted inside a chunk, and killing the process there would
lose everything simulated so far. :class:`StopRequest` replaces the handlers of SIGINT and
SIGTERM while it is active: a signal only sets a flag, which the driver asks at every chunk
boundary (``simulate(..., stop=request)``), so the run ends within one chunk with its results
kept and ``status == "interrupted"``. A second signal while the first is pending restores the
previous handlers and raises ``KeyboardInterrupt`` at once (the results saved so far stay
whole: every write is a temporary file and a rename). The previous handlers are restored on
exit. The exit code convention for a process stopped this way is 128 + the signal number
(130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Context manager and ``stop()`` callable; ``signum`` is the first signal received."""

    def __init__(self, signals=SIGNALS):
        self.signals = tuple(signals)
        self.signum: int | None = None
        self._previous: dict = {}

    def __call__(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int | None:
        return None if self.signum is None else 128 + self.signum

    def _handle(self, signum, frame):
        if self.signum is not None:  # asked twice: stop now
            self._restore()
            raise KeyboardInterrupt
        self.signum = signum

    def _restore(self):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():  # signals reach only it
            for sig in self.signals:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        self._restore()
