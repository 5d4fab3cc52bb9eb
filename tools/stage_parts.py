"""Time the controller's four element-wise functions and one axis's RBF Gaussians on the
paper's fleet size, in a compiled loop: the parts of a vehicle stage bound by the latency of
vmath's polynomials (docs/engine.md, "Tried, measured").

    PYTHONPATH=src python tools/stage_parts.py [--agents 10] [--repeat 15]

To compare two source trees, run it with each ``src`` in turn, alternately.
"""

import argparse
import time

import numpy as np
from numba import njit

from flotilla.control.backstepping import control_law, virtual_control
from flotilla.control.differentiator import levant
from flotilla.control.funnel import transformed_error
from flotilla.learning.rbf import axis_gaussians

#: Not cached (a cached harness keeps the engine code it inlined); no reference counting.
jit = njit(error_model="numpy", _nrt=False)


@jit
def _controller(k, c, s, e, z, h, ed, nc, ne, ng, nf, ngd, nu, fh, e2, acc):
    for _ in range(k):
        transformed_error(e, 10.0, z, h)
        virtual_control(c, s, ed, e, z, h, 10.0, -0.7, 1.0, 1.0, 0.6, nc)
        levant(ne, ng, nc, 100.0, 1e-4, nf, ngd)
        control_law(nu, nc, fh, nf, c, s, z, h, 1.0, 1.0, 0.6, e2, acc)


@jit
def _gaussians(k, x, nodes, out):
    for _ in range(k):
        axis_gaussians(x, nodes, 0.5, out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    n = args.agents
    rng = np.random.default_rng(0)
    arrs = [rng.uniform(-1.0, 1.0, (3, n)) for _ in range(13)]
    arrs[0] *= 5.0  # errors e1 well inside the funnel m = 10
    c, s = np.cos(arrs[0][0]), np.sin(arrs[0][0])
    x, nodes, out = rng.uniform(-2.0, 8.0, n), np.linspace(-2.0, 8.0, 7), np.empty((7, n))
    _controller(1, c, s, *arrs)
    _gaussians(1, x, nodes, out)
    best_c = best_g = float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        _controller(args.calls, c, s, *arrs)
        best_c = min(best_c, time.perf_counter() - t0)
        t0 = time.perf_counter()
        _gaussians(args.calls, x, nodes, out)
        best_g = min(best_g, time.perf_counter() - t0)
    print(f"{n} agents, us per call, best of {args.repeat} x {args.calls}: controller "
          f"(eqs. 48-51, 50) {best_c / args.calls * 1e6:.3f}, Gaussians of one axis (7 nodes) "
          f"{best_g / args.calls * 1e6:.3f}")


if __name__ == "__main__":
    main()
