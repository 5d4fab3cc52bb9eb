"""Time the 500 s paper run with two source trees, alternately, in fresh processes.

    python tools/ab_trees.py OLD_SRC NEW_SRC [--rounds 2]

OLD_SRC / NEW_SRC are ``src`` folders (e.g. of ``git worktree add /tmp/old REV``: /tmp/old/src).
Each round runs each tree once in its own process: one warm-up call, then three timed runs.
"""

import argparse
import os
import subprocess
import sys

CHILD = """
import sys, time
import flotilla
s = flotilla.load_scenario("paper")
flotilla.simulate(s.with_value("simulation.duration", 0.01))
ts = []
for _ in range(3):
    t = time.perf_counter(); flotilla.simulate(s); ts.append(time.perf_counter() - t)
print(" ".join(f"{x:.3f}" for x in ts))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    for r in range(args.rounds):
        for label, src in (("old", args.old), ("new", args.new)):
            env = dict(os.environ, PYTHONPATH=src)
            out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                                 text=True, check=True).stdout.strip()
            print(f"round {r + 1} {label}: {out} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
