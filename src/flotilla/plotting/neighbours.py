"""Nearest neighbours of a fleet at each saved sample, without the (time, N, N) distance array.

A sort-and-sweep search in NumPy (SciPy is not a dependency). At each sample the points are
sorted along the coordinate with the larger spread; each point then walks up the sorted order,
and down it, and stops at the first point that is farther along the sort axis than its nearest
neighbour so far (every later point is farther still, in the plane too). Each pair met updates
both its points. For N points spread over an area a point meets about 2 sqrt(N) others; no walk
runs past N - 1 steps. Work arrays are flat (sample, point) index lists, a chunk of samples at
a time, so memory grows with N, not N^2.

Used by fig. 4 and by the report; imports no matplotlib.
"""

from __future__ import annotations

import numpy as np

#: Samples are searched in chunks of at most this many (sample, agent) entries, so the work
#: arrays stay near 10 MB each whatever the run's length and fleet size.
CHUNK_ENTRIES = 1_000_000


def nearest_neighbours(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest other point at each sample.

    ``xy``: (T, N, 2) positions [m], N >= 2. Returns ``(distance, index)``, both (T, N):
    the Euclidean distance [m] from agent ``i`` to its nearest other agent at sample ``t``
    and that agent's 0-based index (the lowest index among equally near ones is not
    guaranteed).
    """
    xy = np.asarray(xy, float)
    if xy.ndim != 3 or xy.shape[2] != 2 or xy.shape[1] < 2:
        raise ValueError(f"xy must have shape (T, N >= 2, 2), not {xy.shape}")
    t_len, n = xy.shape[:2]
    dist = np.empty((t_len, n))
    who = np.empty((t_len, n), np.int64)
    step = max(1, CHUNK_ENTRIES // n)
    for k0 in range(0, t_len, step):
        dist[k0:k0 + step], who[k0:k0 + step] = _sweep(xy[k0:k0 + step])
    return dist, who


def _sweep(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nearest_neighbours` of one chunk (T, N, 2)."""
    t_len, n = xy.shape[:2]
    axis = np.argmax(np.ptp(xy, axis=1), axis=1)  # (T,) sort along the wider coordinate
    key = np.where(axis[:, None] == 0, xy[..., 0], xy[..., 1])
    order = np.argsort(key, axis=1, kind="stable")
    p = np.take_along_axis(xy, order[..., None], axis=1)
    key = np.take_along_axis(key, order, axis=1)
    best = np.full(t_len * n, np.inf)  # squared distances [m^2], flat (sample, rank)
    idx = np.zeros(t_len * n, np.int64)  # rank of the nearest point so far
    kf, px, py = key.ravel(), p[..., 0].ravel(), p[..., 1].ravel()
    rank = np.tile(np.arange(n), t_len)
    for sign in (1, -1):  # each point looks up the sorted order, then down
        live = np.arange(t_len * n)
        for off in range(1, n):  # bounded: at most N - 1 offsets
            live = live[(rank[live] + sign * off >= 0) & (rank[live] + sign * off < n)]
            other = live + sign * off
            gap = kf[other] - kf[live]
            keep = gap * gap < best[live]  # farther along the sort axis: none nearer after
            live, other = live[keep], other[keep]
            if live.size == 0:
                break
            d = (px[other] - px[live]) ** 2 + (py[other] - py[live]) ** 2
            better = d < best[live]
            best[live[better]] = d[better]
            idx[live[better]] = rank[other[better]]
            better = d < best[other]  # the pair is a candidate of both its points
            best[other[better]] = d[better]
            idx[other[better]] = rank[live[better]]
    best, idx = np.sqrt(best).reshape(t_len, n), idx.reshape(t_len, n)
    rows = np.arange(t_len)[:, None]
    dist = np.empty_like(best)
    who = np.empty_like(idx)
    dist[rows, order] = best
    who[rows, order] = np.take_along_axis(order, idx, axis=1)
    return dist, who


def closest_pair(dist: np.ndarray, who: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the distance [m] of the closest pair and the pair (T, 2) of 0-based agent
    indices (lower first), from the output of :func:`nearest_neighbours`."""
    i = np.argmin(dist, axis=1)
    rows = np.arange(dist.shape[0])
    j = who[rows, i]
    return dist[rows, i], np.sort(np.stack([i, j], axis=1), axis=1)


def pairs_that_matter(dist: np.ndarray, who: np.ndarray, count: int) -> np.ndarray:
    """Up to ``count`` distinct nearest-neighbour pairs (K, 2) of 0-based agent indices that
    come closest over the run, the closest first: every pair that is some agent's nearest
    neighbour at some sample, ranked by its smallest such distance."""
    n = dist.shape[1]
    i = np.broadcast_to(np.arange(n), dist.shape).ravel()
    j = who.ravel()
    code = np.minimum(i, j) * n + np.maximum(i, j)  # one integer per unordered pair
    first = np.argsort(dist.ravel(), kind="stable")
    _, keep = np.unique(code[first], return_index=True)
    chosen = code[first[np.sort(keep)][:count]]
    return np.stack([chosen // n, chosen % n], axis=1)


def pair_distances(xy: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(T, K) distances [m] of the given pairs (K, 2) of 0-based indices; ``xy`` (T, N, 2)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    a, b = xy[:, pairs[:, 0]], xy[:, pairs[:, 1]]
    return np.hypot(a[..., 0] - b[..., 0], a[..., 1] - b[..., 1])


__all__ = ["nearest_neighbours", "closest_pair", "pairs_that_matter", "pair_distances"]
