"""The speed of sweeps against the raw batch on the same runs (docs/performance.md, "Studies").

One study of P points of the paper's scenario (``planner.c1`` varied) x one method x S seeds,
each run ``--duration`` seconds long, is run

1. as one raw ``flotilla.simulate_batch`` of all its runs on every thread (metrics only),
2. by ``flotilla.studies.sweep`` on this machine (chunks on a pool of threads, every point
   written to its file, study.nc assembled; no figures),
3. by the same sweep on a ``distributed.LocalCluster`` of 2 single-thread worker processes:
   once on fresh workers (their first task imports flotilla and loads the compiled code) and
   once more on the same, warm workers,

alternating 1 and 2 ``--repeat`` times, and prints each wall time, the throughput
(scenario-seconds per wall-second) and the ratio to the raw batch. Then the overhead per
point: a sweep of ``--tiny`` points of one 0.01 s run each (no computing to speak of), wall
time per point. Run from the repository root::

    python tools/study_speed.py                       # 16 points x 8 seeds x 60 s
    python tools/study_speed.py --duration 100 --points 8
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

STUDY = """\
scenario = "paper"
methods = ["CNL-FC"]
seeds = "0:{seeds}"
[set]
"simulation.duration" = {duration}
[vary]
"planner.c1" = [{values}]
"""


def write_study(folder: Path, points: int, seeds: int, duration: float) -> Path:
    values = ", ".join(repr(round(0.03 + 0.05 * i / max(1, points - 1), 6)) for i in range(points))
    path = folder / "speed.toml"
    path.write_text(STUDY.format(seeds=seeds, duration=duration, values=values))
    return path


def raw_batch(study) -> tuple[float, float]:
    """(wall, CPU) seconds of one simulate_batch of all the study's runs (their scenarios
    built before the clock starts)."""
    from flotilla.batch import simulate_batch, with_seed

    scs = [with_seed(study.scenarios[p].with_method(m), s) for p in range(study.n_points)
           for m in study.methods for s in study.seeds]
    t0, c0 = time.perf_counter(), time.process_time()
    simulate_batch(scs, record=False)
    return time.perf_counter() - t0, time.process_time() - c0


def timed_sweep(path: Path, out: Path, scheduler=None) -> tuple[float, float]:
    """(wall, CPU of this process) seconds of the whole sweep call (loading and validating
    the study included)."""
    from flotilla.studies import sweep

    t0, c0 = time.perf_counter(), time.process_time()
    sweep(path, out, scheduler=scheduler, figures=False, force=True)
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--tiny", type=int, default=200)
    ap.add_argument("--no-cluster", action="store_true")
    args = ap.parse_args(argv)
    from flotilla.studies import load_study
    from flotilla.studies.runner import LocalPool

    LocalPool.warm()
    tmp = Path(tempfile.mkdtemp(prefix="study-speed-"))
    path = write_study(tmp, args.points, args.seeds, args.duration)
    study = load_study(path)
    work = study.n_points * study.runs_per_point * args.duration
    print(f"{study.n_points} points x {study.runs_per_point} runs x {args.duration:g} s = "
          f"{work:g} scenario-s; load average {os.getloadavg()[0]:.2f}; "
          f"{os.cpu_count()} CPUs")
    rows = []
    for _ in range(args.repeat):
        rows.append(("raw batch", raw_batch(study)))
        rows.append(("sweep, this machine", timed_sweep(path, tmp / "local")))
    if not args.no_cluster:
        rows += cluster_rows(path, tmp)
    best_raw = min(w for name, (w, _) in rows if name == "raw batch")
    for name, (wall, cpu) in rows:
        print(f"{name:40s} {wall:8.2f} s  {work / wall:8.1f} scenario-s/s  "
              f"ratio to the best raw batch {best_raw / wall:.3f}  CPU of this process "
              f"{cpu:7.2f} s")
    tiny = write_study(tmp, args.tiny, 1, 0.01)
    wall, _ = timed_sweep(tiny, tmp / "tiny")
    print(f"overhead per point (sweep of {args.tiny} points of one 0.01 s run): "
          f"{1e3 * wall / args.tiny:.1f} ms")
    return 0


def cluster_rows(path: Path, tmp: Path) -> list:
    """The sweep on a LocalCluster of 2 single-thread workers: fresh workers, then warm."""
    from distributed import LocalCluster

    import flotilla

    src = str(Path(flotilla.__file__).resolve().parent.parent)
    env = {"PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, env=env) as cluster:
        cold = timed_sweep(path, tmp / "dask", cluster.scheduler_address)
        warm = timed_sweep(path, tmp / "dask", cluster.scheduler_address)
    return [("sweep, LocalCluster 2x1, fresh workers", cold),
            ("sweep, LocalCluster 2x1, warm workers", warm)]


if __name__ == "__main__":
    raise SystemExit(main())
