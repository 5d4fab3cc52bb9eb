"""Kill real `flotilla run` processes at random moments and report what survived (the figures
of docs/reliability.md).

    python tools/kill_report.py [--kills 20] [--seed 1]

For each kill: a streamed paper run (200 s; checkpoints every 20 s) gets SIGKILL (or
SIGTERM, every fourth) at a random moment after its folder appears; then the folder is
loaded, the samples counted against those of the part files present before the signal, the
run resumed with `flotilla run --resume`, and the result compared with an uninterrupted
run's, bit for bit. Every fifth kill is of a `--seeds 0:3` batch instead.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from killing import cli, child_env, differences, kill_run, load_quietly, resume  # noqa: E402

RUN = ["paper", "--duration", "200", "--checkpoint-every", "20"]
BATCH = ["paper", "--seeds", "0:3", "--duration", "60", "--checkpoint-every", "10"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    import subprocess

    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        refs = {}
        for name, argv in (("run", RUN), ("batch", BATCH)):
            t0 = time.perf_counter()
            subprocess.run(cli("run", *argv, "--out", tmp / name, "--quiet"), env=child_env(),
                           check=True, capture_output=True)
            refs[name] = (tmp / name, time.perf_counter() - t0)
        import json

        loop_s = json.loads((tmp / "run" / "metrics.json").read_text())["wall_time_s"]
        rate = 200.0 / loop_s  # simulated s per wall s of the loop
        rows = []
        for i in range(args.kills):
            kind = "batch" if i % 5 == 4 else "run"
            signum = signal.SIGTERM if i % 4 == 3 else signal.SIGKILL
            out = tmp / f"kill{i}"
            delay = float(rng.uniform(0.0, 0.6))
            k = kill_run(BATCH if kind == "batch" else RUN, out, delay, signum,
                         axis=1 if kind == "batch" else 0)
            loaded = samples = None
            if not k.finished and (out / "parts").is_dir() and kind == "run":
                try:
                    ds, _ = load_quietly(out)
                    loaded, samples = True, int(ds.time.size)
                except Exception as exc:  # noqa: BLE001 - reported, not hidden
                    loaded = f"no: {exc}"
            same = None
            if not k.finished:
                done = resume(out)
                same = done.returncode == 0 and differences(refs[kind][0], out) == []
            rows.append((i, kind, signal.Signals(signum).name, delay, k, loaded, samples, same))
            print(f"{i:2d} {kind:5s} {signal.Signals(signum).name:7s} after {delay:.2f} s: "
                  + ("finished first" if k.finished else
                     f"rc {k.rc}, parts {k.listed_samples} samples, loaded {samples}, "
                     f"last part {k.lost_wall_s:.2f} s before the signal, resume "
                     f"bit-identical: {same}"), flush=True)
    killed = [r for r in rows if not r[4].finished]
    singles = [r for r in killed if r[1] == "run" and r[2] == "SIGKILL"]
    print(f"\nkills tried {len(rows)}, mid-run {len(killed)} "
          f"({sum(r[1] == 'batch' for r in killed)} batches, "
          f"{sum(r[2] == 'SIGTERM' for r in killed)} SIGTERM)")
    print(f"SIGKILLed single runs: folders loadable {sum(r[5] is True for r in singles)} of "
          f"{len(singles)}; samples >= parts before the kill: "
          f"{sum(r[6] is not None and r[6] >= r[4].listed_samples for r in singles)}")
    print(f"resumes bit-identical: {sum(bool(r[7]) for r in killed)} of {len(killed)}")
    worst = max((r[4].lost_wall_s for r in singles), default=0.0)
    print(f"most computing lost by a SIGKILL (signal time - newest part): {worst:.2f} s of "
          f"wall time, about {worst * rate:.0f} s simulated at {rate:.0f} simulated s per s")
    return 0 if all(r[7] for r in killed) else 1


if __name__ == "__main__":
    sys.exit(main())
