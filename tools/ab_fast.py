"""A/B of the fast engine against an earlier revision of it, in one process.

    PYTHONPATH=src python tools/ab_fast.py [--rev 4f9eda5] [--steps 2000] [--reps 3]
                                           [--lattice N]

The earlier ``src/flotilla/fast.py`` is taken from git (``--rev``), written to a temporary
module (its relative imports made absolute) and compiled next to the working tree's
``flotilla.fast``. Both integrate the bundled paper scenario (CNL-FC, 10 agents) from the same
initial state for ``--steps`` RK4 steps, alternately ``--reps`` times; printed: the smallest
CPU (process) and wall time per step of each, the median and range of the per-repetition
CPU-time ratios (the machine is shared: many short repetitions beat one long one), and the largest relative difference of the
final states, field by field (|a - b| / max |b| over the field, as tests/test_fast.py).
``--lattice N``: instead, N agents on the square lattice of tools/large_n.py (6 m spacing, no
obstacles), the cell list from 64 agents.
"""

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import flotilla
from flotilla import fast
from flotilla.simulate import initial_state, new_monitor
from flotilla.state import unpack


def load_rev(rev):
    root = os.path.join(os.path.dirname(__file__), "..")
    src = subprocess.run(["git", "-C", root, "show", f"{rev}:src/flotilla/fast.py"],
                         check=True, capture_output=True, text=True).stdout
    src = src.replace("from .simulate import", "from flotilla.simulate import")
    d = os.path.join(tempfile.gettempdir(), "flotilla_ab")
    os.makedirs(d, exist_ok=True)
    path = os.path.join(d, f"fast_{rev}.py")
    if not os.path.exists(path) or open(path).read() != src:
        with open(path, "w") as f:
            f.write(src)
    sys.path.insert(0, d)  # importable by name: Numba's cache rebuilds it on load
    mod = importlib.import_module(f"fast_{rev}")
    return mod


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", default="4f9eda5")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--lattice", type=int, default=0, metavar="N")
    args = ap.parse_args()
    old = load_rev(args.rev)
    sc = flotilla.load_scenario("paper")
    p, w = sc.params()
    dt = sc["simulation"]["dt"]
    if args.lattice:
        sys.path.insert(0, os.path.dirname(__file__))
        from large_n import lattice

        n = args.lattice
        off = lattice(n, 6.0)
        p = p._replace(offsets=off, obstacles=np.zeros((0, 3)))
        rng = np.random.default_rng(n)
        q0 = p.ref_position + off
        pose = np.column_stack([q0 + rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.2, 0.2, n)])
        x0 = initial_state(p, pose, np.zeros((n, 3)), pose[:, :2].copy(),
                           np.tile(p.ref_velocity, (n, 1)), "fast")
    else:
        x0 = initial_state(p, **sc.initial(), engine="fast")
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    k = p.obstacles.shape[0]
    engines = {f"prev {args.rev}": old, "work tree": fast}
    fps = {name: mod.prepare(p) for name, mod in engines.items()}
    best = {name: (np.inf, np.inf) for name in engines}
    ratios = []
    final = {}
    for name, mod in engines.items():  # compile
        mod.run_chunk_fast(x0, 0, 2, dt, 1000, p, w, new_monitor(n, k), fps[name])
    for _ in range(args.reps):
        cpu = []
        for name, mod in engines.items():
            mon = new_monitor(n, k)
            w0, c0 = time.perf_counter(), time.process_time()
            out = mod.run_chunk_fast(x0, 0, args.steps, dt, 1000, p, w, mon, fps[name])
            c1, w1 = time.process_time() - c0, time.perf_counter() - w0
            assert out[1] == args.steps and out[2] == 0, out[1:4]
            best[name] = (min(best[name][0], c1), min(best[name][1], w1))
            final[name] = out[0]
            cpu.append(c1)
        ratios.append(cpu[0] / cpu[1])
    what = "lattice" if args.lattice else "paper scenario"
    print(f"{what}, {n} agents, {args.steps} steps of {dt:g} s, best of {args.reps}")
    for name, (c, wl) in best.items():
        print(f"  {name:14s} cpu {1e6 * c / args.steps:7.2f} us/step   wall "
              f"{1e6 * wl / args.steps:7.2f} us/step   "
              f"(x 50,000 steps: cpu {c * 50000 / args.steps:5.2f} s)")
    names = list(engines)
    a = unpack(final[names[1]], n, n_p)._asdict()
    b = unpack(final[names[0]], n, n_p)._asdict()
    worst = 0.0
    for key in a:
        va, vb = np.asarray(a[key], float), np.asarray(b[key], float)
        scale = np.max(np.abs(vb))
        d = float(np.max(np.abs(va - vb)) / scale) if scale > 0 else 0.0
        worst = max(worst, d)
        print(f"  max rel. difference {key:14s} {d:.2e}")
    print(f"  max rel. difference over the state {worst:.2e}")
    ratio = best[names[0]][0] / best[names[1]][0]
    print(f"  speed-up (cpu, best of each) {ratio:.2f}x; per repetition (prev / new, run "
          f"back to back): median {np.median(ratios):.2f}x, range {min(ratios):.2f}-"
          f"{max(ratios):.2f}x")


if __name__ == "__main__":
    sys.exit(main())
