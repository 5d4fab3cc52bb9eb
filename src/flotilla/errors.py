"""Typed errors of flotilla.

``FlotillaError`` is the root. ``ScenarioError`` is raised before a run for bad input and
names the file, the key, the value and what is allowed. ``SimulationFailure`` describes an
event that ended a run (it is *recorded* in the result and in ``metrics.json``; the library
never raises it from inside the compiled loop, but ``Result.raise_for_status()`` turns it into
an exception for callers who prefer one).
"""

from __future__ import annotations

from dataclasses import dataclass


def _shown(value: object) -> str:
    """``repr(value)``, cut to 80 characters for a one-line message."""
    shown = repr(value)
    return shown if len(shown) <= 80 else shown[:77] + "..."


class FlotillaError(Exception):
    """Root of every error flotilla raises on purpose."""


class ScenarioError(FlotillaError, ValueError):
    """A scenario file or value is not valid.

    Parameters
    ----------
    file : str or None
        The scenario file ("<dict>" for an in-memory scenario).
    key : str
        Dotted key, e.g. ``simulation.dt`` or ``formation.offsets[3]``.
    value : object
        The offending value (shown with ``repr``, shortened to 80 characters, except a file
        name, key ``<file>``, which is shown whole).
    allowed : str
        What would be accepted.
    """

    def __init__(self, file: str | None, key: str, value: object, allowed: str):
        self.file = file or "<scenario>"
        self.key = key
        self.value = value
        self.allowed = allowed
        shown = repr(value) if key == "<file>" else _shown(value)
        super().__init__(f"{self.file}: {key} = {shown}: {allowed}")


class ArgumentError(FlotillaError, ValueError):
    """A function or command-line argument that is not a scenario value is out of range
    (a seed range, a thread count, a fleet size). The message names the argument, the value
    and what is allowed."""

    def __init__(self, name: str, value: object, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        shown = _shown(value)
        super().__init__(f"{name} = {shown}: {allowed}")


FAILURE_KINDS = ("left_funnel", "entered_obstacle", "vsp_stalled", "diverged", "collision")


@dataclass(frozen=True)
class FailureEvent:
    """The first event that ended a run.

    ``agent`` is 1-based (as in the paper); ``axis`` is one of ``"x"``, ``"y"``, ``"psi"``
    or None where no axis applies; ``time`` is in seconds. A ``collision`` names the second
    agent in ``other_agent`` (1-based; None for every other kind).
    """

    kind: str
    agent: int | None
    axis: str | None
    time: float
    message: str
    other_agent: int | None = None

    def to_dict(self) -> dict:
        d = {
            "kind": self.kind,
            "agent": self.agent,
            "axis": self.axis,
            "time": self.time,
            "message": self.message,
        }
        if self.other_agent is not None:
            d["other_agent"] = self.other_agent
        return d


class SimulationFailure(FlotillaError, RuntimeError):
    """A run ended early: left the funnel, a VSP entered an obstacle, a VSP stalled, or the
    state became non-finite. Carries the :class:`FailureEvent`."""

    def __init__(self, event: FailureEvent):
        self.event = event
        super().__init__(event.message)


class MissingDependencyError(FlotillaError, ImportError):
    """An optional dependency is not installed; the message gives the install command."""

    def __init__(self, package: str, extra: str, purpose: str):
        self.package = package
        self.extra = extra
        super().__init__(f"{purpose} needs {package}, which is not installed: "
                         f"pip install 'flotilla[{extra}]'")


class ResultError(FlotillaError, ValueError):
    """A result folder or file is missing or is not a flotilla result."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")



class CheckpointError(FlotillaError, ValueError):
    """A run cannot be resumed from its folder: the checkpoint or the folder belongs to
    another scenario, another flotilla version or a finished run, or is unreadable. The
    message names the file, the key, the value found and what a resume needs."""

    def __init__(self, path, key: str, value: object, allowed: str):
        self.path = str(path)
        self.key = key
        self.value = value
        self.allowed = allowed
        shown = _shown(value)
        super().__init__(f"{path}: {key} = {shown}: {allowed}")


class IncompleteRunWarning(UserWarning):
    """A result folder was loaded whose run did not finish (killed, or still running): the
    data are those of the part files flushed so far."""


class PathWarning(UserWarning):
    """A scenario's formation cannot follow its path as drawn: a slot whose inward lateral
    offset reaches a turn's radius stops or runs backwards there (the message gives the
    agents, offsets and radii)."""
