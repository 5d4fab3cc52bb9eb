"""Where a step of the engine spends its time: each part of the step called many times in a
compiled loop, on the bundled paper scenario (or a lattice fleet), best of a few repetitions.

    PYTHONPATH=src python tools/profile_engine.py [--agents N] [--calls 20000]

The parts overlap (a vehicle stage contains the features, the network output and the
controller); "advance" is one whole RK4 step without the monitors. Timings are wall-clock and
drift with whatever else the machine is doing: compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import time

import flotilla
from flotilla.control.backstepping import control_law, virtual_control
from flotilla.control.differentiator import levant
from flotilla.control.funnel import transformed_error
from flotilla.engine.layout import prepare, unpack
from flotilla.engine.loop import evaluate_at, initial_state, kernels_for
from flotilla.engine.monitors import check
from flotilla.engine.step import (advance, new_work, stage_features, vehicle_stage,
                                  vsp_stage)
from flotilla.learning.composite import network_output, spem, weight_update
from flotilla.engine.layout import new_monitor
from numba import njit

#: Not cached: a cached harness would keep the engine code it inlined when the engine changes.
#: Without reference counting, as the engine's own step (flotilla.vmath.jit).
jit = njit(error_model="numpy", _nrt=False)


@jit
def _advance(n, x, x1, ep, ws):
    for _ in range(n):
        advance(0.0, x, x1, 0.01, 0.01, ws.wc, ep, ws)


@jit
def _vsp(n, ep, ws):
    for _ in range(n):
        vsp_stage(1, 0.005, ep, ws)


@jit
def _vehicle(n, x, ep, ws):
    s = unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0])
    for _ in range(n):
        vehicle_stage(1, 0.005, 10.0, -0.7, ws.y, s.weights, ws.wc, ep, ws)


@jit
def _features(n, ep, ws):
    for _ in range(n):
        stage_features(1, ws.y[3:6], ep.separable, ep.rbf_width, ep.centres, ep.axis_u,
                       ep.axis_v, ep.axis_r, ws.gu, ws.gv, ws.gr, ws.gvr, ws.phi, ws.dots)


@jit
def _network(n, x, ep, ws):
    s = unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0])
    for _ in range(n):
        network_output(n - n + 1, s.weights, ws.phi, ws.wc, ep.lam, ws.dots, ws.g, ws.f_hat)


@jit
def _weights(n, x, x1, ep, ws):
    s = unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0])
    s1 = unpack(x1, ep.slot_offset.shape[1], ep.centres.shape[0])
    for _ in range(n):
        weight_update(s.weights, s1.weights, ws.phi, ws.g, ws.wc, ep.lam)


@jit
def _controller(n, ep, ws):
    for _ in range(n):
        transformed_error(ws.e, 10.0, ws.z, ws.h_inv)
        virtual_control(ws.cos, ws.sin, ws.dv[1, 0:3], ws.e, ws.z, ws.h_inv, 10.0, -0.7, ep.k1,
                        ep.kc1, ep.kr, ws.nu_c)
        levant(ws.y[6:9], ws.y[9:12], ws.nu_c, ep.lev_ka, ep.lev_kb, ws.kk[1, 6:9],
               ws.kk[1, 9:12])
        control_law(ws.y[3:6], ws.nu_c, ws.f_hat, ws.kk[1, 6:9], ws.cos, ws.sin, ws.z, ws.h_inv,
                    ep.k2, ep.kc2, ep.kr, ws.e2, ws.acc)
        spem(ws.f_hat, ws.acc, ws.chi, ep.k3, ep.kc3_lx, ep.kr, ws.kk[1, 12:15])


@jit
def _check(n, x, ep, w, mon, ws):
    for _ in range(n):
        check(0.01, x, 0.01, ep, w, mon, ws)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", type=int, default=0, help="lattice fleet size (0: paper)")
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = flotilla.fleet_scenario(args.agents) if args.agents else flotilla.load_scenario("paper")
    p, w = sc.params()
    x0 = initial_state(p, **sc.initial())
    ep = prepare(p)
    ws = new_work(ep, 0.01)
    evaluate_at(kernels_for(ep), 0.0, x0, ep, ws)
    x1 = x0.copy()
    mon = new_monitor(p.offsets.shape[0], p.obstacles.shape[0])
    parts = [("advance (one RK4 step)", _advance, (x0, x1, ep, ws)),
             ("check (monitors)", _check, (x0, ep, w, mon, ws)),
             ("vsp stage", _vsp, (ep, ws)), ("vehicle stage", _vehicle, (x0, ep, ws)),
             ("  features (eq. 7)", _features, (ep, ws)),
             ("  network output (eq. 54)", _network, (x0, ep, ws)),
             ("  controller (eqs. 48-53)", _controller, (ep, ws)),
             ("weight update (eq. 54)", _weights, (x0, x1, ep, ws))]
    print(f"{p.offsets.shape[0]} agents, {p.rbf_centres.shape[0]} RBF nodes; us per call, "
          f"best of {args.repeat} x {args.calls} calls")
    for name, f, a in parts:
        f(1, *a)
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            f(args.calls, *a)
            best = min(best, (time.perf_counter() - t0) / args.calls)
        print(f"  {name:28s} {best * 1e6:9.3f}")


if __name__ == "__main__":
    main()
