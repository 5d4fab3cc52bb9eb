"""The fast engine: the closed loop of :mod:`flotilla.closed_loop` and the loop of
:func:`flotilla.simulate.run_chunk`, restructured for speed with exact identities only.

:func:`run_chunk_fast` returns what :func:`~flotilla.simulate.run_chunk` returns (same state
layout, failure codes, monitors and records); ``tests/test_fast.py`` checks them against each
other. The clear modules stay the readable statement of the equations; this module restates
the same equations (each function names them) in the form that runs fast:

* **VSP first.** The planner (q, p, psi_d; eqs. 42-47) does not depend on the vehicles, so the
  four RK4 stages of every VSP are computed first (:func:`vsp_eval` per stage); then each agent
  takes its whole RK4 step (:func:`agents_pass`, eqs. 48-54 and 41) with its data in cache. This
  is the same RK4 step as the joint one: the stage values of an autonomous subsystem do not
  depend on the rest of the state.
* **Separable RBF.** When the centres are a tensor grid u-major (as
  :func:`flotilla.learning.rbf.grid_centres` builds them) with the one width J of eq. 7,
  phi_j = g_u(u) g_v(v) g_r(r) / sqrt(2 pi J) with per-axis Gaussians: 7 + 7 + 3 exponentials
  instead of 147, and phi_a . phi_b = (g_u,a . g_u,b)(g_v,a . g_v,b)(g_r,a . g_r,b)/(2 pi J).
  Other centres take the direct path (one exponential per node). On a uniform axis the
  per-axis Gaussians follow a product recurrence from the nearest node (two exponentials per
  axis; :func:`axis_gaussians`).
* **Weight law linear in W (eq. 54).** W_dot = lam (phi g^T) - lam k4 W with g = e2 + c lx chi,
  so every RK4 stage value is W_s = a_s W + sum_{r<s} b_sr lam phi_r g_r^T and the step end
  W' = alpha W + sum_r beta_r lam phi_r g_r^T (:func:`weight_coefficients`). A stage needs
  only W_s^T phi_s = a_s W^T phi_s + sum_r b_sr lam (phi_r . phi_s) g_r: no 147 x 3 matrix is
  formed per stage, and W is written once per step.
* **Cheaper exact forms.** atanh(x) = 0.5 log1p(2x/(1-x)) (no cancellation near 0) and
  sig(x)^a = sign(x) exp(a log|x|) (0 at x = 0).
* **No allocation in the step loop**: all buffers live in one :class:`Work` per chunk.
* **Loops that vectorise**: W^T phi and the W update index per-agent views of W and phi
  from 0 (an offset index into the flat state keeps Numba's negative-index fix-up in the
  loop, and the loop scalar).
* **Cell list** for the agent-agent repulsion (acts only within R_s, eq. 45) and for the
  monitored minimum inter-agent distance once the fleet has ``cell_min`` agents or more
  (:func:`repulsion_cells`, :func:`min_pair_cells`): O(N) work per evaluation instead of
  O(N^2). Smaller fleets use the all-pairs loops (same order of sums as the clear code).

What differs from the clear engine is the order of floating-point operations (and a few-ulp
difference of exp/log forms), never a formula. ``docs/engine.md`` has the profile behind these
choices and the measured differences.

Precomputed argument of the compiled functions: ``fp = prepare(p)`` (:class:`FastParams`), plain
arrays instead of the 33 fields of :class:`~flotilla.params.Params`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .simulate import (BOUNDARY_MARGIN, DIVERGED, ENTERED_OBSTACLE, LEFT_FUNNEL, OK, SUBSTEPS,
                       VSP_STALLED, new_record, truncate)

#: Compiled with NumPy's error model: a float division by zero gives inf/NaN as in the clear
#: code's array expressions (and no zero test per division), instead of raising.
jit = njit(cache=True, error_model="numpy")

# Indices of the scalars in FastParams.c.
C1, C2, KREP, RSAFE, REMEDY, SGAIN, SANGLE, FKB, FKL, FKZ = range(10)
K1, KC1, KR, K2, KC2, LKA, LKB, K3, LX, KC3, LAM, K4, COMP, WIDTH, SEP, CELLMIN = range(10, 26)
KC3L = 26  # kc3 lx^kr (eq. 53)
N_CONST = 27
#: Length of an agent's vehicle vector: pose 3, nu 3, nu_e 3, nu_g 3, nu_hat 3, integrals 4.
NV = 19
#: Per-agent outputs: e1, nu_c, mu, f, W^T phi, chi (3 each).
NO = 18
#: Fleets with at least this many agents use the cell list (below it all-pairs is cheaper).
CELL_MIN = 64


class FastParams(NamedTuple):
    """:class:`~flotilla.params.Params` as plain arrays for the fast engine (:func:`prepare`)."""

    c: np.ndarray  #: (N_CONST,) scalars, indexed by the module constants C1, ..., CELLMIN
    mass: np.ndarray  #: (3,) kg, kg, kg m^2
    damp_lin: np.ndarray  #: (3,)
    damp_quad: np.ndarray  #: (3,)
    slot_offset: np.ndarray  #: (N, 2) R2(psi_r) l_i, m
    ref_position: np.ndarray  #: (2,) q_r(0), m
    ref_velocity: np.ndarray  #: (2,) p_r, m/s
    obstacles: np.ndarray  #: (K, 3) [O_x, O_y, R_k], m
    centres: np.ndarray  #: (P, 3) RBF centres
    axis_u: np.ndarray  #: grid axes of the centres (u-major tensor grid), or length 0
    axis_v: np.ndarray
    axis_r: np.ndarray
    axis_rec: np.ndarray  #: (3, 3) per axis [d, exp(-d^2/(2J)), exp(-d^2/J)], d = 0: direct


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


def uniform_step(axis) -> float:
    """The spacing d of ``axis`` if it has at least 3 nodes c_k = c_0 + k d (d > 0, to 4 ulp
    of its largest magnitude, as ``np.linspace`` builds them), else 0."""
    axis = np.asarray(axis, dtype=np.float64)
    n = axis.shape[0]
    if n < 3 or not np.all(np.isfinite(axis)):
        return 0.0
    d = (axis[-1] - axis[0]) / (n - 1)
    tol = 4.0 * np.finfo(np.float64).eps * float(np.max(np.abs(axis)))
    ideal = axis[0] + d * np.arange(n)
    if not d > 0.0 or float(np.max(np.abs(axis - ideal))) > tol:
        return 0.0
    return float(d)


@jit
def _slot_offsets(offsets, heading):
    """R2(psi_r) l_i with the products of formation.reference.slots (eq. 42)."""
    c = np.cos(heading)
    s = np.sin(heading)
    out = np.empty((offsets.shape[0], 2))
    for i in range(offsets.shape[0]):
        out[i, 0] = c * offsets[i, 0] + (-s) * offsets[i, 1]
        out[i, 1] = s * offsets[i, 0] + c * offsets[i, 1]
    return out


def prepare(p, cell_min: int = CELL_MIN, separable: bool = True,
            recurrence: bool = True) -> FastParams:
    """The :class:`FastParams` of ``p``. ``cell_min``: fleets this large use the cell list;
    ``separable=False`` forces the direct RBF path, ``recurrence=False`` one exponential per
    node of each grid axis (:func:`axis_gaussians`; tests)."""
    c = np.zeros(N_CONST)
    for idx, value in ((C1, p.c1), (C2, p.c2), (KREP, p.k_rep), (RSAFE, p.r_safe),
                       (REMEDY, p.saddle_remedy), (SGAIN, p.saddle_gain),
                       (SANGLE, p.saddle_angle), (FKB, p.funnel_kb), (FKL, p.funnel_kl),
                       (FKZ, p.funnel_kz), (K1, p.k1), (KC1, p.kc1), (KR, p.kr), (K2, p.k2),
                       (KC2, p.kc2), (LKA, p.lev_ka), (LKB, p.lev_kb), (K3, p.k3), (LX, p.lx),
                       (KC3, p.kc3), (LAM, p.lam), (K4, p.k4), (COMP, p.composite),
                       (WIDTH, p.rbf_width), (CELLMIN, cell_min)):
        c[idx] = value
    c[KC3L] = p.kc3 * p.lx ** p.kr
    axes = grid_axes(p.rbf_centres) if separable else None
    empty = np.zeros(0)
    rec = np.zeros((3, 3))
    if axes is None:
        au = av = ar = empty
    else:
        au, av, ar = axes
        c[SEP] = 1.0
        for k, axis in enumerate(axes):
            d = uniform_step(axis) if recurrence else 0.0
            if d > 0.0:
                rec[k] = (d, np.exp(-d * d / (2.0 * p.rbf_width)), np.exp(-d * d / p.rbf_width))
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    return FastParams(c, f64(p.mass), f64(p.damp_lin), f64(p.damp_quad),
                      _slot_offsets(f64(p.offsets), float(p.ref_heading)), f64(p.ref_position),
                      f64(p.ref_velocity), f64(p.obstacles).reshape(-1, 3),
                      f64(p.rbf_centres), f64(au), f64(av), f64(ar), rec)


# ---------------------------------------------------------------------------
# Scalar forms
# ---------------------------------------------------------------------------

@jit
def atanh(x):
    """atanh(x) = 0.5 log1p(2x/(1-x)) for the transformed error z1 = atanh(e1/m) (eq. 48):
    exact form, accurate near 0; inf at 1, NaN beyond."""
    return 0.5 * np.log1p(2.0 * x / (1.0 - x))


@jit
def sig(x, a):
    """sig(x)^a = sign(x) |x|^a = sign(x) exp(a log|x|) of the finite-time terms (eqs. 49, 50,
    53); 0 at x = 0."""
    if x > 0.0:
        return np.exp(a * np.log(x))
    if x < 0.0:
        return -np.exp(a * np.log(-x))
    return x * 0.0  # 0, or NaN for NaN


@jit
def wrap_angle(x):
    """Wrap into (-pi, pi], as control.funnel.wrap_angle (the heading error of eq. 18,
    READING.md section 3)."""
    return np.pi - np.mod(np.pi - x, 2.0 * np.pi)


#: Largest exponent (x - c_k)^2 / (2J) of an axis for which the recurrence is used: every
#: Gaussian of the axis is then above exp(-600) ~ 1e-261, a normal number, so no product of
#: the recurrence underflows or overflows.
REC_MAX_EXPONENT = 600.0


@njit(cache=True, error_model="numpy", inline="always")
def axis_gaussians(x, ax, rec, row, inv_two_j, out, i, s):
    """out[i, s, k] = exp(-(x - c_k)^2 / (2J)) for the nodes c_k of one grid axis (the
    per-axis factors of eq. 7). ``rec[row]`` = [d, Q, C] (FastParams.axis_rec).

    On a uniform axis (d > 0: c_k = c_0 + k d) by recurrence from the nearest node k*: with
    t = x - c_k*, E = exp(d t / J), Q = exp(-d^2 / (2J)), C = exp(-d^2 / J),
    g_{k*+m+1} = g_{k*+m} E Q C^m and g_{k*-m-1} = g_{k*-m} Q C^m / E (exact: the exponents
    differ by -((x - c_k -+ d)^2 - (x - c_k)^2) / (2J)). Two exponentials per axis instead of
    one per node; the rounding grows with the number of factors, a few 1e-15 relative for
    the paper's 7-node axes (tests/test_fast.py). Direct when d = 0, or when some exponent
    exceeds REC_MAX_EXPONENT (or is NaN)."""
    n = ax.shape[0]
    d = rec[row, 0]
    t0 = x - ax[0]
    t1 = x - ax[n - 1]
    if d > 0.0 and max(t0 * t0, t1 * t1) * inv_two_j <= REC_MAX_EXPONENT:
        k = min(max(int(np.floor(t0 / d + 0.5)), 0), n - 1)
        tk = x - ax[k]
        gk = np.exp(-(tk * tk) * inv_two_j)
        e = np.exp((2.0 * inv_two_j) * d * tk)
        out[i, s, k] = gk
        q = rec[row, 1]
        cc = rec[row, 2]
        r = e * q
        g = gk
        for kk in range(k + 1, n):
            g *= r
            out[i, s, kk] = g
            r *= cc
        r = q / e
        g = gk
        for kk in range(k - 1, -1, -1):
            g *= r
            out[i, s, kk] = g
            r *= cc
        return
    for kk in range(n):
        dd = x - ax[kk]
        out[i, s, kk] = np.exp(-(dd * dd) * inv_two_j)


# ---------------------------------------------------------------------------
# Neighbour search: cell list (uniform grid, counting sort)
# ---------------------------------------------------------------------------

class Cells(NamedTuple):
    """Buffers of one cell list over N points (allocated once per chunk)."""

    cell: np.ndarray  #: (N,) int64 cell of each point
    order: np.ndarray  #: (N,) int64 points sorted by cell (ascending index inside a cell)
    start: np.ndarray  #: (max_cells + 1,) int64 first slot of each cell in ``order``
    fill: np.ndarray  #: (max_cells,) int64 scratch


@jit
def new_cells(n):
    max_cells = 4 * n + 16
    return Cells(np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(max_cells + 1, np.int64),
                 np.zeros(max_cells, np.int64))


@jit
def build_cells(pos, radius, cl):
    """Sort the points ``pos`` (N, 2) into square cells of side s >= radius (s doubles until
    the grid has at most 4N + 16 cells). Two points at distance <= radius are then in the
    same or adjacent cells. Returns (nx, ny); (0, 0) when that cannot be done (a non-finite
    coordinate or radius): the caller then uses all pairs."""
    n = pos.shape[0]
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for i in range(n):
        x = pos[i, 0]
        y = pos[i, 1]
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
    ncell = nx * ny
    start = cl.start
    for c in range(ncell + 1):
        start[c] = 0
    for i in range(n):
        cx = min(int((pos[i, 0] - xmin) / side), nx - 1)
        cy = min(int((pos[i, 1] - ymin) / side), ny - 1)
        c = cy * nx + cx
        cl.cell[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
        cl.fill[c] = start[c]
    for i in range(n):
        c = cl.cell[i]
        cl.order[cl.fill[c]] = i
        cl.fill[c] += 1
    return nx, ny, xmin, ymin, side


@jit
def _pair_force(q, i, j, k, r_safe, out):
    dx = q[i, 0] - q[j, 0]
    dy = q[i, 1] - q[j, 1]
    d2 = dx * dx + dy * dy
    if d2 > _cut2(r_safe):  # surely beyond R_s: no square root (see _cut2)
        return
    d = np.sqrt(d2)
    if 0.0 < d <= r_safe:
        g = 0.5 * k / (d * d * d)
        out[i, 0] += g * dx
        out[i, 1] += g * dy
        out[j, 0] -= g * dx
        out[j, 1] -= g * dy


@jit
def _cut2(r_safe):
    """A bound on the squared distance beyond which sqrt(d2) > r_safe for sure (the margin
    covers the rounding of r_safe^2 and of the square root), so the exact test
    0 < sqrt(d2) <= r_safe is needed only below it; NaN fails the bound and takes the test."""
    return r_safe * r_safe * (1.0 + 1e-12)


@jit
def repulsion_all_pairs(q, k, r_safe, out):
    """s_i of eq. 45 into ``out`` (N, 2), all pairs, the sums in the order of
    formation.potential.agent_repulsion."""
    n = q.shape[0]
    cut2 = _cut2(r_safe)
    for i in range(n):
        sx = 0.0
        sy = 0.0
        for j in range(n):
            if j == i:
                continue
            dx = q[i, 0] - q[j, 0]
            dy = q[i, 1] - q[j, 1]
            d2 = dx * dx + dy * dy
            if d2 > cut2:
                continue
            d = np.sqrt(d2)
            if 0.0 < d <= r_safe:
                g = 0.5 * k / (d * d * d)
                sx += g * dx
                sy += g * dy
        out[i, 0] = sx
        out[i, 1] = sy


@jit
def repulsion_cells(q, k, r_safe, out, cl):
    """s_i of eq. 45 into ``out`` (N, 2) through the cell list: each pair within R_s once,
    both agents updated (the pair terms are exact negatives). Falls back to all pairs when
    the cell list cannot be built. Returns the number of pairs examined."""
    nx, ny, _, _, _ = build_cells(q, r_safe, cl)
    if nx == 0:
        repulsion_all_pairs(q, k, r_safe, out)
        n = q.shape[0]
        return n * (n - 1) // 2
    n = q.shape[0]
    for i in range(n):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
    start = cl.start
    order = cl.order
    examined = 0
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            for a in range(start[c], start[c + 1]):
                i = order[a]
                for b in range(a + 1, start[c + 1]):
                    _pair_force(q, i, order[b], k, r_safe, out)
                    examined += 1
                for nb in range(4):  # half stencil: E, NW, N, NE
                    ox = 1 if nb == 0 else nb - 2
                    oy = 0 if nb == 0 else 1
                    ex = cx + ox
                    ey = cy + oy
                    if ex < 0 or ex >= nx or ey >= ny:
                        continue
                    c2 = ey * nx + ex
                    for b in range(start[c2], start[c2 + 1]):
                        _pair_force(q, i, order[b], k, r_safe, out)
                        examined += 1
    return examined


@jit
def _better(d, i, j, bd, bi, bj):
    """Is pair (i, j), i < j, at distance d before (bi, bj) at bd: smaller, or equal and
    lexicographically first (the pair the clear all-pairs loop would keep)?"""
    if d < bd:
        return True
    return d == bd and (i < bi or (i == bi and j < bj))


@jit
def min_pair_all(pos):
    """(d, i, j) of the closest pair (i < j), ties to the lexicographically first pair."""
    n = pos.shape[0]
    bd = np.inf
    bi = 0
    bj = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < bd:
                bd, bi, bj = d, i, j
    return bd, bi, bj


@jit
def min_pair_cells(pos, radius, cl):
    """(d, i, j) of the closest pair among the pairs within ``radius`` (exactly those are
    found), or (inf, 0, 0) if none is. Any pair farther than ``radius`` is farther than the
    result, so the result is the global minimum whenever it is <= radius. Falls back to all
    pairs when the cell list cannot be built."""
    nx, ny, _, _, _ = build_cells(pos, radius, cl)
    if nx == 0:
        return min_pair_all(pos)
    start = cl.start
    order = cl.order
    bd = np.inf
    bi = 0
    bj = 0
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            for a in range(start[c], start[c + 1]):
                i0 = order[a]
                for nb in range(5):  # own cell (later points), E, NW, N, NE
                    if nb == 0:
                        c2 = c
                        b0 = a + 1
                    else:
                        ex = cx + (1 if nb == 1 else nb - 3)
                        ey = cy + (0 if nb == 1 else 1)
                        if ex < 0 or ex >= nx or ey >= ny:
                            continue
                        c2 = ey * nx + ex
                        b0 = start[c2]
                    for b in range(b0, start[c2 + 1]):
                        j0 = order[b]
                        dx = pos[i0, 0] - pos[j0, 0]
                        dy = pos[i0, 1] - pos[j0, 1]
                        d = np.sqrt(dx * dx + dy * dy)
                        if d <= radius:
                            i = min(i0, j0)
                            j = max(i0, j0)
                            if _better(d, i, j, bd, bi, bj):
                                bd, bi, bj = d, i, j
    return bd, bi, bj


# ---------------------------------------------------------------------------
# Work buffers and layout of the flat state (flotilla.state)
# ---------------------------------------------------------------------------

class Work(NamedTuple):
    """Buffers of one chunk (stage index first where there are four RK4 stages)."""

    qs: np.ndarray  #: (4, N, 2) VSP position at each stage
    ps: np.ndarray  #: (4, N, 2) VSP velocity
    psis: np.ndarray  #: (4, N) psi_d
    tau: np.ndarray  #: (4, N, 2) tau (eq. 44)
    psidd: np.ndarray  #: (4, N) psi_d_dot
    rep: np.ndarray  #: (N, 2) agent repulsion
    pos: np.ndarray  #: (N, 2) AUV positions (monitor)
    kk: np.ndarray  #: (N, 4, NV) vehicle-vector derivative at each stage
    phi: np.ndarray  #: (N, 4, P) features at each stage
    g: np.ndarray  #: (N, 4, 3) e2 + c lx chi at each stage
    fu: np.ndarray  #: (N, 4, nu) per-axis Gaussians (separable path)
    fv: np.ndarray
    fr: np.ndarray
    y: np.ndarray  #: (NV,) scratch
    ys: np.ndarray  #: (NV,) scratch
    out: np.ndarray  #: (N, NO) outputs of the last stage-1 evaluation
    cells: Cells
    wc: np.ndarray  #: (25,) weight_coefficients(dt)
    wc_sub: np.ndarray  #: (25,) weight_coefficients(dt / SUBSTEPS)


@jit
def weight_coefficients(h, leak):
    """RK4 of W_dot = A(t) - L W (eq. 54, L = lam k4, A = lam phi g^T) in closed form:
    stage values W_s = a_s W + sum_{r<s} b_sr A_r and the step end W' = alpha W +
    sum_r beta_r A_r. Returns [a (4), b (4 x 4 row-major), alpha, beta (4)]."""
    # Element-wise code only: array literals and slice assignments pull in the compiled
    # formatting of shape-mismatch errors, several seconds of cold compile.
    f = (0.0, 0.5 * h, 0.5 * h, h)
    wts = (1.0, 2.0, 2.0, 1.0)
    out = np.zeros(25)
    a = out[0:4]
    b = out[4:20].reshape((4, 4))
    a[0] = 1.0
    for s in range(1, 4):
        a[s] = 1.0 - f[s] * leak * a[s - 1]
        for r in range(s - 1):
            b[s, r] = -f[s] * leak * b[s - 1, r]
        b[s, s - 1] = f[s]
    acc = 0.0
    for s in range(4):
        acc += wts[s] * a[s]
    out[20] = 1.0 - (h / 6.0) * leak * acc
    for r in range(4):
        acc = 0.0
        for s in range(r + 1, 4):
            acc += wts[s] * b[s, r]
        out[21 + r] = (h / 6.0) * (wts[r] - leak * acc)
    return out


@jit
def new_work(fp, dt):
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    lk = fp.c[LAM] * fp.c[K4]
    return Work(np.zeros((4, n, 2)), np.zeros((4, n, 2)), np.zeros((4, n)), np.zeros((4, n, 2)),
                np.zeros((4, n)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 4, NV)),
                np.zeros((n, 4, n_p)), np.zeros((n, 4, 3)),
                np.zeros((n, 4, max(1, fp.axis_u.shape[0]))),
                np.zeros((n, 4, max(1, fp.axis_v.shape[0]))),
                np.zeros((n, 4, max(1, fp.axis_r.shape[0]))), np.zeros(NV), np.zeros(NV),
                np.zeros((n, NO)), new_cells(n), weight_coefficients(dt, lk),
                weight_coefficients(dt / SUBSTEPS, lk))


@jit
def _load(x, i, n, n_p, y):
    """Agent i's vehicle vector (pose, nu, nu_e, nu_g, nu_hat, integrals) from the flat x."""
    for j in range(3):
        y[j] = x[3 * i + j]
        y[3 + j] = x[3 * n + 3 * i + j]
        y[6 + j] = x[11 * n + 3 * i + j]
        y[9 + j] = x[14 * n + 3 * i + j]
        y[12 + j] = x[17 * n + 3 * i + j]
    a = 20 * n + 3 * n_p * n + 4 * i
    for j in range(4):
        y[15 + j] = x[a + j]


@jit
def _store_agent(x, i, n, n_p, y):
    for j in range(3):
        x[3 * i + j] = y[j]
        x[3 * n + 3 * i + j] = y[3 + j]
        x[11 * n + 3 * i + j] = y[6 + j]
        x[14 * n + 3 * i + j] = y[9 + j]
        x[17 * n + 3 * i + j] = y[12 + j]
    a = 20 * n + 3 * n_p * n + 4 * i
    for j in range(4):
        x[a + j] = y[15 + j]


@jit
def funnel(t, kb, kl, kz):
    """(m, m_dot) of eq. 48 (as control.funnel.funnel)."""
    decay = kb * np.exp(-kl * t)
    return decay + kz, -kl * decay


# ---------------------------------------------------------------------------
# Planner: eqs. 42-47 for every VSP at one stage
# ---------------------------------------------------------------------------

@jit
def _saddle(qx, qy, qsx, qsy, psx, psy, ax, ay, nx, ny, cx, cy, radius, cos_on):
    """(w, t_x, t_y) of the saddle remedy (formation.potential.saddle_tangent): a departure
    from the printed eqs. 45-47, ../shared/paper/READING.md section 2."""
    a_norm = np.sqrt(ax ** 2 + ay ** 2)
    if a_norm == 0.0:
        return 0.0, 0.0, 0.0
    cos_t = -(ax * nx + ay * ny) / a_norm
    w = min(max((cos_t - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    p_norm = np.sqrt(psx ** 2 + psy ** 2)
    if p_norm > 1e-12:
        ux = psx / p_norm
        uy = psy / p_norm
    else:
        ux = ax / a_norm
        uy = ay / a_norm
    cos_f = -(ux * nx + uy * ny)
    w *= min(max((cos_f - cos_on) / (1.0 - cos_on), 0.0), 1.0)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    tol = 1e-9 * radius
    side = _side(ux, uy, qsx - cx, qsy - cy, tol)
    if side == 0.0:
        side = _side(ux, uy, qx - cx, qy - cy, tol)
    if side == 0.0:
        side = 1.0
    px = side * -uy
    py = side * ux
    along = px * nx + py * ny
    tx = px - along * nx
    ty = py - along * ny
    t_norm = np.sqrt(tx ** 2 + ty ** 2)
    if t_norm < 1e-12:
        return w, -side * ny, side * nx
    return w, tx / t_norm, ty / t_norm


@jit
def _side(ux, uy, wx, wy, tol):
    c = ux * wy - uy * wx
    if c > tol:
        return 1.0
    if c < -tol:
        return -1.0
    return 0.0


@jit
def vsp_eval(t, q, pv, tau, psidd, fp, rep, cl):
    """tau_i (eq. 44 with eqs. 45-47 and the saddle remedy) and psi_d_dot of every VSP at
    time t, written into ``tau`` (N, 2) and ``psidd`` (N,)."""
    c = fp.c
    n = q.shape[0]
    c1 = c[C1]
    c2 = c[C2]
    k = c[KREP]
    rs = c[RSAFE]
    remedy = c[REMEDY] == 1.0
    gain = c[SGAIN]
    cos_on = np.cos(c[SANGLE])
    if n >= c[CELLMIN]:
        repulsion_cells(q, k, rs, rep, cl)
    else:
        repulsion_all_pairs(q, k, rs, rep)
    qrx = fp.ref_position[0] + fp.ref_velocity[0] * t
    qry = fp.ref_position[1] + fp.ref_velocity[1] * t
    prx = fp.ref_velocity[0]
    pry = fp.ref_velocity[1]
    obs = fp.obstacles
    so = fp.slot_offset
    for i in range(n):
        qx = q[i, 0]
        qy = q[i, 1]
        qsx = qrx + so[i, 0]
        qsy = qry + so[i, 1]
        ax = c1 * (qsx - qx) + c2 * (prx - pv[i, 0])
        ay = c1 * (qsy - qy) + c2 * (pry - pv[i, 1])
        ox = 0.0
        oy = 0.0
        for kk in range(obs.shape[0]):
            relx = qx - obs[kk, 0]
            rely = qy - obs[kk, 1]
            rho = np.sqrt(relx ** 2 + rely ** 2)
            d = rho - obs[kk, 2]
            if not (0.0 < d <= rs):
                continue
            nx = relx / rho
            ny = rely / rho
            mag = 0.5 * k / (d * d)
            ox += mag * nx
            oy += mag * ny
            if remedy:
                w, tx, ty = _saddle(qx, qy, qsx, qsy, prx, pry, ax, ay, nx, ny, obs[kk, 0],
                                    obs[kk, 1], obs[kk, 2], cos_on)
                if w > 0.0:
                    ox += gain * w * mag * tx
                    oy += gain * w * mag * ty
        tx_ = ax + rep[i, 0] + ox
        ty_ = ay + rep[i, 1] + oy
        tau[i, 0] = tx_
        tau[i, 1] = ty_
        px = pv[i, 0]
        py = pv[i, 1]
        psidd[i] = (px * ty_ - py * tx_) / (px ** 2 + py ** 2)


# ---------------------------------------------------------------------------
# Evaluation at a state, one RK4 step (controller, learning and vehicle: eqs. 48-54 and 41
# in agents_pass), checks
# ---------------------------------------------------------------------------

@jit
def evaluate(t, x, fp, ws):
    """Stage 1 of a step from (t, x): VSP tau and psi_d_dot into ws.tau[0], ws.psidd[0];
    every agent's derivative, features and outputs into ws.kk[:, 0], ws.phi[:, 0], ws.out."""
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    q = x[6 * n:8 * n].reshape((n, 2))
    pv = x[8 * n:10 * n].reshape((n, 2))
    for i in range(n):
        ws.qs[0, i, 0] = q[i, 0]
        ws.qs[0, i, 1] = q[i, 1]
        ws.ps[0, i, 0] = pv[i, 0]
        ws.ps[0, i, 1] = pv[i, 1]
        ws.psis[0, i] = x[10 * n + i]
    vsp_eval(t, ws.qs[0], ws.ps[0], ws.tau[0], ws.psidd[0], fp, ws.rep, ws.cells)
    m, m_dot = funnel(t, fp.c[FKB], fp.c[FKL], fp.c[FKZ])
    agents_pass(x, x, 0.0, t, ws.wc, fp, ws, (t, t, t, t), (0.0, 0.0, 0.0, 0.0), m, m_dot, m,
                m_dot, m, m_dot)


@jit
def advance(t, x, x_new, h, t_new, wc, fp, ws):
    """One RK4 step of length h from (t, x), given its first stage in ws (:func:`evaluate`),
    into x_new; then the first stage of the next step at (t_new, x_new) into ws."""
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    c = fp.c
    frac = (0.0, 0.5 * h, 0.5 * h, h)
    times = (t, t + 0.5 * h, t + 0.5 * h, t + h)
    # VSP stages 2-4 (the planner does not see the vehicles).
    for s in range(1, 4):
        f = frac[s]
        for i in range(n):
            for j in range(2):
                ws.qs[s, i, j] = ws.qs[0, i, j] + f * ws.ps[s - 1, i, j]
                ws.ps[s, i, j] = ws.ps[0, i, j] + f * ws.tau[s - 1, i, j]
            ws.psis[s, i] = ws.psis[0, i] + f * ws.psidd[s - 1, i]
        vsp_eval(times[s], ws.qs[s], ws.ps[s], ws.tau[s], ws.psidd[s], fp, ws.rep, ws.cells)
    h6 = h / 6.0
    for i in range(n):
        for j in range(2):
            qn = ws.qs[0, i, j] + h6 * (ws.ps[0, i, j] + 2.0 * ws.ps[1, i, j]
                                       + 2.0 * ws.ps[2, i, j] + ws.ps[3, i, j])
            pn = ws.ps[0, i, j] + h6 * (ws.tau[0, i, j] + 2.0 * ws.tau[1, i, j]
                                       + 2.0 * ws.tau[2, i, j] + ws.tau[3, i, j])
            x_new[6 * n + 2 * i + j] = qn
            x_new[8 * n + 2 * i + j] = pn
            ws.qs[0, i, j] = qn
            ws.ps[0, i, j] = pn
        psn = ws.psis[0, i] + h6 * (ws.psidd[0, i] + 2.0 * ws.psidd[1, i]
                                    + 2.0 * ws.psidd[2, i] + ws.psidd[3, i])
        x_new[10 * n + i] = psn
        ws.psis[0, i] = psn
    # Stage 1 of the next step for the VSPs (needs every new VSP position); the agents'
    # stages 2-4 below read only indices 1-3.
    vsp_eval(t_new, ws.qs[0], ws.ps[0], ws.tau[0], ws.psidd[0], fp, ws.rep, ws.cells)
    m_half, md_half = funnel(t + 0.5 * h, c[FKB], c[FKL], c[FKZ])
    m_full, md_full = funnel(t + h, c[FKB], c[FKL], c[FKZ])
    m_new, md_new = funnel(t_new, c[FKB], c[FKL], c[FKZ])
    agents_pass(x, x_new, h, t_new, wc, fp, ws, times, frac, m_half, md_half, m_full, md_full,
                m_new, md_new)


@jit
def agents_pass(x, x_new, h, t_new, wc, fp, ws, times, frac, m_half, md_half, m_full, md_full,
                m_new, md_new):
    """Per agent: if h > 0, its whole RK4 step given the VSP stages in ws, then its first
    stage of the next step at (t_new, x_new); else only the first stage at (t_new, x).

    One stage of agent i (stage s, at time ts with funnel m, md): the derivative of its
    vehicle vector ys (eqs. 48-53 and 41) into kk[i, s], its features (eq. 7) into
    phi[i, s], g_s = e2 + c lx chi (eq. 54) into g[i, s], the outputs [e1, nu_c, mu, f,
    W_s^T phi, chi] into out[i]. W = x[w0:w0 + 3P] (P, 3) is the weight matrix at the start
    of the step (of x_new for the first stage of the next step); W_s^T phi_s is formed from it
    and the earlier stages (module docstring, :func:`weight_coefficients`).

    The stage is written out here rather than called: every array a compiled function takes
    as a parameter, or a view it makes, costs two atomic reference-count updates per call,
    and the profile (docs/engine.md) showed those to cost more than the exponentials."""
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    y = ws.y
    ys = ws.ys
    qs, ps, psis, psidd = ws.qs, ws.ps, ws.psis, ws.psidd
    phi, g, fu, fv, fr, kk, out = ws.phi, ws.g, ws.fu, ws.fv, ws.fr, ws.kk, ws.out
    c, mass, dl, dq, cen = fp.c, fp.mass, fp.damp_lin, fp.damp_quad, fp.centres
    au, av, ar, arec = fp.axis_u, fp.axis_v, fp.axis_r, fp.axis_rec
    inv_two_j = 1.0 / (2.0 * c[WIDTH])
    norm = 1.0 / np.sqrt(2.0 * np.pi * c[WIDTH])  # phi = g_u g_v g_r norm (eq. 7)
    inv_2pij = 1.0 / (2.0 * np.pi * c[WIDTH])  # phi_a . phi_b = (products of axes) inv_2pij
    im0 = 1.0 / mass[0]
    im1 = 1.0 / mass[1]
    im2 = 1.0 / mass[2]
    h6 = h / 6.0
    alpha = wc[20]
    lam = c[LAM]
    b0 = wc[21] * lam
    b1 = wc[22] * lam
    b2 = wc[23] * lam
    b3 = wc[24] * lam
    step = h > 0.0  # (a flag argument would compile twice: literal True and False)
    first = 1 if step else 4
    for i in range(n):
        _load(x, i, n, n_p, y)
        w0 = 20 * n + 3 * n_p * i
        # The agent's W (P, 3) row-major in x and x_new, and its features, as views: one
        # reference count per agent, and loops over them index from 0 (see W^T phi below).
        wx = x[w0:w0 + 3 * n_p]
        wn = x_new[w0:w0 + 3 * n_p]
        phi_i = phi[i]
        for it in range(first, 5):
            if it < 4:
                s = it
                f = frac[s]
                for j in range(NV):
                    ys[j] = y[j] + f * kk[i, s - 1, j]
                ts = times[s]
                m = m_full if s == 3 else m_half
                md = md_full if s == 3 else md_half
                use_new = False
            else:
                s = 0
                ts = t_new
                m = m_new
                md = md_new
                use_new = step
                if step:
                    for j in range(NV):
                        ys[j] = y[j] + h6 * (kk[i, 0, j] + 2.0 * kk[i, 1, j]
                                             + 2.0 * kk[i, 2, j] + kk[i, 3, j])
                    _store_agent(x_new, i, n, n_p, ys)
                    g00, g01, g02 = b0 * g[i, 0, 0], b0 * g[i, 0, 1], b0 * g[i, 0, 2]
                    g10, g11, g12 = b1 * g[i, 1, 0], b1 * g[i, 1, 1], b1 * g[i, 1, 2]
                    g20, g21, g22 = b2 * g[i, 2, 0], b2 * g[i, 2, 1], b2 * g[i, 2, 2]
                    g30, g31, g32 = b3 * g[i, 3, 0], b3 * g[i, 3, 1], b3 * g[i, 3, 2]
                    for j in range(n_p):
                        p0, p1, p2, p3 = phi_i[0, j], phi_i[1, j], phi_i[2, j], phi_i[3, j]
                        a = 3 * j
                        wn[a] = alpha * wx[a] + p0 * g00 + p1 * g10 + p2 * g20 + p3 * g30
                        wn[a + 1] = alpha * wx[a + 1] + p0 * g01 + p1 * g11 + p2 * g21 + p3 * g31
                        wn[a + 2] = alpha * wx[a + 2] + p0 * g02 + p1 * g12 + p2 * g22 + p3 * g32
                else:
                    for j in range(NV):
                        ys[j] = y[j]
            qx = qs[s, i, 0]
            qy = qs[s, i, 1]
            psid = psis[s, i]
            pvx = ps[s, i, 0]
            pvy = ps[s, i, 1]
            psid_dot = psidd[s, i]
            kr = c[KR]
            k1 = c[K1]
            kc1 = c[KC1]
            k2 = c[K2]
            kc2 = c[KC2]
            ka = c[LKA]
            kb = c[LKB]
            lx = c[LX]
            psi = ys[2]
            cp = np.cos(psi)
            sp = np.sin(psi)
            # e1 (eq. 18), z1 (eq. 48), h (eq. 22), nu_c (eq. 49) in the earth frame, then R^T.
            # Divisions only where needed: 1/m once, hi = 1/h = (m^2 - e^2)/m.
            inv_m = 1.0 / m
            mdm = md * inv_m
            e0 = ys[0] - qx
            e1 = ys[1] - qy
            e2 = wrap_angle(ys[2] - psid)
            z0 = atanh(e0 * inv_m)
            z1 = atanh(e1 * inv_m)
            z2 = atanh(e2 * inv_m)
            hi0 = (m * m - e0 * e0) * inv_m
            hi1 = (m * m - e1 * e1) * inv_m
            hi2 = (m * m - e2 * e2) * inv_m
            E0 = pvx + mdm * e0 + (-k1 * z0 - kc1 * sig(z0, kr)) * hi0
            E1 = pvy + mdm * e1 + (-k1 * z1 - kc1 * sig(z1, kr)) * hi1
            E2 = psid_dot + mdm * e2 + (-k1 * z2 - kc1 * sig(z2, kr)) * hi2
            nc0 = cp * E0 + sp * E1
            nc1 = -sp * E0 + cp * E1
            nc2 = E2
            u = ys[3]
            v = ys[4]
            r = ys[5]
            # Levant differentiator (eq. 51).
            d0 = ys[6] - nc0
            d1 = ys[7] - nc1
            d2 = ys[8] - nc2
            nf0 = -ka * np.sqrt(abs(d0)) * np.tanh(d0) + ys[9]
            nf1 = -ka * np.sqrt(abs(d1)) * np.tanh(d1) + ys[10]
            nf2 = -ka * np.sqrt(abs(d2)) * np.tanh(d2) + ys[11]
            # Features (eq. 7).
            n_p = phi.shape[2]
            width = c[WIDTH]
            sep = c[SEP] == 1.0
            if sep:
                axis_gaussians(u, au, arec, 0, inv_two_j, fu, i, s)
                axis_gaussians(v, av, arec, 1, inv_two_j, fv, i, s)
                axis_gaussians(r, ar, arec, 2, inv_two_j, fr, i, s)
                j = 0
                for a in range(au.shape[0]):
                    gu = fu[i, s, a] * norm
                    for b in range(av.shape[0]):
                        guv = gu * fv[i, s, b]
                        for e in range(ar.shape[0]):
                            phi[i, s, j] = guv * fr[i, s, e]
                            j += 1
            else:
                den = np.sqrt(2.0 * np.pi * width)
                for j in range(n_p):
                    du = u - cen[j, 0]
                    dv = v - cen[j, 1]
                    dr = r - cen[j, 2]
                    phi[i, s, j] = np.exp(-(du ** 2 + dv ** 2 + dr ** 2) / (2.0 * width)) / den
            # W_s^T phi_s (module docstring): four interleaved partial sums per column (the
            # order of the sum differs from linalg.tmatvec by round-off only; it breaks the
            # chain of adds). Through the agent's views wr and ph (indices from 0: no
            # negative-index fix-up per access, so the loop vectorises; docs/engine.md).
            wr = wn if use_new else wx
            ph = phi_i[s]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            b0_ = 0.0
            b1_ = 0.0
            b2_ = 0.0
            c0_ = 0.0
            c1_ = 0.0
            c2_ = 0.0
            d0_ = 0.0
            d1_ = 0.0
            d2_ = 0.0
            j = 0
            while j + 4 <= n_p:
                wq = 3 * j
                pa = ph[j]
                pb = ph[j + 1]
                pc = ph[j + 2]
                pd = ph[j + 3]
                a0 += wr[wq] * pa
                a1 += wr[wq + 1] * pa
                a2 += wr[wq + 2] * pa
                b0_ += wr[wq + 3] * pb
                b1_ += wr[wq + 4] * pb
                b2_ += wr[wq + 5] * pb
                c0_ += wr[wq + 6] * pc
                c1_ += wr[wq + 7] * pc
                c2_ += wr[wq + 8] * pc
                d0_ += wr[wq + 9] * pd
                d1_ += wr[wq + 10] * pd
                d2_ += wr[wq + 11] * pd
                j += 4
            while j < n_p:
                wq = 3 * j
                pa = ph[j]
                a0 += wr[wq] * pa
                a1 += wr[wq + 1] * pa
                a2 += wr[wq + 2] * pa
                j += 1
            f0 = (a0 + b0_) + (c0_ + d0_)
            f1 = (a1 + b1_) + (c1_ + d1_)
            f2 = (a2 + b2_) + (c2_ + d2_)
            if s > 0:
                a_s = wc[s]
                f0 *= a_s
                f1 *= a_s
                f2 *= a_s
                lam = c[LAM]
                for rr in range(s):
                    if sep:
                        du = 0.0
                        for a in range(au.shape[0]):
                            du += fu[i, rr, a] * fu[i, s, a]
                        dv = 0.0
                        for a in range(av.shape[0]):
                            dv += fv[i, rr, a] * fv[i, s, a]
                        dw = 0.0
                        for a in range(ar.shape[0]):
                            dw += fr[i, rr, a] * fr[i, s, a]
                        dot = du * dv * dw * inv_2pij
                    else:
                        dot = 0.0
                        for j in range(n_p):
                            dot += phi[i, rr, j] * phi[i, s, j]
                    coef = wc[4 + 4 * s + rr] * lam * dot
                    f0 += coef * g[i, rr, 0]
                    f1 += coef * g[i, rr, 1]
                    f2 += coef * g[i, rr, 2]
            # Control law (eq. 50).
            ee0 = u - nc0
            ee1 = v - nc1
            ee2 = r - nc2
            hz0 = z0 / hi0
            hz1 = z1 / hi1
            hz2 = z2 / hi2
            # mu = M a (eq. 50); the dynamics below use a = M^-1 mu directly.
            acc0 = -f0 + nf0 - (cp * hz0 + sp * hz1) - k2 * ee0 - kc2 * sig(ee0, kr)
            acc1 = -f1 + nf1 - (-sp * hz0 + cp * hz1) - k2 * ee1 - kc2 * sig(ee1, kr)
            acc2 = -f2 + nf2 - hz2 - k2 * ee2 - kc2 * sig(ee2, kr)
            mu0 = mass[0] * acc0
            mu1 = mass[1] * acc1
            mu2 = mass[2] * acc2
            # Vehicle (eq. 41): f(nu) = M^-1 (-C(nu) nu - D(nu) nu).
            ft0 = (-((-mass[1] * v) * r) - (dl[0] + dq[0] * abs(u)) * u) * im0
            ft1 = (-((mass[0] * u) * r) - (dl[1] + dq[1] * abs(v)) * v) * im1
            ft2 = ((-((mass[1] * v) * u + (-mass[0] * u) * v) - (dl[2] + dq[2] * abs(r)) * r)
                   * im2)
            kk[i, s, 0] = cp * u + (-sp) * v
            kk[i, s, 1] = sp * u + cp * v
            kk[i, s, 2] = r
            kk[i, s, 3] = ft0 + acc0
            kk[i, s, 4] = ft1 + acc1
            kk[i, s, 5] = ft2 + acc2
            kk[i, s, 6] = nf0
            kk[i, s, 7] = nf1
            kk[i, s, 8] = nf2
            kk[i, s, 9] = -kb * np.tanh(ys[9] - nf0)
            kk[i, s, 10] = -kb * np.tanh(ys[10] - nf1)
            kk[i, s, 11] = -kb * np.tanh(ys[11] - nf2)
            # SPEM (eq. 52-53) and g of the weight law (eq. 54).
            ch0 = u - ys[12]
            ch1 = v - ys[13]
            ch2 = r - ys[14]
            kc3l = c[KC3L]
            k3 = c[K3]
            kk[i, s, 12] = f0 + acc0 + k3 * ch0 + kc3l * sig(ch0, kr)
            kk[i, s, 13] = f1 + acc1 + k3 * ch1 + kc3l * sig(ch1, kr)
            kk[i, s, 14] = f2 + acc2 + k3 * ch2 + kc3l * sig(ch2, kr)
            cl = c[COMP] * lx
            g[i, s, 0] = ee0 + cl * ch0
            g[i, s, 1] = ee1 + cl * ch1
            g[i, s, 2] = ee2 + cl * ch2
            # Running integrals of |e1| and |f - W^T phi|.
            en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            q0 = ft0 - f0
            q1 = ft1 - f1
            q2 = ft2 - f2
            efn = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
            kk[i, s, 15] = en
            kk[i, s, 16] = ts * en
            kk[i, s, 17] = efn
            kk[i, s, 18] = ts * efn
            out[i, 0] = e0
            out[i, 1] = e1
            out[i, 2] = e2
            out[i, 3] = nc0
            out[i, 4] = nc1
            out[i, 5] = nc2
            out[i, 6] = mu0
            out[i, 7] = mu1
            out[i, 8] = mu2
            out[i, 9] = ft0
            out[i, 10] = ft1
            out[i, 11] = ft2
            out[i, 12] = f0
            out[i, 13] = f1
            out[i, 14] = f2
            out[i, 15] = ch0
            out[i, 16] = ch1
            out[i, 17] = ch2


@jit
def all_finite(x):
    """Whether every entry of x is finite: the largest exponent field (an integer reduction,
    which the compiler vectorises) is below the all-ones field of inf and NaN."""
    bits = x.view(np.uint64)
    expo = np.uint64(0x7FF0000000000000)
    worst = np.uint64(0)
    for k in range(bits.shape[0]):
        e = bits[k] & expo
        if e > worst:
            worst = e
    return worst < expo


@jit
def first_nonfinite_agent(x, n, n_p):
    """The first agent with a non-finite entry in any of its fields, or -1."""
    for i in range(n):
        bad = False
        for j in range(3):
            for a in (3 * i, 3 * n + 3 * i, 11 * n + 3 * i, 14 * n + 3 * i, 17 * n + 3 * i):
                if not np.isfinite(x[a + j]):
                    bad = True
        for j in range(2):
            if not (np.isfinite(x[6 * n + 2 * i + j]) and np.isfinite(x[8 * n + 2 * i + j])):
                bad = True
        if not np.isfinite(x[10 * n + i]):
            bad = True
        a = 20 * n + 3 * n_p * i
        for j in range(3 * n_p):
            if not np.isfinite(x[a + j]):
                bad = True
        a = 20 * n + 3 * n_p * n + 4 * i
        for j in range(4):
            if not np.isfinite(x[a + j]):
                bad = True
        if bad:
            return i
    return -1


@jit
def observe(t, x, dt, fp, w, mon, ws):
    """simulate.observe for the state x at t, from the outputs :func:`evaluate` /
    :func:`advance` left in ws: the non-finite test, then :func:`check`."""
    bad = first_nonfinite_agent(x, fp.slot_offset.shape[0], fp.centres.shape[0])
    if bad >= 0:
        return DIVERGED, bad, -1, False
    return check(t, x, dt, fp, w, mon, ws)


@jit
def check(t, x, dt, fp, w, mon, ws):
    """simulate.observe's checks and monitor updates for a finite state x at t, from the
    outputs in ws. Returns (code, agent, axis, active)."""
    n = fp.slot_offset.shape[0]
    c = fp.c
    m, _ = funnel(t, c[FKB], c[FKL], c[FKZ])
    out = ws.out
    for i in range(n):
        for j in range(3):
            if not (abs(out[i, j]) < m):
                return LEFT_FUNNEL, i, j, False
    active = False
    obs = fp.obstacles
    rs = c[RSAFE]
    for i in range(n):
        for k in range(obs.shape[0]):
            dx = x[6 * n + 2 * i] - obs[k, 0]
            dy = x[6 * n + 2 * i + 1] - obs[k, 1]
            d = np.sqrt(dx * dx + dy * dy) - obs[k, 2]
            if d <= 0.0:
                return ENTERED_OBSTACLE, i, k, False
            if d <= rs:
                active = True
    for k in range(obs.shape[0]):
        for i in range(n):
            dx = x[3 * i] - obs[k, 0]
            dy = x[3 * i + 1] - obs[k, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < mon.min_obstacle[k]:
                mon.min_obstacle[k] = d
                mon.min_obstacle_agent[k] = i
    pos = ws.pos
    for i in range(n):
        pos[i, 0] = x[3 * i]
        pos[i, 1] = x[3 * i + 1]
    radius = mon.min_pair[0]
    if n >= c[CELLMIN] and np.isfinite(radius):
        # Only pairs closer than the running minimum can change it: the cell list finds
        # exactly the pairs within it.
        d, i, j = min_pair_cells(pos, radius, ws.cells)
    else:
        d, i, j = min_pair_all(pos)
    if d < mon.min_pair[0]:
        mon.min_pair[0] = d
        mon.min_pair_agents[0] = i
        mon.min_pair_agents[1] = j
        mon.min_pair_time[0] = t
    min_obstacle, min_obstacle_agent = mon.min_obstacle, mon.min_obstacle_agent
    funnel_margin, error_min, error_max = mon.funnel_margin, mon.error_min, mon.error_max
    max_control, last_unsettled = mon.max_control, mon.last_unsettled
    grid_out_time, max_heading_rate = mon.grid_out_time, mon.max_heading_rate
    stall_timer, stall_onset = mon.stall_timer, mon.stall_onset
    grid_lo, grid_hi = w.grid_lo, w.grid_hi
    settle_band, transient, stall_speed, stall_time = (w.settle_band, w.transient,
                                                       w.stall_speed, w.stall_time)
    psidd0 = ws.psidd[0]
    stalled = -1
    for i in range(n):
        unsettled = False
        for j in range(3):
            e = out[i, j]
            a = abs(e)
            margin = (m - a) / m
            if margin < funnel_margin[0]:
                funnel_margin[0] = margin
            if a > settle_band:
                unsettled = True
            if t >= transient:
                error_min[i, j] = min(error_min[i, j], e)
                error_max[i, j] = max(error_max[i, j], e)
            max_control[i, j] = max(max_control[i, j], abs(out[i, 6 + j]))
        if unsettled:
            last_unsettled[i] = t
        for j in range(3):
            nu = x[3 * n + 3 * i + j]
            if nu < grid_lo[j] or nu > grid_hi[j]:
                grid_out_time[i] += dt
                break
        max_heading_rate[i] = max(max_heading_rate[i], abs(psidd0[i]))
        sx = x[8 * n + 2 * i]
        sy = x[8 * n + 2 * i + 1]
        speed = np.sqrt(sx ** 2 + sy ** 2)
        if speed < stall_speed:
            stall_timer[i] += dt
            if stall_timer[i] >= stall_time and np.isnan(stall_onset[i]):
                stall_onset[i] = t - stall_timer[i]
                if stalled < 0:
                    stalled = i
        else:
            stall_timer[i] = 0.0
    if stalled >= 0 and w.stall_ends_run:
        return VSP_STALLED, stalled, -1, active
    return OK, -1, -1, active


@jit
def store(rec, j, t, x, fp, ws):
    """Save the state x at t and the outputs in ws as sample j of the record."""
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    c = fp.c
    m, _ = funnel(t, c[FKB], c[FKL], c[FKZ])
    rec.time[j] = t
    rec.funnel[j] = m
    out = ws.out
    for i in range(n):
        for a in range(3):
            rec.pose[j, i, a] = x[3 * i + a]
            rec.velocity[j, i, a] = x[3 * n + 3 * i + a]
            rec.tracking_error[j, i, a] = out[i, a]
            rec.virtual_control[j, i, a] = out[i, 3 + a]
            rec.control[j, i, a] = out[i, 6 + a]
            rec.f[j, i, a] = out[i, 9 + a]
            rec.f_estimate[j, i, a] = out[i, 12 + a]
            rec.prediction_error[j, i, a] = out[i, 15 + a]
        for a in range(2):
            rec.vsp_position[j, i, a] = x[6 * n + 2 * i + a]
            rec.vsp_velocity[j, i, a] = x[8 * n + 2 * i + a]
            rec.desired_pose[j, i, a] = x[6 * n + 2 * i + a]
        rec.desired_pose[j, i, 2] = x[10 * n + i]
        acc = 0.0
        a0 = 20 * n + 3 * n_p * i
        for a in range(3 * n_p):
            acc += x[a0 + a] ** 2
        rec.weight_norm[j, i] = np.sqrt(acc)
        a0 = 20 * n + 3 * n_p * n + 4 * i
        for a in range(4):
            rec.integrals[j, i, a] = x[a0 + a]


@jit
def diagnose(t, x, x_new, dt, fp, w, mon, ws):
    """simulate.diagnose_step: re-integrate a step that turned the state non-finite in
    SUBSTEPS sub-steps; (code, agent, axis, time) of what happened first."""
    n = fp.slot_offset.shape[0]
    n_p = fp.centres.shape[0]
    h = dt / SUBSTEPS
    xs = x.copy()
    xn = np.empty_like(x)
    evaluate(t, xs, fp, ws)
    for sub in range(SUBSTEPS):
        t0 = t + sub * h
        t_sub = t + (sub + 1) * h
        advance(t0, xs, xn, h, t_sub, ws.wc_sub, fp, ws)
        code, agent, axis, _ = observe(t_sub, xn, 0.0, fp, w, mon, ws)
        if code == DIVERGED:
            evaluate(t0, xs, fp, ws)
            observe(t0, xs, 0.0, fp, w, mon, ws)
            m, _ = funnel(t0, fp.c[FKB], fp.c[FKL], fp.c[FKZ])
            best = np.inf
            bi = 0
            bj = 0
            for i in range(n):
                for j in range(3):
                    margin = (m - abs(ws.out[i, j])) / m
                    if margin < best:
                        best, bi, bj = margin, i, j
            if best < BOUNDARY_MARGIN:
                return LEFT_FUNNEL, bi, bj, t_sub
            return DIVERGED, agent, axis, t_sub
        if code == LEFT_FUNNEL:
            return code, agent, axis, t_sub
        xs, xn = xn, xs
    bad = first_nonfinite_agent(x_new, n, n_p)
    return DIVERGED, max(bad, 0), -1, t + dt


@jit
def run_chunk_fast(x, k0, n_steps, dt, save_every, p, w, mon, fp):
    """simulate.run_chunk with the fast engine: advance x from step k0 by up to n_steps RK4
    steps. ``p`` (Params) is not read: ``fp = prepare(p)`` carries it.

    Returns (x, steps_done, code, agent, axis, t_event, active flags (n_steps,), record).
    """
    n = fp.slot_offset.shape[0]
    n_save = 0
    for k in range(k0 + 1, k0 + n_steps + 1):
        if k % save_every == 0:
            n_save += 1
    rec = new_record(n_save + 1, n)
    active = np.zeros(n_steps, np.bool_)
    ws = new_work(fp, dt)
    xa = x.copy()
    xb = np.empty_like(x)
    evaluate(k0 * dt, xa, fp, ws)
    jj = 0
    for step in range(n_steps):
        k = k0 + step
        t = k * dt
        t_new = (k + 1) * dt
        advance(t, xa, xb, dt, t_new, ws.wc, fp, ws)
        if all_finite(xb):
            code, agent, axis, act = check(t_new, xb, dt, fp, w, mon, ws)
            t_event = t_new
        else:
            code, agent, axis, t_event = diagnose(t, xa, xb, dt, fp, w, mon, ws)
            act = False
        if code != OK:
            if k % save_every != 0:
                evaluate(k * dt, xa, fp, ws)
                observe(k * dt, xa, 0.0, fp, w, mon, ws)
                store(rec, jj, k * dt, xa, fp, ws)
                jj += 1
            return xa, step, code, agent, axis, t_event, active[:step], truncate(rec, jj)
        active[step] = act
        xa, xb = xb, xa
        if (k + 1) % save_every == 0:
            store(rec, jj, t_new, xa, fp, ws)
            jj += 1
    return xa, n_steps, OK, -1, -1, n_steps * dt + k0 * dt, active, truncate(rec, jj)


@jit
def initial_record_fast(x, p, w, mon, fp):
    """simulate.initial_record with the fast engine."""
    n = fp.slot_offset.shape[0]
    # Sizes and indices as run-time values: an integer literal (1, 0) in a call compiles a
    # separate version of the callee for that literal.
    rec = new_record(n - n + 1, n)
    t0 = rec.time[0]
    j0 = rec.time.shape[0] - 1
    ws = new_work(fp, 0.01)
    evaluate(t0, x, fp, ws)
    code, agent, axis, act = observe(t0, x, t0, fp, w, mon, ws)
    store(rec, j0, t0, x, fp, ws)
    return code, agent, axis, act, rec


@jit
def virtual_control_fast(t, x, fp):
    """nu_c (N, 3) of eq. 49 for every agent at (t, x) (for the initial differentiator state)."""
    ws = new_work(fp, 0.01)
    evaluate(t, x, fp, ws)
    return ws.out[:, 3:6].copy()


def engine_functions(p):
    """(initial_record, run_chunk) with the signatures of the clear ones, bound to
    ``prepare(p)`` (what :func:`flotilla.simulate.integrate` calls)."""
    fp = prepare(p)

    def first_record(x, p, w, mon):
        return initial_record_fast(x, p, w, mon, fp)

    def chunk(x, k0, n_steps, dt, save_every, p, w, mon):
        return run_chunk_fast(x, k0, n_steps, dt, save_every, p, w, mon, fp)

    return first_record, chunk


__all__ = ["FastParams", "prepare", "grid_axes", "run_chunk_fast", "initial_record_fast",
           "virtual_control_fast", "engine_functions", "evaluate", "advance", "agents_pass",
           "vsp_eval", "weight_coefficients", "observe", "check", "build_cells",
           "repulsion_cells", "repulsion_all_pairs", "min_pair_cells", "min_pair_all",
           "new_work", "new_cells"]
