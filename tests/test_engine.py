"""Pieces of the one engine that restate an equation by an exact identity, checked against the
plain formula, the NumPy twin (tests/twin.py) or a hand expectation:

* RBF features: grid detection (``learning.rbf.grid_axes``); the separable form (three
  per-axis Gaussians multiplied) against the direct one (one exponential per node) and eq. 7
  in NumPy; the feature dot products of the closed-form weight law; the whole right-hand
  side and RK4 step with the direct path forced (``prepare(p, separable=False)``) against
  the twin and against the separable path.
* The closed-form RK4 of the weight law (``learning.composite.weight_coefficients``) against
  an explicit RK4 of W_dot = A_s - L W.
* The neighbour search (``formation.cells``, positions (2, N)): the cell list finds exactly
  the pairs within the radius; the agent repulsion through it equals all pairs; the closest
  pair is the same (ties to the first pair); the squared-distance prefilter
  (``potential._cut2``) never drops a pair at or inside R_s; a run with the cell list forced
  (``prepare(p, cell_min=2)``) equals the all-pairs run.
* Failure events of crafted scenarios (kind, agent, axis, time, steps done, last sample)
  against hand expectations and the twin.

Tolerances: where only the order of a floating-point sum changes, a few roundings of the
result (~1e-16 relative each), with a stated margin; where the elementary functions differ
(vmath against libm), the argument of tests/test_twin_compare.py (``RTOL`` = 1e-12 with a
floor of 1e-12 times the component's largest magnitude, measured ~1e-15).
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import flotilla
from flotilla.engine.layout import State, new_monitor, prepare, unpack
from flotilla.engine.loop import (BOUNDARY_MARGIN, advance_at, evaluate_at, initial_record,
                                  initial_state, integrate, kernels_for, run_chunk)
from flotilla.engine.step import SUBSTEPS, new_work, rhs
from flotilla.formation import potential
from flotilla.formation.cells import build_cells, closest_pair_all, closest_pair_cells, new_cells
from flotilla.formation.potential import agent_repulsion, agent_repulsion_cells
from flotilla.learning.composite import weight_coefficients
from flotilla.learning.rbf import (axis_gaussians, features, grid_axes, grid_centres,
                                   tensor_features)
from flotilla.params import METHODS, method_params

sys.path.insert(0, os.path.dirname(__file__))
import twin  # noqa: E402
from test_runs import SMALL, small  # noqa: E402
from test_twin_compare import (SMALL_FLEET, SMALL_FLEET_PRINTED, _close,  # noqa: E402
                               compare_rhs, random_state, to_twin)

def _params(text):
    if text is None:
        return flotilla.load_scenario("paper").params()
    return flotilla.parse_scenario(text).params()


CASES = [("paper", None), ("small-remedy", SMALL_FLEET), ("small-printed", SMALL_FLEET_PRINTED)]


@pytest.fixture(scope="module")
def params():
    return {name: _params(text)[0] for name, text in CASES}


# ---------------------------------------------------------------------------
# RBF features
# ---------------------------------------------------------------------------

def test_grid_axes_detects_tensor_grids_only(params):
    p = params["paper"]
    axes = grid_axes(p.rbf_centres)
    assert axes is not None and [a.size for a in axes] == [7, 7, 3]
    # The axes are the grid's: the centres are their u-major product.
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    np.testing.assert_array_equal(grid, p.rbf_centres)
    c = grid_centres((3, 1, 2), ((0.0, 1.0), (2.0, 3.0), (-1.0, 1.0)))
    assert [a.size for a in grid_axes(c)] == [3, 1, 2]
    assert grid_axes(c)[1][0] == 2.5  # one node: the middle of its range
    assert [a.size for a in grid_axes(params["small-remedy"].rbf_centres)] == [3, 3, 2]
    rng = np.random.default_rng(3)
    assert grid_axes(rng.permutation(p.rbf_centres)) is None
    assert grid_axes(rng.normal(size=(147, 3))) is None
    assert grid_axes(p.rbf_centres[:-1]) is None  # one node missing
    assert grid_axes(np.zeros((0, 3))) is None
    moved = p.rbf_centres.copy()
    moved[5, 2] += 1e-9
    assert grid_axes(moved) is None
    assert prepare(p).separable
    ep = prepare(p, separable=False)
    assert not ep.separable
    assert not prepare(p._replace(rbf_centres=moved)).separable
    np.testing.assert_array_equal(ep.centres, p.rbf_centres)


def _numpy_features(nu, centres, width):
    """eq. 7 in NumPy, nu (3, N) -> (N, P); exp's argument rounded once, as the direct form."""
    with np.errstate(under="ignore", over="ignore"):
        d2 = np.sum((nu.T[:, None, :] - centres[None]) ** 2, axis=-1)
        return np.exp(-d2 / (2.0 * width)) / np.sqrt(2.0 * np.pi * width)


def test_separable_features_equal_direct_and_eq7(params):
    """phi of the tensor form, of the direct form and of NumPy's eq. 7 over velocities inside,
    at and far beyond the grid (exponents A = |nu - c|^2/(2J) up to ~800).

    exp(-A) is defined only to ~A ulps by the rounding of its argument A (which the tensor
    form splits into three per-axis parts): relative agreement 1e-13 where A <= 50 (values
    above 2e-22, scaled by A/50 beyond; measured 1.3e-14, about 2A ulps), and absolute
    1e-250 where the value is below 1e-250
    (vmath.exp returns 0 below e^-707.7 where libm gives subnormal numbers; |nu| = 1e200
    overflows the square to inf: exactly 0)."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for name in ("paper", "small-remedy"):
        p = params[name]
        au, av, ar = grid_axes(p.rbf_centres)
        for width in (p.rbf_width, 0.3, 2.7):
            n = 64
            nu = np.vstack([rng.uniform(-12.0, 18.0, n), rng.uniform(-8.0, 8.0, n),
                            rng.uniform(-8.0, 8.0, n)])
            nu[:, :3] = p.rbf_centres[[0, 40 % len(p.rbf_centres), -1]].T  # on nodes
            nu[:, 3:6] = [[60.0, -50.0, 1e200], [0.0, 30.0, 0.0], [0.0, 0.0, -1e200]]  # far
            gu, gv, gr = (np.zeros((a.size, n)) for a in (au, av, ar))
            for x, a, g in ((nu[0], au, gu), (nu[1], av, gv), (nu[2], ar, gr)):
                axis_gaussians(np.ascontiguousarray(x), a, 1.0 / (2.0 * width), g)
            sep = np.zeros((n, len(p.rbf_centres)))
            tensor_features(gu, gv, gr, 1.0 / np.sqrt(2.0 * np.pi * width),
                            np.zeros(av.size * ar.size), sep)
            direct = np.zeros_like(sep)
            features(nu, p.rbf_centres, width, direct)
            ref = _numpy_features(nu, p.rbf_centres, width)
            with np.errstate(over="ignore"):
                expo = np.sum((nu.T[:, None, :] - p.rbf_centres[None]) ** 2, axis=-1) / (2 * width)
            big = ref > 1e-250
            assert big.any() and (~big).any()
            for got in (sep, direct):
                rel = np.abs(got[big] / ref[big] - 1.0)
                assert np.all(rel <= 1e-13 * np.maximum(1.0, expo[big] / 50.0))
                np.testing.assert_allclose(got[~big], ref[~big], rtol=0.0, atol=1e-250)
                core = expo[big] <= 50.0
                worst = max(worst, float(np.max(rel[core])))
            # On a node the feature is exactly 1/sqrt(2 pi J) (exp(0) = 1, both forms).
            for i, j in enumerate([0, 40 % len(p.rbf_centres), len(p.rbf_centres) - 1]):
                assert direct[i, j] == 1.0 / np.sqrt(2.0 * np.pi * width)
    assert worst < 1e-13


def _work_at(t, x, ep, dt=0.01):
    ws = new_work(ep, dt)
    evaluate_at(kernels_for(ep), t, x, ep, ws)
    return ws


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_separable_and_direct_rhs_match_each_other_and_twin(params, name):
    """The whole right-hand side with the direct RBF path forced: every derivative and
    output against the twin (test_twin_compare's RTOL, same reasoning: only the elementary
    functions and the order of operations differ), and against the separable path; the
    features and W^T phi of the work buffers against eq. 7 and the twin's einsum."""
    p = params[name]
    sep, direct = prepare(p), prepare(p, separable=False)
    assert sep.separable and not direct.separable
    rng = np.random.default_rng([5, len(name)])
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    for j in range(2):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        compare_rhs(t, x, p, f"direct {name} state {j}", ep=direct)
        a_dot, a_out = rhs(t, x, sep)
        b_dot, b_out = rhs(t, x, direct)
        ga, gb = to_twin(a_dot, p), to_twin(b_dot, p)
        for key in State._fields:
            _close(ga[key], gb[key], f"sep vs direct {key}", tag="engine sep-direct")
        for key in a_out._fields:
            _close(getattr(a_out, key), getattr(b_out, key), f"sep vs direct {key}",
                   tag="engine sep-direct")
        s = to_twin(x, p)
        phi = twin.rbf(s["velocity"], p)
        for ep, label in ((sep, "separable"), (direct, "direct")):
            ws = _work_at(t, x, ep)
            _close(ws.phi[0], phi, f"{label} phi", tag="engine", per_axis=False)
            _close(ws.f_hat.T, twin.nn_output(s["weights"], phi), f"{label} W^T_phi",
                   tag="engine")
        assert unpack(x, n, n_p).weights.shape == (n, 3, n_p)


@pytest.mark.parametrize("name", [c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_direct_path_rk4_step_matches_twin_and_separable(params, name, method):
    """One RK4 step with the direct RBF path against the twin's and against the separable
    step (RTOL with the floor: the per-evaluation agreement of ~1e-15, dt = 0.01 scaling the
    increments); after the step the work buffers hold phi_1..phi_3 of the step's stages and
    their dot products with phi_3, which the closed-form weight law uses: the separable
    identity (g_u . g_u')(g_v . g_v')(g_r . g_r')/(2 pi J) and the direct sum over the P
    nodes against NumPy's dot of the stored features. All terms are positive (no
    cancellation): a sum of P <= 147 terms is good to P ulps at worst, ~1e-15 typically,
    and the separable product adds a few roundings; rtol 1e-13."""
    p = method_params(params[name], method)
    rng = np.random.default_rng([191, METHODS.index(method), len(name)])
    dt = 0.01
    t = float(rng.uniform(0.0, 20.0))
    x = random_state(p, t, rng)
    want = twin.rk4_step(t, to_twin(x, p), dt, p)
    steps = {}
    for sep in (True, False):
        ep = prepare(p, separable=sep)
        ws = _work_at(t, x, ep, dt)
        x_new = np.full_like(x, np.nan)
        advance_at(kernels_for(ep), t, x, x_new, dt, t + dt, ws.wc, ep, ws)
        steps[sep] = x_new
        got = to_twin(x_new, p)
        for key in State._fields:
            _close(got[key], want[key], f"sep={sep} step {key}", tag="engine step")
        for r in (1, 2):
            dots = np.einsum("ip,ip->i", ws.phi[r], ws.phi[3])
            np.testing.assert_allclose(ws.dots[r], dots, rtol=1e-13, atol=0.0)
    a, b = to_twin(steps[True], p), to_twin(steps[False], p)
    for key in State._fields:
        _close(a[key], b[key], f"sep vs direct step {key}", tag="engine sep-direct")


# ---------------------------------------------------------------------------
# Closed-form weight law
# ---------------------------------------------------------------------------

def test_weight_coefficients_are_rk4_of_the_linear_law():
    """W' = A_s - L W with a different A at each stage: the closed form equals RK4."""
    rng = np.random.default_rng(1)
    for h, leak in ((0.37, 1.3), (0.01, 1e-3), (0.01 / SUBSTEPS, 1e-3)):
        w0 = rng.normal(size=(5, 3))
        a = rng.normal(size=(4, 5, 3))
        k1 = a[0] - leak * w0
        k2 = a[1] - leak * (w0 + 0.5 * h * k1)
        k3 = a[2] - leak * (w0 + 0.5 * h * k2)
        k4 = a[3] - leak * (w0 + h * k3)
        stages = [w0, w0 + 0.5 * h * k1, w0 + 0.5 * h * k2, w0 + h * k3]
        end = w0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        wc = weight_coefficients(h, leak)
        assert wc.shape == (25,)
        b = wc[4:20].reshape(4, 4)
        assert np.all(np.triu(b) == 0.0)  # stage s uses only the earlier stages r < s
        for s in range(4):
            got = wc[s] * w0 + sum(b[s, r] * a[r] for r in range(s))
            # Same sums regrouped (coefficients multiplied out first): a few roundings of
            # O(1) values, ~1e-16 each; 1e-14 leaves a factor of ~50.
            np.testing.assert_allclose(got, stages[s], rtol=1e-14, atol=1e-14)
        got = wc[20] * w0 + sum(wc[21 + r] * a[r] for r in range(4))
        np.testing.assert_allclose(got, end, rtol=1e-14, atol=1e-14)


def test_weight_coefficients_without_leak_are_the_rk4_tableau():
    """L = 0: W_s = W + c_s h A_{s-1}, W' = W + (h/6)(A_1 + 2A_2 + 2A_3 + A_4), exactly."""
    h = 0.01
    wc = weight_coefficients(h, 0.0)
    want = np.zeros(25)
    want[0:4] = 1.0
    want[4 + 4 * 1 + 0] = 0.5 * h
    want[4 + 4 * 2 + 1] = 0.5 * h
    want[4 + 4 * 3 + 2] = h
    want[20] = 1.0
    want[21:25] = (h / 6.0) * np.array([1.0, 2.0, 2.0, 1.0])
    np.testing.assert_array_equal(wc, want)


# ---------------------------------------------------------------------------
# Neighbour search and agent repulsion
# ---------------------------------------------------------------------------

def _cloud(n, rng):
    """(2, n) points at a density with a few neighbours within 5 m each, an exact coincidence
    (d = 0: no force) and a pair 5 m apart along x (at the radius up to rounding)."""
    side = np.sqrt(n) * 4.0
    q = rng.uniform(-side / 2, side / 2, (2, n)) + np.array([[300.0], [-40.0]])
    q[:, 1] = q[:, 0]
    q[:, 3] = q[:, 2] + np.array([5.0, 0.0])
    return np.ascontiguousarray(q)


def _pairs_distance(q):
    d = np.sqrt((q[0][:, None] - q[0][None]) ** 2 + (q[1][:, None] - q[1][None]) ** 2)
    return d


@pytest.mark.parametrize("n", [50, 300])
def test_cell_list_equals_all_pairs(n):
    rng = np.random.default_rng(n)
    q = _cloud(n, rng)
    r = 5.0
    cl = new_cells(n)
    nx, ny, x0, y0, side = build_cells(q, r, cl)
    assert nx > 1 and ny > 1 and side >= r
    assert nx * ny <= cl.fill.shape[0]
    # Every point is in its cell; ``order`` lists the points by cell, ascending inside one.
    d = _pairs_distance(q)
    cx = np.minimum(((q[0] - x0) / side).astype(int), nx - 1)
    cy = np.minimum(((q[1] - y0) / side).astype(int), ny - 1)
    np.testing.assert_array_equal(cl.cell, cy * nx + cx)
    np.testing.assert_array_equal(cl.order, np.argsort(cl.cell, kind="stable"))
    np.testing.assert_array_equal(cl.start[:nx * ny + 1],
                                  np.searchsorted(np.sort(cl.cell), np.arange(nx * ny + 1)))
    # Pairs within r all lie in the same or adjacent cells.
    i, j = np.nonzero(np.triu(d <= r, 1))
    assert i.size > n // 2
    assert np.all(np.abs(cx[i] - cx[j]) <= 1) and np.all(np.abs(cy[i] - cy[j]) <= 1)
    # Forces.
    want = np.zeros((2, n))
    agent_repulsion(q, 2.0, r, want)
    got = np.zeros((2, n))
    examined = agent_repulsion_cells(q, 2.0, r, got, cl)
    assert examined >= i.size  # at least every pair within r was looked at
    if n == 300:
        assert examined < n * (n - 1) // 2 / 5
    # The same pair terms summed in another order (cells vs index order): a few neighbours
    # per agent, roundings of ~1e-16 each; 1e-13 leaves a factor of ~10 or more.
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())
    assert np.any(want[:, 3] != 0.0)
    # Closest pair: d = 0 of the coincident pair, then without it.
    assert closest_pair_cells(q, r, cl) == closest_pair_all(q) == (0.0, 0, 1)
    q2 = np.ascontiguousarray(np.delete(q, 1, axis=1))
    cl2 = new_cells(n - 1)
    d2 = _pairs_distance(q2)
    d2[np.arange(n - 1), np.arange(n - 1)] = np.inf
    best = d2.min()
    a, b = np.unravel_index(np.argmin(d2), d2.shape)
    for radius in (best, 2 * best, r):
        assert closest_pair_cells(q2, radius, cl2) == closest_pair_all(q2) == (
            best, min(a, b), max(a, b))
    # No pair within the radius: nothing found, honestly.
    assert closest_pair_cells(q2, 0.5 * best, cl2)[0] == np.inf
    # Non-finite positions: no cell list; the cell path takes all pairs (the same numbers).
    q2[0, 4] = np.nan
    assert build_cells(q2, r, cl2)[0] == 0
    got = np.zeros((2, n - 1))
    want = np.zeros((2, n - 1))
    agent_repulsion_cells(q2, 2.0, r, got, cl2)
    agent_repulsion(q2, 2.0, r, want)
    np.testing.assert_array_equal(got, want)
    assert closest_pair_cells(q2, r, cl2) == closest_pair_all(q2)


def test_closest_pair_ties_go_to_the_first_pair():
    """80 points in 20 groups of four, 10 m apart along x in each group: 60 pairs tie at
    10 m; both searches keep (0, 1), the first in index order."""
    shift = np.repeat(np.arange(20) * 100.0, 4)
    q = np.ascontiguousarray(np.vstack([np.tile([0.0, 10.0, 20.0, 30.0], 20) + shift, shift]))
    cl = new_cells(q.shape[1])
    assert closest_pair_cells(q, 10.0, cl) == closest_pair_all(q) == (10.0, 0, 1)
    # Listed in another order, the first tied pair in index order is another one.
    perm = np.ascontiguousarray(q[:, ::-1])
    assert closest_pair_cells(perm, 10.0, cl) == closest_pair_all(perm) == (10.0, 0, 1)
    perm = np.ascontiguousarray(q[:, [5, 0, 6, 1] + list(range(7, 80)) + [2, 3, 4]])
    assert closest_pair_cells(perm, 10.0, cl) == closest_pair_all(perm) == (10.0, 0, 2)


def _plain_repulsion(q, k, r):
    """eq. 45 as printed, pair by pair in index order: d = sqrt(d^2), on iff 0 < d <= R_s."""
    out = np.zeros_like(q)
    for i in range(q.shape[1]):
        for j in range(q.shape[1]):
            if i != j:
                dx, dy = q[:, i] - q[:, j]
                d = np.sqrt(dx * dx + dy * dy)
                if 0.0 < d <= r:
                    g = 0.5 * k / (d * d * d)
                    out[:, i] += (g * dx, g * dy)
    return out


def test_repulsion_distance_prefilter_is_exact():
    """The squared-distance bound that skips the square root of far pairs (potential._cut2)
    never skips a pair with sqrt(d^2) <= R_s: pairs at, just inside and just beyond R_s get
    the force of the plain formula (eq. 45), bit for bit, all pairs and through the cell
    list; and above the bound sqrt(d^2) > R_s for every radius tried."""
    r, k = 5.0, 2.0
    base = np.array([3.0, -7.0])
    pts = [base]
    for ang in np.linspace(0.0, 2.0 * np.pi, 13)[:-1]:
        for rad in (np.nextafter(r, 0.0), r, np.nextafter(r, 10.0), r * (1 + 3e-16),
                    r * (1 + 1e-12)):
            pts.append(base + rad * np.array([np.cos(ang), np.sin(ang)]))
    q = np.ascontiguousarray(np.array(pts).T)
    got = np.zeros_like(q)
    agent_repulsion(q, k, r, got)
    want = _plain_repulsion(q, k, r)
    np.testing.assert_array_equal(got, want)
    on = [np.sqrt(np.sum((q[:, m] - base) ** 2)) <= r for m in range(1, q.shape[1])]
    assert any(on) and not all(on)  # some ring points are on, some off
    # Each ring point with the centre alone, through the cell list (one pair: no ordering).
    cl = new_cells(2)
    for m in range(1, q.shape[1]):
        pair = np.ascontiguousarray(q[:, [0, m]])
        got = np.zeros((2, 2))
        agent_repulsion_cells(pair, k, r, got, cl)
        np.testing.assert_array_equal(got, _plain_repulsion(pair, k, r))
        assert np.array_equal(got[:, 0], -got[:, 1])  # the pair terms are exact negatives
    # The bound itself: the smallest d^2 above it has a square root beyond R_s.
    rng = np.random.default_rng(2)
    for radius in np.concatenate([[5.0, 1.0, 0.1, 1e3], 10.0 ** rng.uniform(-3, 4, 2000)]):
        cut2 = potential._cut2(radius)
        assert cut2 >= radius * radius
        assert np.sqrt(np.nextafter(cut2, np.inf)) > radius
    # A NaN position fails the bound, takes the exact test and gives no force to anyone.
    qn = q.copy()
    qn[0, 5] = np.nan
    got = np.zeros_like(qn)
    agent_repulsion(qn, k, r, got)
    rest = np.delete(np.arange(q.shape[1]), 5)
    np.testing.assert_array_equal(got[:, rest], _plain_repulsion(q[:, rest], k, r))
    assert np.all(got[:, 5] == 0.0)


# A tight 3 x 2 lattice, 4 m apart (< R_s = 5 m): the agent repulsion acts from the start.
TIGHT = """
obstacle = []
[simulation]
duration = 1.0
dt = 0.01
[reference]
position = [0.0, 0.0]
velocity = [1.0, 0.0]
[formation]
offsets = [[10.0, 0.0], [14.0, 0.0], [18.0, 0.0], [10.0, 4.0], [14.0, 4.0], [18.0, 4.0]]
[initial]
pose = [[10.3, -0.2, 0.1], [14.2, 0.1, 0.0], [17.9, 0.2, -0.1], [10.1, 4.1, 0.0],
        [13.8, 3.9, 0.2], [18.2, 4.0, 0.0]]
"""


def _chunk(p, w, x0, n_steps, dt, cell_min):
    ep = prepare(p, cell_min=cell_min)
    mon = new_monitor(p.offsets.shape[0], p.obstacles.shape[0])
    code = initial_record(x0, ep, w, mon)[0]
    assert code == 0
    out = run_chunk(x0, 0, n_steps, dt, 5, ep, w, mon, kernels_for(ep))
    return ep, out, mon


def test_cell_list_run_equals_all_pairs_run(short_paper):
    """Runs with the cell list forced on (cell_min = 2) against all pairs (the default below
    CELL_MIN agents).

    * The paper fleet, 0.5 s: no two VSPs come within R_s, so the repulsion is exactly zero
      either way, and the closest AUV pair comes from the same arithmetic: the runs are equal
      bit for bit (state, record, monitors).
    * A tight lattice of 6 (TIGHT), 1 s, the repulsion on throughout: the pair terms are
      summed in another order, so tau differs by an ulp now and then. The VSP states absorb
      it (an ulp of tau times dt/6 is far below an ulp of p ~ 1 m/s: they agree bit for bit
      here), but psi_d_dot and nu_c see tau directly, and the closed loop grows that over
      100 steps: measured 2.4e-14 of the component's scale at most (the velocity, whose
      yaw-rate component is small), ~1e-14 in nu_hat, <= 2e-15 elsewhere. Allowed: 1e-12
      with the per-component floor of test_twin_compare, ~40 times the measurement and far
      below any difference in which pairs act (a pair term is ~0.1 m/s^2). The cell run also
      matches the twin over the same steps (test_twin_compare's tolerance for runs, 1e-10;
      measured 7e-14), and the monitored closest pair is the same pair at the same time.
    """
    p, w = short_paper.params()
    x0 = initial_state(p, **short_paper.initial())
    ep_c, a, ma = _chunk(p, w, x0, 50, 0.01, 2)
    ep_a, b, mb = _chunk(p, w, x0, 50, 0.01, 1000)
    assert ep_c.use_cells and not ep_a.use_cells and not prepare(p).use_cells
    q = unpack(a[0], *(p.offsets.shape[0], p.rbf_centres.shape[0])).vsp_position
    assert np.min(_pairs_distance(np.ascontiguousarray(q.T)) + 1e9 * np.eye(10)) > p.r_safe
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:6] == b[1:6]
    for f in a[7]._fields:
        np.testing.assert_array_equal(getattr(a[7], f), getattr(b[7], f), err_msg=f)
    for f in ma._fields:
        np.testing.assert_array_equal(getattr(ma, f), getattr(mb, f), err_msg=f)

    sc = flotilla.parse_scenario(TIGHT, file="tight.toml")
    p, w = sc.params()
    x0 = initial_state(p, **sc.initial())
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    ep_c, a, ma = _chunk(p, w, x0, 100, 0.01, 2)
    ep_a, b, mb = _chunk(p, w, x0, 100, 0.01, 1000)
    assert ep_c.use_cells and not ep_a.use_cells
    assert a[1:3] == (100, 0) and b[1:3] == (100, 0)
    # The repulsion acts (at the start and at the end).
    for x in (x0, a[0]):
        qv = unpack(x, n, n_p).vsp_position
        assert np.count_nonzero(np.any(twin.agent_repulsion(qv, p) != 0.0, axis=1)) >= 4
    ga, gb = to_twin(a[0], p), to_twin(b[0], p)
    for key in State._fields:
        _close(ga[key], gb[key], f"cells vs all pairs {key}",
               tag="engine cells-vs-pairs")
    s_twin = twin.simulate(to_twin(x0, p), p, 0.01, 100)
    for key in State._fields:
        _close(ga[key], s_twin[key], f"cells run vs twin {key}", rtol=1e-10,
               tag="engine cells-vs-twin")
    assert tuple(ma.min_pair_agents) == tuple(mb.min_pair_agents)
    assert ma.min_pair_time[0] == mb.min_pair_time[0]
    np.testing.assert_allclose(ma.min_pair, mb.min_pair, rtol=1e-12)


# ---------------------------------------------------------------------------
# Failure events
# ---------------------------------------------------------------------------

def _run(sc, save_interval=0.03):
    p, w = sc.params()
    x0 = initial_state(p, **sc.initial())
    sim = sc["simulation"]
    raw = integrate(p, w, x0, sim["dt"], sim["duration"], save_interval)
    return p, w, x0, sim["dt"], raw


def _last_sample_is_last_good_state(raw, p, dt, t_last):
    """After a failure the record ends at the last good state (appended when off the save
    grid), which is the run's final state."""
    rec = raw.record
    assert rec.time[-1] == pytest.approx(t_last, abs=1e-12)
    s = unpack(raw.final_state, p.offsets.shape[0], p.rbf_centres.shape[0])
    np.testing.assert_array_equal(rec.pose[-1], s.pose)
    np.testing.assert_array_equal(rec.vsp_position[-1], s.vsp_position)
    np.testing.assert_array_equal(rec.integrals[-1], s.integrals)
    assert np.all(np.isfinite(raw.final_state))


def _twin_vsp_crossing(p, x0, dt, n_max):
    """The first step k at which the twin's VSPs (RK4 of q_dot = p, p_dot = tau, eq. 43; they
    do not see the vehicles) put VSP i inside obstacle o: (k, i, o), and the smallest margin
    |q - O| - R seen at the steps around it (how far from a tie the crossing is)."""
    s = to_twin(x0, p)
    q, v = s["vsp_position"].copy(), s["vsp_velocity"].copy()
    obs = np.asarray(p.obstacles)

    def f(t, q, v):
        return v, twin.vsp_input(t, q, v, p)

    for k in range(n_max):
        t = k * dt
        k1 = f(t, q, v)
        k2 = f(t + dt / 2, q + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = f(t + dt / 2, q + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = f(t + dt, q + dt * k3[0], v + dt * k3[1])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        gap = np.linalg.norm(q[:, None] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
        if np.any(gap <= 0.0):
            i, o = np.argwhere(gap <= 0.0)[0]
            return k + 1, int(i), int(o), float(-gap[i, o]), q
    raise AssertionError("no crossing")


def test_entered_obstacle_event():
    """No repulsion (potential_gain = 0); VSP 1 starts at its slot x = 10 with the slot
    velocity 1 m/s, so it moves at exactly 1 m/s (tau = 0 up to rounding): x_1 = 10 + t. The
    second obstacle's edge is at x = 18.005, so the first step that puts the VSP inside is
    k = 801 (x = 18.01; at k = 800, x = 18.00 is 5 mm out: no tie), and the twin's VSPs say
    the same. Event: entered_obstacle, agent 1, obstacle 2 (the first is off the path), at
    t = 8.01 s; 800 steps done; the record ends at the last good state t = 8.00 s."""
    sc = small(duration=20.0, extra="[planner]\npotential_gain = 0.0",
               obstacles="[[obstacle]]\ncenter = [0.0, 50.0]\nradius = 3.0\n"
                         "[[obstacle]]\ncenter = [20.005, 0.0]\nradius = 2.0")
    p, _, x0, dt, raw = _run(sc)
    k, i, o, depth, _ = _twin_vsp_crossing(p, x0, dt, 900)
    assert (k, i, o) == (801, 0, 1) and depth > 1e-3
    f = raw.failure
    assert (f.kind, f.agent, f.axis) == ("entered_obstacle", 1, None)
    assert "entered obstacle 2 " in f.message
    assert f.time == pytest.approx(k * dt, abs=1e-12)
    assert raw.steps == k - 1
    _last_sample_is_last_good_state(raw, p, dt, (k - 1) * dt)
    q = unpack(raw.final_state, p.offsets.shape[0], p.rbf_centres.shape[0]).vsp_position
    assert q[0, 0] == pytest.approx(18.0, abs=1e-9) and q[0, 1] == pytest.approx(0.0, abs=1e-9)


def test_vsp_stalled_event():
    """Both VSPs sit in their slots moving at the slot velocity 0.001 m/s < stall_speed
    (0.02 m/s): tau = 0, so they stay below it. The stall timer adds dt = 0.01 per step:
    after 50 steps it is 0.50 (< stall_time = 0.505), after 51 it is 0.51: the event is at
    step 51, t = 0.51 s, agent 1 (the first of the two that stall together), both onsets at
    t = 0 (to rounding of the timer sum). A stall is a good state: the run ends *at* it,
    51 steps done, the record ends at t = 0.51 s; with stall_ends_run = false it goes on."""
    sc = small(duration=2.0, sim="stall_time = 0.505", vel="[0.001, 0.0]")
    p, w, _, dt, raw = _run(sc)
    assert w.stall_speed == 0.02 and w.stall_ends_run
    f = raw.failure
    assert (f.kind, f.agent, f.axis) == ("vsp_stalled", 1, None)
    assert f.time == pytest.approx(0.51, abs=1e-12)
    assert raw.steps == 51
    _last_sample_is_last_good_state(raw, p, dt, 0.51)
    np.testing.assert_allclose(raw.monitor.stall_onset, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(raw.monitor.stall_timer, [0.51, 0.51], rtol=1e-12)
    speed = np.linalg.norm(raw.record.vsp_velocity, axis=-1)
    np.testing.assert_allclose(speed, 0.001, rtol=1e-9)
    _, _, _, _, go_on = _run(small(duration=1.0, sim="stall_time = 0.505\nstall_ends_run = false",
                                   vel="[0.001, 0.0]"))
    assert go_on.failure is None and go_on.steps == 100
    np.testing.assert_allclose(go_on.monitor.stall_onset, [0.0, 0.0], atol=1e-12)


def test_diverged_event():
    """Agent 1 starts at u = 1e300 m/s: the quadratic damping overflows in the first step, which
    is re-integrated in SUBSTEPS = 16 sub-steps; the first sub-step already overflows (the
    twin's too, in agent 1 only: the vehicles do not couple), from a state on the funnel's
    centre line (e1 = 0, margin 1 > BOUNDARY_MARGIN): diverged, agent 1, t = dt/16; no step
    done; the record holds the initial state only."""
    sc = small(duration=1.0, extra="velocity = [[1e300, 0.0, 0.0], [0.0, 0.0, 0.0]]")
    p, _, x0, dt, raw = _run(sc)
    s0 = to_twin(x0, p)
    with np.errstate(all="ignore"):
        sub = twin.rk4_step(0.0, s0, dt / SUBSTEPS, p)
        e1 = twin.rhs(0.0, s0, p)[1]["tracking_error"]
    bad = [i for i in range(2) if not all(np.all(np.isfinite(v[i])) for v in sub.values())]
    assert bad == [0] and np.all(e1 == 0.0) and BOUNDARY_MARGIN < 1.0
    f = raw.failure
    assert (f.kind, f.agent, f.axis) == ("diverged", 1, None)
    assert f.time == pytest.approx(dt / SUBSTEPS, abs=1e-15)
    assert raw.steps == 0
    np.testing.assert_array_equal(raw.final_state, x0)
    assert raw.record.time.tolist() == [0.0]


def _twin_substep_event(t, s, dt, p):
    """The loop's diagnosis of a non-finite step (engine.loop docstring) with the twin:
    re-integrate from (t, s) in SUBSTEPS sub-steps; the first sub-step that leaves the funnel
    (some |e1| >= m, first agent then axis) or turns the state non-finite (then left_funnel
    at the smallest margin of the sub-step's start if that margin is below BOUNDARY_MARGIN,
    else diverged). Returns (kind, agent, axis, sub-step j (1-based), margin at its start)."""
    h = dt / SUBSTEPS
    with np.errstate(all="ignore"):
        for j in range(1, SUBSTEPS + 1):
            t0 = t + (j - 1) * h
            out = twin.rhs(t0, s, p)[1]
            margin = (out["funnel"] - np.abs(out["tracking_error"])) / out["funnel"]
            s = twin.rk4_step(t0, s, h, p)
            if not all(np.all(np.isfinite(v)) for v in s.values()):
                i, a = np.unravel_index(np.argmin(margin), margin.shape)
                kind = "left_funnel" if margin[i, a] < BOUNDARY_MARGIN else "diverged"
                return kind, int(i), int(a), j, float(margin[i, a])
            out = twin.rhs(t0 + h, s, p)[1]
            hit = np.argwhere(~(np.abs(out["tracking_error"]) < out["funnel"]))
            if hit.size:
                return "left_funnel", int(hit[0][0]), int(hit[0][1]), j, float(margin.min())
    return None


def test_left_funnel_event():
    """Agent 1 starts 3 rad off its desired heading in a funnel that shrinks at 5 1/s to
    0.01: faster than the yaw loop can follow. The twin, from the same initial state:
    43 steps inside the funnel (its state equals the engine's last good state to the run
    tolerance of test_twin_compare, 1e-10 with the floor; measured ~1e-14), the 44th step
    non-finite (the barrier atanh(e1/m) past the wall), and re-integrated in sub-steps the
    5th turns non-finite from 0.07 % of the wall (below BOUNDARY_MARGIN): left_funnel, agent
    1, axis psi, t = 0.43 + 5 dt/16 s. The engine reports the same event; 43 steps done."""
    text = "obstacle = []\n" + SMALL.format(
        duration=3.0, sim="", vel="[1.0, 0.0]",
        extra="[funnel]\namplitude = 10.0\ndecay = 5.0\nfloor = 0.01").replace(
        "pose = [[10.0, 0.0, 0.0]", "pose = [[10.0, 0.0, 3.0]")
    p, _, x0, dt, raw = _run(flotilla.parse_scenario(text, file="funnel.toml"))
    s = to_twin(x0, p)
    k = 0
    with np.errstate(all="ignore"):
        while True:
            nxt = twin.rk4_step(k * dt, s, dt, p)
            if not all(np.all(np.isfinite(v)) for v in nxt.values()):
                break
            out = twin.rhs((k + 1) * dt, nxt, p)[1]
            assert np.all(np.abs(out["tracking_error"]) < out["funnel"])  # else: a plain exit
            s, k = nxt, k + 1
            assert k < 300
    kind, i, a, j, margin = _twin_substep_event(k * dt, s, dt, p)
    assert (k, kind, i, a, j) == (43, "left_funnel", 0, 2, 5) and margin < BOUNDARY_MARGIN
    f = raw.failure
    assert (f.kind, f.agent, f.axis) == ("left_funnel", 1, "psi")
    assert f.time == pytest.approx(k * dt + j * dt / SUBSTEPS, abs=1e-12)
    assert raw.steps == k
    got = to_twin(raw.final_state, p)
    for key in State._fields:
        _close(got[key], s[key], f"left funnel last good state {key}", rtol=1e-10,
               tag="engine failure-run")
    _last_sample_is_last_good_state(raw, p, dt, k * dt)

