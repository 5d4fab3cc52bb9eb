"""The regular grid of RBF centres (eq. 7; docs/reading.md: the paper gives 147 nodes, no
centres): plain NumPy, built when a scenario is read (no compiled code is loaded for it)."""

from __future__ import annotations

import itertools

import numpy as np


def grid_centres(counts, ranges):
    """Centres (P, 3) of a regular grid: ``counts`` = (nu, nv, nr), ``ranges`` = ((lo, hi), ...).

    An axis with one node puts it at the middle of its range.
    """
    axes = []
    for n, (lo, hi) in zip(counts, ranges):
        axes.append(np.linspace(lo, hi, n) if n > 1 else np.array([(lo + hi) / 2.0]))
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


def grid_axes(centres):
    """(axis_u, axis_v, axis_r) if ``centres`` is exactly the u-major tensor grid of three axes
    (node (iu, iv, ir) at index (iu nv + iv) nr + ir), else None."""
    centres = np.asarray(centres, dtype=np.float64)
    n_p = centres.shape[0]
    if n_p == 0:
        return None
    nr = 1
    while nr < n_p and centres[nr, 0] == centres[0, 0] and centres[nr, 1] == centres[0, 1]:
        nr += 1
    nvr = nr
    while nvr < n_p and centres[nvr, 0] == centres[0, 0]:
        nvr += nr
    if nvr % nr or n_p % nvr:
        return None
    au = centres[::nvr, 0].copy()
    av = centres[:nvr:nr, 1].copy()
    ar = centres[:nr, 2].copy()
    grid = np.stack(np.meshgrid(au, av, ar, indexing="ij"), axis=-1).reshape(-1, 3)
    if grid.shape != centres.shape or not np.array_equal(grid, centres):
        return None
    return au, av, ar


__all__ = ["grid_centres", "grid_axes"]
