"""Generate the key tables of docs/studies.md from the study and tune schemas.

The tables of study-file keys, ``[sample]`` keys, tune-file keys and the variables of
``study.nc`` come from ``flotilla.studies.spec`` (``STUDY_KEYS``, ``SAMPLE_KEYS``,
``TUNE_KEYS``) and ``flotilla.studies.tables.VARIABLES``; each is written between a pair of
markers ``<!-- BEGIN GENERATED NAME -->`` / ``<!-- END GENERATED NAME -->`` of
docs/studies.md, whose prose is written by hand. Run from anywhere::

    python tools/gen_study_docs.py           # rewrites the generated blocks of docs/studies.md
    python tools/gen_study_docs.py --check   # exits 1 if they are stale

``tests/test_study_docs.py`` renders the blocks in memory and compares them with the file, so
the document cannot drift from the code.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from flotilla.studies.spec import SAMPLE_KEYS, STUDY_KEYS, TUNE_KEYS, KeyDoc
from flotilla.studies.runner import NOT_KEPT
from flotilla.studies.tables import OPTIONAL, VARIABLES

ROOT = Path(__file__).resolve().parent.parent
OUTPUT = ROOT / "docs" / "studies.md"
KINDS = {"str": "string", "float": "float64", "int": "int64 (-1: none)",
         "pair": "int64, extra dimension `pair_member` (`i`, `j`)",
         "obstacle": "float64, extra dimension `obstacle` (1..K)"}


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def key_table(keys: dict[str, KeyDoc]) -> str:
    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for name, k in keys.items():
        lines.append("| " + " | ".join(_cell(c) for c in (f"`{name}`", k.kind, k.default,
                                                           k.doc)) + " |")
    return "\n".join(lines)


def variable_table() -> str:
    lines = ["| variable | type | units | meaning |", "|---|---|---|---|"]
    for name, (kind, units, doc) in VARIABLES.items():
        note = " Only where the runs' metrics have `collisions`." if name in OPTIONAL else ""
        lines.append("| " + " | ".join(_cell(c) for c in (f"`{name}`", KINDS[kind],
                                                           units or "-", doc + note)) + " |")
    lines += ["", "Every other scalar number of the runs' metrics.json (a metric a later "
              "flotilla adds, such as a count) is kept too, under its own name (int64 when "
              "every value is an integer, else float64), but for "
              + ", ".join(f"`{k}`" for k in NOT_KEPT)
              + ": timings, and what the dimensions or the scenario already say."]
    return "\n".join(lines)


def blocks() -> dict[str, str]:
    """The generated blocks, by marker name."""
    return {"STUDY KEYS": key_table(STUDY_KEYS), "SAMPLE KEYS": key_table(SAMPLE_KEYS),
            "TUNE KEYS": key_table(TUNE_KEYS), "VARIABLES": variable_table()}


def render(text: str) -> str:
    """``text`` (docs/studies.md) with every generated block rewritten."""
    for name, body in blocks().items():
        pattern = re.compile(rf"(<!-- BEGIN GENERATED {name} -->\n).*?(<!-- END GENERATED "
                             rf"{name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{OUTPUT}: no markers for the generated block {name!r}")
        text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the blocks are stale")
    ap.add_argument("--output", type=Path, default=OUTPUT)
    args = ap.parse_args(argv)
    current = args.output.read_text(encoding="utf-8")
    text = render(current)
    if args.check:
        if current != text:
            print(f"{args.output} is stale; run python tools/gen_study_docs.py", file=sys.stderr)
            return 1
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
