"""Decentralised safety-barrier filter on the commanded accelerations (beyond the paper).

The safety barrier certificates of Wang, Ames and Egerstedt (IEEE T-RO 33(3), 2017), taken
to relative degree 2 (the input is a force, i.e. an acceleration) with an exponential control
barrier function (Nguyen and Sreenath, ACC 2016). Earth frame, SI units: positions x_i (m),
velocities v_i (m/s), accelerations a_i (m/s^2); docs/safety.md is the user's account.

**Barrier.** For agents i, j (hull radii r_i, r_j, m) with Dx = x_i - x_j, Dv = v_i - v_j and
D_ij = r_i + r_j + margin::

    h = |Dx|^2 - D_ij^2  (m^2),   h' = 2 Dx.Dv,   h'' = 2 |Dv|^2 + 2 Dx.(a_i - a_j)

and the exponential CBF condition, gains k1 (1/s) and k0 (1/s^2)::

    h'' + k1 h' + k0 h >= 0,      s^2 + k1 s + k0 = (s + p_s)(s + p_l),  0 < p_s <= p_l

(real roots: k1^2 >= 4 k0; p_s, p_l = (k1 -+ sqrt(k1^2 - 4 k0)) / 2).

**Guarantee (exact double integrator, x_i'' = a_i).** Let psi = h' + p_l h. Then
psi' + p_s psi = h'' + (p_s + p_l) h' + p_s p_l h >= 0, so psi(t) >= psi(0) exp(-p_s t). If
h(0) >= 0 and h'(0) + p_l h(0) >= 0, then psi >= 0 for all t, so h' >= -p_l h and
h(t) >= h(0) exp(-p_l t) >= 0: the pair never comes closer than D_ij. The larger root is the
weakest such initial condition and cannot be weakened: with equality the solution is
h = A exp(-p_s t) + B exp(-p_l t), (p_l - p_s) A = h'(0) + p_l h(0), and A < 0 makes h
negative at large t. Using the smaller root instead (h'(0) + p_s h(0) >= 0, a stronger
assumption) gives the stronger h(t) >= h(0) exp(-p_s t). Started inside (h(0) < 0) the
condition drives h back: psi >= psi(0) exp(-p_s t) gives liminf h >= 0.

**Halves (decentralisation).** Agent i takes the half constraint::

    Dx.a_i >= b_ij,   b_ij = -( |Dv|^2 + (k1/2) h' + (k0/2) h ) / 2

and agent j the mirror (Dx, Dv -> -Dx, -Dv; h, h' are even in them, so b_ji = b_ij):
-Dx.a_j >= b_ij. Their sum is Dx.(a_i - a_j) >= 2 b_ij = -|Dv|^2 - (k1/2) h' - (k0/2) h,
which times 2 is h'' + k1 h' + k0 h >= 0: both halves imply the pair's condition. (Computed
from j's side, Dx and Dv are negated exactly in IEEE arithmetic, so both agents hold the same
b bit for bit.)

**Obstacles.** Disc O_k of radius R_k moving at the constant velocity w_k (0: static):
h = |x_i - O_k|^2 - (R_k + r_i + margin)^2, Dv = v_i - w_k, h'' = 2|Dv|^2 + 2 Dx.a_i; agent i
takes it in full: Dx.a_i >= -( |Dv|^2 + (k1/2) h' + (k0/2) h ).

**Robust margin.** If the true acceleration is a_i + e_i with |e_i| <= eps_i (the learned-
dynamics error M^-1 e_f, an unmodelled current, a saturation gap), each half gets
b_ij + eps_i |Dx| (the obstacle row b + eps_i |Dx|): then
2 Dx.(a_i + e_i - a_j - e_j) >= 2 Dx.(a_i - a_j) - 2 |Dx| (eps_i + eps_j) and the true pair
condition holds. ``robust_margin`` is eps (m/s^2), the same for every agent.

**QP, solved exactly.** Per agent: min |a - a_nom|^2 s.t. G a >= b (rows g_k). In two
unknowns the minimiser is a_nom, the projection of a_nom onto one line g_k.a = b_k, or the
intersection of two lines (KKT: a - a_nom = sum of lambda_k g_k over <= 2 independent active
rows, by Caratheodory). Every such candidate is computed, those feasible to the tolerance
``FEAS_TOL`` (1 + |a_nom| + max_k |b_k|/|g_k| + |a|) m/s^2 on every row's distance
(b_k - g_k.a)/|g_k| are kept and the cheapest is returned: a feasible candidate costs at least
the optimum and the optimum is a candidate, so this is the optimum (to the tolerance). Lines
at an angle below ``PARALLEL_TOL`` rad are taken as parallel (their intersection is over 1e9
times their offsets away). :func:`safety_filter` solves the QP on the rows a_nom violates,
adds any row the result violates and solves again: a minimiser of a subset of the rows that
satisfies all of them minimises over all of them, so this is exact too, and cheap when few
rows bind. All pairs and obstacles are included (N = 10 here: O(N^2) rows per evaluation);
:func:`neglect_distance` is the range beyond which a row is implied by an acceleration bound.

**Fallback (status 2, no feasible candidate).** The acceleration closest to a_nom among those
minimising the largest shortfall t(a) = max_k (b_k - g_k.a)/|g_k| (m/s^2). t* = min t is the LP
min t s.t. n_k.a + t >= beta_k (n_k = g_k/|g_k|, beta_k = b_k/|g_k|), whose dual is
max sum lambda_k beta_k over lambda >= 0, sum lambda_k = 1, sum lambda_k n_k = 0; its vertices
are an antiparallel pair (lambda = 1/2, 1/2) or a triple with 0 inside the triangle of
normals (barycentric lambda), so t* is the largest of those values. Then the QP with every
b_k lowered by (t* + slack)|g_k| is solved exactly. Why: it is defined and finite for finite
data, symmetric in the rows (an agent squeezed between two neighbours stops between them
instead of favouring one), and tends to the QP's solution as the conflict vanishes (t* -> 0).
Rows with g = 0 (coincident centres) cannot be helped by any acceleration: the fallback
ignores them.

**Not guaranteed.** The guarantee is for the commanded acceleration acting exactly, in
continuous time, with both agents filtering with the same gains, radii and measurements. The
AUVs' true acceleration differs by the learned-dynamics error and by thrust saturation. With
|e_i| <= eps_i and no margin, psi' + p_s psi >= -c, c = 2 |Dx| (eps_i + eps_j), gives
h(t) >= -sup c / k0 (rigorous; loose, c is taken over the whole past); at rest against the
barrier k0 h = -c, i.e. the distance sqrt(D^2 + q^2) - q, q = (eps_i + eps_j)/k0, a
penetration of up to q, more in transients (1.15 m for q = 1 m, D = 2.5 m in
tests/test_safety.py). ``robust_margin`` = eps restores h >= 0 (:func:`safety_filter_robust`).
Thrust limits can make the QP infeasible: ``accel_limit`` bounds |a| by an inscribed octagon,
so that an agent that cannot brake enough is flagged (status 2) instead of silently
saturating; status 2 voids the guarantee for that agent's pairs. Applying the filter once per
step (a zero-order hold) instead of at every RK4 stage adds an error of order dt.

Arrays: x, v, a_nom (2, N), agents contiguous; obstacles (K, 3) rows [O_x, O_y, R_k] (current
centres: the caller moves them); obstacle_velocity (K, 2); status 0 = a_out == a_nom (filter
inactive), 1 = active, 2 = infeasible (fallback).
"""

from __future__ import annotations

import numpy as np

from ..vmath import jit

#: Relative feasibility tolerance: a row holds when a misses its half-plane by at most
#: FEAS_TOL (1 + |a_nom| + max_k |b_k|/|g_k| + |a|) m/s^2.
FEAS_TOL = 1e-10
#: |sin| of the angle between two lines below which they are treated as parallel.
PARALLEL_TOL = 1e-9
#: Fallback: the shortfall t* is raised by _SLACK x the tolerance before the exact QP.
_SLACK = 1.0
STATUS_INACTIVE = 0
STATUS_ACTIVE = 1
STATUS_INFEASIBLE = 2
_COS_PI8 = 0.9238795325112867  # cos(pi/8): inscribed octagon of the acceleration bound
_OCT = 0.7071067811865476  # cos(pi/4)
_OCTAGON = ((1.0, 0.0), (_OCT, _OCT), (0.0, 1.0), (-_OCT, _OCT), (-1.0, 0.0), (-_OCT, -_OCT),
            (0.0, -1.0), (_OCT, -_OCT))


@jit
def pair_constraint(dx, dy, dvx, dvy, h_margin_sq, k0, k1, robust_margin=0.0):
    """Agent i's half (gx, gy, b) of the pair barrier: Dx.a_i >= b with (gx, gy) = Dx (m),
    b = -(|Dv|^2 + (k1/2) h' + (k0/2) h)/2 + robust_margin |Dx| (m^2/s^2), h = |Dx|^2 - D^2,
    h' = 2 Dx.Dv. ``dx, dy`` = x_i - x_j (m), ``dvx, dvy`` = v_i - v_j (m/s), ``h_margin_sq``
    = D_ij^2 (m^2), k0 (1/s^2), k1 (1/s), robust_margin (m/s^2). Agent j's half is this
    function of (-dx, -dy, -dvx, -dvy): the same b."""
    h = dx * dx + dy * dy - h_margin_sq
    h_dot = 2.0 * (dx * dvx + dy * dvy)
    b = -0.5 * ((dvx * dvx + dvy * dvy) + 0.5 * k1 * h_dot + 0.5 * k0 * h)
    return dx, dy, b + robust_margin * np.sqrt(dx * dx + dy * dy)


@jit
def obstacle_constraint(dx, dy, dvx, dvy, r_sum_sq, k0, k1, robust_margin=0.0):
    """Agent i's full obstacle barrier (gx, gy, b): Dx.a_i >= b with (gx, gy) = Dx = x_i - O_k
    (m), b = -(|Dv|^2 + (k1/2) h' + (k0/2) h) + robust_margin |Dx| (m^2/s^2),
    h = |Dx|^2 - (R_k + r_i + margin)^2, ``r_sum_sq`` = (R_k + r_i + margin)^2 (m^2),
    ``dvx, dvy`` = v_i - w_k (m/s; w_k the obstacle's constant velocity)."""
    h = dx * dx + dy * dy - r_sum_sq
    h_dot = 2.0 * (dx * dvx + dy * dvy)
    b = -((dvx * dvx + dvy * dvy) + 0.5 * k1 * h_dot + 0.5 * k0 * h)
    return dx, dy, b + robust_margin * np.sqrt(dx * dx + dy * dy)


@jit
def neglect_distance(k0, k1, speed_bound, accel_limit, d_safe, robust_margin, share):
    """Distance (m) beyond which a row is implied by |a| <= ``accel_limit`` (m/s^2) while
    |Dv| <= ``speed_bound`` (m/s): d >= q + sqrt(q^2 + D^2), q = (s k1 U + A + eps)/(s k0),
    ``share`` s = 1/2 for a pair half, 1 for an obstacle, D = ``d_safe``. Proof: b <=
    s (k1 U d - (k0/2)(d^2 - D^2)) + eps d <= -A d there, and -A d <= Dx.a for |a| <= A. Such a
    row changes neither the feasible set nor the QP's solution (the fallback may differ)."""
    q = (share * k1 * speed_bound + accel_limit + robust_margin) / (share * k0)
    return q + np.sqrt(q * q + d_safe * d_safe)


@jit
def _row(G, b, k, shift):
    """Row k as (gx, gy, b_k - shift |g_k|, |g_k|^2)."""
    gx = G[k, 0]
    gy = G[k, 1]
    gg = gx * gx + gy * gy
    bk = b[k]
    if shift != 0.0:
        bk -= shift * np.sqrt(gg)
    return gx, gy, bk, gg


@jit
def _feasible(G, b, m, shift, ax, ay, tol):
    """Whether (ax, ay) misses no half-plane g_k.a >= b_k - shift |g_k| by more than ``tol``
    (m/s^2). A row with g = 0 holds iff b_k <= 0, except in the fallback (shift > 0), which
    ignores it. NaN fails."""
    for k in range(m):
        gx, gy, bk, gg = _row(G, b, k, shift)
        r = gx * ax + gy * ay - bk
        if r >= 0.0:
            continue
        if gg == 0.0:
            if shift > 0.0:
                continue
            return False
        if not (-r <= tol * np.sqrt(gg)):
            return False
    return True


@jit
def _scale(anx, any_, G, b, m):
    """1 + |a_nom| + max_k |b_k|/|g_k| (m/s^2): the size the tolerances are relative to."""
    s = 0.0
    for k in range(m):
        gg = G[k, 0] * G[k, 0] + G[k, 1] * G[k, 1]
        if gg > 0.0:
            s = max(s, abs(b[k]) / np.sqrt(gg))
    return 1.0 + np.sqrt(anx * anx + any_ * any_) + s


@jit
def _tol(scale, ax, ay):
    return FEAS_TOL * (scale + np.sqrt(ax * ax + ay * ay))


@jit
def _candidates(anx, any_, G, b, m, shift, scale):
    """(found, ax, ay): the cheapest feasible candidate of min |a - a_nom|^2 s.t.
    g_k.a >= b_k - shift |g_k|, over the projections of a_nom onto each line it violates and
    the intersections of every two non-parallel lines (a candidate no cheaper than the best
    so far is not checked)."""
    best = np.inf
    bx = anx
    by = any_
    found = False
    for k in range(m):
        gx, gy, bk, gg = _row(G, b, k, shift)
        r = bk - (gx * anx + gy * any_)
        if not (gg > 0.0 and r > 0.0):  # KKT: an active row has lambda = r/|g|^2 > 0
            continue
        t = r / gg
        px = anx + t * gx
        py = any_ + t * gy
        cost = t * t * gg
        if cost < best and _feasible(G, b, m, shift, px, py, _tol(scale, px, py)):
            best, bx, by, found = cost, px, py, True
    for k in range(m):
        gkx, gky, bk, ggk = _row(G, b, k, shift)
        for l in range(k + 1, m):
            glx, gly, bl, ggl = _row(G, b, l, shift)
            det = gkx * gly - gky * glx
            if not (abs(det) > PARALLEL_TOL * np.sqrt(ggk * ggl)):
                continue
            px = (bk * gly - bl * gky) / det
            py = (gkx * bl - glx * bk) / det
            cost = (px - anx) * (px - anx) + (py - any_) * (py - any_)
            if cost < best and _feasible(G, b, m, shift, px, py, _tol(scale, px, py)):
                best, bx, by, found = cost, px, py, True
    return found, bx, by


@jit
def _unit(G, b, k):
    """Row k normalised: (n_x, n_y, beta_k = b_k/|g_k|, |g_k| > 0)."""
    g = np.sqrt(G[k, 0] * G[k, 0] + G[k, 1] * G[k, 1])
    if not (g > 0.0):
        return 0.0, 0.0, 0.0, False
    return G[k, 0] / g, G[k, 1] / g, b[k] / g, True


@jit
def _minimax(G, b, m):
    """t* = min_a max_k (b_k - g_k.a)/|g_k| (m/s^2) by the vertices of the dual LP: an
    antiparallel pair gives (beta_k + beta_l)/2, a triple with 0 inside the triangle of its
    normals sum lambda beta with lambda_k = (n_l x n_q)/S, ... (barycentric, S their sum).
    -inf when the dual has no vertex (the normals lie in an open half-plane: t* = -inf)."""
    t = -np.inf
    for k in range(m):
        nkx, nky, bek, okk = _unit(G, b, k)
        if not okk:
            continue
        for l in range(k + 1, m):
            nlx, nly, bel, okl = _unit(G, b, l)
            if not okl:
                continue
            ckl = nkx * nly - nky * nlx
            if abs(ckl) <= PARALLEL_TOL and nkx * nlx + nky * nly < 0.0:
                t = max(t, 0.5 * (bek + bel))
            for q in range(l + 1, m):
                nqx, nqy, beq, okq = _unit(G, b, q)
                if not okq:
                    continue
                clq = nlx * nqy - nly * nqx
                cqk = nqx * nky - nqy * nkx
                s = ckl + clq + cqk
                if not (abs(s) > PARALLEL_TOL):
                    continue
                lk = clq / s
                ll = cqk / s
                lq = ckl / s
                if lk >= 0.0 and ll >= 0.0 and lq >= 0.0:
                    t = max(t, lk * bek + ll * bel + lq * beq)
    return t


@jit
def _fallback(anx, any_, G, b, m, scale):
    """The acceleration closest to a_nom among those whose largest shortfall is t* (+ slack):
    the exact QP with every b_k lowered by (t* + slack)|g_k|; the slack grows tenfold until it
    is feasible, and a_nom is the answer once the shift reaches a_nom's own shortfall."""
    t_nom = 0.0  # a_nom's largest shortfall
    for k in range(m):
        nx, ny, beta, ok = _unit(G, b, k)
        if ok:
            t_nom = max(t_nom, beta - (nx * anx + ny * any_))
    t = max(_minimax(G, b, m), 0.0)
    slack = _SLACK * FEAS_TOL * scale
    for _ in range(16):
        shift = t + slack
        if not (shift < t_nom):
            break
        found, ax, ay = _candidates(anx, any_, G, b, m, shift, scale + shift)
        if found:
            return ax, ay
        slack *= 10.0
    return anx, any_


@jit
def _solve(anx, any_, G, b, m, scale):
    """(ax, ay, status) of the QP on rows [0, m) with the tolerance scale ``scale``."""
    if _feasible(G, b, m, 0.0, anx, any_, _tol(scale, anx, any_)):
        return anx, any_, STATUS_INACTIVE
    found, ax, ay = _candidates(anx, any_, G, b, m, 0.0, scale)
    if found:
        return ax, ay, STATUS_ACTIVE
    ax, ay = _fallback(anx, any_, G, b, m, scale)
    return ax, ay, STATUS_INFEASIBLE


@jit
def solve_qp2(a_nom_x, a_nom_y, G, b, m):
    """min |a - a_nom|^2 s.t. G[k] . a >= b[k], k < m, exactly (module docstring): returns
    (ax, ay, status), status 0 = a_nom is feasible (returned as is), 1 = constrained optimum,
    2 = infeasible (the fallback: closest to a_nom among the minimisers of the largest
    shortfall). ``G`` (>= m, 2), ``b`` (>= m,) are read only; a in m/s^2."""
    return _solve(a_nom_x, a_nom_y, G, b, m, _scale(a_nom_x, a_nom_y, G, b, m))


@jit
def _gather(G, b, start, m, ax, ay, tol):
    """Move the rows of [start, m) that (ax, ay) violates by more than ``tol`` to the front of
    that range; returns start + their number."""
    n = start
    for k in range(start, m):
        r = G[k, 0] * ax + G[k, 1] * ay - b[k]
        if r >= 0.0:
            continue
        gg = G[k, 0] * G[k, 0] + G[k, 1] * G[k, 1]
        if gg > 0.0 and -r <= tol * np.sqrt(gg):
            continue
        if k != n:
            for c in range(2):
                G[k, c], G[n, c] = G[n, c], G[k, c]
            b[k], b[n] = b[n], b[k]
        n += 1
    return n


@jit
def _solve_active(anx, any_, G, b, m):
    """The QP on all m rows by growing active sets: solve on the rows violated so far, add the
    rows the answer violates, repeat (exact: a subset's minimiser feasible for all rows is the
    minimiser over all). Rows are reordered in place; infeasible -> the fallback on all rows."""
    scale = _scale(anx, any_, G, b, m)
    na = _gather(G, b, 0, m, anx, any_, _tol(scale, anx, any_))
    if na == 0:
        return anx, any_, STATUS_INACTIVE
    while True:
        found, ax, ay = _candidates(anx, any_, G, b, na, 0.0, scale)
        if not found:
            ax, ay = _fallback(anx, any_, G, b, m, scale)
            return ax, ay, STATUS_INFEASIBLE
        grown = _gather(G, b, na, m, ax, ay, _tol(scale, ax, ay))
        if grown == na:
            return ax, ay, STATUS_ACTIVE
        na = grown


@jit
def _fill_rows(i, x, v, radius, margin, obstacles, obstacle_velocity, use_obstacles, k0, k1,
               robust_margin, accel_limit, G, b):
    """Agent i's rows into G, b: its halves of every pair, its obstacles, the octagon
    |a| <= accel_limit (when finite: -n_q.a >= -A cos(pi/8), n_q at q pi/4); returns m."""
    m = 0
    for j in range(x.shape[1]):
        if j == i:
            continue
        d = radius[i] + radius[j] + margin
        gx, gy, bk = pair_constraint(x[0, i] - x[0, j], x[1, i] - x[1, j], v[0, i] - v[0, j],
                                     v[1, i] - v[1, j], d * d, k0, k1, robust_margin)
        G[m, 0] = gx
        G[m, 1] = gy
        b[m] = bk
        m += 1
    if use_obstacles:
        for k in range(obstacles.shape[0]):
            d = obstacles[k, 2] + radius[i] + margin
            gx, gy, bk = obstacle_constraint(
                x[0, i] - obstacles[k, 0], x[1, i] - obstacles[k, 1],
                v[0, i] - obstacle_velocity[k, 0], v[1, i] - obstacle_velocity[k, 1], d * d,
                k0, k1, robust_margin)
            G[m, 0] = gx
            G[m, 1] = gy
            b[m] = bk
            m += 1
    if accel_limit < np.inf:
        for q in range(8):
            G[m, 0] = -_OCTAGON[q][0]
            G[m, 1] = -_OCTAGON[q][1]
            b[m] = -accel_limit * _COS_PI8
            m += 1
    return m


@jit
def scratch_rows(n_agents, n_obstacles, use_obstacles, accel_limit):
    """The number of rows M the scratch G (M, 2), b (M,) of :func:`safety_filter` needs."""
    return (n_agents - 1 + (n_obstacles if use_obstacles else 0)
            + (8 if accel_limit < np.inf else 0))


@jit
def safety_filter(x, v, a_nom, radius, margin, obstacles, obstacle_velocity, use_obstacles,
                  k0, k1, G, b, a_out, status):
    """Filter the nominal accelerations ``a_nom`` (2, N) (m/s^2) of agents at ``x`` (2, N)
    (m), ``v`` (2, N) (m/s) through their barriers (module docstring) into ``a_out`` (2, N)
    and ``status`` (N,) int64 (0 inactive: a_out = a_nom exactly, 1 active, 2 infeasible);
    returns the number of agents whose acceleration changed (status != 0). ``radius`` (N,)
    hull radii and ``margin`` (m); ``obstacles`` (K, 3) [O_x, O_y, R_k] (m) and
    ``obstacle_velocity`` (K, 2) (m/s), used when ``use_obstacles``; gains k0 (1/s^2), k1
    (1/s), k1^2 >= 4 k0. ``G`` (M, 2), ``b`` (M,): scratch, M >= :func:`scratch_rows`.
    Allocates nothing. :func:`safety_filter_robust` with robust_margin = 0, no bound."""
    return safety_filter_robust(x, v, a_nom, radius, margin, obstacles, obstacle_velocity,
                                use_obstacles, k0, k1, G, b, a_out, status, 0.0, np.inf)


@jit
def safety_filter_robust(x, v, a_nom, radius, margin, obstacles, obstacle_velocity,
                         use_obstacles, k0, k1, G, b, a_out, status, robust_margin,
                         accel_limit):
    """:func:`safety_filter` with the robust margin eps = ``robust_margin`` (m/s^2; every
    row's b + eps |Dx|) and the bound |a| <= ``accel_limit`` (m/s^2, inf: none) as the eight
    rows of an inscribed octagon (module docstring). (Separate, not default arguments: Numba
    dispatches omitted arguments from Python ~50x slower.)"""
    n = x.shape[1]
    need = scratch_rows(n, obstacles.shape[0], use_obstacles, accel_limit)
    if G.shape[0] < need or b.shape[0] < need:
        raise ValueError("safety_filter: scratch G, b have fewer rows than scratch_rows(...)")
    changed = 0
    for i in range(n):
        m = _fill_rows(i, x, v, radius, margin, obstacles, obstacle_velocity, use_obstacles,
                       k0, k1, robust_margin, accel_limit, G, b)
        ax, ay, st = _solve_active(a_nom[0, i], a_nom[1, i], G, b, m)
        a_out[0, i] = ax
        a_out[1, i] = ay
        status[i] = st
        if st != STATUS_INACTIVE:
            changed += 1
    return changed


__all__ = ["pair_constraint", "obstacle_constraint", "neglect_distance", "solve_qp2",
           "safety_filter", "safety_filter_robust", "scratch_rows", "FEAS_TOL", "PARALLEL_TOL",
           "STATUS_INACTIVE", "STATUS_ACTIVE", "STATUS_INFEASIBLE"]
