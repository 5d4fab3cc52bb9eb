"""docs/studies.md: its key tables are generated from the schemas and must not drift."""

import importlib.util
import tomllib
from pathlib import Path

ROOT = Path(__file__).parent.parent
DOC = ROOT / "docs" / "studies.md"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_study_docs",
                                                  ROOT / "tools" / "gen_study_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_blocks_are_up_to_date():
    text = DOC.read_text(encoding="utf-8")
    assert _generator().render(text) == text, ("docs/studies.md is stale: run "
                                               "`python tools/gen_study_docs.py`")


def test_every_key_and_variable_is_documented():
    from flotilla.studies.spec import SAMPLE_KEYS, STUDY_KEYS, TUNE_KEYS
    from flotilla.studies.tables import VARIABLES

    text = DOC.read_text(encoding="utf-8")
    for name in list(STUDY_KEYS) + list(SAMPLE_KEYS) + list(TUNE_KEYS) + list(VARIABLES):
        assert f"| `{name}` |" in text, name


def test_the_documented_examples_are_valid_files():
    """The study and tune files of the docs (tools/studies/) load, and every TOML block of
    docs/studies.md that looks like a study file is one."""
    from flotilla.studies import load_study, load_tune

    for path in sorted((ROOT / "tools" / "studies").glob("*.toml")):
        (load_tune if "tune" in path.name else load_study)(path)
    blocks = DOC.read_text(encoding="utf-8").split("```toml\n")[1:]
    assert blocks
    for block in blocks:
        tomllib.loads(block.split("```", 1)[0])
