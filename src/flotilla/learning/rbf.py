"""Gaussian RBF network (eq. 7) on the body velocity nu = [u, v, r].

    phi_j(nu) = exp(-|nu - c_j|^2 / (2 J)) / sqrt(2 pi J)

The paper gives 147 nodes but no centres or width (``READING.md`` section 3). flotilla puts
the centres on a regular grid (default 7 x 7 x 3 over u in [-2, 8] m/s, v in [-2.5, 2.5] m/s,
r in [-2, 2] rad/s, J = 1, chosen to cover the bundled scenario's velocity envelope after
start-up; READING.md's narrower v, r in [-1, 1] left CNL outside the grid for 35 s and it
left the funnel at 43 s), u-major order: node (iu, iv, ir) has index (iu*nv + iv)*nr + ir.
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit


def grid_centres(counts, ranges):
    """Centres (P, 3) of a regular grid: ``counts`` = (nu, nv, nr), ``ranges`` = ((lo, hi), ...).

    An axis with one node puts it at the middle of its range.
    """
    axes = []
    for n, (lo, hi) in zip(counts, ranges):
        axes.append(np.linspace(lo, hi, n) if n > 1 else np.array([(lo + hi) / 2.0]))
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


@njit(cache=True)
def features(nu, centres, width):
    """phi(nu) of eq. 7, shape (P,)."""
    d = nu - centres
    sq = d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2
    return np.exp(-sq / (2.0 * width)) / np.sqrt(2.0 * np.pi * width)
