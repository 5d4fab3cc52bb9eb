"""Study and tune files: their keys, parsing and validation.

A *study file* (TOML) names a base scenario, fixed overrides (``[set]``), the keys to vary
(``[vary]``: a grid; ``[sample]``: random points), the methods and the seeds. A *tune file*
names the gains to tune with their bounds (``[gains]``), the training and test seeds and the
search's settings. Both are validated before anything runs: every problem raises
:class:`StudyError` with one line ``FILE: KEY = VALUE: ALLOWED``, like a scenario's. A value
that the scenario's own validation refuses is reported under the study's key with the
scenario's reason. ``docs/studies.md`` lists every key (generated from :data:`STUDY_KEYS`,
:data:`SAMPLE_KEYS` and :data:`TUNE_KEYS` by ``tools/gen_study_docs.py``).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ArgumentError, FlotillaError, ScenarioError
from ..params import METHODS
from ..scenario import SCHEMA, Scenario, _suggest, from_dict, load_scenario

#: Largest study or tune file read (bytes).
MAX_FILE_BYTES = 1 * 2**20
#: Most points a study may have (grid combinations times sampled points): every point's
#: scenario is built and validated before the sweep starts (about 1 ms each; a few kB of
#: memory each for the paper's fleet).
MAX_POINTS = 100_000


class StudyError(FlotillaError, ValueError):
    """A study or tune file, or one of its values, is not valid. The message names the file,
    the key (``vary.planner.c1[2]``, ``seeds``, ...), the value and what is allowed."""

    def __init__(self, file, key: str, value: object, allowed: str):
        from ..errors import _shown

        self.file = str(file)
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{self.file}: {key} = {_shown(value)}: {allowed}")


@dataclass(frozen=True)
class KeyDoc:
    """One key of a study or tune file, for validation messages and the generated docs."""

    kind: str  #: what it holds, in words
    default: str  #: the default, in words (TOML where it is a value)
    doc: str


STUDY_KEYS: dict[str, KeyDoc] = {
    "scenario": KeyDoc("string", '`"paper"`', "the base scenario: a bundled name or a TOML "
                       "file, relative to the study (or tune) file"),
    "methods": KeyDoc("list of strings", "the scenario's `simulation.method`",
                      "the methods to run, each of " + ", ".join(f"`{m}`" for m in METHODS)),
    "seeds": KeyDoc("string or list of integers", "`[0]`", "the `initial.seed` values "
                    "(initial poses drawn as by `flotilla run --seeds`): `\"A:B\"` (A..B-1), "
                    "`\"A:B:S\"`, `\"1,5,9\"` or a list of distinct integers >= 0"),
    "description": KeyDoc("string", '`""`', "free text, kept in study.nc"),
    "chunk": KeyDoc("integer >= 1", "automatic", "runs per task (one call of the compiled "
                    "batch); the results do not depend on it"),
    "set": KeyDoc("table", "none", "fixed overrides: dotted scenario keys and their values"),
    "vary": KeyDoc("table", "none", "a grid: dotted scenario keys and non-empty lists of "
                   "values; every combination is a point"),
    "sample": KeyDoc("table", "none", "random points: `count`, optional `seed` and `log`, "
                     "and dotted scenario keys with ranges `[lo, hi]`"),
}

SAMPLE_KEYS: dict[str, KeyDoc] = {
    "count": KeyDoc("integer >= 1", "required", "the number of random points"),
    "seed": KeyDoc("integer >= 0", "`0`", "the seed of the points' draw "
                   "(`numpy.random.default_rng(seed)`)"),
    "log": KeyDoc("list of strings", "`[]`", "sampled keys drawn uniformly in log space "
                  "(their range must be > 0); the others uniformly in [lo, hi)"),
}

OBJECTIVES = ("tracking_itae_mean", "tracking_iae_mean", "learning_itae_mean",
              "learning_iae_mean")

TUNE_KEYS: dict[str, KeyDoc] = {
    "scenario": STUDY_KEYS["scenario"],
    "method": KeyDoc("string", "the scenario's `simulation.method`", "the method whose gains "
                     "are tuned, one of " + ", ".join(f"`{m}`" for m in METHODS)),
    "train_seeds": KeyDoc("string or list of integers", '`"0:8"`', "the seeds each candidate "
                          "is run on (the objective is their mean)"),
    "test_seeds": KeyDoc("string or list of integers", '`"1000:1016"`', "held-out seeds for "
                         "the comparison of the tuned with the scenario's gains; disjoint "
                         "from `train_seeds`"),
    "objective": KeyDoc("string", '`"tracking_itae_mean"`', "the metric minimised, one of "
                        + ", ".join(f"`{o}`" for o in OBJECTIVES)),
    "energy_weight": KeyDoc("number >= 0", "`0.0`", "weight of the mean control energy "
                            "(J per agent) added to the objective"),
    "generations": KeyDoc("integer >= 1", "`10`", "CMA-ES generations (one batch each)"),
    "population": KeyDoc("integer >= 2", "CMA-ES's `4 + floor(3 ln n)`",
                         "candidates per generation"),
    "sigma": KeyDoc("number > 0", "`0.25`", "initial CMA-ES step, in the search space where "
                    "every gain's bounds map to [0, 1]"),
    "seed": KeyDoc("integer >= 0", "`0`", "the seed of CMA-ES: the same file gives the same "
                   "tuning"),
    "chunk": STUDY_KEYS["chunk"],
    "description": STUDY_KEYS["description"],
    "set": STUDY_KEYS["set"],
    "gains": KeyDoc("table", "required", "the gains: dotted numeric scenario keys and their "
                    "bounds `[lo, hi]`; searched in log space where lo > 0; the scenario's "
                    "value must lie within the bounds (the search starts there)"),
}

#: Scenario keys a study does not take, and why.
RESERVED = {"simulation.method": "set by methods = [...], not a scenario key here",
            "initial.seed": "set by seeds = ..., not a scenario key here",
            "initial.pose": "the initial poses are drawn from the seeds"}
DOTTED = tuple(f"{sec}.{k}" for sec, keys in SCHEMA.items() for k in keys)


# ---------------------------------------------------------------------------------------------
# Reading a file
# ---------------------------------------------------------------------------------------------

def read_toml(path: str | Path) -> tuple[dict, str]:
    """(data, text) of a study or tune file; StudyError for a missing, huge, non-UTF-8 or
    syntactically bad file."""
    path = Path(path)
    if not path.is_file():
        raise StudyError(path, "<file>", str(path), "an existing study (TOML) file")
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise StudyError(path, "<file>", str(path), f"a readable file ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise StudyError(path, "<file>", f"more than {MAX_FILE_BYTES} bytes",
                         f"a file of at most {MAX_FILE_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text), text
    except UnicodeDecodeError as exc:
        raise StudyError(path, "<file>", f"byte {exc.start}", "UTF-8 text") from None
    except (ValueError, RecursionError) as exc:
        raise StudyError(path, "<syntax>", str(exc).split("\n")[0], "valid TOML") from None


class Checker:
    """Checks of the values of one file; every failure is a StudyError naming the file."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, key: str, value, allowed: str):
        raise StudyError(self.file, key, value, allowed)

    def keys(self, data: dict, known: dict, kind: str) -> None:
        """Refuse top-level keys of ``data`` not in ``known`` (with "did you mean"); ``kind``:
        study or tune."""
        for k in data:
            if k not in known:
                self.fail(k, data[k], f"not a key of a {kind} file; keys are "
                          + ", ".join(known) + (_suggest(k, known) or _dotted_hint(k)))

    def integer(self, key: str, v, lo: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            self.fail(key, v, f"an integer >= {lo}")
        return v

    def number(self, key: str, v, lo: float, open_lo: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < lo or (open_lo and v == lo):
            self.fail(key, v, f"a finite number {'>' if open_lo else '>='} {lo:g}")
        return float(v)

    def string(self, key: str, v, choices=None) -> str:
        if not isinstance(v, str) or (choices is not None and v not in choices):
            self.fail(key, v, "a string" if choices is None else "one of " + ", ".join(
                repr(c) for c in choices) + (_suggest(str(v), choices) if isinstance(v, str)
                                             else ""))
        return v

    def table(self, key: str, v) -> dict:
        if not isinstance(v, dict):
            self.fail(key, v, f"a table [{key}] of dotted scenario keys")
        return v

    def seeds(self, key: str, v) -> tuple[int, ...]:
        """Seeds from a string (``"0:16"``, ``"0:16:2"``, ``"1,5,9"``) or a list."""
        from ..batch import parse_seeds

        allowed = ('a string "A:B" (A..B-1), "A:B:S" or "1,5,9", or a list of distinct '
                   "integers >= 0")
        if isinstance(v, str):
            try:
                return tuple(parse_seeds(v))
            except ArgumentError:
                self.fail(key, v, allowed)
        if not isinstance(v, list) or not v or len(set(map(repr, v))) != len(v) or any(
                isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < 2**63 for x in v):
            self.fail(key, v, allowed)
        return tuple(v)

    def dotted(self, where: str, key: str, value) -> str:
        """A scenario key ``section.key`` a study may set (``where``: the table's name,
        ``value``: what the file gives it, for the message)."""
        if key in RESERVED:
            self.fail(f"{where}.{key}", value, RESERVED[key])
        if key.partition(".")[0] in ("obstacle", "obstacles"):
            self.fail(f"{where}.{key}", value, "a scenario key SECTION.KEY; obstacles are not "
                      "set or swept by a study (give them in the scenario file)")
        if key not in DOTTED:
            section = key.partition(".")[0]
            hint = _suggest(key, DOTTED)
            if key in STUDY_KEYS or key in TUNE_KEYS:
                hint = (f" ({key!r} is a top-level key: in TOML it goes before the first "
                        "[table])")
            if not hint and section in SCHEMA:
                hint = f" ([{section}] has " + ", ".join(SCHEMA[section]) + ")"
            self.fail(f"{where}.{key}", value, "not a scenario key SECTION.KEY" + hint)
        return key


def _dotted_hint(key: str) -> str:
    """For a top-level key that is a scenario key: where it belongs."""
    return (f" (scenario keys go in [set], [vary], [sample] or [gains] as \"{key}\")"
            if key in DOTTED else "")


def resolve_scenario(ck: Checker, data: dict, study_dir: Path) -> Scenario:
    """The base scenario a study or tune file names (a bundled name or a path relative to the
    file)."""
    name = ck.string("scenario", data.get("scenario", "paper"))
    path = study_dir / name
    try:
        return load_scenario(path if path.exists() else name)
    except ScenarioError as exc:
        ck.fail("scenario", name, exc.allowed if exc.key == "<file>" else
                f"a valid scenario ({exc})")


def apply(ck: Checker, scenario: Scenario, key: str, value, where: str) -> Scenario:
    """``scenario.with_value(key, value)``, a refusal reported under the study's key."""
    try:
        return scenario.with_value(key, value)
    except ScenarioError as exc:
        ck.fail(where, value, refusal(exc, key))


def refusal(exc: ScenarioError, key: str | None = None) -> str:
    """What the scenario allows, from its refusal (naming the scenario's key where it is not
    ``key``: a rule across keys)."""
    return exc.allowed + ("" if exc.key == key else f" (the scenario's {exc.key})")


def apply_set(ck: Checker, base: Scenario, table) -> tuple[Scenario, dict]:
    """The base scenario with the ``[set]`` overrides, and the overrides."""
    fixed = {}
    for key, value in ck.table("set", table).items():
        ck.dotted("set", key, value)
        base = apply(ck, base, key, value, f"set.{key}")
        fixed[key] = value
    return base, fixed


def _scalar_key(ck: Checker, where: str, key: str, v) -> str:
    """A key that takes a number (float or int), for ranges (``v``: the range given)."""
    spec = SCHEMA[key.partition(".")[0]][key.partition(".")[2]]
    if spec.kind not in ("float", "int"):
        ck.fail(where, v, f"a range of a key that takes one number ({key} takes "
                f"{spec.allowed()})")
    return spec.kind


def bounds(ck: Checker, base: Scenario, where: str, key: str, v) -> tuple[float, float]:
    """A range [lo, hi] of a numeric key: lo < hi, both accepted by the scenario."""
    _scalar_key(ck, where, key, v)
    if not (isinstance(v, list) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in v)) or not v[0] < v[1]:
        ck.fail(where, v, "a range [lo, hi] of two finite numbers with lo < hi")
    for j, x in enumerate(v):
        apply(ck, base, key, _typed(key, x), f"{where}[{j}]")
    return float(v[0]), float(v[1])


def _typed(key: str, x: float):
    """A number in the type of ``key`` (integer keys take rounded values)."""
    section, _, name = key.partition(".")
    return int(round(x)) if SCHEMA[section][name].kind == "int" else float(x)


def fingerprint(content: dict) -> str:
    """SHA-256 of a JSON rendering (sorted keys) of ``content``."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=repr).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# Study files
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Study:
    """A validated study: the base scenario with ``[set]`` applied, the methods, the seeds,
    the grid (``vary``: key -> values) and the random points (``sample``: key -> (lo, hi),
    ``samples``: the drawn rows), and every point's scenario (``scenarios``, in point
    order: the grid's combinations in C order, the last ``[vary]`` key fastest, then the
    sampled points inside each)."""

    file: str
    text: str
    scenario: Scenario  #: the base scenario as loaded
    base: Scenario  #: with [set] applied
    methods: tuple
    seeds: tuple
    fixed: dict
    vary: dict
    sample: dict
    samples: tuple  #: (count, len(sample)) values, one row per sampled point
    sample_seed: int
    log: tuple
    chunk: int | None
    description: str
    scenarios: tuple = field(repr=False, default=())

    @property
    def dims(self) -> list[tuple[str, list]]:
        """The swept dimensions (name, coordinate values), before ``method`` and ``seed``:
        one per ``[vary]`` key, then ``point`` for a sampled study."""
        out = [(k, list(v)) for k, v in self.vary.items()]
        if self.sample:
            out.append(("point", list(range(len(self.samples)))))
        return out

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.dims)

    @property
    def n_points(self) -> int:
        return math.prod(self.shape)

    @property
    def runs_per_point(self) -> int:
        return len(self.methods) * len(self.seeds)

    def overrides(self, p: int) -> dict:
        """The swept values of point ``p`` (key -> value)."""
        out, rest = {}, p
        sizes = [len(v) for v in self.vary.values()] + ([len(self.samples)] if self.sample else [])
        index = []
        for n in reversed(sizes):  # C order: the last dimension fastest
            rest, i = divmod(rest, n)
            index.append(i)
        index.reverse()
        for (key, values), i in zip(self.vary.items(), index):
            out[key] = values[i]
        if self.sample:
            out.update({key: _typed(key, x) for key, x in zip(self.sample,
                                                               self.samples[index[-1]])})
        return out

    def content(self) -> dict:
        """What the results depend on (the fingerprint's input): the base scenario as given,
        every override, the methods and the seeds."""
        return {"scenario": self.scenario.given, "set": self.fixed,
                "vary": {k: list(v) for k, v in self.vary.items()},
                "sample": {k: list(v) for k, v in self.sample.items()},
                "samples": [list(r) for r in self.samples], "methods": list(self.methods),
                "seeds": list(self.seeds)}

    def fingerprint(self) -> str:
        return fingerprint(self.content())


def load_study(path: str | Path, scenario: Scenario | None = None) -> Study:
    """Read and validate a study file. ``scenario``: use this base scenario instead of the
    one the file names (a resume rebuilds the study of a folder from its stored scenario)."""
    data, text = read_toml(path)
    return parse_study(data, text, str(path), Path(path).parent, scenario)


def parse_study(data: dict, text: str, file: str, study_dir: Path,
                scenario: Scenario | None = None) -> Study:
    """Validate a parsed study file (see :func:`load_study`)."""
    ck = Checker(file)
    ck.keys(data, STUDY_KEYS, "study")
    loaded = scenario if scenario is not None else resolve_scenario(ck, data, study_dir)
    base, fixed = apply_set(ck, loaded, data.get("set", {}))
    methods = _methods(ck, data.get("methods", [base.method]))
    seeds = ck.seeds("seeds", data.get("seeds", [0]))
    vary = _vary(ck, base, data.get("vary", {}), fixed)
    sample, count, sseed, log = _sample(ck, base, data.get("sample"), fixed, vary)
    samples = _draw(sample, count, sseed, log)
    chunk = ck.integer("chunk", data["chunk"], 1) if "chunk" in data else None
    study = Study(file, text, loaded, base, methods, seeds, fixed, vary, sample, samples,
                  sseed, log, chunk, ck.string("description", data.get("description", "")))
    if study.n_points > MAX_POINTS:
        ck.fail("vary", f"<{study.n_points} points>", f"at most {MAX_POINTS:,} points")
    return _with_scenarios(ck, study)


def _methods(ck: Checker, v) -> tuple:
    allowed = "a non-empty list of distinct methods, each of " + ", ".join(METHODS)
    if not isinstance(v, list) or not v or len(set(map(repr, v))) != len(v):
        ck.fail("methods", v, allowed)
    for i, m in enumerate(v):
        if m not in METHODS:
            ck.fail(f"methods[{i}]", m, "one of " + ", ".join(METHODS)
                    + (_suggest(m, METHODS) if isinstance(m, str) else ""))
    return tuple(v)


def _vary(ck: Checker, base: Scenario, table, fixed: dict) -> dict:
    vary = {}
    for key, values in ck.table("vary", table).items():
        ck.dotted("vary", key, values)
        if key in fixed:
            ck.fail(f"vary.{key}", values, "a key not also in [set]")
        if not isinstance(values, list) or not values:
            ck.fail(f"vary.{key}", values, "a non-empty list of values (one per grid line)")
        if len(set(json.dumps(x, sort_keys=True) for x in values)) != len(values):
            ck.fail(f"vary.{key}", values, "distinct values")
        for i, x in enumerate(values):
            apply(ck, base, key, x, f"vary.{key}[{i}]")
        vary[key] = tuple(values)
    return vary


def _sample(ck: Checker, base: Scenario, table, fixed: dict, vary: dict):
    """(ranges, count, seed, log keys) of a [sample] table (({}, 0, 0, ()) without one)."""
    if table is None:
        return {}, 0, 0, ()
    table = ck.table("sample", table)
    for key in table:
        if "." not in key and key not in SAMPLE_KEYS:
            ck.fail(f"sample.{key}", table[key], "not a key of [sample]; keys are "
                    + ", ".join(SAMPLE_KEYS) + " and dotted scenario keys"
                    + _suggest(key, SAMPLE_KEYS))
    if "count" not in table:
        ck.fail("sample.count", None, "required in [sample]: the number of random points")
    count = ck.integer("sample.count", table["count"], 1)
    seed = ck.integer("sample.seed", table.get("seed", 0), 0)
    ranges = {}
    for key, v in table.items():
        if key in SAMPLE_KEYS:
            continue
        ck.dotted("sample", key, v)
        if key in fixed or key in vary:
            ck.fail(f"sample.{key}", v, "a key not also in [set] or [vary]")
        ranges[key] = bounds(ck, base, f"sample.{key}", key, v)
    if not ranges:
        ck.fail("sample", table, "at least one dotted scenario key with a range [lo, hi]")
    log = table.get("log", [])
    if not isinstance(log, list):
        ck.fail("sample.log", log, "a list of sampled keys")
    for i, key in enumerate(log):
        if key not in ranges:
            ck.fail(f"sample.log[{i}]", key, "a key sampled in [sample]: "
                    + ", ".join(ranges) + (_suggest(str(key), ranges) if isinstance(key, str)
                                           else ""))
        if ranges[key][0] <= 0:
            ck.fail(f"sample.{key}", list(ranges[key]), "a range with lo > 0 (sampled in log)")
    return ranges, count, seed, tuple(log)


def _draw(sample: dict, count: int, seed: int, log: tuple) -> tuple:
    """``count`` points uniform in the ranges (log-uniform for the ``log`` keys): one draw
    ``numpy.random.default_rng(seed).random((count, len(sample)))``."""
    if not sample:
        return ()
    import numpy as np

    u = np.random.default_rng(seed).random((count, len(sample)))
    rows = []
    for row in u:
        out = []
        for x, (key, (lo, hi)) in zip(row, sample.items()):
            if key in log:
                out.append(float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))))
            else:
                out.append(float(lo + x * (hi - lo)))
        rows.append(tuple(out))
    return tuple(rows)


def with_values(scenario: Scenario, values: dict) -> Scenario:
    """The scenario with several dotted keys set, validated once (as ``with_value`` one key
    after the other would give)."""
    data = copy.deepcopy(scenario.given)
    for key, value in values.items():
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value
    return from_dict(data, file=scenario.source, text=scenario.text, name=scenario.name)


def combination(exc: ScenarioError) -> str:
    """What the scenario allows, from its refusal of a combination of values."""
    return f"a combination the scenario accepts ({exc.key}: {exc.allowed})"


def _with_scenarios(ck: Checker, study: Study) -> Study:
    """The study with every point's scenario, each point and each seed validated (a
    combination the scenario refuses is reported with its values)."""
    from dataclasses import replace

    from ..batch import with_seed

    scenarios = []
    for p in range(study.n_points):
        values = study.overrides(p)
        try:
            s = with_values(study.base, values)
        except ScenarioError as exc:
            ck.fail("point", values, combination(exc))
        for seed in study.seeds:
            try:
                with_seed(s, seed)
            except ScenarioError as exc:
                ck.fail("point", {**values, "seed": seed}, combination(exc))
        scenarios.append(s)
    return replace(study, scenarios=tuple(scenarios))


# ---------------------------------------------------------------------------------------------
# Tune files
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Tune:
    """A validated tune file: the base scenario (``[set]`` and ``method`` applied), the gains
    with their bounds and starting values, the seeds and the search's settings."""

    file: str
    text: str
    scenario: Scenario  #: as loaded
    base: Scenario  #: [set] and the method applied
    method: str
    gains: dict  #: key -> (lo, hi)
    start: dict  #: key -> the base scenario's value
    train_seeds: tuple
    test_seeds: tuple
    objective: str
    energy_weight: float
    generations: int
    population: int | None
    sigma: float
    seed: int
    chunk: int | None
    description: str
    fixed: dict

    def is_log(self, key: str) -> bool:
        """Whether ``key`` is searched in log space (its lower bound is > 0)."""
        return self.gains[key][0] > 0

    def to_unit(self, values: dict) -> list[float]:
        """Gains -> the search space, where each gain's bounds map to [0, 1] (log-linearly
        for a positive range)."""
        out = []
        for key, (lo, hi) in self.gains.items():
            x = float(values[key])
            out.append((math.log(x / lo) / math.log(hi / lo)) if self.is_log(key)
                       else (x - lo) / (hi - lo))
        return out

    def from_unit(self, u) -> dict:
        """The search space -> gains (the inverse of :meth:`to_unit`; integer keys rounded)."""
        out = {}
        for x, (key, (lo, hi)) in zip(u, self.gains.items()):
            x = min(max(float(x), 0.0), 1.0)
            v = lo * math.exp(x * math.log(hi / lo)) if self.is_log(key) else lo + x * (hi - lo)
            out[key] = _typed(key, min(max(v, lo), hi))
        return out


def load_tune(path: str | Path) -> Tune:
    """Read and validate a tune file."""
    data, text = read_toml(path)
    return parse_tune(data, text, str(path), Path(path).parent)


def parse_tune(data: dict, text: str, file: str, tune_dir: Path) -> Tune:
    """Validate a parsed tune file (see :func:`load_tune`)."""
    ck = Checker(file)
    ck.keys(data, TUNE_KEYS, "tune")
    loaded = resolve_scenario(ck, data, tune_dir)
    method = ck.string("method", data.get("method", loaded.method), METHODS)
    base, fixed = apply_set(ck, loaded.with_method(method), data.get("set", {}))
    gains, start = _gains(ck, base, data.get("gains"))
    train = ck.seeds("train_seeds", data.get("train_seeds", "0:8"))
    test = ck.seeds("test_seeds", data.get("test_seeds", "1000:1016"))
    common = sorted(set(train) & set(test))
    if common:
        ck.fail("test_seeds", data.get("test_seeds"), f"seeds disjoint from train_seeds "
                f"(both hold {common[:5]}): the comparison is on held-out draws")
    pop = data.get("population")
    return Tune(file, text, loaded, base, method, gains, start, train, test,
                ck.string("objective", data.get("objective", OBJECTIVES[0]), OBJECTIVES),
                ck.number("energy_weight", data.get("energy_weight", 0.0), 0.0),
                ck.integer("generations", data.get("generations", 10), 1),
                None if pop is None else ck.integer("population", pop, 2),
                ck.number("sigma", data.get("sigma", 0.25), 0.0, open_lo=True),
                ck.integer("seed", data.get("seed", 0), 0),
                ck.integer("chunk", data["chunk"], 1) if "chunk" in data else None,
                ck.string("description", data.get("description", "")), fixed)


def _gains(ck: Checker, base: Scenario, table) -> tuple[dict, dict]:
    if table is None:
        ck.fail("gains", None, "required: a table [gains] of dotted scenario keys and their "
                "bounds [lo, hi]")
    gains, start = {}, {}
    for key, v in ck.table("gains", table).items():
        ck.dotted("gains", key, v)
        lo, hi = bounds(ck, base, f"gains.{key}", key, v)
        section, _, name = key.partition(".")
        x = base[section][name]
        if not lo <= x <= hi:
            ck.fail(f"gains.{key}", v, f"bounds holding the scenario's value {x:g} (the "
                    "search starts there)")
        gains[key], start[key] = (lo, hi), x
    if not gains:
        ck.fail("gains", table, "at least one gain")
    return gains, start
