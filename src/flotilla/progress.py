"""Progress reporting: the ``progress`` argument of :func:`flotilla.simulate` and
:func:`flotilla.simulate_batch` is ``None``/``False`` (nothing), ``True`` (a tqdm bar on
stderr) or a callable ``progress(t, T)`` called at every chunk boundary with the simulated
time reached and the total."""

from __future__ import annotations

import sys
from typing import Callable

from .errors import ArgumentError


def bar(total: float, label: str, delay: float = 2.0):
    """(callback, close) for a tqdm bar over simulated seconds on stderr, shown after
    ``delay`` seconds of wall time."""
    from tqdm import tqdm

    b = tqdm(total=round(total, 6), unit="s", desc=label, delay=delay, file=sys.stderr,
             bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                        "[{elapsed}<{remaining}]")

    def update(t, _total):
        b.update(round(t, 6) - b.n)

    return update, b.close


def resolve(progress, total: float, label: str) -> tuple[Callable | None, Callable[[], None]]:
    """(callback or None, close) for a ``progress`` argument."""
    if progress is None or progress is False:
        return None, lambda: None
    if progress is True:
        return bar(total, label, delay=0.0)
    if callable(progress):
        return progress, lambda: None
    raise ArgumentError("progress", progress, "True (a progress bar), False or None (none), "
                        "or a callable progress(t, total)")


__all__ = ["bar", "resolve"]
