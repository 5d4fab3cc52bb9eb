"""The fast engine (flotilla.fast) against the clear one (closed_loop, simulate.run_chunk).

The fast engine restates the same equations with exact identities (separable RBF, VSP stages
first, the weight law's RK4 in closed form, log1p/exp-log forms, cell list); it changes the
order of floating-point operations, never a formula. So:

* per evaluation and per RK4 step, from random states that exercise every branch (the
  states of test_twin_compare: agent repulsion, obstacle repulsion with the saddle remedy in
  and out of its cone, wrapped headings, random weights; three methods), every field agrees
  to ``RTOL = 1e-12`` relative with an absolute floor of 1e-12 times the field's largest
  magnitude (the cancellation argument of test_twin_compare's docstring; measured ~1e-15);
* the cell list finds exactly the pairs within the radius, so forces agree to a few ulps
  (only the order of the sums differs) and the minimum distance exactly;
* over a run, round-off grows with the error dynamics (test_twin_compare: ~1e-13 after 200
  steps of the stiff start-up); runs are compared at ``RUN_RTOL = 1e-9`` with the same kind
  of floor, and failure events (kind, agent, axis, time) must be identical.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import flotilla
from flotilla import fast
from flotilla.closed_loop import closed_loop
from flotilla.learning.rbf import features, grid_centres
from flotilla.params import METHODS, method_params
from flotilla.simulate import (initial_state, integrate, new_monitor, rk4_step, run_chunk)
from flotilla.state import State, unpack

sys.path.insert(0, os.path.dirname(__file__))
from test_runs import SMALL, small  # noqa: E402
from test_twin_compare import SMALL_FLEET, SMALL_FLEET_PRINTED, random_state  # noqa: E402

RTOL = 1e-12
RUN_RTOL = 1e-9


def _close(a, b, what, rtol=RTOL):
    """Finite entries equal to ``rtol`` with an absolute floor of rtol times the largest
    finite magnitude; non-finite entries (inf monitors before the first step, NaN stall onsets,
    overflowed states of a diverged run) identical. Returns the largest scaled difference."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    fa, fb = np.isfinite(a), np.isfinite(b)
    np.testing.assert_array_equal(fa, fb, err_msg=what + " (finite entries)")
    np.testing.assert_array_equal(a[~fa], b[~fb], err_msg=what + " (non-finite entries)")
    a, b = a[fa], b[fb]
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale, err_msg=what)
    diff = float(np.max(np.abs(a - b)) / scale) if scale > 0 else 0.0
    key = ("per step " if rtol <= RTOL else "run ") + what.split()[-1]
    WORST[key] = max(WORST.get(key, 0.0), diff)
    return diff


#: Largest scaled difference seen per field (printed by test_zz_report with ``-s``).
WORST: dict[str, float] = {}


def _params(text):
    if text is None:
        return flotilla.load_scenario("paper").params()
    return flotilla.parse_scenario(text).params()


CASES = [("paper", None), ("small-remedy", SMALL_FLEET), ("small-printed", SMALL_FLEET_PRINTED)]


# ---------------------------------------------------------------------------
# Pieces
# ---------------------------------------------------------------------------

def test_grid_axes_detects_tensor_grids_only():
    p, _ = _params(None)
    axes = fast.grid_axes(p.rbf_centres)
    assert axes is not None and [a.size for a in axes] == [7, 7, 3]
    c = grid_centres((3, 1, 2), ((0.0, 1.0), (2.0, 3.0), (-1.0, 1.0)))
    assert [a.size for a in fast.grid_axes(c)] == [3, 1, 2]
    rng = np.random.default_rng(3)
    assert fast.grid_axes(rng.permutation(p.rbf_centres)) is None
    assert fast.grid_axes(rng.normal(size=(147, 3))) is None
    moved = p.rbf_centres.copy()
    moved[5, 2] += 1e-9
    assert fast.grid_axes(moved) is None
    assert fast.prepare(p).c[fast.SEP] == 1.0
    assert fast.prepare(p._replace(rbf_centres=moved)).c[fast.SEP] == 0.0


def _direct_axis(x, axis, width):
    with np.errstate(over="ignore"):
        return np.exp(-((x - axis) ** 2) / (2.0 * width))


def test_axis_gaussians_recurrence_equals_direct():
    """The product recurrence on a uniform axis equals one exponential per node to 1e-13
    relative where the exponent A = (x - c_k)^2 / (2J) is at most 50 (scaled by A/50 beyond:
    the direct exp(-A) carries the rounding of A too), inside, at and beyond the ends of the
    axis; far outside
    (some exponent above REC_MAX_EXPONENT), non-finite x and non-uniform axes take the direct
    path (equal bit for bit)."""
    p, _ = _params(None)
    fp = fast.prepare(p)
    assert np.all(fp.axis_rec[:, 0] > 0.0)  # the paper's three axes are uniform
    assert np.all(fast.prepare(p, recurrence=False).axis_rec == 0.0)
    assert fast.uniform_step(np.array([0.0, 1.0, 2.5])) == 0.0
    assert fast.uniform_step(np.array([0.0, 1.0])) == 0.0
    assert fast.uniform_step(np.linspace(-2.0, 8.0, 7)) > 0.0
    rng = np.random.default_rng(11)
    worst = 0.0
    cases = [(fp.axis_u, 0, (-2.0, 8.0)), (fp.axis_v, 1, (-2.5, 2.5)),
             (fp.axis_r, 2, (-2.0, 2.0)),
             (np.linspace(-3.0, 3.0, 15), None, (-3.0, 3.0))]
    for width in (p.rbf_width, 0.3, 2.7):
        for axis, row, (lo, hi) in cases:
            n = axis.size
            if row is None:
                d = fast.uniform_step(axis)
                rec = np.array([[d, np.exp(-d * d / (2 * width)), np.exp(-d * d / width)]])
                row = 0
            else:
                d = axis[1] - axis[0]
                rec = np.zeros((3, 3))
                rec[row] = (d, np.exp(-d * d / (2 * width)), np.exp(-d * d / width))
            span = hi - lo
            xs = np.concatenate([rng.uniform(lo - span, hi + span, 400), axis,
                                 axis + 0.5 * d, [lo - 30.0, hi + 30.0, 1e300, -1e300]])
            out = np.zeros((1, 1, n))
            for x in xs:
                fast.axis_gaussians(x, axis, rec, row, 1.0 / (2.0 * width), out, 0, 0)
                ref = _direct_axis(x, axis, width)
                # exp(-A) itself is only defined to ~A ulp by the rounding of its argument A:
                # 1e-13 relative up to A = 50 (values above 2e-22), proportionally beyond.
                with np.errstate(over="ignore"):
                    expo = (x - axis) ** 2 / (2.0 * width)
                big = ref > 1e-250
                rel = np.abs(out[0, 0][big] / ref[big] - 1.0)
                assert np.all(rel <= 1e-13 * np.maximum(1.0, expo[big] / 50.0)), (x, rel)
                np.testing.assert_allclose(out[0, 0][~big], ref[~big], rtol=0.0, atol=1e-250)
                core = big & (expo <= 50.0)
                if core[big].any():
                    worst = max(worst, float(np.max(rel[core[big]])))
            far = hi + np.sqrt(2.0 * width * fast.REC_MAX_EXPONENT) + span + 1.0
            for x in (far, lo - far, np.nan, np.inf):
                fast.axis_gaussians(x, axis, rec, row, 1.0 / (2.0 * width), out, 0, 0)
                direct = np.zeros((1, 1, n))
                fast.axis_gaussians(x, axis, np.zeros((3, 3)), row, 1.0 / (2.0 * width),
                                    direct, 0, 0)
                np.testing.assert_array_equal(out, direct)
    WORST["recurrence vs exp"] = worst
    assert worst < 1e-13


def _work_at(t, x, fp):
    ws = fast.new_work(fp, 0.01)
    fast.evaluate(t, x, fp, ws)
    return ws


@pytest.mark.parametrize("name,text", CASES, ids=[c[0] for c in CASES])
def test_separable_features_equal_direct(name, text):
    p, _ = _params(text)
    rng = np.random.default_rng(5)
    x = random_state(p, 3.0, rng)
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    sep = _work_at(3.0, x, fast.prepare(p))
    direct = _work_at(3.0, x, fast.prepare(p, separable=False))
    s = unpack(x, n, n_p)
    for i in range(n):
        phi = features(s.velocity[i], p.rbf_centres, p.rbf_width)
        _close(sep.phi[i, 0], phi, f"separable phi, agent {i}")
        _close(direct.phi[i, 0], phi, f"direct phi, agent {i}")
        _close(sep.out[i, 12:15], s.weights[i].T @ phi, f"W^T phi, agent {i}")
        _close(direct.out[i, 12:15], s.weights[i].T @ phi, f"W^T phi direct, agent {i}")


def _clear_derivative(t, x, p):
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    ds, out = closed_loop(t, unpack(x, n, n_p), p)
    return unpack(ds, n, n_p), out


@pytest.mark.parametrize("name,text", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_evaluation_equals_closed_loop(name, text, method):
    base, _ = _params(text)
    p = method_params(base, method)
    fp = fast.prepare(p)
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    rng = np.random.default_rng([77, METHODS.index(method), len(name)])
    for j in range(4):
        t = float(rng.uniform(0.0, 20.0))
        x = random_state(p, t, rng)
        ds, out = _clear_derivative(t, x, p)
        ws = _work_at(t, x, fp)
        where = f"{name}/{method} state {j}"
        _close(ws.tau[0], out.tau, where + " tau")
        _close(ws.psidd[0], out.psi_d_dot, where + " psi_d_dot")
        k = ws.kk[:, 0]
        for key, sl in (("pose", slice(0, 3)), ("velocity", slice(3, 6)), ("nu_e", slice(6, 9)),
                        ("nu_g", slice(9, 12)), ("nu_hat", slice(12, 15)),
                        ("integrals", slice(15, 19))):
            _close(k[:, sl], getattr(ds, key), f"{where} d/dt {key}")
        s = unpack(x, n, n_p)
        w_dot = p.lam * (ws.phi[:, 0, :, None] * ws.g[:, 0, None, :] - p.k4 * s.weights)
        _close(w_dot, ds.weights, where + " d/dt weights")
        for key, sl in (("tracking_error", slice(0, 3)), ("nu_c", slice(3, 6)),
                        ("control", slice(6, 9)), ("f", slice(9, 12)),
                        ("f_estimate", slice(12, 15)), ("prediction_error", slice(15, 18))):
            _close(ws.out[:, sl], getattr(out, key), f"{where} {key}")


def test_weight_coefficients_are_rk4_of_the_linear_law():
    """W' = A_s - L W with a different A at each stage: the closed form equals RK4."""
    rng = np.random.default_rng(1)
    h, leak = 0.37, 1.3
    w0 = rng.normal(size=(5, 3))
    a = rng.normal(size=(4, 5, 3))
    k1 = a[0] - leak * w0
    k2 = a[1] - leak * (w0 + 0.5 * h * k1)
    k3 = a[2] - leak * (w0 + 0.5 * h * k2)
    k4 = a[3] - leak * (w0 + h * k3)
    stages = [w0, w0 + 0.5 * h * k1, w0 + 0.5 * h * k2, w0 + h * k3]
    end = w0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    wc = fast.weight_coefficients(h, leak)
    b = wc[4:20].reshape(4, 4)
    for s in range(4):
        got = wc[s] * w0 + sum(b[s, r] * a[r] for r in range(s))
        # Same sums regrouped (coefficients multiplied out first): a few roundings of O(1)
        # values, ~1e-16 each; 1e-14 leaves a factor of ~50.
        np.testing.assert_allclose(got, stages[s], rtol=1e-14, atol=1e-14)
    got = wc[20] * w0 + sum(wc[21 + r] * a[r] for r in range(4))
    np.testing.assert_allclose(got, end, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("name,text", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_split_step_equals_joint_rk4(name, text, method):
    """One fast step (VSP stages first, agents whole) against the clear joint RK4 step."""
    base, _ = _params(text)
    p = method_params(base, method)
    n, n_p = p.offsets.shape[0], p.rbf_centres.shape[0]
    rng = np.random.default_rng([91, METHODS.index(method), len(name)])
    worst = 0.0
    for sep in (True, False):
        fp = fast.prepare(p, separable=sep)
        for j in range(3):
            t = float(rng.uniform(0.0, 20.0))
            x = random_state(p, t, rng)
            dt = 0.01
            want = rk4_step(t, x, dt, p)
            ws = _work_at(t, x, fp)
            got = np.empty_like(x)
            fast.advance(t, x, got, dt, t + dt, ws.wc, fp, ws)
            g, w_ = unpack(got, n, n_p), unpack(want, n, n_p)
            for key in State._fields:
                worst = max(worst, _close(getattr(g, key), getattr(w_, key),
                                          f"{name}/{method} sep={sep} state {j}: {key}"))
            # ws now holds stage 1 at the new state: the clear derivative there.
            ds, out = _clear_derivative(t + dt, want, p)
            _close(ws.out[:, 6:9], out.control, "control at the new state")
    assert worst < RTOL


# ---------------------------------------------------------------------------
# Cell list
# ---------------------------------------------------------------------------

def _cloud(n, rng):
    # Density such that each point has a few neighbours within 5 m, and a few exact
    # coincidences and pairs at exactly the radius.
    side = np.sqrt(n) * 4.0
    q = rng.uniform(-side / 2, side / 2, (n, 2)) + np.array([300.0, -40.0])
    q[1] = q[0]  # d = 0: no force
    q[3] = q[2] + np.array([5.0, 0.0])  # d = R_s exactly: force on
    return q


def test_repulsion_distance_prefilter_is_exact():
    """The squared-distance bound that skips the square root of far pairs (fast._cut2) never
    skips a pair with sqrt(d^2) <= R_s: pairs at, just inside and just beyond R_s get the
    force of the plain formula (eq. 45, d = sqrt(d^2), on iff 0 < d <= R_s), bit for bit."""
    r = 5.0
    k = 2.0
    base = np.array([3.0, -7.0])
    q = [base]
    for ang in np.linspace(0.0, 2.0 * np.pi, 13)[:-1]:
        for rad in np.nextafter(r, 0.0), r, np.nextafter(r, 10.0), r * (1 + 3e-16):
            q.append(base + rad * np.array([np.cos(ang), np.sin(ang)]))
    q = np.array(q)
    got = np.zeros_like(q)
    fast.repulsion_all_pairs(q, k, r, got)
    want = np.zeros_like(q)
    for i in range(q.shape[0]):
        for j in range(q.shape[0]):
            if i != j:
                dx, dy = q[i] - q[j]
                d = np.sqrt(dx * dx + dy * dy)
                if 0.0 < d <= r:
                    g = 0.5 * k / (d * d * d)
                    want[i] += (g * dx, g * dy)
    np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(want[0]) > 0  # some ring points are on, some off
    on = [np.sqrt(np.sum((p - base) ** 2)) <= r for p in q[1:]]
    assert any(on) and not all(on)


@pytest.mark.parametrize("n", [50, 300])
def test_cell_list_equals_all_pairs(n):
    rng = np.random.default_rng(n)
    q = _cloud(n, rng)
    r = 5.0
    cl = fast.new_cells(n)
    nx, ny, x0, y0, side = fast.build_cells(q, r, cl)
    assert nx > 1 and ny > 1 and side >= r
    # Pairs within r all lie in the same or adjacent cells.
    d = np.linalg.norm(q[:, None] - q[None], axis=-1)
    cx = np.minimum(((q[:, 0] - x0) / side).astype(int), nx - 1)
    cy = np.minimum(((q[:, 1] - y0) / side).astype(int), ny - 1)
    np.testing.assert_array_equal(cl.cell, cy * nx + cx)
    i, j = np.nonzero(np.triu(d <= r, 1))
    assert i.size > n // 2
    assert np.all(np.abs(cx[i] - cx[j]) <= 1) and np.all(np.abs(cy[i] - cy[j]) <= 1)
    assert sorted(cl.order) == list(range(n))
    # Forces.
    want = np.zeros((n, 2))
    fast.repulsion_all_pairs(q, 2.0, r, want)
    got = np.zeros((n, 2))
    examined = fast.repulsion_cells(q, 2.0, r, got, cl)
    if n == 300:
        assert examined < n * (n - 1) // 2 / 5
    # The same pair terms summed in another order (cells vs index order): a few dozen
    # neighbours per agent, roundings of ~1e-16 each; 1e-13 leaves a factor of ~10.
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())
    assert np.any(want[3] != 0.0)
    # Minimum distance: d = 0 of the coincident pair, then without it.
    assert fast.min_pair_cells(q, r, cl) == fast.min_pair_all(q) == (0.0, 0, 1)
    q2 = np.delete(q, 1, axis=0)
    cl2 = fast.new_cells(n - 1)
    d2 = np.linalg.norm(q2[:, None] - q2[None], axis=-1)
    d2[np.arange(n - 1), np.arange(n - 1)] = np.inf
    best = d2.min()
    a, b = np.unravel_index(np.argmin(d2), d2.shape)
    for radius in (best, 2 * best, r):
        assert fast.min_pair_cells(q2, radius, cl2) == fast.min_pair_all(q2) == (best, min(a, b),
                                                                               max(a, b))
    # No pair within the radius: nothing found, honestly.
    assert fast.min_pair_cells(q2, 0.5 * best, cl2)[0] == np.inf
    # Non-finite positions: all pairs (as the clear loop).
    q2[4, 0] = np.nan
    assert fast.build_cells(q2, r, cl2)[0] == 0
    got = np.zeros((n - 1, 2))
    want = np.zeros((n - 1, 2))
    fast.repulsion_cells(q2, 2.0, r, got, cl2)
    fast.repulsion_all_pairs(q2, 2.0, r, want)
    np.testing.assert_array_equal(got, want)


def test_min_pair_ties_go_to_the_first_pair():
    q = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]] * 20)
    q += np.repeat(np.arange(20) * 100.0, 4)[:, None]
    cl = fast.new_cells(q.shape[0])
    assert fast.min_pair_cells(q, 10.0, cl) == fast.min_pair_all(q) == (10.0, 0, 1)


# ---------------------------------------------------------------------------
# Runs
# ---------------------------------------------------------------------------

def _compare_runs(a, b, rtol=RUN_RTOL):
    assert a.status == b.status
    assert a.failure == b.failure
    da, db = a.dataset, b.dataset
    np.testing.assert_array_equal(da.time.values, db.time.values)
    worst = 0.0
    for name in da.data_vars:
        worst = max(worst, _close(da[name].values, db[name].values, name, rtol))
    ma, mb = a.metrics, b.metrics
    for key in ("status", "failure", "steps", "min_inter_agent_pair",
                "min_distance_to_obstacle_centre_agent", "obstacle_windows", "settling_time",
                "stalls", "warnings", "saved_samples", "min_inter_agent_time"):
        assert ma[key] == mb[key], key
    for key in ("min_distance_to_obstacle_centre", "tracking_iae", "learning_iae",
                "funnel_margin", "max_control", "rbf_grid_exit_time", "error_range"):
        if ma[key] is not None:
            _close(ma[key], mb[key], key, rtol)
    if ma["min_inter_agent_distance"] is not None:
        _close(ma["min_inter_agent_distance"], mb["min_inter_agent_distance"], "min pair", rtol)
    return worst


def test_short_paper_run_fast_equals_clear(short_paper):
    s = short_paper.with_value("simulation.save_interval", 0.05)
    worst = _compare_runs(flotilla.simulate(s, engine="fast"),
                          flotilla.simulate(s, engine="clear"))
    assert worst < RUN_RTOL


FAILURES = [
    ("entered_obstacle", lambda: small(duration=20.0, extra="[planner]\npotential_gain = 0.0",
                                       obstacles="[[obstacle]]\ncenter = [20.0, 0.0]\n"
                                                 "radius = 2.0")),
    ("vsp_stalled", lambda: small(duration=2.0, sim="stall_time = 0.5", vel="[0.001, 0.0]")),
    ("diverged", lambda: small(duration=1.0,
                               extra="velocity = [[1e300, 0.0, 0.0], [0.0, 0.0, 0.0]]")),
    ("left_funnel", lambda: flotilla.parse_scenario("obstacle = []\n" + SMALL.format(
        duration=3.0, sim="", vel="[1.0, 0.0]",
        extra="[funnel]\namplitude = 10.0\ndecay = 5.0\nfloor = 0.01").replace(
        "pose = [[10.0, 0.0, 0.0]", "pose = [[10.0, 0.0, 3.0]"), file="funnel.toml")),
]


@pytest.mark.parametrize("kind,make", FAILURES, ids=[f[0] for f in FAILURES])
def test_failure_runs_fast_equal_clear(kind, make):
    s = make().with_value("simulation.save_interval", 0.03)
    a = flotilla.simulate(s, engine="fast")
    b = flotilla.simulate(s, engine="clear")
    assert a.failure is not None and a.failure.kind == kind
    _compare_runs(a, b)


def test_cell_list_run_equals_all_pairs_run(short_paper):
    """The paper fleet with the cell list forced on (cell_min = 2): same run."""
    sc = short_paper.with_value("simulation.duration", 0.5)
    p, w = sc.params()
    x0 = initial_state(p, **sc.initial())
    runs = []
    for cell_min in (2, 1000):
        fp = fast.prepare(p, cell_min=cell_min)
        mon = new_monitor(10, 3)
        fast.initial_record_fast(x0, p, w, mon, fp)
        out = fast.run_chunk_fast(x0, 0, 50, 0.01, 5, p, w, mon, fp)
        runs.append((out, mon))
    (a, ma), (b, mb) = runs
    _close(a[0], b[0], "state", 1e-12)
    assert a[1:6] == b[1:6]
    assert ma.min_pair[0] == mb.min_pair[0]
    assert tuple(ma.min_pair_agents) == tuple(mb.min_pair_agents)


def test_initial_state_engines_agree(paper):
    """nu_e(0) = nu_c(0) computed by either engine (the fast one never compiles the clear)."""
    p, _ = paper.params()
    a = initial_state(p, **paper.initial(), engine="fast")
    b = initial_state(p, **paper.initial(), engine="clear")
    _close(a, b, "initial state")
    with pytest.raises(ValueError, match="engine"):
        initial_state(p, **paper.initial(), engine="numpy")


def test_engine_argument_is_checked(short_paper):
    p, w = short_paper.params()
    with pytest.raises(ValueError, match="engine"):
        integrate(p, w, np.zeros(1), 0.01, 0.01, 0.01, engine="quick")


def test_chunk_contract_equals_run_chunk(short_paper):
    """run_chunk_fast returns what run_chunk returns (same tuple, record fields, monitor)."""
    p, w = short_paper.params()
    x0 = initial_state(p, **short_paper.initial(), engine="clear")
    ma, mb = new_monitor(10, 3), new_monitor(10, 3)
    fa = fast.run_chunk_fast(x0, 0, 30, 0.01, 7, p, w, ma, fast.prepare(p))
    fb = run_chunk(x0, 0, 30, 0.01, 7, p, w, mb)
    assert len(fa) == len(fb) and fa[1:6] == fb[1:6]
    np.testing.assert_array_equal(fa[6], fb[6])
    assert fa[7]._fields == fb[7]._fields
    for name in fb[7]._fields:
        _close(getattr(fa[7], name), getattr(fb[7], name), name, RUN_RTOL)
    for name in ma._fields:
        _close(getattr(ma, name), getattr(mb, name), name, RUN_RTOL)


def test_zz_report():
    """Print the largest differences measured above (pytest -s); fails if none were taken."""
    assert WORST
    print("\nlargest scaled differences fast vs clear:")
    for key, value in sorted(WORST.items(), key=lambda kv: -kv[1])[:12]:
        print(f"  {key:28s} {value:.2e}")
