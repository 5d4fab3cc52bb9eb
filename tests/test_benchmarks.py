"""Smoke test of the benchmark suite (benchmarks/run.py): it imports, parses its arguments,
fits the cost exponent and formats its tables, and its NumPy-twin worker runs. No timing is
asserted anywhere (the machines are noisy)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

RUN = Path(__file__).resolve().parent.parent / "benchmarks" / "run.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("flotilla_benchmarks", RUN)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_arguments(bench):
    args = bench.build_parser().parse_args(["--quick", "--json", "out.json", "--markdown", "-",
                                            "--cases", "ab"])
    assert args.quick and args.json == "out.json" and args.markdown == "-" and args.cases == "ab"
    assert bench.main(["--cases", "axz"]) == 2


def test_cost_exponent(bench):
    assert bench.cost_exponent([10, 100, 1000], [5.0, 1.0, 10.0]) == pytest.approx(1.0)
    assert bench.cost_exponent([100, 300, 1000], [1.0, 9.0, 100.0]) == pytest.approx(2.0)
    assert bench.cost_exponent([10, 100], [1.0, 2.0]) is None


def test_tables(bench):
    fl = {"time_s": 2.0, "first_call_s": 0.5, "peak_mib": 300.0, "status": "completed"}
    tw = {"time_s": 50.0, "peak_mib": 100.0, "scaled": True, "measured_steps": 10,
          "case_steps": 1000, "scenarios": 1}
    row = bench._row("a", "paper", fl, tw, bench._twin_note(tw))
    assert row["ratio"] == pytest.approx(25.0)
    md = bench.markdown_table([row])
    assert md.splitlines()[0].startswith("| case | what | flotilla [s]")
    assert "| a | paper | 2 | 0.5 | 50 | 25 |" in md
    assert "ratio" in bench.text_table([row])
    assert "scaled to 1000" in row["note"]


def test_twin_worker_runs(bench):
    out = bench.run_worker("a_twin", {"duration": 0.05, "budget": 0.0})
    assert out["measured_steps"] == 3 and out["case_steps"] == 5 and out["scaled"]
    assert out["time_s"] > 0 and out["peak_mib"] > 0
