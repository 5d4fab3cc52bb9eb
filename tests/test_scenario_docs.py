"""docs/scenario.md is generated from the schema and must not drift from it."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _generator():
    spec = importlib.util.spec_from_file_location("gen_scenario_docs",
                                                  ROOT / "tools" / "gen_scenario_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_docs_match_schema():
    text = _generator().render()
    current = (ROOT / "docs" / "scenario.md").read_text(encoding="utf-8")
    assert current == text, ("docs/scenario.md is stale: run "
                             "`python tools/gen_scenario_docs.py` and commit the result")


def test_docs_list_every_key():
    from flotilla.scenario import OBSTACLE_KEYS, SCHEMA

    text = _generator().render()
    for section, keys in SCHEMA.items():
        assert f"### `[{section}]`" in text
        for key in keys:
            assert f"| `{key}` |" in text, f"{section}.{key}"
    for key in OBSTACLE_KEYS:
        assert f"| `{key}` |" in text


def _documented_rows():
    """(section, key, type, default text, range text) of every row of the key tables of
    docs/scenario.md, read from the file (not from the schema)."""
    rows, section = [], None
    for line in (ROOT / "docs" / "scenario.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("### `["):
            section = line.split("`")[1].strip("[]")
        elif section and line.startswith("| `") and section != "obstacle":
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            rows.append((section, cells[0].strip("`"), cells[1], cells[2], cells[4]))
    return rows


def test_documented_defaults_are_the_defaults():
    """The default written in the docs is the value a scenario gets when it omits the key
    (parsed from the docs' text as TOML, compared with what validation fills in)."""
    import tomllib

    from flotilla.scenario import from_dict

    values = from_dict({}).values
    rows = _documented_rows()
    assert len(rows) > 40
    checked = 0
    for section, key, _, default, _ in rows:
        text = default.strip("`")
        try:
            parsed = tomllib.loads(f"x = {text}")["x"]
        except tomllib.TOMLDecodeError:  # "none (drawn)" and the like: no value to compare
            print(f"{section}.{key}: default {text!r} is not a value")
            continue
        assert values[section][key] == parsed, f"{section}.{key}: docs {text}"
        checked += 1
    assert checked > 30


def test_documented_number_ranges_are_enforced():
    """Just outside each documented finite bound of a number key, validation refuses the
    value and names that key; an open bound refuses the bound itself."""
    import math
    import re

    from flotilla.errors import ScenarioError
    from flotilla.scenario import from_dict

    checked = 0
    for section, key, kind, _, allowed in _documented_rows():
        m = re.fullmatch(r"([\[(])(\S+), (\S+)([\])])", allowed)
        if kind != "number" or not m:
            continue
        num = lambda t: float(eval(t, {"__builtins__": {}, "pi": math.pi, "inf": math.inf}))  # noqa: E731, S307
        lo_open, lo, hi, hi_open = m.group(1) == "(", num(m.group(2)), num(m.group(3)), \
            m.group(4) == ")"
        bad = []
        if lo != float("-inf"):
            bad.append(lo if lo_open else lo - max(1.0, abs(lo)))
        if hi != float("inf"):
            bad.append(hi if hi_open else hi + max(1.0, abs(hi)))
        for value in bad:
            try:
                from_dict({section: {key: value}})
            except ScenarioError as exc:
                assert exc.key == f"{section}.{key}", (section, key, value, str(exc))
            else:
                raise AssertionError(f"{section}.{key} = {value} accepted; docs say {allowed}")
            checked += 1
    assert checked > 30
