"""The nearest-neighbour search behind fig. 4 and the report, against brute force over every
pair (exact: both take the same differences of the same floats, so the distances agree to
rounding, 1e-12 relative)."""

import numpy as np
import pytest

from flotilla.plotting import neighbours as nb


def _brute(xy):
    d = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
    n = xy.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


def _clouds():
    """Point sets that stress the sweep: random, on a vertical line (all equal sort keys), on
    a lattice (many ties), with duplicate points, and the smallest fleets."""
    rng = np.random.default_rng(7)
    yield rng.uniform(0, 100, (6, 50, 2))
    line = np.zeros((3, 40, 2))
    line[..., 1] = rng.uniform(0, 10, (3, 40))
    yield line
    g = np.stack(np.meshgrid(np.arange(8.0), np.arange(5.0)), -1).reshape(1, -1, 2) * 3.0
    yield np.repeat(g, 2, axis=0)
    dup = rng.normal(size=(4, 30, 2))
    dup[:, 7] = dup[:, 3]
    yield dup
    yield rng.normal(size=(5, 2, 2))
    yield rng.normal(size=(5, 3, 2)) * [1e3, 1e-3]


@pytest.mark.parametrize("xy", list(_clouds()), ids=lambda a: f"{a.shape[0]}x{a.shape[1]}")
def test_nearest_neighbours_equal_brute_force(xy):
    d = _brute(xy)
    dist, who = nb.nearest_neighbours(xy)
    np.testing.assert_allclose(dist, d.min(axis=2), rtol=1e-12, atol=0)
    # the index found is a nearest one (ties may name another of the equally near)
    np.testing.assert_allclose(np.take_along_axis(d, who[..., None], 2)[..., 0], dist,
                               rtol=1e-12, atol=0)
    assert not (who == np.arange(xy.shape[1])).any()


def test_chunks_do_not_change_the_answer(monkeypatch):
    xy = np.random.default_rng(3).uniform(0, 50, (9, 40, 2))
    whole = nb.nearest_neighbours(xy)
    monkeypatch.setattr(nb, "CHUNK_ENTRIES", 90)  # two samples per chunk, the last one alone
    parts = nb.nearest_neighbours(xy)
    np.testing.assert_array_equal(whole[0], parts[0])


def test_closest_pair_and_pair_distances():
    xy = np.random.default_rng(5).uniform(0, 30, (7, 25, 2))
    d = _brute(xy)
    value, pair = nb.closest_pair(*nb.nearest_neighbours(xy))
    np.testing.assert_allclose(value, d.min(axis=(1, 2)), rtol=1e-12)
    np.testing.assert_allclose(nb.pair_distances(xy, pair)[np.arange(7), np.arange(7)], value,
                               rtol=1e-12)
    assert (pair[:, 0] < pair[:, 1]).all()


def test_pairs_that_matter_are_the_closest_neighbour_pairs():
    xy = np.random.default_rng(11).uniform(0, 40, (5, 30, 2))
    dist, who = nb.nearest_neighbours(xy)
    pairs = nb.pairs_that_matter(dist, who, 8)
    assert pairs.shape == (8, 2) and len({tuple(p) for p in pairs}) == 8
    # brute force: each pair that is someone's nearest neighbour, ranked by its least distance
    d = _brute(xy)
    best = {}
    for t in range(5):
        for i in range(30):
            j = int(np.argmin(d[t, i]))
            key = (min(i, j), max(i, j))
            best[key] = min(best.get(key, np.inf), d[t, i, j])
    ranked = sorted(best, key=best.get)[:8]
    assert [tuple(p) for p in pairs.tolist()] == ranked
    # the closest pair of the whole run comes first
    lows = nb.pair_distances(xy, pairs).min(axis=0)
    assert lows[0] == pytest.approx(d.min())


def test_bad_shape_is_an_error():
    with pytest.raises(ValueError, match=r"\(T, N >= 2, 2\)"):
        nb.nearest_neighbours(np.zeros((3, 1, 2)))
