"""Neighbour search for the planar fleet: a cell list (uniform grid, counting sort).

The agent-agent repulsion acts only within R_s (eq. 45), and the monitored minimum AUV
distance can only change through pairs closer than the running minimum: both need the pairs
within a radius, which a cell list of side >= radius finds in O(N) work instead of O(N^2).
Points are (2, N) arrays (x row, y row), as everywhere in the compiled core.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..vmath import jit, jit_alloc


class Cells(NamedTuple):
    """Buffers of one cell list over N points (allocated once per chunk)."""

    cell: np.ndarray  #: (N,) int64 cell of each point
    order: np.ndarray  #: (N,) int64 points sorted by cell (ascending index inside a cell)
    start: np.ndarray  #: (max_cells + 1,) int64 first slot of each cell in ``order``
    fill: np.ndarray  #: (max_cells,) int64 scratch


@jit_alloc
def new_cells(n):
    max_cells = 4 * n + 16
    return Cells(np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(max_cells + 1, np.int64),
                 np.zeros(max_cells, np.int64))


@jit
def build_cells(pos, radius, cl):
    """Sort the points ``pos`` (2, N) into square cells of side s >= radius (s doubles until
    the grid has at most 4N + 16 cells). Two points at distance <= radius are then in the
    same or adjacent cells. Returns (nx, ny, x_min, y_min, s); nx = 0 when that cannot be
    done (a non-finite coordinate or radius): the caller then uses all pairs."""
    n = pos.shape[1]
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for i in range(n):
        x = pos[0, i]
        y = pos[1, i]
        if not (np.isfinite(x) and np.isfinite(y)):
            return 0, 0, 0.0, 0.0, 0.0
        xmin = min(xmin, x)
        xmax = max(xmax, x)
        ymin = min(ymin, y)
        ymax = max(ymax, y)
    # The 1e-9 margin keeps points at distance exactly `radius` in adjacent cells despite the
    # rounding of the divisions below.
    side = radius * (1.0 + 1e-9)
    if not (np.isfinite(side) and side > 0.0):
        return 0, 0, 0.0, 0.0, 0.0
    wx = xmax - xmin
    wy = ymax - ymin
    max_cells = cl.fill.shape[0]
    while (wx / side + 1.0) * (wy / side + 1.0) > max_cells:
        side *= 2.0
    nx = int(wx / side) + 1
    ny = int(wy / side) + 1
    start = cl.start
    for c in range(nx * ny + 1):
        start[c] = 0
    for i in range(n):
        cx = min(int((pos[0, i] - xmin) / side), nx - 1)
        cy = min(int((pos[1, i] - ymin) / side), ny - 1)
        c = cy * nx + cx
        cl.cell[i] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
        cl.fill[c] = start[c]
    for i in range(n):
        c = cl.cell[i]
        cl.order[cl.fill[c]] = i
        cl.fill[c] += 1
    return nx, ny, xmin, ymin, side


@jit
def neighbour_cell(cx, cy, nb, nx, ny):
    """Cell index of neighbour ``nb`` (0: E, 1: NW, 2: N, 3: NE; the half stencil that visits
    each pair of adjacent cells once) of cell (cx, cy), or -1 outside the grid."""
    ex = cx + (1 if nb == 0 else nb - 2)
    ey = cy + (0 if nb == 0 else 1)
    if ex < 0 or ex >= nx or ey >= ny:
        return -1
    return ey * nx + ex


@jit
def better_pair(d, i, j, bd, bi, bj):
    """Is pair (i, j), i < j, at distance d before (bi, bj) at bd: smaller, or equal and
    lexicographically first (the pair an all-pairs loop in index order keeps)?"""
    if d < bd:
        return True
    return d == bd and (i < bi or (i == bi and j < bj))


@jit
def closest_pair_all(pos):
    """(d, i, j) of the closest pair (i < j) of ``pos`` (2, N), ties to the first pair."""
    n = pos.shape[1]
    bd = np.inf
    bi = 0
    bj = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos[0, i] - pos[0, j]
            dy = pos[1, i] - pos[1, j]
            d = np.sqrt(dx * dx + dy * dy)
            if d < bd:
                bd, bi, bj = d, i, j
    return bd, bi, bj


@jit
def closest_pair_cells(pos, radius, cl):
    """(d, i, j) of the closest pair among the pairs within ``radius`` (exactly those are
    found), or (inf, 0, 0) if none is. Any pair farther than ``radius`` is farther than the
    result, so the result is the global minimum whenever it is <= radius. Falls back to all
    pairs when the cell list cannot be built."""
    nx, ny, _, _, _ = build_cells(pos, radius, cl)
    if nx == 0:
        return closest_pair_all(pos)
    start = cl.start
    order = cl.order
    bd = np.inf
    bi = np.int64(0)  # not literal 0s: they would compile better_pair twice
    bj = np.int64(0)
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            for a in range(start[c], start[c + 1]):
                i0 = order[a]
                for nb in range(-1, 4):  # own cell (later points), then the half stencil
                    c2 = c if nb < 0 else neighbour_cell(cx, cy, nb, nx, ny)
                    if c2 < 0:
                        continue
                    for b in range(a + 1 if nb < 0 else start[c2], start[c2 + 1]):
                        j0 = order[b]
                        dx = pos[0, i0] - pos[0, j0]
                        dy = pos[1, i0] - pos[1, j0]
                        d = np.sqrt(dx * dx + dy * dy)
                        if d <= radius:
                            i = min(i0, j0)
                            j = max(i0, j0)
                            if better_pair(d, i, j, bd, bi, bj):
                                bd, bi, bj = d, i, j
    return bd, bi, bj


@jit
def _keep_pair(i0, j0, d, pi, pj, pd, m):
    """Append pair (min, max) at distance d to the lists if there is room; the new count."""
    if m < pi.shape[0]:
        pi[m] = min(i0, j0)
        pj[m] = max(i0, j0)
        pd[m] = d
        return m + 1
    return m


@jit
def _sort_pairs(pi, pj, pd, m):
    """Insertion sort of the first m pairs by (i, j): the order does not depend on how they
    were found (all pairs or the cell list)."""
    for a in range(1, m):
        i, j, d = pi[a], pj[a], pd[a]
        b = a - 1
        while b >= 0 and (pi[b] > i or (pi[b] == i and pj[b] > j)):
            pi[b + 1], pj[b + 1], pd[b + 1] = pi[b], pj[b], pd[b]
            b -= 1
        pi[b + 1], pj[b + 1], pd[b + 1] = i, j, d


@jit
def pairs_within(pos, radius, use_cells, cl, pi, pj, pd):
    """Every pair (i < j) of ``pos`` (2, N) at distance < ``radius`` into ``pi``, ``pj``,
    ``pd`` (capacity C: the first C found are kept), sorted by (i, j); returns how many were
    kept. Through the cell list when ``use_cells`` (and it can be built), else all pairs."""
    n = pos.shape[1]
    nx, ny = 0, 0
    if use_cells:
        nx, ny, _, _, _ = build_cells(pos, radius, cl)
    m = 0
    if nx == 0:
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[0, i] - pos[0, j]
                dy = pos[1, i] - pos[1, j]
                d = np.sqrt(dx * dx + dy * dy)
                if d < radius:
                    m = _keep_pair(i, j, d, pi, pj, pd, m)
    else:
        for cy in range(ny):
            for cx in range(nx):
                c = cy * nx + cx
                for a in range(cl.start[c], cl.start[c + 1]):
                    i0 = cl.order[a]
                    for nb in range(-1, 4):  # own cell (later points), then the half stencil
                        c2 = c if nb < 0 else neighbour_cell(cx, cy, nb, nx, ny)
                        if c2 < 0:
                            continue
                        for b in range(a + 1 if nb < 0 else cl.start[c2], cl.start[c2 + 1]):
                            j0 = cl.order[b]
                            dx = pos[0, i0] - pos[0, j0]
                            dy = pos[1, i0] - pos[1, j0]
                            d = np.sqrt(dx * dx + dy * dy)
                            if d < radius:
                                m = _keep_pair(i0, j0, d, pi, pj, pd, m)
    _sort_pairs(pi, pj, pd, m)
    return m


__all__ = ["Cells", "new_cells", "build_cells", "neighbour_cell", "closest_pair_all",
           "closest_pair_cells", "pairs_within"]
