"""Where one step of the paper run spends its time (clear engine; fast engine if importable).

Times compiled harness loops around the pieces of one RK4 step of the bundled 10-AUV scenario
at a state taken 5 s into the run. Usage::

    PYTHONPATH=src python tools/profile_engine.py [--fast]

Prints CPU microseconds per call (process time, so that other processes on a shared machine
do not count); see docs/engine.md for the measured table.
"""

import sys
import time

import numpy as np
from numba import njit

import flotilla
from flotilla.closed_loop import closed_loop, rhs
from flotilla.learning.composite import weight_law
from flotilla.learning.rbf import features
from flotilla.linalg import tmatvec
from flotilla.simulate import (integrate, new_monitor, observe, rk4_step_from_k1, run_chunk,
                               initial_state)
from flotilla.state import unpack


@njit
def h_rhs(t, x, p, reps):
    acc = 0.0
    for _ in range(reps):
        acc += rhs(t, x, p)[0]
    return acc


@njit
def h_step(t, x, k1, dt, p, reps):
    acc = 0.0
    for _ in range(reps):
        acc += rk4_step_from_k1(t, x, k1, dt, p)[0]
    return acc


@njit
def h_observe(t, x, dt, p, w, mon, reps):
    acc = 0.0
    for _ in range(reps):
        acc += observe(t, x, dt, p, w, mon)[5][0]
    return acc


@njit
def h_features(x, p, reps):
    s = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0])
    acc = 0.0
    for _ in range(reps):
        for i in range(s.velocity.shape[0]):
            phi = features(s.velocity[i], p.rbf_centres, p.rbf_width)
            acc += tmatvec(s.weights[i], phi)[0]
    return acc


@njit
def h_weight_law(x, p, reps):
    s = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0])
    e = np.ones(3)
    acc = 0.0
    for _ in range(reps):
        for i in range(s.velocity.shape[0]):
            phi = features(s.velocity[i], p.rbf_centres, p.rbf_width)
            acc += weight_law(s.weights[i], phi, e, e, p.lam, p.k4, p.lx, p.composite)[0, 0]
    return acc


@njit
def h_exp(x, reps):
    acc = 0.0
    for r in range(reps):
        for j in range(147):
            acc += np.exp(-x * j * 1e-3 - r * 1e-9)
    return acc


@njit
def h_explog(x, reps):
    acc = 0.0
    for r in range(reps):
        for j in range(147):
            acc += np.exp(0.6 * np.log(x + j * 1e-3 + r * 1e-9))
    return acc


@njit
def h_tanh(x, reps):
    acc = 0.0
    for r in range(reps):
        for j in range(147):
            acc += np.tanh(x + j * 1e-3 + r * 1e-9)
    return acc


@njit
def h_pow(x, reps):
    acc = 0.0
    for r in range(reps):
        for j in range(147):
            acc += (x + j * 1e-3 + r * 1e-9) ** 0.6
    return acc


def per_call(f, *args, reps):
    f(*args, 1)
    t0 = time.process_time()
    f(*args, reps)
    return (time.process_time() - t0) / reps * 1e6


def main():
    sc = flotilla.load_scenario("paper").with_value("simulation.duration", 5.0)
    p, w = sc.params()
    x0 = initial_state(p, **sc.initial(), engine="clear")
    raw = integrate(p, w, x0, 0.01, 5.0, 1.0, engine="clear")
    x = raw.final_state
    mon = new_monitor(10, 3)
    dt = 0.01
    k1 = rhs(5.0, x, p)
    rows = []
    t0 = time.process_time()
    run_chunk(x, 500, 1000, dt, 10, p, w, mon)
    rows.append(("run_chunk, one step (clear)", (time.process_time() - t0) / 1000 * 1e6))
    rows.append(("rk4 step given k1 (3 rhs)", per_call(h_step, 5.0, x, k1, dt, p, reps=2000)))
    rows.append(("rhs = closed_loop (10 agents)", per_call(h_rhs, 5.0, x, p, reps=5000)))
    rows.append(("observe (closed_loop + checks)", per_call(h_observe, 5.0, x, dt, p, w, mon,
                                                           reps=5000)))
    rows.append(("features + W^T phi, 10 agents", per_call(h_features, x, p, reps=5000)))
    rows.append(("features + weight_law, 10 agents", per_call(h_weight_law, x, p, reps=5000)))
    rows.append(("147 exp", per_call(h_exp, 0.5, reps=20000)))
    rows.append(("147 exp + 147 log (eq. log|x|)", per_call(h_explog, 0.5, reps=20000)))
    rows.append(("147 tanh", per_call(h_tanh, 0.5, reps=20000)))
    rows.append(("147 pow(x, 0.6)", per_call(h_pow, 0.5, reps=20000)))
    if "--fast" in sys.argv:
        from flotilla import fast
        fp = fast.prepare(p)
        mon = new_monitor(10, 3)
        fast.run_chunk_fast(x, 500, 10, dt, 10, p, w, mon, fp)
        t0 = time.process_time()
        fast.run_chunk_fast(x, 500, 5000, dt, 10, p, w, mon, fp)
        rows.append(("run_chunk_fast, one step", (time.process_time() - t0) / 5000 * 1e6))
    for name, us in rows:
        print(f"{name:40s} {us:10.2f} us")


if __name__ == "__main__":
    main()
