"""A 10,000 s run of the paper's scenario: memory stays bounded, the error inside the funnel.

Marked ``slow`` (about 8 min on two cores with the clarity-first core): excluded from the
default run, run it with ``python -m pytest -m slow``. Memory: the driver keeps the saved
samples, so it grows with duration / save_interval (here 1 s: 10,001 samples of 2.9 kB for
10 agents) and not with the 10^6 integration steps; the monitors are fixed-size.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flotilla

ROOT = Path(__file__).resolve().parent.parent
CHILD = """
import resource, sys
from flotilla.cli import main
rc = main(sys.argv[1:])
print("peak_rss_kib", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(rc)
"""


def _run(scenario, out):
    path = out.parent / f"{out.name}.toml"
    path.write_text(scenario.to_toml())
    proc = subprocess.run([sys.executable, "-c", CHILD, "run", str(path), "--out", str(out),
                           "--quiet"], capture_output=True, text=True, timeout=3600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT / "src")))
    assert proc.returncode == 0, proc.stderr
    rss = int(proc.stdout.split("peak_rss_kib")[1].split()[0]) * 1024
    return json.loads((out / "metrics.json").read_text()), rss


@pytest.mark.slow
def test_ten_thousand_seconds_in_bounded_memory(tmp_path):
    paper = flotilla.load_scenario("paper").with_value("simulation.save_interval", 1.0)
    short, short_rss = _run(paper.with_value("simulation.duration", 10.0), tmp_path / "short")
    long, long_rss = _run(paper.with_value("simulation.duration", 1e4), tmp_path / "long")
    ds = flotilla.load(tmp_path / "long")
    samples = ds.sizes["time"]
    record_bytes = sum(v.values.nbytes for v in ds.data_vars.values()) + ds.time.values.nbytes
    print(f"\n10,000 s: wall {long['wall_time_s']:.1f} s, peak RSS {long_rss / 2**20:.0f} MiB "
          f"(10 s run: {short_rss / 2**20:.0f} MiB), {samples} samples = "
          f"{record_bytes / 2**20:.1f} MiB, funnel margin {long['funnel_margin']:.4f}, final "
          f"max |e1| {float(abs(ds.tracking_error.isel(time=-1)).max()):.3g}")
    assert long["status"] == "completed" and long["simulated_time"] == 1e4
    assert samples == 10_001
    # The error stays inside the funnel all along (checked every step) and at the end.
    assert long["funnel_margin"] > 0
    assert float(abs(ds.tracking_error.isel(time=-1)).max()) < float(ds.funnel.isel(time=-1))
    assert np.all(np.isfinite(ds.pose.values))
    # Bounded: over the 10 s run the memory grows by the records (kept, concatenated, and
    # written: at most 4 copies) and not with the 10^6 steps.
    assert long_rss - short_rss < 4 * record_bytes + 64 * 2**20
