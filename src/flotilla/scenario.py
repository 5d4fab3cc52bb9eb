"""Scenario files: schema, loading and validation.

A scenario is one TOML file that describes a whole run. Every key may be left out and then
takes the paper's value (``docs/scenario.md`` lists every key with its unit and range).
Validation happens before any run; each problem raises :class:`~flotilla.errors.ScenarioError`
with one line naming the file, the key, the value and what is allowed.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ArgumentError, ScenarioError
from .learning.grid import grid_centres
from .params import METHODS, REMEDY_NONE, REMEDY_TANGENTIAL, Params, Watch, method_params
from .vehicles import HULL_RADIUS, PAPER_DAMPING_LINEAR, PAPER_DAMPING_QUADRATIC, PAPER_MASS

#: Paper offsets l_1..l_10 (m), with the l6 erratum of READING.md section 2.
PAPER_OFFSETS = [[30.0, 0.0], [10.0, -20.0], [10.0, 20.0], [-10.0, -40.0], [-10.0, 0.0],
                 [-10.0, 40.0], [-30.0, -60.0], [-30.0, -30.0], [-30.0, 30.0], [-30.0, 60.0]]
#: Paper obstacles O_k, R_k (m).
PAPER_OBSTACLES = [{"center": [500.0, 150.0], "radius": 40.0},
                   {"center": [300.0, 100.0], "radius": 20.0},
                   {"center": [300.0, 200.0], "radius": 10.0}]
REMEDIES = {"none": REMEDY_NONE, "tangential": REMEDY_TANGENTIAL}
MAX_AGENTS = 100_000
MAX_STEPS = 10**9
#: Largest scenario file read (bytes): 100,000 agents' rows fit; a 50 MB file is refused unread.
MAX_FILE_BYTES = 16 * 2**20
#: Deepest nesting of tables and arrays below the top level (the schema needs 3: a section,
#: an array of rows, a row).
MAX_DEPTH = 6
#: Largest |coordinate| of a position (m): beyond it float64 rounding (2e-10 m at 1e6 m)
#: stops being negligible against the metre-scale geometry, and such values are typos.
MAX_COORDINATE = 1e6
#: Largest |initial heading| (rad); a larger value is most likely in degrees.
MAX_HEADING = 2 * math.pi


@dataclass(frozen=True)
class Key:
    """One scenario key: kind, default, unit, allowed range, description."""

    kind: str  # float | int | bool | str | vec | rows | ints
    default: Any
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    length: int | None = None  # vec length, or row length for rows
    choices: tuple = ()
    inf_ok: bool = False  # +inf allowed (a limit that is not there)
    per_agent: bool = False  # a vec that may also be one row per agent

    def allowed(self) -> str:
        if self.kind == "str":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        rng = self.range_text()
        if self.kind == "vec":
            what = "numbers (inf: none)" if self.inf_ok else "finite numbers"
            rows = ", or one such row per agent" if self.per_agent else ""
            return f"an array of {self.length} {what}" + (f", each {rng}" if rng else "") + rows
        if self.kind == "ints":
            return f"an array of {self.length} integers" + (f", each {rng}" if rng else "")
        if self.kind == "rows":
            return f"an array of rows of {self.length} finite numbers"
        what = "an integer" if self.kind == "int" else "a finite number"
        rows = ", or one such number per agent" if self.per_agent else ""
        return what + (f" {rng}" if rng else "") + rows

    def range_text(self) -> str:
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        return " and ".join(parts)


def _f(default, unit, doc, lo=None, hi=None, lo_open=False, hi_open=False):
    return Key("float", default, unit, doc, lo, hi, lo_open, hi_open)


#: ``[reference] kind`` values, and the keys each kind reads (others are refused).
PATH_KINDS = ("line", "circle", "waypoints", "lawnmower")
PATH_KEYS = {"line": ("position", "velocity", "heading", "speed"),
             "circle": ("center", "radius", "turn", "start_angle", "speed"),
             "waypoints": ("points", "fillet_radius", "transition_length", "transition_shape",
                           "speed"),
             "lawnmower": ("origin", "heading", "leg_length", "spacing", "legs", "first_turn",
                           "transition_length", "transition_shape", "speed")}
PATH_REQUIRED = {"line": (), "circle": ("center", "radius"),
                 "waypoints": ("points", "fillet_radius"),
                 "lawnmower": ("origin", "leg_length", "spacing", "legs")}

#: ``[actuator] anti_windup`` codes (Params.anti_windup; control.anti_windup).
ANTI_WINDUP = {"none": 0, "auxiliary": 1, "chen": 2}

POS = dict(lo=0.0, lo_open=True)
NONNEG = dict(lo=0.0)

#: The schema: section -> key -> Key. ``obstacle`` (array of tables) is handled apart.
SCHEMA: dict[str, dict[str, Key]] = {
    "simulation": {
        "duration": _f(500.0, "s", "simulated time T", hi=1e7, **POS),
        "dt": _f(0.01, "s", "fixed RK4 step", hi=1.0, **POS),
        "method": Key("str", "CNL-FC", "", "controller variant (paper section 6)",
                      choices=METHODS),
        "save_interval": _f(0.1, "s", "time between saved samples (rounded to a multiple of dt)",
                            **POS),
        "transient": _f(10.0, "s", "error ranges are taken over t >= transient", **NONNEG),
        "settle_band": _f(0.05, "m, m, rad", "band on every |e1| component for settling_time",
                          **POS),
        "stall_speed": _f(0.02, "m/s", "a VSP slower than this is stalling", **POS),
        "stall_time": _f(5.0, "s", "stalling this long in a row is a vsp_stalled event", **POS),
        "stall_ends_run": Key("bool", True, "", "whether a vsp_stalled event ends the run"),
        "checkpoint_interval": _f(100.0, "s", "simulated time between checkpoints of a run "
                                  "into a folder (0: none; results do not depend on it)",
                                  **NONNEG),
        "collision_ends_run": Key("bool", False, "", "whether a collision (two hulls "
                                  "overlapping, vehicle.radius) ends the run as a failure; "
                                  "false: recorded and the run goes on"),
    },
    "reference": {
        "kind": Key("str", "line", "", "the path of the TRP (docs/paths.md): 'line' (the "
                    "paper), 'circle', 'waypoints', 'lawnmower'", choices=PATH_KINDS),
        "position": Key("vec", [200.0, 150.0], "m", "line: TRP position q_r at t = 0",
                        length=2),
        "velocity": Key("vec", [1.0, 0.0], "m/s", "line: TRP velocity p_r (constant); agrees "
                        "with heading and speed when they are given", length=2),
        "heading": _f(0.0, "rad", "line: its heading, the formation's psi_r (default: the "
                      "direction of velocity); lawnmower: the first leg's", lo=-10.0, hi=10.0),
        "speed": _f(None, "m/s", "speed along the path (line default: |velocity|; others: 1)",
                    hi=100.0, **POS),
        "center": Key("vec", None, "m", "circle: its centre", length=2),
        "radius": _f(None, "m", "circle: its radius", hi=1e6, **POS),
        "turn": Key("str", "ccw", "", "circle: 'ccw' (counter-clockwise) or 'cw'",
                    choices=("ccw", "cw")),
        "start_angle": _f(0.0, "rad", "circle: polar angle (from +x, about the centre) of the "
                          "TRP at t = 0", lo=-10.0, hi=10.0),
        "points": Key("rows", None, "m", "waypoints: [[x, y], ...], at least 2", length=2),
        "fillet_radius": _f(None, "m", "waypoints: radius of the turns at the interior points",
                            hi=1e6, **POS),
        "origin": Key("vec", None, "m", "lawnmower: start of the first leg", length=2),
        "leg_length": _f(None, "m", "lawnmower: length of each leg", hi=1e7, **POS),
        "spacing": _f(None, "m", "lawnmower: distance between legs (turns of radius about "
                      "spacing/2)", hi=1e6, **POS),
        "legs": Key("int", None, "", "lawnmower: number of legs", lo=1, hi=10000),
        "first_turn": Key("str", "left", "", "lawnmower: side of the first turn",
                          choices=("left", "right")),
        "transition_length": _f(None, "m", "waypoints, lawnmower: length of the transitions "
                                "into and out of each turn (default: the turn radius; 0: "
                                "plain arcs, curvature jumps)", lo=0.0, hi=1e6),
        "transition_shape": Key("str", "bloss", "", "waypoints, lawnmower: 'bloss' (curvature "
                                "and its rate continuous) or 'clothoid'",
                                choices=("bloss", "clothoid")),
    },
    "formation": {
        "offsets": Key("rows", PAPER_OFFSETS, "m", "slot offsets l_i, one row [lx, ly] per agent",
                       length=2),
    },
    "initial": {
        "pose": Key("rows", None, "m, m, rad",
                    "initial poses [x, y, psi], one row per agent (default: drawn with seed)",
                    length=3),
        "velocity": Key("rows", None, "m/s, m/s, rad/s", "initial [u, v, r] (default 0)",
                        length=3),
        "vsp_position": Key("rows", None, "m", "initial VSP positions (default: AUV positions)",
                            length=2),
        "vsp_velocity": Key("rows", None, "m/s",
                            "initial VSP velocities (default: reference velocity)", length=2),
        "seed": Key("int", 0, "", "seed for drawing poses when pose is absent", lo=0, hi=2**63 - 1),
        "spread": _f(40.0, "m", "half-width of the square poses are drawn in", hi=1e6, **POS),
    },
    "vehicle": {
        "mass": Key("vec", list(PAPER_MASS), "kg, kg, kg m^2",
                    "diagonal of M (one row per agent: a heterogeneous fleet)", length=3, lo=0.0,
                    lo_open=True, per_agent=True),
        "damping_linear": Key("vec", list(PAPER_DAMPING_LINEAR), "N s/m, N s/m, N m s/rad",
                              "linear damping (or one row per agent)", length=3, lo=0.0,
                              per_agent=True),
        "damping_quadratic": Key("vec", list(PAPER_DAMPING_QUADRATIC),
                                 "N s^2/m^2, N s^2/m^2, N m s^2/rad^2",
                                 "quadratic damping (or one row per agent)", length=3, lo=0.0,
                                 per_agent=True),
        "radius": Key("float", HULL_RADIUS, "m", "radius of the disc containing the hull, "
                      "about half its length, for the collision check (0: no check; or one "
                      "number per agent)", lo=0.0, hi=1e3, per_agent=True),
    },
    "planner": {
        "c1": _f(0.05, "1/s^2", "VSP position gain (eq. 44)", **POS),
        "c2": _f(0.5, "1/s", "VSP velocity gain (eq. 44)", **POS),
        "potential_gain": _f(4.0, "m^3/s^2", "potential strength k_s (eq. 13)", **NONNEG),
        "safety_radius": _f(5.0, "m", "potential radius R_s (eq. 13)", **POS),
        "saddle_remedy": Key("str", "tangential", "",
                             "'none' = printed law; 'tangential' = saddle remedy",
                             choices=tuple(REMEDIES)),
        "saddle_gain": _f(1.0, "", "tangential / radial magnitude of the remedy", **NONNEG),
        "saddle_angle": _f(0.2, "rad", "half-angle of the cone where the remedy acts", lo=0.0,
                           hi=math.pi / 2, lo_open=True),
        "moving_obstacle_term": Key("str", "none", "", "'ge_cui' = the distance of the obstacle "
                                    "potential shortened by the braking distance of the "
                                    "approach to a moving obstacle (Ge and Cui 2002); 'none'",
                                    choices=("none", "ge_cui")),
        "max_deceleration": _f(0.5, "m/s^2", "a_max of the braking distance v^2/(2 a_max)",
                               hi=100.0, **POS),
        "feedforward": Key("bool", True, "", "add the slot's acceleration to eq. 44 (a curved "
                           "path or a formation change; false: eq. 44 as printed; the same on "
                           "a straight line)"),
    },
    "funnel": {
        "amplitude": _f(10.0, "m", "k_b in m(t) = k_b exp(-k_l t) + k_z", **NONNEG),
        "decay": _f(0.07, "1/s", "k_l", **NONNEG),
        "floor": _f(1.0, "m", "k_z", **POS),
    },
    "controller": {
        "k1": _f(5.0, "1/s", "eq. 49 linear gain", **POS),
        "kc1": _f(0.5, "", "eq. 49 finite-time gain", **NONNEG),
        "kr": _f(0.6, "", "finite-time exponent", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        "k2": _f(5.0, "1/s", "eq. 50 linear gain", **POS),
        "kc2": _f(0.5, "", "eq. 50 finite-time gain", **NONNEG),
    },
    "differentiator": {
        "kappa1": _f(100.0, "", "Levant gain kappa_1 (eq. 51)", **POS),
        "kappa2": _f(1e-4, "", "Levant gain kappa_2 (eq. 51)", **NONNEG),
    },
    "learning": {
        "k3": _f(0.1, "1/s", "SPEM linear gain (eq. 53)", **NONNEG),
        "lambda_chi": _f(200.0, "", "prediction-error weight (eqs. 53-54)", **NONNEG),
        "kc3": _f(0.1, "", "SPEM finite-time gain (eq. 53)", **NONNEG),
        "rate": _f(0.1, "", "learning rate lambda (eq. 54)", **NONNEG),
        "leakage": _f(0.01, "", "weight leakage k4 (eq. 54)", **NONNEG),
    },
    "current": {
        "speed": _f(0.0, "m/s", "speed V of the water over ground (0: still water, the paper)",
                    lo=0.0, hi=5.0),
        "direction": _f(0.0, "rad", "direction beta the water flows toward, from +x",
                        lo=-10.0, hi=10.0),
        "speed_std": _f(0.0, "m/s", "stationary std of the Gauss-Markov variation of the speed "
                        "(0: constant)", lo=0.0, hi=5.0),
        "direction_std": _f(0.0, "rad", "stationary std of the Gauss-Markov variation of the "
                            "direction (0: constant)", lo=0.0, hi=10.0),
        "time_constant": _f(600.0, "s", "correlation time of the variation", hi=1e7, **POS),
        "seed": Key("int", 0, "", "key of the variation (a counter-based stream)", lo=0,
                    hi=2**63 - 1),
    },
    "actuator": {
        "max_force": Key("vec", [math.inf] * 3, "N, N, N m",
                         "thrust limits [X, Y, N]: the applied force is the command clipped to "
                         "+-max_force (inf: no limit, the paper)", length=3, lo=0.0,
                         inf_ok=True),
        "time_constant": _f(0.0, "s", "first-order thruster lag T (0: none; else >= "
                            "simulation.dt)", lo=0.0, hi=1e4),
        "max_rate": Key("vec", [math.inf] * 3, "N/s, N/s, N m/s",
                        "limits on the rate of the thrusters' force (inf: none; needs "
                        "time_constant > 0)", length=3, lo=0.0, lo_open=True, inf_ok=True),
        "anti_windup": Key("str", "none", "", "'none' = plain clipping; 'auxiliary' = the "
                           "first-order auxiliary system (Chen, Ge and Ren 2011) driven by "
                           "applied - commanded; 'chen' = with their nonlinear term (stiff)",
                           choices=tuple(ANTI_WINDUP)),
        "anti_windup_gain": _f(1.0, "1/s", "K of the auxiliary system", hi=1e4, **POS),
        "anti_windup_threshold": _f(1e-3, "m/s", "sigma, the ball of the 'chen' form", hi=1e3,
                                    **POS),
    },
    "sensors": {
        "pose_std": Key("vec", [0.0, 0.0, 0.0], "m, m, rad",
                        "std of the white noise on the measured pose [x, y, psi] (0: exact)",
                        length=3, lo=0.0, hi=100.0),
        "velocity_std": Key("vec", [0.0, 0.0, 0.0], "m/s, m/s, rad/s",
                            "std of the white noise on the measured velocity [u, v, r]",
                            length=3, lo=0.0, hi=10.0),
        "rate": _f(0.0, "Hz", "noise samples per second, held in between (0: every step)",
                   lo=0.0, hi=1e6),
        "seed": Key("int", 0, "", "key of the noise (a counter-based stream)", lo=0,
                    hi=2**63 - 1),
        "bias_std": Key("vec", [0.0] * 6, "m, m, rad, m/s, m/s, rad/s",
                        "stationary std of a Gauss-Markov bias on [x, y, psi, u, v, r] (0: none)",
                        length=6, lo=0.0, hi=100.0),
        "bias_time_constant": _f(100.0, "s", "correlation time of the bias", hi=1e7, **POS),
    },
    "safety": {
        "filter": Key("str", "none", "", "'barrier' = the decentralised safety-barrier filter "
                      "on the commanded motion (Wang, Ames and Egerstedt 2017; "
                      "docs/safety.md); 'none' = the paper", choices=("none", "barrier")),
        "margin": _f(0.5, "m", "added to the two hull radii: the barrier keeps centres "
                     "r_i + r_j + margin apart", lo=0.0, hi=1e3),
        "k0": _f(400.0, "1/s^2", "barrier gain k0 of h'' + k1 h' + k0 h >= 0", hi=1e4, **POS),
        "k1": _f(40.0, "1/s", "barrier gain k1 (k1^2 >= 4 k0: real roots)", hi=1e4, **POS),
        "include_obstacles": Key("bool", True, "", "also keep the AUVs (hull radius + "
                                 "margin) off the obstacle discs"),
        "robust_margin": _f(0.0, "m/s^2", "bound on the acceleration the filter cannot "
                            "predict (learned-dynamics error): each row tightened by it",
                            lo=0.0, hi=1e3),
        "prediction": Key("str", "spem", "", "the unknown f in the filter's prediction "
                          "of the acceleration: 'network' = W^T phi; 'spem' = W^T phi plus "
                          "the SPEM's correction k3 chi + kc3 lx^kr sig(chi)^kr (eq. 53)",
                          choices=("spem", "network")),
    },
    "rbf": {
        "nodes": Key("ints", [7, 7, 3], "", "grid nodes along u, v, r (147 in the paper)",
                     length=3, lo=1, hi=64),
        "u_range": Key("vec", [-2.0, 8.0], "m/s", "grid range of u [lo, hi]", length=2),
        "v_range": Key("vec", [-2.5, 2.5], "m/s", "grid range of v [lo, hi]", length=2),
        "r_range": Key("vec", [-2.0, 2.0], "rad/s", "grid range of r [lo, hi]", length=2),
        "width": _f(1.0, "(m/s)^2", "RBF width J (eq. 7)", hi=1e6, **POS),
    },
}
OBSTACLE_KEYS = {"center": Key("vec", None, "m", "obstacle centre O_k (at t = 0 if it moves; "
                                "optional with path: its first point)", length=2),
                 "velocity": Key("vec", None, "m/s", "constant velocity of a moving obstacle "
                                 "(default: fixed)", length=2, lo=-100.0, hi=100.0),
                 "path": Key("rows", None, "m", "waypoints [[x, y], ...] the obstacle follows "
                             "from the first at speed, stopping at the last", length=2),
                 "speed": _f(None, "m/s", "speed along path (required with path)", hi=100.0,
                             **POS),
                 "radius": _f(None, "m", "obstacle radius R_k", hi=1e7, **POS)}
SECTIONS = tuple(SCHEMA) + ("obstacle",)


def _suggest(name: str, options) -> str:
    same_letters = [o for o in options if o.lower() == name.lower()]
    close = same_letters or difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _home(key: str, besides: str = "") -> str:
    """Where a key that is not in its table belongs, as a hint: the sections holding it."""
    homes = [sec for sec, keys in SCHEMA.items() if key in keys and sec != besides]
    return f" ({key!r} is a key of {' and '.join(f'[{h}]' for h in homes)})" if homes else ""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Checker:
    def __init__(self, file: str):
        self.file = file

    def fail(self, key, value, allowed):
        raise ScenarioError(self.file, key, value, allowed)

    def number(self, name, v, spec: Key, integer=False):
        if integer:
            if not isinstance(v, int) or isinstance(v, bool):
                self.fail(name, v, spec.allowed())
        elif not _is_number(v):
            self.fail(name, v, spec.allowed())
        try:
            v = int(v) if integer else float(v)
        except OverflowError:  # an integer too large for a float
            self.fail(name, v, spec.allowed())
        if not integer and not math.isfinite(v) and not (spec.inf_ok and v == math.inf):
            self.fail(name, v, spec.allowed())
        if spec.lo is not None and (v < spec.lo or (spec.lo_open and v == spec.lo)):
            self.fail(name, v, spec.allowed())
        if spec.hi is not None and (v > spec.hi or (spec.hi_open and v == spec.hi)):
            self.fail(name, v, spec.allowed())
        return v

    def value(self, name, v, spec: Key):
        if spec.kind == "float" and spec.per_agent and isinstance(v, list):
            if not v or len(v) > MAX_AGENTS:
                self.fail(name, f"<{len(v)} numbers>", spec.allowed())
            return [self.number(f"{name}[{i}]", x, spec) for i, x in enumerate(v)]
        if spec.kind == "float":
            return self.number(name, v, spec)
        if spec.kind == "int":
            return self.number(name, v, spec, integer=True)
        if spec.kind == "bool":
            if not isinstance(v, bool):
                self.fail(name, v, spec.allowed())
            return v
        if spec.kind == "str":
            if v not in spec.choices:
                self.fail(name, v, spec.allowed() + _suggest(str(v), spec.choices))
            return v
        if spec.per_agent and isinstance(v, list) and v and all(isinstance(r, list) for r in v):
            if len(v) > MAX_AGENTS:
                self.fail(name, f"<{len(v)} rows>", f"at most {MAX_AGENTS} rows")
            one = Key(spec.kind, None, spec.unit, spec.doc, spec.lo, spec.hi, spec.lo_open,
                      spec.hi_open, spec.length)
            return [self.value(f"{name}[{i}]", row, one) for i, row in enumerate(v)]
        if spec.kind in ("vec", "ints"):
            if not isinstance(v, list) or len(v) != spec.length:
                self.fail(name, v, spec.allowed())
            return [self.number(f"{name}[{j}]", x, spec, integer=spec.kind == "ints")
                    for j, x in enumerate(v)]
        if spec.kind == "rows":
            if not isinstance(v, list) or len(v) == 0:
                self.fail(name, v, f"a non-empty array of rows of {spec.length} finite numbers")
            if len(v) > MAX_AGENTS:
                self.fail(name, f"<{len(v)} rows>", f"at most {MAX_AGENTS} rows")
            free = Key("float", None, spec.unit, spec.doc)
            rows = []
            for i, row in enumerate(v):
                if not isinstance(row, list) or len(row) != spec.length:
                    self.fail(f"{name}[{i}]", row, f"a row of {spec.length} finite numbers")
                rows.append([self.number(f"{name}[{i}][{j}]", x, free) for j, x in enumerate(row)])
            return rows
        raise AssertionError(spec.kind)  # schema bug, not user input


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: plain Python values in SI units.

    ``values[section][key]`` holds every key (defaults filled in); ``obstacles`` is a list of
    ``(center_x, center_y, radius)``; ``source`` the file name (or ``"<dict>"``), ``text``
    the file's text (stored in results) and ``given`` the parsed data as written (before
    defaults), from which :meth:`with_value` re-validates.
    """

    values: dict
    obstacles: tuple
    source: str = "<dict>"
    text: str = ""
    name: str = "scenario"
    given: dict = field(default_factory=dict)
    #: per obstacle: {} (fixed), {"velocity": [vx, vy]} or {"path": [...], "speed": s}; empty
    #: when every obstacle is fixed (formation.obstacles)
    motions: tuple = ()
    #: formation changes: (time, offsets, blend_time) in time order ([[formation.change]])
    changes: tuple = ()

    def __getitem__(self, section: str) -> dict:
        return self.values[section]

    @property
    def method(self) -> str:
        return self.values["simulation"]["method"]

    @property
    def n_agents(self) -> int:
        return len(self.values["formation"]["offsets"])

    def with_value(self, key: str, value) -> "Scenario":
        """A new, re-validated scenario with ``key`` (dotted, e.g. ``simulation.dt``) set."""
        section, _, name = key.partition(".")
        data = copy.deepcopy(self.given)
        data.setdefault(section, {})[name] = value
        return from_dict(data, file=self.source, text=self.text, name=self.name)

    def with_method(self, method: str) -> "Scenario":
        """The same scenario with another controller variant."""
        return self.with_value("simulation.method", method)

    def to_toml(self) -> str:
        """This scenario as TOML text with every key written out (drawn initial poses
        included), so that ``parse_scenario(s.to_toml())`` has the same values and obstacles.

        Floats are written with ``repr``, which reads back to the same float64."""
        lines = [f"# flotilla scenario {self.name!r}, resolved from {self.source}"]
        if not self.obstacles:
            lines.append("obstacle = []")
        for section, keys in SCHEMA.items():
            lines.append(f"\n[{section}]")
            if section == "reference":  # its kind's keys only (the others are derived)
                keys = ("kind",) + PATH_KEYS[self.values["reference"]["kind"]]
            for key in keys:
                value = self.values[section][key]
                if value is not None:
                    lines.append(f"{key} = {_toml_value(value)}")
            if section == "formation":
                for t, offsets, blend in self.changes:
                    lines.append(f"\n[[formation.change]]\ntime = {_toml_value(t)}\n"
                                 f"offsets = {_toml_value(offsets)}\n"
                                 f"blend_time = {_toml_value(blend)}")
        for k, (ox, oy, r) in enumerate(self.obstacles):
            lines.append(f"\n[[obstacle]]\ncenter = {_toml_value([ox, oy])}\n"
                         f"radius = {_toml_value(r)}")
            for key, value in (self.motions[k] if self.motions else {}).items():
                lines.append(f"{key} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"

    def params(self) -> tuple[Params, Watch]:
        """Numerical parameters of the compiled core for this scenario's method."""
        v = self.values
        rbf = v["rbf"]
        centres = grid_centres(rbf["nodes"], (rbf["u_range"], rbf["v_range"], rbf["r_range"]))
        obstacles = np.array(self.obstacles, dtype=np.float64).reshape(-1, 3)
        pl, ct, lr = v["planner"], v["controller"], v["learning"]
        p = Params(
            mass=np.array(v["vehicle"]["mass"], float),
            damp_lin=np.array(v["vehicle"]["damping_linear"], float),
            damp_quad=np.array(v["vehicle"]["damping_quadratic"], float),
            c1=pl["c1"], c2=pl["c2"], k_rep=pl["potential_gain"], r_safe=pl["safety_radius"],
            offsets=np.array(v["formation"]["offsets"], float),
            ref_position=np.array(v["reference"]["position"], float),
            ref_velocity=np.array(v["reference"]["velocity"], float),
            ref_heading=v["reference"]["heading"], obstacles=obstacles,
            saddle_remedy=REMEDIES[pl["saddle_remedy"]], saddle_gain=pl["saddle_gain"],
            saddle_angle=pl["saddle_angle"],
            funnel_kb=v["funnel"]["amplitude"], funnel_kl=v["funnel"]["decay"],
            funnel_kz=v["funnel"]["floor"],
            k1=ct["k1"], kc1=ct["kc1"], kr=ct["kr"], k2=ct["k2"], kc2=ct["kc2"],
            lev_ka=v["differentiator"]["kappa1"], lev_kb=v["differentiator"]["kappa2"],
            k3=lr["k3"], lx=lr["lambda_chi"], kc3=lr["kc3"], lam=lr["rate"], k4=lr["leakage"],
            composite=1.0, rbf_centres=centres, rbf_width=rbf["width"],
            current=v["current"]["speed"] * np.array([math.cos(v["current"]["direction"]),
                                                      math.sin(v["current"]["direction"])]),
            max_force=np.array(v["actuator"]["max_force"], float),
            pose_std=np.array(v["sensors"]["pose_std"], float),
            velocity_std=np.array(v["sensors"]["velocity_std"], float),
            sensor_rate=float(v["sensors"]["rate"] or 1.0 / v["simulation"]["dt"]),
            sensor_seed=int(v["sensors"]["seed"]), **_world_params(v), **self._tracks(),
            **self._slots())
        sim = v["simulation"]
        w = Watch(sim["stall_speed"], sim["stall_time"], sim["stall_ends_run"], sim["transient"],
                  sim["settle_band"], centres.min(axis=0), centres.max(axis=0),
                  sim["collision_ends_run"])
        return method_params(p, self.method), w

    def _slots(self) -> dict:
        """The path and formation-change fields of Params (none for the paper's line)."""
        v = self.values
        out = {"feedforward": bool(v["planner"]["feedforward"])}
        if v["reference"]["kind"] != "line":
            table, speed = path_table(v["reference"])
            out.update(path=table, path_speed=speed)
        if self.changes:
            n = self.n_agents
            out.update(change_times=np.array([c[0] for c in self.changes], float),
                       change_blend=np.array([c[2] for c in self.changes], float),
                       change_offsets=np.array([c[1] for c in self.changes],
                                               float).reshape(-1, n, 2))
        return out

    def _tracks(self) -> dict:
        """The obstacle tracks of Params (none when every obstacle is fixed)."""
        if not self.motions:
            return {}
        from .formation.obstacles import tracks

        return tracks(self.obstacles, self.motions)

    def initial(self) -> dict:
        """Initial arrays: pose, velocity, vsp_position, vsp_velocity (agents leading)."""
        ini = self.values["initial"]
        n = self.n_agents
        pose = np.array(ini["pose"], float)
        vel = np.zeros((n, 3)) if ini["velocity"] is None else np.array(ini["velocity"], float)
        q0 = pose[:, :2].copy() if ini["vsp_position"] is None else np.array(ini["vsp_position"], float)
        p0 = (np.tile(np.array(self.values["reference"]["velocity"], float), (n, 1))
              if ini["vsp_velocity"] is None else np.array(ini["vsp_velocity"], float))
        return {"pose": pose, "velocity": vel, "vsp_position": q0, "vsp_velocity": p0}


def _world_params(v: dict) -> dict:
    """The Params fields of the variation of [current], the lag and anti-windup of
    [actuator] and the bias of [sensors]."""
    cu, ac, se = v["current"], v["actuator"], v["sensors"]
    return dict(
        bias_std=np.array(se["bias_std"], float), bias_time_constant=se["bias_time_constant"],
        current_speed=cu["speed"], current_direction=cu["direction"],
        current_std=np.array([cu["speed_std"], cu["direction_std"]], float),
        current_time_constant=cu["time_constant"], current_seed=int(cu["seed"]),
        current_rate=1.0 / v["simulation"]["dt"], thrust_time_constant=ac["time_constant"],
        max_rate=np.array(ac["max_rate"], float),
        anti_windup=ANTI_WINDUP[ac["anti_windup"]],
        anti_windup_gain=ac["anti_windup_gain"],
        anti_windup_threshold=ac["anti_windup_threshold"],
        hull_radius=np.array(v["vehicle"]["radius"], float).reshape(-1),
        safety=int(v["safety"]["filter"] == "barrier"), safety_margin=v["safety"]["margin"],
        safety_k0=v["safety"]["k0"], safety_k1=v["safety"]["k1"],
        safety_obstacles=bool(v["safety"]["include_obstacles"]),
        safety_robust=v["safety"]["robust_margin"],
        safety_prediction=int(v["safety"]["prediction"] == "spem"),
        moving_obstacle_term=int(v["planner"]["moving_obstacle_term"] == "ge_cui"),
        max_deceleration=v["planner"]["max_deceleration"])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # finite after validation; repr round-trips exactly
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")  # schema bug, not user input


def random_initial_poses(offsets, ref_position, seed: int, spread: float, min_separation: float,
                         obstacles=(), max_tries: int = 100_000,
                         heading: float = 0.0) -> np.ndarray:
    """Draw initial poses: positions uniform in a square of half-width ``spread`` around the
    centroid of the slots at t = 0, headings uniform in [-pi, pi); rejection keeps every pair
    at least ``min_separation`` apart and every AUV outside the obstacles' safety zones.
    ``numpy.random.default_rng(seed)`` is the only source of randomness."""
    offsets = np.asarray(offsets, float)
    rng = np.random.default_rng(seed)
    c, sn = math.cos(heading), math.sin(heading)
    mean = offsets.mean(axis=0)
    centre = np.asarray(ref_position, float) + np.array([c * mean[0] - sn * mean[1],
                                                         sn * mean[0] + c * mean[1]])
    out = np.empty((len(offsets), 3))
    placed = 0
    for _ in range(max_tries):
        xy = centre + rng.uniform(-spread, spread, 2)
        psi = rng.uniform(-math.pi, math.pi)
        if placed and np.min(np.hypot(*(out[:placed, :2] - xy).T)) < min_separation:
            continue
        if any(math.hypot(xy[0] - ox, xy[1] - oy) <= r + min_separation for ox, oy, r in obstacles):
            continue
        out[placed] = (xy[0], xy[1], psi)
        placed += 1
        if placed == len(offsets):
            return out
    raise ScenarioError(None, "initial.spread", spread,
                        f"too small to place {len(offsets)} agents {min_separation:g} m apart")


def from_dict(data: dict, file: str = "<dict>", text: str = "", name: str = "scenario") -> Scenario:
    """Validate a parsed scenario (as from TOML) and fill in defaults."""
    ck = _Checker(file)
    if not isinstance(data, dict):
        ck.fail("<top level>", data, "a table of sections")
    values: dict[str, dict] = {}
    for sec in data:
        if sec not in SECTIONS:
            ck.fail(sec, "[...]" if isinstance(data[sec], dict) else data[sec],
                    "not a section; sections are " + ", ".join(SECTIONS)
                    + (_home(sec) or _suggest(sec, SECTIONS)))
    for sec, keys in SCHEMA.items():
        given = data.get(sec, {})
        if not isinstance(given, dict):
            ck.fail(sec, given, f"a table [{sec}]")
        for key in given:
            if key not in keys and not (sec == "formation" and key == "change"):
                ck.fail(f"{sec}.{key}", given[key], f"not a key of [{sec}]; keys are "
                        + ", ".join(keys) + (_suggest(key, keys) or _home(key, sec)))
        values[sec] = {k: (ck.value(f"{sec}.{k}", given[k], spec) if k in given
                           else copy.deepcopy(spec.default))
                       for k, spec in keys.items()}
    obstacles, motions = _obstacles(ck, data)
    _reference(ck, values, data.get("reference", {}))
    changes = _formation_changes(ck, values, data.get("formation", {}))
    _cross_checks(ck, values, obstacles, data)
    return Scenario(values, tuple(obstacles), file, text, name, copy.deepcopy(data),
                    tuple(motions), tuple(changes))


def _reference(ck: _Checker, v: dict, given: dict) -> None:
    """[reference]: only the keys of its kind; a line's velocity, heading and speed agree
    (each derived from the others when absent); a curved path is built
    (formation.paths) and position, velocity and heading become the TRP's at t = 0."""
    ref = v["reference"]
    kind = ref["kind"]
    for key in given:
        if key != "kind" and key not in PATH_KEYS[kind]:
            ck.fail(f"reference.{key}", given[key], "absent with kind = " + repr(kind)
                    + " (its keys: " + ", ".join(PATH_KEYS[kind]) + ")")
    for key in PATH_REQUIRED[kind]:
        if key not in given:
            ck.fail(f"reference.{key}", None, f"required with kind = {kind!r}: "
                    + SCHEMA["reference"][key].allowed())
    if kind == "line":
        _line(ck, ref, given)
        return
    try:
        table, speed = path_table(ref)
    except ScenarioError as exc:  # named through this file
        ck.fail(exc.key, exc.value, exc.allowed)
    from .formation.paths import path_point, slot_reversal

    flagged = slot_reversal(table, v["formation"]["offsets"])
    if flagged:
        import warnings

        from .errors import PathWarning

        warnings.warn(PathWarning(
            f"{ck.file}: reference: the slots of agents "
            + ", ".join(f"{i + 1} (inward offset {off:g} m, turn radius {r:.4g} m)"
                        for i, off, r in flagged)
            + " reach the turn radius: they stop or run backwards in the turn (widen the turns "
            "or narrow the formation)"), stacklevel=2)

    qx, qy, vx, vy, _, _, psi, _, _ = path_point(0.0, speed, table)
    ref.update(position=[float(qx), float(qy)], velocity=[float(vx), float(vy)],
               heading=float(psi), speed=speed)


def _line(ck: _Checker, ref: dict, given: dict) -> None:
    """A line's velocity, heading and speed: velocity alone sets the other two; heading
    and/or speed alone set velocity = speed [cos heading, sin heading]; all given must agree."""
    vel = ref["velocity"]
    if "velocity" not in given:
        speed = ref["speed"] if ref["speed"] is not None else 1.0
        ref["velocity"] = [speed * math.cos(ref["heading"]), speed * math.sin(ref["heading"])]
        ref["speed"] = speed
        return
    norm = math.hypot(vel[0], vel[1])
    heading = ref["heading"] if "heading" in given else math.atan2(vel[1], vel[0])
    speed = ref["speed"] if ref["speed"] is not None else norm
    want = [speed * math.cos(heading), speed * math.sin(heading)]
    if math.hypot(vel[0] - want[0], vel[1] - want[1]) > 1e-9 * max(1.0, norm):
        ck.fail("reference.velocity", vel, f"the line's speed {speed:g} m/s along its heading "
                f"{heading:g} rad, {[round(w, 12) for w in want]}: give heading and speed "
                "(the formation turns with the heading) or velocity alone")
    ref["heading"], ref["speed"] = heading, speed


def path_table(ref: dict):
    """(PathTable, speed) of a curved [reference] (values filled in); raises ScenarioError
    through the caller's file when the geometry cannot be built."""
    from .formation import paths

    kind, speed = ref["kind"], ref["speed"] if ref["speed"] is not None else 1.0
    try:
        if kind == "circle":
            table = paths.build_circle(ref["center"], ref["radius"], ref["turn"],
                                       ref["start_angle"])[0]
        elif kind == "waypoints":
            table = paths.build_waypoints(ref["points"], ref["fillet_radius"],
                                          ref["transition_length"], ref["transition_shape"])[0]
        else:
            table = paths.build_lawnmower(ref["origin"], ref["heading"], ref["leg_length"],
                                          ref["spacing"], ref["legs"], ref["transition_length"],
                                          ref["transition_shape"], ref["first_turn"])[0]
    except ArgumentError as exc:
        raise ScenarioError(None, f"reference.{exc.name}", exc.value, exc.allowed) from None
    return table, float(speed)


def _formation_changes(ck: _Checker, v: dict, given: dict) -> list:
    """[[formation.change]] tables: time (s), offsets (one row per agent), blend_time (s);
    in time order, each blend over before the next change."""
    raw = given.get("change", [])
    if not isinstance(raw, list):
        ck.fail("formation.change", raw, "an array of tables [[formation.change]] with time, "
                "offsets and blend_time")
    n, out, free = len(v["formation"]["offsets"]), [], 0.0
    spec = {"time": _f(None, "s", "", lo=0.0, hi=1e7), "blend_time": _f(None, "s", "", hi=1e7,
                                                                        **POS),
            "offsets": SCHEMA["formation"]["offsets"]}
    for c, ch in enumerate(raw):
        name = f"formation.change[{c}]"
        if not isinstance(ch, dict):
            ck.fail(name, ch, "a table with time, offsets and blend_time")
        for key in ch:
            if key not in spec:
                ck.fail(f"{name}.{key}", ch[key], "not a key of [[formation.change]]; keys are "
                        "time, offsets, blend_time" + _suggest(key, spec))
        vals = {}
        for key in spec:
            if key not in ch:
                ck.fail(f"{name}.{key}", None, "required: " + spec[key].allowed())
            vals[key] = ck.value(f"{name}.{key}", ch[key], spec[key])
        if len(vals["offsets"]) != n:
            ck.fail(f"{name}.offsets", f"<{len(vals['offsets'])} rows>",
                    f"{n} rows, one per agent of formation.offsets")
        if vals["time"] < free:
            ck.fail(f"{name}.time", vals["time"], f">= {free:g} s (after the change before it "
                    "and its blend)")
        free = vals["time"] + vals["blend_time"]
        out.append((vals["time"], vals["offsets"], vals["blend_time"]))
    return out


def _obstacles(ck: _Checker, data: dict) -> tuple[list, list]:
    """The obstacles [(x, y, R)] at t = 0 and their motions (formation.obstacles.tracks)."""
    if "obstacle" not in data:
        return [(o["center"][0], o["center"][1], o["radius"]) for o in PAPER_OBSTACLES], []
    raw = data["obstacle"]
    if not isinstance(raw, list):
        ck.fail("obstacle", raw, "an array of tables [[obstacle]] with center and radius")
    out, motions = [], []
    for k, ob in enumerate(raw):
        name = f"obstacle[{k}]"
        if not isinstance(ob, dict):
            ck.fail(name, ob, "a table with center = [x, y] and radius")
        for key in ob:
            if key not in OBSTACLE_KEYS:
                ck.fail(f"{name}.{key}", ob[key], "not a key of [[obstacle]]; keys are "
                        + ", ".join(OBSTACLE_KEYS) + _suggest(key, OBSTACLE_KEYS))
        c, motion = _obstacle_motion(ck, name, ob)
        if "radius" not in ob:
            ck.fail(f"{name}.radius", None, "required: " + OBSTACLE_KEYS["radius"].allowed())
        r = ck.value(f"{name}.radius", ob["radius"], OBSTACLE_KEYS["radius"])
        out.append((c[0], c[1], r))
        motions.append(motion)
    return out, (motions if any(motions) else [])


def _obstacle_motion(ck: _Checker, name: str, ob: dict) -> tuple[list, dict]:
    """The centre at t = 0 and the motion ({}, {"velocity"}, or {"path", "speed"})."""
    spec = OBSTACLE_KEYS
    if "path" in ob:
        path = ck.value(f"{name}.path", ob["path"], spec["path"])
        if len(path) < 2:
            ck.fail(f"{name}.path", ob["path"], "at least 2 waypoints [[x, y], ...]")
        for m in range(1, len(path)):
            if path[m] == path[m - 1]:
                ck.fail(f"{name}.path[{m}]", path[m], "a waypoint other than the one before")
        if "velocity" in ob:
            ck.fail(f"{name}.velocity", ob["velocity"], "absent when path is given (the path "
                    "and speed set the motion)")
        if "speed" not in ob:
            ck.fail(f"{name}.speed", None, "required with path: " + spec["speed"].allowed())
        speed = ck.value(f"{name}.speed", ob["speed"], spec["speed"])
        if "center" in ob and ck.value(f"{name}.center", ob["center"], spec["center"]) != path[0]:
            ck.fail(f"{name}.center", ob["center"], f"absent, or the first waypoint {path[0]}")
        return path[0], {"path": path, "speed": speed}
    if "speed" in ob:
        ck.fail(f"{name}.speed", ob["speed"], "only with path (a constant velocity is "
                "velocity = [vx, vy])")
    if "center" not in ob:
        ck.fail(f"{name}.center", None, "required: " + spec["center"].allowed())
    c = ck.value(f"{name}.center", ob["center"], spec["center"])
    if "velocity" in ob:
        v = ck.value(f"{name}.velocity", ob["velocity"], spec["velocity"])
        return c, ({"velocity": v} if any(x != 0.0 for x in v) else {})
    return c, {}


def _coordinates(ck: _Checker, v: dict, obstacles: list) -> None:
    """Positions within MAX_COORDINATE of the origin, initial headings within MAX_HEADING."""
    where = f"a coordinate with |value| <= {MAX_COORDINATE:g} m"
    ini = v["initial"]
    rows = [("reference.position", [v["reference"]["position"]], False),
            ("formation.offsets", v["formation"]["offsets"], True),
            ("initial.pose", ini["pose"] or [], True),
            ("initial.vsp_position", ini["vsp_position"] or [], True)]
    rows += [(f"obstacle[{k}].center", [[ox, oy]], False) for k, (ox, oy, _) in enumerate(obstacles)]
    for key, table, indexed in rows:
        for i, row in enumerate(table):
            for j in range(2):
                if abs(row[j]) > MAX_COORDINATE:
                    ck.fail(f"{key}[{i}][{j}]" if indexed else f"{key}[{j}]", row[j], where)
    for i, row in enumerate(ini["pose"] or []):
        if abs(row[2]) > MAX_HEADING:
            ck.fail(f"initial.pose[{i}][2]", row[2], f"a heading in radians, |psi| <= 2 pi = "
                    f"{MAX_HEADING:.6g} (degrees given?)")


def _obstacle_overlaps(ck: _Checker, obstacles: list) -> None:
    for k, (xk, yk, rk) in enumerate(obstacles):
        for j, (xj, yj, rj) in enumerate(obstacles[:k]):
            d = math.hypot(xk - xj, yk - yj)
            if not d > rk + rj:
                ck.fail(f"obstacle[{k}].center", [xk, yk],
                        f"clear of obstacle[{j}] (centre [{xj:g}, {yj:g}], radius {rj:g} m): "
                        f"centre distance {d:.4g} m must be > {rk + rj:g} m, the sum of the radii "
                        "(merge overlapping discs into one)")


def _vehicle_checks(ck: _Checker, v: dict) -> None:
    """Per-agent [vehicle] rows, one per agent; a sensor rate the step can sample."""
    n, dt = len(v["formation"]["offsets"]), v["simulation"]["dt"]
    for key in ("mass", "damping_linear", "damping_quadratic"):
        rows = v["vehicle"][key]
        if rows and isinstance(rows[0], list) and len(rows) != n:
            ck.fail(f"vehicle.{key}", f"<{len(rows)} rows>",
                    f"3 numbers, or one row per agent ({n} rows, as formation.offsets)")
    radius = v["vehicle"]["radius"]
    if isinstance(radius, list) and len(radius) != n:
        ck.fail("vehicle.radius", f"<{len(radius)} numbers>",
                f"a number, or one per agent ({n}, as formation.offsets)")
    if v["sensors"]["rate"] * dt > 1.0 + 1e-9:
        ck.fail("sensors.rate", v["sensors"]["rate"],
                f"0 (every step) or <= 1/simulation.dt = {1.0 / dt:g} Hz")
    sf = v["safety"]
    if sf["k1"] ** 2 < 4.0 * sf["k0"]:
        ck.fail("safety.k1", sf["k1"], f">= 2 sqrt(safety.k0) = {2.0 * math.sqrt(sf['k0']):g} "
                "1/s (real roots of s^2 + k1 s + k0: the barrier's guarantee needs them)")
    ac = v["actuator"]
    if 0.0 < ac["time_constant"] < dt:
        ck.fail("actuator.time_constant", ac["time_constant"],
                f"0 (no lag) or >= simulation.dt = {dt:g} s (RK4 is unstable on the lag for "
                "time_constant < dt / 2.785)")
    if ac["time_constant"] == 0.0 and any(math.isfinite(r) for r in ac["max_rate"]):
        ck.fail("actuator.max_rate", ac["max_rate"],
                "inf on every axis unless actuator.time_constant > 0 (a rate limit needs the "
                "thrusters' lag state)")


def _cross_checks(ck: _Checker, v: dict, obstacles: list, data: dict) -> None:
    sim, ini, pl = v["simulation"], v["initial"], v["planner"]
    _coordinates(ck, v, obstacles)
    _obstacle_overlaps(ck, obstacles)
    if sim["dt"] > sim["duration"]:
        ck.fail("simulation.dt", sim["dt"], f"<= simulation.duration = {sim['duration']:g}")
    if sim["duration"] / sim["dt"] > MAX_STEPS:
        ck.fail("simulation.duration", sim["duration"],
                f"at most {MAX_STEPS:g} steps of dt = {sim['dt']:g} s")
    if sim["save_interval"] < sim["dt"]:
        ck.fail("simulation.save_interval", sim["save_interval"], f">= simulation.dt = {sim['dt']:g}")
    _vehicle_checks(ck, v)
    if 0 < sim["checkpoint_interval"] < sim["dt"]:
        ck.fail("simulation.checkpoint_interval", sim["checkpoint_interval"],
                f"0 (no checkpoints) or >= simulation.dt = {sim['dt']:g}")
    for name in ("u_range", "v_range", "r_range"):
        lo, hi = v["rbf"][name]
        if not lo < hi:
            ck.fail(f"rbf.{name}", [lo, hi], "[lo, hi] with lo < hi")
    offsets = np.array(v["formation"]["offsets"], float)
    n = len(offsets)
    r_safe = pl["safety_radius"]
    for i, l in enumerate(offsets):
        if math.hypot(*l) <= r_safe:
            ck.fail(f"formation.offsets[{i}]", l.tolist(),
                    f"|l_i| > planner.safety_radius = {r_safe:g} m (paper remark 3)")
    for i in range(n):
        for j in range(i):
            if np.array_equal(offsets[i], offsets[j]):
                ck.fail(f"formation.offsets[{i}]", offsets[i].tolist(),
                        f"distinct slots (same as formation.offsets[{j}])")
    for key in ("pose", "velocity", "vsp_position", "vsp_velocity"):
        if ini[key] is not None and len(ini[key]) != n:
            ck.fail(f"initial.{key}", f"<{len(ini[key])} rows>",
                    f"{n} rows, one per agent of formation.offsets")
    if ini["pose"] is None:
        try:
            ini["pose"] = random_initial_poses(offsets, v["reference"]["position"], ini["seed"],
                                               ini["spread"], 2.0 * r_safe, obstacles,
                                               heading=v["reference"]["heading"]).tolist()
        except ScenarioError as exc:  # name this scenario's file, not "<scenario>"
            ck.fail(exc.key, exc.value, exc.allowed)
    pose = np.array(ini["pose"], float)
    q0 = pose[:, :2] if ini["vsp_position"] is None else np.array(ini["vsp_position"], float)
    pkey = "initial.pose" if ini["vsp_position"] is None else "initial.vsp_position"
    for i in range(n):
        for j in range(i):
            if np.array_equal(pose[i, :2], pose[j, :2]):
                ck.fail(f"initial.pose[{i}]", pose[i].tolist(),
                        f"distinct positions (same as initial.pose[{j}])")
            if np.array_equal(q0[i], q0[j]):
                ck.fail(f"{pkey}[{i}]", q0[i].tolist(),
                        f"distinct VSP positions (same as row {j})")
    for k, (ox, oy, r) in enumerate(obstacles):
        for i in range(n):
            if math.hypot(pose[i, 0] - ox, pose[i, 1] - oy) <= r:
                ck.fail(f"initial.pose[{i}]", pose[i].tolist(),
                        f"outside obstacle[{k}] (centre [{ox:g}, {oy:g}], radius {r:g} m)")
            if math.hypot(q0[i, 0] - ox, q0[i, 1] - oy) <= r:
                ck.fail(f"{pkey}[{i}]", q0[i].tolist(),
                        f"a VSP outside obstacle[{k}] (centre [{ox:g}, {oy:g}], radius {r:g} m)")
    p0 = (np.tile(v["reference"]["velocity"], (n, 1)) if ini["vsp_velocity"] is None
          else np.array(ini["vsp_velocity"], float))
    vkey = "reference.velocity" if ini["vsp_velocity"] is None else "initial.vsp_velocity"
    for i in range(n):
        if math.hypot(*p0[i]) == 0.0:
            ck.fail(vkey if ini["vsp_velocity"] is None else f"{vkey}[{i}]", p0[i].tolist(),
                    "a non-zero VSP velocity (psi_d = atan2(p_y, p_x) is undefined at 0)")
    m0 = v["funnel"]["amplitude"] + v["funnel"]["floor"]
    psi_d0 = np.arctan2(p0[:, 1], p0[:, 0])
    for i in range(n):
        e = [pose[i, 0] - q0[i, 0], pose[i, 1] - q0[i, 1],
             math.remainder(pose[i, 2] - psi_d0[i], 2 * math.pi)]
        for j, ax in enumerate(("x", "y", "psi")):
            if not abs(e[j]) < m0:
                ck.fail(f"initial.pose[{i}]", pose[i].tolist(),
                        f"inside the funnel at t = 0: |e1_{ax}| = {abs(e[j]):.4g} must be < "
                        f"m(0) = {m0:g} (the AUV must start near its VSP)")


def bundled() -> dict[str, Path]:
    """Names and paths of the scenarios shipped with the package."""
    base = resources.files("flotilla") / "scenarios"
    return {Path(str(p)).stem: Path(str(p)) for p in base.iterdir() if str(p).endswith(".toml")}


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load and validate a scenario from a TOML file or a bundled name (``"paper"``)."""
    name = str(path_or_name)
    path = Path(name)
    ships = bundled()
    if not path.exists() and name in ships:
        path = ships[name]
    file = str(path)
    if not path.exists():
        raise ScenarioError(file, "<file>", name, "an existing TOML file or a bundled scenario ("
                            + ", ".join(sorted(ships)) + ")" + _suggest(name, ships))
    if path.is_dir():
        raise ScenarioError(file, "<file>", name, "a file, not a directory")
    limit = f"a scenario file of at most {MAX_FILE_BYTES} bytes ({MAX_FILE_BYTES / 2**20:g} MiB)"
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(file, "<file>", f"{size} bytes", limit)
        with path.open("rb") as fh:  # also bounds what a pipe or device can feed in
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(file, "<file>", name, f"a readable file ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(file, "<file>", f"more than {MAX_FILE_BYTES} bytes", limit)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(file, "<file>", f"byte {exc.start}", "UTF-8 text") from None
    scenario = parse_scenario(text, file=file, name=path.stem)
    if not scenario.given:  # an empty save, or a file of comments: not a request for defaults
        raise ScenarioError(file, "<file>", "no sections or keys", "a scenario with at least one "
                            "section or key (the paper's scenario is the bundled name 'paper')")
    return scenario


def parse_scenario(text: str, file: str = "<string>", name: str = "scenario") -> Scenario:
    """Parse and validate TOML text."""
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of too many digits
        raise ScenarioError(file, "<syntax>", str(exc).split("\n")[0], "valid TOML") from None
    except RecursionError:
        raise ScenarioError(file, "<syntax>", "deep nesting", "valid TOML of sane depth") from None
    _check_depth(data, file)
    return from_dict(data, file=file, text=text, name=name)


def _check_depth(data: dict, file: str) -> None:
    """Refuse tables and arrays nested deeper than MAX_DEPTH (walked without recursion)."""
    stack = [(data, 0, "")]
    while stack:
        node, depth, path = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(file, path, f"nested {depth} deep",
                                f"tables and arrays nested at most {MAX_DEPTH} deep")
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for key, child in items:
            if isinstance(child, (dict, list)):
                sub = f"{path}.{key}" if isinstance(key, str) else f"{path}[{key}]"
                stack.append((child, depth + 1, sub.lstrip(".") if depth < 2 else path))

