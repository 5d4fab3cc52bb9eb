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
