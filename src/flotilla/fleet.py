"""Large fleets: a lattice formation, obstacles scaled to it, and the scenario around them.

:func:`lattice_offsets` places N slots on a square lattice of even side m (the smallest even
m with m^2 >= N), ranks across the direction of travel, filled from the front rank and, in
the last rank, from the middle out. With m even every lattice coordinate is an odd multiple
of spacing/2, so no slot sits at the formation's reference point: |l_i| >= spacing/sqrt(2)
and any two slots are at least ``spacing`` apart. ``spacing > 2 R_s`` then keeps every
|l_i| > R_s (the paper's remark 3, checked by the scenario) and the slots out of each
other's repulsion range.

:func:`fleet_scenario` builds a validated :class:`~flotilla.scenario.Scenario` around it:
the paper's controller and planner values, the reference point starting at the origin with
velocity [1, 0] m/s, initial poses at the slots with a seeded jitter, and the paper's three
obstacles (section 6) scaled by the fleet's width over the paper's 120 m and placed so that
the front rank reaches the first of them after ``encounter_time`` seconds. The scenario's
``text`` is a TOML file (:func:`fleet_toml`) that ``flotilla run`` reads back.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ArgumentError
from .vehicles import PAPER_DAMPING_LINEAR, PAPER_DAMPING_QUADRATIC, PAPER_MASS
from .scenario import MAX_AGENTS, Scenario, parse_scenario

#: The paper's obstacles relative to the reference point at t = 0 (m): O1, O2, O3 as
#: [along, across, radius], and the paper fleet's width (offsets from y = -60 to 60 m).
PAPER_OBSTACLES_REL = ((300.0, 0.0, 40.0), (100.0, -50.0, 20.0), (100.0, 50.0, 10.0))
PAPER_WIDTH = 120.0


def _check_int(name, v, lo, hi):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ArgumentError(name, v, f"an integer from {lo} to {hi}")
    return int(v)


def _check_float(name, v, allowed, ok):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
            or not math.isfinite(v) or not ok(float(v)):
        raise ArgumentError(name, v, allowed)
    return float(v)


def lattice_side(n: int) -> int:
    """The smallest even m with m^2 >= n."""
    m = math.isqrt(n - 1) + 1 if n > 1 else 1
    return m + (m % 2)


def lattice_offsets(n: int, spacing: float = 20.0, r_safe: float = 5.0) -> np.ndarray:
    """(n, 2) slot offsets l_i (m) on a square lattice, front rank first (x is along the
    direction of travel).

    Raises :class:`~flotilla.errors.ArgumentError` unless 1 <= n <= 100000 and
    spacing > 2 r_safe.
    """
    n = _check_int("n_agents", n, 1, MAX_AGENTS)
    r_safe = _check_float("r_safe", r_safe, "a finite number > 0 (m)", lambda v: v > 0)
    spacing = _check_float("spacing", spacing,
                           f"a finite number > 2 R_s = {2 * r_safe:g} m (|l_i| > R_s and slots "
                           "out of each other's repulsion range)", lambda v: v > 2 * r_safe)
    m = lattice_side(n)
    half = (m - 1) / 2.0
    across = sorted(range(m), key=lambda r: (abs(r - half), r))  # middle out
    out = np.empty((n, 2))
    for i in range(n):
        rank, j = divmod(i, m)
        out[i] = ((half - rank) * spacing, (across[j] - half) * spacing)
    return out


def fleet_obstacles(offsets: np.ndarray, speed: float, encounter_time: float) -> list:
    """The paper's obstacles scaled to the fleet: [(x, y, R), ...] relative to the reference
    point at t = 0 (heading 0). Sizes and lateral positions scale with the fleet's width over
    the paper's 120 m (at least 1/2); O2 and O3 stand ``speed * encounter_time`` ahead of the
    front rank, O1 behind them as in the paper."""
    width = float(np.ptp(offsets[:, 1])) if len(offsets) > 1 else 0.0
    f = max(width / PAPER_WIDTH, 0.5)
    front = float(offsets[:, 0].max())
    o2_along, o2_r = PAPER_OBSTACLES_REL[1][0], PAPER_OBSTACLES_REL[1][2]
    base = front + speed * encounter_time + o2_r * f  # O2's near edge at front + speed * t_enc
    return [(base + (a - o2_along) * f, c * f, r * f) for a, c, r in PAPER_OBSTACLES_REL]


def _fmt(v) -> str:
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(float(v))


def fleet_toml(data: dict, comment: str = "") -> str:
    """TOML text of a scenario dict (sections of scalars and arrays, ``obstacle`` as an
    array of tables)."""
    lines = [f"# {c}" for c in comment.splitlines()]
    if "obstacle" in data and not data["obstacle"]:
        lines.append("obstacle = []  # no obstacles (leaving the key out means the paper's)")
    for sec, keys in data.items():
        if sec == "obstacle":
            continue
        lines += ["", f"[{sec}]"]
        for k, v in keys.items():
            if isinstance(v, (list, np.ndarray)) and len(v) and isinstance(v[0], (list, np.ndarray)):
                lines.append(f"{k} = [")
                lines += [f"    {_fmt(row)}," for row in v]
                lines.append("]")
            else:
                lines.append(f"{k} = {_fmt(v)}")
    for ob in data.get("obstacle", []):
        lines += ["", "[[obstacle]]", f"center = {_fmt(ob['center'])}",
                  f"radius = {_fmt(ob['radius'])}"]
    return "\n".join(lines) + "\n"


def fleet_scenario(n: int, spacing: float = 20.0, *, seed: int = 0, duration: float = 100.0,
                   jitter: float = 2.0, heading_spread: float = math.pi / 6,
                   obstacles: bool = True, encounter_time: float = 60.0,
                   method: str = "CNL-FC", dt: float = 0.01,
                   save_interval: float = 1.0, vehicle_spread: float = 0.0) -> Scenario:
    """A validated scenario of an n-agent lattice fleet (see the module docstring).

    Parameters
    ----------
    n : int
        Number of agents, 1..100000.
    spacing : float
        Lattice spacing, m; > 2 R_s (R_s = 5 m, the paper's safety radius).
    seed : int
        Seed of the initial jitter (``numpy.random.default_rng(seed)``).
    duration, dt, save_interval : float
        ``[simulation]`` values, s (``save_interval`` defaults to 1 s: a 1000-agent record
        at 0.1 s would hold 290 MB per 100 s).
    jitter : float
        Initial positions are the slots at t = 0 plus a uniform offset in
        [-jitter, jitter]^2, m; 0 <= jitter < (spacing - 2 R_s)/2 keeps the AUVs 2 R_s apart.
    heading_spread : float
        Initial headings uniform in [-heading_spread, heading_spread], rad, in [0, pi].
    obstacles : bool
        Whether to place the scaled paper obstacles (:func:`fleet_obstacles`).
    encounter_time : float
        Seconds until the front rank reaches the first obstacles, >= 0.
    method : str
        Controller variant.
    vehicle_spread : float
        A heterogeneous fleet: each agent's mass and damping are the paper's times
        (1 + vehicle_spread U(-1, 1)), drawn per agent and axis after the poses (so the poses
        of a seed do not change), in [0, 0.9]; 0: every vehicle the paper's.
    """
    r_safe = 5.0
    offsets = lattice_offsets(n, spacing, r_safe)
    seed = _check_int("seed", seed, 0, 2**63 - 1)
    limit = (float(spacing) - 2 * r_safe) / 2
    jitter = _check_float("jitter", jitter, f"a finite number in [0, {limit:g}) m, i.e. "
                          "below (spacing - 2 R_s)/2", lambda v: 0 <= v < limit)
    heading_spread = _check_float("heading_spread", heading_spread,
                                  "a finite number in [0, pi] (rad)",
                                  lambda v: 0 <= v <= math.pi)
    encounter_time = _check_float("encounter_time", encounter_time, "a finite number >= 0 (s)",
                                  lambda v: v >= 0)
    rng = np.random.default_rng(seed)
    xy = offsets + rng.uniform(-jitter, jitter, offsets.shape)
    psi = rng.uniform(-heading_spread, heading_spread, len(offsets))
    pose = np.column_stack([xy, psi]).round(6)
    spread = _check_float("vehicle_spread", vehicle_spread, "a finite number in [0, 0.9]",
                          lambda v: 0 <= v <= 0.9)
    data = {
        "simulation": {"duration": duration, "dt": dt, "method": method,
                       "save_interval": save_interval},
        "reference": {"position": [0.0, 0.0], "velocity": [1.0, 0.0], "heading": 0.0},
        "formation": {"offsets": offsets.tolist()},
        "initial": {"pose": pose.tolist()},
        **({"vehicle": {key: (np.asarray(base) * (1 + spread * rng.uniform(-1, 1, (n, 3))))
                        .round(6).tolist()
                        for key, base in (("mass", PAPER_MASS),
                                          ("damping_linear", PAPER_DAMPING_LINEAR),
                                          ("damping_quadratic", PAPER_DAMPING_QUADRATIC))}}
           if spread > 0 else {}),
        "obstacle": ([{"center": [x, y], "radius": r}
                      for x, y, r in fleet_obstacles(offsets, 1.0, encounter_time)]
                     if obstacles else []),
    }
    comment = (f"A {len(offsets)}-agent lattice fleet made by flotilla.fleet.fleet_scenario("
               f"n={len(offsets)}, spacing={float(spacing):g}, seed={seed}, jitter={jitter:g}, "
               f"heading_spread={heading_spread:g},\nobstacles={obstacles}, "
               f"encounter_time={encounter_time:g}, vehicle_spread={spread:g}); every other key "
               "takes the paper's value.")
    return parse_scenario(fleet_toml(data, comment), file=f"<fleet n={len(offsets)}>",
                          name=f"fleet{len(offsets)}")


__all__ = ["lattice_offsets", "lattice_side", "fleet_obstacles", "fleet_scenario", "fleet_toml"]
