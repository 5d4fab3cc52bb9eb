"""A 20,000 s run of the paper's scenario: memory stays bounded, the error inside the funnel.

Marked ``slow`` (about 70 s on two cores): excluded from the default run, run it with
``python -m pytest -m slow``. A run streams its samples into part files and consolidates them
into result.nc one part at a time (flotilla.stream), so its peak memory does not grow with the
duration: the 20,000 s run (2 x 10^6 steps, 200,001 samples, 550 MiB of result) must peak
within 1.2 x the 2,000 s run's resident memory.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flotilla
from flotilla.dataset import stacked

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from killing import child_env  # noqa: E402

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
                          env=child_env())
    assert proc.returncode == 0, proc.stderr
    rss = int(proc.stdout.split("peak_rss_kib")[1].split()[0]) * 1024
    return json.loads((out / "metrics.json").read_text()), rss


@pytest.mark.slow
def test_twenty_thousand_seconds_in_the_memory_of_two_thousand(tmp_path):
    paper = flotilla.load_scenario("paper")  # saved every 0.1 s
    short, short_rss = _run(paper.with_value("simulation.duration", 2e3), tmp_path / "short")
    long, long_rss = _run(paper.with_value("simulation.duration", 2e4), tmp_path / "long")
    ds = flotilla.load(tmp_path / "long")
    samples = ds.sizes["time"]
    size = (tmp_path / "long" / "result.nc").stat().st_size
    print(f"\n20,000 s: wall {long['wall_time_s']:.1f} s, peak RSS {long_rss / 2**20:.0f} MiB "
          f"(2,000 s run: {short_rss / 2**20:.0f} MiB), {samples} samples, result.nc "
          f"{size / 2**20:.0f} MiB, funnel margin {long['funnel_margin']:.4f}, final "
          f"max |e1| {float(abs(stacked(ds, 'tracking_error').isel(time=-1)).max()):.3g}")
    assert long["status"] == "completed" and long["simulated_time"] == 2e4
    assert samples == 200_001
    # The error stays inside the funnel all along (checked every step) and at the end.
    assert long["funnel_margin"] > 0
    assert float(abs(stacked(ds, 'tracking_error').isel(time=-1)).max()) < float(ds.funnel.isel(time=-1))
    assert np.all(np.isfinite(ds.position.isel(time=slice(-1000, None)).values))
    # Bounded: ten times the duration, not more than 1.2 times the memory.
    assert long_rss <= 1.2 * short_rss, (long_rss, short_rss)
