"""Steady-state time of one paper run (bundled scenario, CNL-FC, 10 agents) with the engine
and the NumPy twin (tests/twin.py), measured in one process.

    PYTHONPATH=src python tools/engine_times.py [--duration 500] [--twin-steps 100]

Compilation is excluded (the engine runs a short warm-up first). The twin is timed over
``--twin-steps`` RK4 steps and scaled to the duration (its cost per step is constant).
Prints wall and CPU (process) seconds; the CPU time excludes waiting for a shared core.
"""

import argparse
import os
import sys
import time

import flotilla
from flotilla.engine.layout import unpack
from flotilla.engine.loop import initial_state, integrate


def timed(f):
    w0, c0 = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=500.0)
    ap.add_argument("--twin-steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (the best is kept)")
    args = ap.parse_args()
    sc = flotilla.load_scenario("paper")
    p, w = sc.params()
    dt = sc["simulation"]["dt"]
    save = sc["simulation"]["save_interval"]
    rows = []
    x0 = initial_state(p, **sc.initial())
    integrate(p, w, x0, dt, 2 * dt, save)  # compile or load the cache
    best = None
    for _ in range(args.repeat):
        raw, wall, cpu = timed(lambda: integrate(p, w, x0, dt, args.duration, save))
        if best is None or wall < best[1]:
            best = ("flotilla (best of %d)" % args.repeat, wall, cpu, raw.failure)
    rows.append(best)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    import twin

    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    s = {k: v.copy() for k, v in unpack(x0, n, n_p)._asdict().items()}
    s["weights"] = s["weights"].transpose(0, 2, 1).copy()  # engine W^T -> twin W

    def run_twin():
        st = s
        for k in range(args.twin_steps):
            st = twin.rk4_step(k * dt, st, dt, p)
        return st

    _, wall, cpu = timed(run_twin)
    scale = args.duration / dt / args.twin_steps
    rows.append((f"NumPy twin (x{scale:.0f} of {args.twin_steps} steps)", wall * scale,
                 cpu * scale, None))
    print(f"paper scenario, {args.duration:g} s, dt = {dt:g} s, {p.offsets.shape[0]} agents")
    for name, wall, cpu, failure in rows:
        print(f"  {name:40s} wall {wall:8.2f} s   cpu {cpu:8.2f} s   "
              f"{'ok' if failure is None else failure.kind}")
    base = rows[-1]
    for name, wall, cpu, _ in rows[:-1]:
        print(f"  twin / {name}: wall {base[1] / wall:6.1f}x   cpu {base[2] / cpu:6.1f}x")


if __name__ == "__main__":
    main()
