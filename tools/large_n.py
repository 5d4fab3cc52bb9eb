"""Quick large-fleet check of the engine: time per RK4 step for N agents on a square
lattice (spacing 6 m, a little over R_s = 5 m, so the repulsion acts while VSPs settle), the
paper's vehicle, controller and obstacles moved out of the way. Not the official fleet
generator (that is benchmarks/): offsets are made here.

    PYTHONPATH=src python tools/large_n.py [--steps 200] [N ...]
"""

import argparse
import math
import time

import numpy as np

import flotilla
from flotilla.engine.loop import initial_state, integrate


def lattice(n, spacing):
    side = math.ceil(math.sqrt(n))
    ij = np.array([(i, j) for i in range(side) for j in range(side)][:n], float)
    off = (ij - ij.mean(axis=0)) * spacing
    return off


def run(n, steps):
    sc = flotilla.load_scenario("paper")
    p, w = sc.params()
    off = lattice(n, 6.0)
    p = p._replace(offsets=off, obstacles=np.zeros((0, 3)))
    rng = np.random.default_rng(n)
    q0 = p.ref_position + off
    pose = np.column_stack([q0 + rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.2, 0.2, n)])
    vel = np.zeros((n, 3))
    x0 = initial_state(p, pose, vel, pose[:, :2].copy(), np.tile(p.ref_velocity, (n, 1)))
    dt = 0.01
    integrate(p, w, x0, dt, 2 * dt, 1.0)  # compile / warm
    t0 = time.perf_counter()
    raw = integrate(p, w, x0, dt, steps * dt, 1.0, chunk_steps=steps)
    wall = time.perf_counter() - t0
    return wall / raw.steps, raw


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("n", nargs="*", type=int, default=[100, 300, 1000])
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    rows = []
    for n in args.n:
        per, raw = run(n, args.steps)
        status = "ok" if raw.failure is None else raw.failure.kind
        rows.append((n, per))
        print(f"N = {n:5d}: {per * 1e3:8.3f} ms/step, {per * 1e4:7.1f} s per 100 s simulated, "
              f"{per / n * 1e6:6.2f} us per agent-step, min pair {raw.monitor.min_pair[0]:.2f} m, "
              f"{status}")
    if len(rows) >= 2:
        (n0, t0), (n1, t1) = rows[0], rows[-1]
        print(f"cost exponent {n0} -> {n1}: {math.log(t1 / t0) / math.log(n1 / n0):.3f}")


if __name__ == "__main__":
    main()
