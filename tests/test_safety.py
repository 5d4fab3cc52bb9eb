"""The safety-barrier filter (flotilla.control.safety): the exact 2-unknown QP against
independent solvers (SciPy's SLSQP and an LP for feasibility and the fallback's shortfall),
KKT at the returned point, the halves adding up to the pair's condition, and closed-loop
crossings of double integrators (RK4, dt = 0.01 s) that collide without the filter and keep
every h >= 0 with it."""

import numpy as np
import pytest
from scipy.optimize import linprog, minimize, nnls

from flotilla.control import safety as sf

K0, K1 = 1.0, 2.0  # recommended defaults (docs/safety.md): double root p = 1/s
DT = 0.01


# ---------------------------------------------------------------- the QP, against SciPy

def _lp_shortfall(G, b):
    """t* = min_a max_k (b_k - g_k.a)/|g_k| by linprog (t bounded below by -100)."""
    g = np.linalg.norm(G, axis=1)
    n, beta = G / g[:, None], b / g
    res = linprog(c=[0.0, 0.0, 1.0], A_ub=np.column_stack([-n, -np.ones(len(b))]), b_ub=-beta,
                  bounds=[(None, None), (None, None), (-100.0, None)], method="highs")
    assert res.status == 0
    return res.fun


def _slsqp(a_nom, G, b):
    res = minimize(lambda a: 0.5 * np.sum((a - a_nom) ** 2), a_nom, jac=lambda a: a - a_nom,
                   method="SLSQP", constraints=[{"type": "ineq", "fun": lambda a: G @ a - b,
                                                 "jac": lambda a: G}],
                   options={"ftol": 1e-15, "maxiter": 500})
    return res.x


def _kkt(a, a_nom, G, b):
    """Largest violation of the KKT conditions at a: primal feasibility, stationarity with
    lambda >= 0 on the active rows (NNLS), complementary slackness."""
    g = np.linalg.norm(G, axis=1)
    slack = (G @ a - b) / g
    active = np.abs(slack) <= 1e-8 * (1.0 + np.abs(b / g).max() + np.linalg.norm(a_nom))
    lam = np.zeros(len(b))
    stat = np.linalg.norm(a - a_nom)
    if active.any():
        lam[active], stat = nnls(G[active].T, a - a_nom)
    return max(0.0, -slack.min()), stat, np.abs(lam * slack).max(), lam.min()


def _instances(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        m = int(rng.integers(1, 8))
        G = rng.normal(size=(m, 2)) * rng.uniform(0.1, 10.0, size=(m, 1))
        b = rng.normal(size=m) * rng.uniform(0.1, 10.0)
        yield rng.normal(scale=3.0, size=2), G, b


def test_qp_matches_slsqp_and_kkt():
    n_feasible = n_active = n_infeasible = 0
    for a_nom, G, b in _instances(1, 600):
        ax, ay, st = sf.solve_qp2(a_nom[0], a_nom[1], G, b, len(b))
        a = np.array([ax, ay])
        t_star = _lp_shortfall(G, b)
        if abs(t_star) < 1e-7:
            continue  # on the border of feasibility: either answer is right
        if t_star > 0.0:  # infeasible
            assert st == sf.STATUS_INFEASIBLE
            g = np.linalg.norm(G, axis=1)
            shortfall = ((b - G @ a) / g).max()
            # the fallback's shortfall is t* plus its slack, FEAS_TOL x the instance's scale
            slack = sf.FEAS_TOL * (1 + np.linalg.norm(a_nom) + np.abs(b / g).max())
            assert np.isfinite(a).all() and abs(shortfall - t_star - slack) <= 1e-12 * (1 + t_star)
            n_infeasible += 1
            continue
        n_feasible += 1
        if st == sf.STATUS_INACTIVE:
            assert (a == a_nom).all() and (G @ a_nom >= b).all()
            continue
        assert st == sf.STATUS_ACTIVE
        n_active += 1
        ref = _slsqp(a_nom, G, b)
        assert np.linalg.norm(a - ref) <= 1e-8 * (1.0 + np.linalg.norm(a))
        primal, stat, compl, lam_min = _kkt(a, a_nom, G, b)
        scale = 1.0 + np.linalg.norm(a) + np.abs(b).max()
        assert primal <= 1e-9 * scale and stat <= 1e-9 * scale and compl <= 1e-9 * scale
        assert lam_min >= 0.0
    assert n_active > 150 and n_infeasible > 50 and n_feasible > 300


def test_fallback_of_a_squeezed_agent():
    """a_x >= 1 and a_x <= -1: the fallback splits the shortfall (a_x = 0, within the slack)
    and keeps a_y; a third row with g = 0 is ignored."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    b = np.array([1.0, 1.0, 3.0])
    for m in (2, 3):
        ax, ay, st = sf.solve_qp2(0.3, 0.7, G, b, m)
        assert st == sf.STATUS_INFEASIBLE and abs(ax) < 1e-7 and ay == 0.7
    # three normals at 120 degrees, each b = 1: t* = 1 at a = 0
    n = np.array([[np.cos(q), np.sin(q)] for q in (0.0, 2.1, 4.2)])
    ax, ay, st = sf.solve_qp2(5.0, -2.0, n, np.ones(3), 3)
    assert st == sf.STATUS_INFEASIBLE and np.hypot(ax, ay) < 1e-6


# ---------------------------------------------------------------- the barrier's halves

def test_halves_add_up_to_the_pair_condition():
    rng = np.random.default_rng(2)
    for _ in range(500):
        dx, dy, dvx, dvy = rng.normal(scale=[20, 20, 5, 5])
        ai, aj = rng.normal(scale=3.0, size=(2, 2))
        d2 = rng.uniform(1.0, 30.0)
        k1 = rng.uniform(0.1, 5.0)
        k0 = rng.uniform(0.0, k1 * k1 / 4)
        gx, gy, bi = sf.pair_constraint(dx, dy, dvx, dvy, d2, k0, k1)
        hx, hy, bj = sf.pair_constraint(-dx, -dy, -dvx, -dvy, d2, k0, k1)
        assert (gx, gy, hx, hy) == (dx, dy, -dx, -dy) and bi == bj  # the mirror, bit for bit
        h = dx * dx + dy * dy - d2
        h_dot = 2 * (dx * dvx + dy * dvy)
        h_ddot = 2 * (dvx * dvx + dvy * dvy) + 2 * (dx * (ai[0] - aj[0]) + dy * (ai[1] - aj[1]))
        half_i = gx * ai[0] + gy * ai[1] - bi
        half_j = hx * aj[0] + hy * aj[1] - bj
        pair = h_ddot + k1 * h_dot + k0 * h
        assert abs(2 * (half_i + half_j) - pair) <= 1e-11 * (1 + abs(h_ddot) + abs(h) + abs(h_dot))
        # the robust margin adds eps |Dx| to each half
        _, _, br = sf.pair_constraint(dx, dy, dvx, dvy, d2, k0, k1, 0.3)
        assert abs(br - bi - 0.3 * np.hypot(dx, dy)) <= 1e-12 * (1 + abs(bi))


def test_neglect_distance_rows_are_implied_by_the_bound():
    rng = np.random.default_rng(3)
    A, U, D, eps = 4.0, 10.0, 3.0, 0.2
    for share, fn in ((0.5, sf.pair_constraint), (1.0, sf.obstacle_constraint)):
        d_star = sf.neglect_distance(K0, K1, U, A, D, eps, share)
        for _ in range(300):
            d = d_star * rng.uniform(1.0, 3.0)
            q, w = rng.uniform(0, 2 * np.pi, size=2)
            speed = U * rng.uniform(0.0, 1.0)
            _, _, bk = fn(d * np.cos(q), d * np.sin(q), speed * np.cos(w), speed * np.sin(w),
                          D * D, K0, K1, eps)
            assert bk <= -A * d


# ---------------------------------------------------------------- closed loop

def _nominal(x, v, goal, speed=5.0, gain=2.0):
    """Drive toward the goal at up to ``speed`` (m/s): a = gain (v_des - v)."""
    d = goal - x
    dist = np.linalg.norm(d, axis=0)
    v_des = d * (np.minimum(speed, 0.5 * dist) / np.maximum(dist, 1e-12))
    return gain * (v_des - v)


def _run(x0, goal, radius, margin=0.5, obstacles=None, w=None, filtered=True, t_end=16.0,
         disturbance=0.0, robust=0.0, k0=K0, k1=K1, v0=None, a_nom_fn=_nominal):
    """RK4 on x'' = a (+ a disturbance of size ``disturbance`` toward the nearest agent), the
    filter at every stage. Returns (min over steps of h / D^2 over pairs and obstacles,
    min distance - D, number of status-2 evaluations)."""
    n = x0.shape[1]
    obs0 = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, float)
    w = np.zeros((len(obs0), 2)) if w is None else np.asarray(w, float)
    M = sf.scratch_rows(n, len(obs0), True, np.inf)
    G, bs = np.zeros((M, 2)), np.zeros(M)
    a_out, status = np.zeros((2, n)), np.zeros(n, np.int64)
    dpair = radius[:, None] + radius[None, :] + margin
    dobs = obs0[:, 2][:, None] + radius[None, :] + margin
    infeasible = 0

    def acc(t, x, v):
        nonlocal infeasible
        a_nom = a_nom_fn(x, v, goal)
        obs = obs0.copy()
        obs[:, :2] += w * t
        if filtered:
            sf.safety_filter_robust(x, v, a_nom, radius, margin, obs, w, True, k0, k1, G, bs,
                                    a_out, status, robust, np.inf)
            infeasible += int((status == 2).sum())
            a = a_out.copy()
        else:
            a = a_nom
        if disturbance:
            diff = x[:, :, None] - x[:, None, :]
            dist = np.linalg.norm(diff, axis=0) + np.eye(n) * 1e9
            j = dist.argmin(axis=1)
            a = a - disturbance * diff[:, np.arange(n), j] / dist[np.arange(n), j]
        return a

    def margins(t, x):
        diff = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=0)
        iu = np.triu_indices(n, 1)
        h = [(diff[iu] ** 2 - dpair[iu] ** 2) / dpair[iu] ** 2]
        gap = [diff[iu] - dpair[iu]]
        if len(obs0):
            c = obs0[:, :2] + w * t
            do = np.linalg.norm(x[:, None, :] - c.T[:, :, None], axis=0)
            h.append(((do ** 2 - dobs ** 2) / dobs ** 2).ravel())
            gap.append((do - dobs).ravel())
        return np.concatenate(h).min(), np.concatenate(gap).min()

    x = x0.astype(float).copy()
    v = np.zeros_like(x) if v0 is None else v0.astype(float).copy()
    h_min, gap_min = margins(0.0, x)
    t = 0.0
    for _ in range(int(round(t_end / DT))):
        k1x, k1v = v, acc(t, x, v)
        k2x, k2v = v + 0.5 * DT * k1v, acc(t + 0.5 * DT, x + 0.5 * DT * k1x, v + 0.5 * DT * k1v)
        k3x, k3v = v + 0.5 * DT * k2v, acc(t + 0.5 * DT, x + 0.5 * DT * k2x, v + 0.5 * DT * k2v)
        k4x, k4v = v + DT * k3v, acc(t + DT, x + DT * k3x, v + DT * k3v)
        x = x + DT / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + DT / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += DT
        hm, gm = margins(t, x)
        h_min, gap_min = min(h_min, hm), min(gap_min, gm)
    return h_min, gap_min, infeasible


#: h / D^2 and distance - D (m) may dip this far below 0 at the RK4 steps: the barrier holds
#: in continuous time, RK4 with the filter at every stage follows it to its error (the
#: filter's output has kinks where rows become active, so not O(dt^4) there). Measured: the
#: runs below never dip below 0.
H_TOL = 1e-9

CROSSINGS = {
    # name: (start (2, N), goal (2, N), obstacles, obstacle velocity)
    "head-on, offset": (np.array([[-30.0, 30.0], [0.0, 0.0]]),
                        np.array([[30.0, -30.0], [1.0, -1.0]]), None, None),
    "head-on exact": (np.array([[-30.0, 30.0], [0.0, 0.0]]),
                      np.array([[30.0, -30.0], [0.0, 0.0]]), None, None),
    "90 degrees": (np.array([[-30.0, 0.0], [0.0, -30.0]]), np.array([[30.0, 0.0], [0.0, 30.0]]),
                   None, None),
    "4-agent swap": (np.array([[-30.0, 30.0, 0.0, 0.0], [0.0, 0.0, -30.0, 30.0]]),
                     np.array([[30.0, -30.0, 0.0, 0.0], [0.0, 0.0, 30.0, -30.0]]), None, None),
    "4-agent swap, skewed": (np.array([[-30.0, 30.0, 1.0, -1.0], [0.0, 0.0, -30.0, 30.0]]),
                             np.array([[30.0, -30.0, -1.0, 1.0], [1.0, -1.0, 30.0, -30.0]]),
                             None, None),
    "at an obstacle": (np.array([[-30.0], [0.2]]), np.array([[30.0], [0.0]]),
                       [[0.0, 0.0, 3.0]], None),
    "moving obstacle": (np.array([[-30.0], [0.0]]), np.array([[30.0], [0.0]]),
                        [[0.0, -21.0, 3.0]], [[0.0, 3.0]]),
}


@pytest.mark.parametrize("name", list(CROSSINGS))
def test_crossings_collide_without_and_stay_safe_with_the_filter(name):
    x0, goal, obs, w = CROSSINGS[name]
    radius = np.full(x0.shape[1], 1.0)
    h_free, gap_free, _ = _run(x0, goal, radius, obstacles=obs, w=w, filtered=False)
    assert gap_free < -1.0  # not vacuous: they pass through each other (or the obstacle)
    h_min, gap_min, infeasible = _run(x0, goal, radius, obstacles=obs, w=w)
    assert h_min >= -H_TOL and gap_min >= -H_TOL and infeasible == 0


def test_initial_condition_uses_the_larger_root():
    """Distinct roots p_s = 0.5, p_l = 2 (k1 = 2.5, k0 = 1); a pair at 4 m (D = 2.5) closing at
    u m/s, the nominal pushing them together hard (so the barrier holds with equality). u = 2:
    h' + p_l h >= 0 > h' + p_s h, safe. u = 3: h' + p_l h < 0, and h goes negative."""
    k0, k1 = 1.0, 2.5
    p_l = (k1 + np.sqrt(k1 * k1 - 4 * k0)) / 2
    x0 = np.array([[-2.0, 2.0], [0.0, 0.0]])

    def push(x, v, goal):
        return 20.0 * np.array([[1.0, -1.0], [0.0, 0.0]])

    for u, safe in ((2.0, True), (3.0, False)):
        v0 = np.array([[u / 2, -u / 2], [0.0, 0.0]])
        h0, h_dot0 = 16.0 - 6.25, 2 * 4.0 * -u
        assert (h_dot0 + p_l * h0 >= 0) == safe
        h_min, _, _ = _run(x0, x0, np.ones(2), t_end=5.0, k0=k0, k1=k1, v0=v0, a_nom_fn=push)
        assert (h_min >= -H_TOL) == safe


def test_robust_margin_covers_a_bounded_acceleration_error():
    """An adversarial error of 0.5 m/s^2 toward the other agent: the plain barrier is
    breached (by about 2 eps/k0 = 1 m), robust_margin = 0.5 keeps h >= 0."""
    x0, goal, _, _ = CROSSINGS["head-on exact"]
    radius = np.ones(2)
    _, gap_plain, _ = _run(x0, goal, radius, disturbance=0.5)
    assert gap_plain < -0.3
    h_min, gap_min, _ = _run(x0, goal, radius, disturbance=0.5, robust=0.5)
    assert h_min >= -H_TOL and gap_min >= -H_TOL


# ---------------------------------------------------------------- filter behaviour

def _scratch(n, k=0, limit=np.inf):
    m = sf.scratch_rows(n, k, True, limit)
    return np.zeros((m, 2)), np.zeros(m), np.zeros((2, n)), np.zeros(n, np.int64)


def test_inactive_when_far_apart():
    rng = np.random.default_rng(4)
    n = 10
    x = np.stack(np.meshgrid(np.arange(5) * 200.0, np.arange(2) * 200.0)).reshape(2, n)
    v = rng.normal(scale=1.0, size=(2, n))
    a_nom = rng.normal(scale=2.0, size=(2, n))
    obs = np.array([[100.0, 100.0, 20.0]])
    G, b, a_out, status = _scratch(n, 1)
    changed = sf.safety_filter(x, v, a_nom, np.full(n, 1.0), 0.5, obs, np.zeros((1, 2)), True,
                               K0, K1, G, b, a_out, status)
    assert changed == 0 and (status == 0).all() and np.array_equal(a_out, a_nom)


def test_infeasible_squeeze_is_flagged_and_finite():
    """The middle agent of three on a line, both neighbours rushing at it: its two halves
    conflict (a_x >= b > 0 and a_x <= -b)."""
    x = np.array([[-3.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    v = np.array([[3.0, 0.0, -3.0], [0.0, 0.0, 0.0]])
    a_nom = np.zeros((2, 3))
    G, b, a_out, status = _scratch(3)
    changed = sf.safety_filter(x, v, a_nom, np.full(3, 1.0), 0.5, np.zeros((0, 3)),
                               np.zeros((0, 2)), False, K0, K1, G, b, a_out, status)
    assert status[1] == sf.STATUS_INFEASIBLE and changed == 3 and np.isfinite(a_out).all()
    assert abs(a_out[0, 1]) < 1e-6 and a_out[1, 1] == 0.0  # symmetric: stays between them


def test_acceleration_limit_and_scratch_check():
    rng = np.random.default_rng(5)
    A = 3.0
    G, b, a_out, status = _scratch(4, 0, A)
    for _ in range(200):
        x = rng.uniform(-10, 10, size=(2, 4))
        v = rng.normal(scale=3.0, size=(2, 4))
        a_nom = rng.normal(scale=5.0, size=(2, 4))
        sf.safety_filter_robust(x, v, a_nom, np.full(4, 0.5), 0.5, np.zeros((0, 3)),
                                np.zeros((0, 2)), False, K0, K1, G, b, a_out, status, 0.0, A)
        ok = status != sf.STATUS_INFEASIBLE
        assert (np.linalg.norm(a_out, axis=0)[ok] <= A * (1 + 1e-9)).all()
    with pytest.raises(ValueError):
        sf.safety_filter_robust(x, v, a_nom, np.full(4, 0.5), 0.5, np.zeros((0, 3)),
                                np.zeros((0, 2)), False, K0, K1, G[:8], b[:8], a_out, status,
                                0.0, A)
