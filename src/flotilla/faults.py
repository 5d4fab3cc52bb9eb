"""Fault injection: deliberate faults applied by the simulation driver at a step boundary.

Faults test that a run which goes wrong is *recorded*, not crashed: each fault below produces
a documented failure kind (:mod:`flotilla.engine.monitors`) for the agent it hits, and everything
simulated up to it is kept and saved like any failed run. Pass them to
``flotilla.simulate(scenario, faults=[...])`` (or
``flotilla.engine.loop.integrate(..., faults=...)``).

A fault acts at the step boundary k = round(time / dt), 0 < k < number of steps: the driver
stops the compiled loop there, edits the state (or the parameters), and checks the edited
state at t = k dt with the same check the loop applies after every step, so a fault that
makes the state invalid is reported at exactly the fault time. Agents are numbered from 1.

===================  =====================================================  ==================
fault                what it does at t = k dt                               failure it gives
===================  =====================================================  ==================
``NonFinite``        sets one element of one agent's state to NaN or inf     ``diverged``, that
                     (``field`` is a :class:`flotilla.engine.layout.State` field)    agent, at t
``ThrustSpike``      adds ``impulse`` J (N s, N s, N m s, body frame) to     ``left_funnel``,
                     the agent's momentum: nu += M^-1 J, the limit of a      that agent, soon
                     thrust spike shorter than dt (eq. 41 with an extra      after t, if J is
                     force of integral J)                                    large enough;
                                                                            ``diverged`` if
                                                                            the next step
                                                                            overflows
``ObstacleAppears``  a disc of ``radius`` centred on the agent's VSP is      ``entered_obstacle``,
                     added to the obstacles (it repels and is monitored      that agent, at t
                     like the others from then on)
===================  =====================================================  ==================

The compiled step is untouched: faults only split the chunks at their steps.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .errors import ScenarioError
from .engine.layout import State, unpack


class NonFinite(NamedTuple):
    """Set ``State.<field>[agent - 1].flat[index]`` to ``value`` (NaN or inf) at ``time`` (s)."""

    time: float
    agent: int
    field: str = "velocity"
    index: int = 0
    value: float = math.nan


class ThrustSpike(NamedTuple):
    """A thrust impulse ``impulse`` = [J_u, J_v, J_r] (N s, N s, N m s, body frame) on
    ``agent`` at ``time`` (s): its velocity jumps by M^-1 J."""

    time: float
    agent: int
    impulse: tuple


class ObstacleAppears(NamedTuple):
    """An obstacle of ``radius`` (m) appears centred on ``agent``'s VSP at ``time`` (s)."""

    time: float
    agent: int
    radius: float = 5.0


FAULTS = (NonFinite, ThrustSpike, ObstacleAppears)


def describe(fault) -> dict:
    """JSON-ready description, as stored in metrics.json and result.nc."""
    d = {"fault": type(fault).__name__}
    for k, v in fault._asdict().items():
        d[k] = [float(x) for x in v] if isinstance(v, (tuple, list, np.ndarray)) else v
    if isinstance(fault, NonFinite):
        d["value"] = repr(float(fault.value))  # JSON has no NaN or inf
    return d


def schedule(faults, dt: float, n_steps: int, n_agents: int) -> list:
    """[(step, fault), ...] sorted by step; refuses faults outside the run or the fleet."""
    out = []
    for i, f in enumerate(faults):
        if not isinstance(f, FAULTS):
            raise ScenarioError("<faults>", f"faults[{i}]", f, "a NonFinite, ThrustSpike or "
                                "ObstacleAppears from flotilla.faults")
        k = int(round(f.time / dt)) if math.isfinite(f.time) else -1
        if not 0 < k < n_steps:
            raise ScenarioError("<faults>", f"faults[{i}].time", f.time,
                                f"a time in (0, duration) at least one step dt = {dt:g} s "
                                "from both ends")
        if not (isinstance(f.agent, int) and 1 <= f.agent <= n_agents):
            raise ScenarioError("<faults>", f"faults[{i}].agent", f.agent,
                                f"an agent number from 1 to {n_agents}")
        if isinstance(f, NonFinite) and (f.field not in State._fields or math.isfinite(f.value)):
            raise ScenarioError("<faults>", f"faults[{i}]", f, "a State field name and a NaN "
                                "or infinite value")
        if isinstance(f, ThrustSpike) and (len(f.impulse) != 3
                                           or not all(math.isfinite(x) for x in f.impulse)):
            raise ScenarioError("<faults>", f"faults[{i}].impulse", f.impulse,
                                "3 finite numbers (N s, N s, N m s)")
        if isinstance(f, ObstacleAppears) and not (math.isfinite(f.radius) and f.radius > 0):
            raise ScenarioError("<faults>", f"faults[{i}].radius", f.radius, "a number > 0")
        out.append((k, f))
    return sorted(out, key=lambda kf: kf[0])


def apply(fault, x: np.ndarray, p, mon):
    """(x, p, mon) after the fault; x is copied, p and mon are replaced where they change."""
    x = x.copy()
    s = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0])  # views into x
    i = fault.agent - 1
    if isinstance(fault, NonFinite):
        values = getattr(s, fault.field)
        if values.ndim == 1:
            values[i] = fault.value
        else:
            values[i].reshape(-1)[fault.index] = fault.value
    elif isinstance(fault, ThrustSpike):
        mass = np.broadcast_to(np.asarray(p.mass, float).reshape(-1, 3), (s.velocity.shape[0], 3))
        s.velocity[i] += np.asarray(fault.impulse, float) / mass[i]
    else:
        row = np.array([[s.vsp_position[i, 0], s.vsp_position[i, 1], float(fault.radius)]])
        p = p._replace(obstacles=np.ascontiguousarray(np.vstack([p.obstacles, row])))
        if p.obstacle_waypoints is not None:  # moving obstacles: a fixed track for the new one
            wp = np.zeros((1,) + p.obstacle_waypoints.shape[1:])
            wp[0, 0] = row[0, :2]
            p = p._replace(
                obstacle_waypoints=np.concatenate([p.obstacle_waypoints, wp]),
                obstacle_times=np.concatenate([p.obstacle_times,
                                               np.zeros((1, wp.shape[1]))]),
                obstacle_points=np.append(p.obstacle_points, 1),
                obstacle_velocity=np.vstack([p.obstacle_velocity, np.zeros((1, 2))]))
        # The loop's per-obstacle monitors must grow with the obstacle list.
        mon = mon._replace(min_obstacle=np.append(mon.min_obstacle, np.inf),
                           min_obstacle_agent=np.append(mon.min_obstacle_agent, 0))
    return x, p, mon


__all__ = ["NonFinite", "ThrustSpike", "ObstacleAppears", "apply", "schedule", "describe"]
