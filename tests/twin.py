"""Plain-NumPy twin of the flotilla closed loop (test oracle).

Written from /work/shared/paper/READING.md and the paper
(/work/shared/paper/000_070e5a568160ad3a.txt), independently of ``src/``.
Equation numbers are the paper's.  Agents are on the leading axis of every
array: N agents, P RBF nodes, K obstacles.

State ``s`` (dict of float64 arrays):
    pose (N,3) [x, y, psi]       velocity (N,3) [u, v, r] (body frame)
    vsp_position (N,2) q         vsp_velocity (N,2) p
    psi_d (N,)                   nu_e, nu_g (N,3) Levant states
    nu_hat (N,3) SPEM state      weights (N,P,3) W
    integrals (N,4) [IAE_e, ITAE_e, IAE_f, ITAE_f]

Choices made where READING.md leaves one open (all documented, none hidden):
    * Levant differentiator uses the element-wise |.|^(1/2) (READING.md 3).
    * nu_c uses "+ h^-1(-k1 z1 - kc1 sig(z1)^kr)" (sign erratum, eq. 49).
    * mu uses R(psi)^T h z1 (transpose erratum, eq. 50).
    * The funnel is m(t) = kb exp(-kl t) + kz (Remark 7 with the missing t).
    * Obstacle repulsion is active for 0 < d <= R_s (outside the disc only).
    * The optional saddle remedy (``saddle_remedy == 1``) is a departure from
      the paper: a tangential term on the obstacle's upstream face.
    * psi_d_dot is the exact derivative of atan2(p_y, p_x); it is undefined
      (division by zero) when p = 0, and this twin does not guard it.
"""

import itertools
import types

import numpy as np


STATE_KEYS = ("pose", "velocity", "vsp_position", "vsp_velocity", "psi_d",
              "nu_e", "nu_g", "nu_hat", "weights", "integrals", "thrust", "windup",
              "sensor_bias", "current_offset")


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------

def sig(x, a):
    """sig(x)^a = |x|^a sign(x), element-wise (notation of section 4)."""
    return np.abs(x) ** a * np.sign(x)


def wrap(x):
    """Wrap an angle into (-pi, pi]: pi - mod(pi - x, 2 pi)."""
    return np.pi - np.mod(np.pi - x, 2.0 * np.pi)


def cross2(a, b):
    """Scalar 2-D cross product a_x b_y - a_y b_x over the last axis."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def perp(a):
    """Rotate 2-D vectors by +90 degrees: [-a_y, a_x]."""
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def rotate(psi, x):
    """R(psi) x for 3-vectors (eq. 41), R = [[c,-s,0],[s,c,0],[0,0,1]]."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * x[:, 0] - s * x[:, 1],
                     s * x[:, 0] + c * x[:, 1],
                     x[:, 2]], axis=-1)


def rotate_T(psi, x):
    """R(psi)^T x = R(psi)^-1 x for 3-vectors (eq. 41 / 49)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * x[:, 0] + s * x[:, 1],
                     -s * x[:, 0] + c * x[:, 1],
                     x[:, 2]], axis=-1)


def rot2(angle):
    """2-D rotation matrix R(alpha) of eq. 8 / eq. 42."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------------
# Plant (eq. 41)
# ---------------------------------------------------------------------------

def plant_f(nu, p):
    """f(nu) = M^-1 (-C(nu) nu - D(nu) nu), eq. 41 (element-wise, M diagonal).

    C(nu) = [[0,0,-m22 v],[0,0,m11 u],[m22 v,-m11 u,0]],
    D(nu) = diag(damp_lin + damp_quad |nu|).
    """
    mass = np.asarray(p.mass, float)  # (3,), or (N, 3) for a heterogeneous fleet
    m11, m22 = mass[..., 0], mass[..., 1]
    u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
    c_nu = np.stack([-m22 * v * r,
                     m11 * u * r,
                     m22 * v * u - m11 * u * v], axis=-1)
    d_nu = (np.asarray(p.damp_lin) + np.asarray(p.damp_quad) * np.abs(nu)) * nu
    return (-c_nu - d_nu) / np.asarray(p.mass)


def current_over_ground(s, p):
    """V_c (earth frame): the constant p.current, or with a Gauss-Markov variation
    max(V0 + dV, 0) [cos(beta0 + dbeta), sin(beta0 + dbeta)] from the state's offsets."""
    std = np.asarray(getattr(p, "current_std", np.zeros(2)), float)
    if not np.any(std > 0):
        return np.asarray(getattr(p, "current", np.zeros(2)), float)
    off = s["current_offset"]
    speed = max(p.current_speed + off[0], 0.0)
    beta = p.current_direction + off[1]
    return np.array([speed * np.cos(beta), speed * np.sin(beta)])


def plant_f_in_current(nu, psi, p, vc=None):
    """The plant's f in an irrotational current V_c (earth frame), written independently:
    f = M^-1 (-C(nu_r) nu_r - D(nu_r) nu_r) + d/dt(R^T V_c), nu_r = nu - R^T [V_c, 0]
    (d/dt taken with V_c held: the frame's turning only)."""
    if vc is None:
        vc = np.asarray(getattr(p, "current", np.zeros(2)), float)
    c, s = np.cos(psi), np.sin(psi)
    u_c = c * vc[0] + s * vc[1]  # R^T V_c
    v_c = -s * vc[0] + c * vc[1]
    nu_cur = np.stack([u_c, v_c, np.zeros_like(u_c)], axis=-1)
    r = nu[:, 2]
    # d/dt (R(psi)^T V_c) = r [v_c, -u_c, 0] (V_c constant over ground)
    rotation = np.stack([r * v_c, -r * u_c, np.zeros_like(r)], axis=-1)
    return plant_f(nu - nu_cur, p) + rotation


def applied_force(mu, p, thrust=None):
    """tau = clip(mu, -max_force, max_force) per axis (no limits: mu); with a thruster lag
    (p.thrust_time_constant > 0) the clip of the thrusters' state ``thrust`` instead."""
    lim = np.asarray(getattr(p, "max_force", np.full(3, np.inf)), float)
    if lag_on(p):
        return np.clip(thrust, -lim, lim)
    return np.clip(mu, -lim, lim)


def lag_on(p) -> bool:
    return float(getattr(p, "thrust_time_constant", 0.0)) > 0.0


def thrust_rate(mu, thrust, p):
    """d tau_a/dt = clip((mu - tau_a)/T, -max_rate, max_rate) (first-order lag, rate limit)."""
    if not lag_on(p):
        return np.zeros_like(mu)
    rate = np.asarray(p.max_rate, float)
    return np.clip((mu - thrust) / p.thrust_time_constant, -rate, rate)


def windup_rate(z2, delta, zeta, p):
    """Auxiliary anti-windup system, per agent: zeta_dot = -K zeta + Delta (anti_windup 1);
    with Chen, Ge and Ren's (2011) term (anti_windup 2): zeta_dot = -K zeta
    - [(|z2.Delta| + |Delta|^2/2)/|zeta|^2] zeta + Delta for |zeta| >= sigma, the linear
    part inside (flotilla's choice)."""
    code = int(getattr(p, "anti_windup", 0))
    if code == 0:
        return np.zeros_like(zeta)
    norm2 = np.sum(zeta ** 2, axis=1)
    extra = np.where((code == 2) & (norm2 >= p.anti_windup_threshold ** 2),
                     (np.abs(np.sum(z2 * delta, axis=1)) + 0.5 * np.sum(delta ** 2, axis=1))
                     / np.where(norm2 > 0, norm2, 1.0), 0.0)
    return -(p.anti_windup_gain + extra)[:, None] * zeta + delta


def gaussian(seed, agent, sample, comp):
    """Standard normal of the keyed stream (Box-Muller of two keyed uniforms)."""
    u1 = _uniform(seed, agent, sample, 2 * comp)
    u2 = _uniform(seed, agent, sample, 2 * comp + 1)
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * np.pi * u2)


def gauss_markov(x, t, t_new, rate, tau, std, draw):
    """Exact first-order Gauss-Markov step of x (flat) at a new sample k = floor(t_new rate):
    x = a x + sqrt(1 - a^2) std w_k, a = exp(-1/(rate tau)); ``draw(j, k)`` gives w_k of
    component j. Unchanged when no new sample begins."""
    k = int(np.floor(t_new * rate + 1e-6))
    if k == int(np.floor(t * rate + 1e-6)):
        return x
    a = np.exp(-1.0 / (rate * tau))
    out = x.copy()
    for j in range(x.size):
        if std[j] > 0:
            out[j] = a * x[j] + np.sqrt(1.0 - a * a) * std[j] * draw(j, k)
    return out


def discrete_step(t, t_new, s, p):
    """The sensors' bias and the current's variation from t to t_new (new dict)."""
    s = dict(s)
    bias_std = np.asarray(getattr(p, "bias_std", np.zeros(6)), float)
    if np.any(bias_std > 0):
        n = s["sensor_bias"].shape[0]
        seed = int(p.sensor_seed)
        s["sensor_bias"] = gauss_markov(
            s["sensor_bias"].reshape(-1), t, t_new, p.sensor_rate, p.bias_time_constant,
            np.tile(bias_std, n), lambda j, k: gaussian(seed, j // 6, k, 6 + j % 6)).reshape(n, 6)
    cur_std = np.asarray(getattr(p, "current_std", np.zeros(2)), float)
    if np.any(cur_std > 0):
        seed = int(p.current_seed)
        s["current_offset"] = gauss_markov(s["current_offset"], t, t_new, p.current_rate,
                                           p.current_time_constant, cur_std,
                                           lambda j, k: gaussian(seed, 0, k, 16 + j))
    return s


_MASK = (1 << 64) - 1


def _splitmix64(z: int) -> int:
    """splitmix64's output function on Python integers (Steele, Lea and Flood 2014)."""
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _uniform(seed, agent, sample, comp):
    z = _splitmix64(seed)
    z = _splitmix64(z ^ ((agent * 0xD1B54A32D192ED03) & _MASK))
    z = _splitmix64(z ^ ((sample * 0x8CB92BA72F3D8DD7) & _MASK))
    z = _splitmix64(z ^ ((comp * 0xABC98388FB8FAC03) & _MASK))
    return (z >> 11) / 2.0 ** 53


def measurement_noise(t_sample, n, p):
    """(N, 6) noise held from t_sample: [pose (3), velocity (3)] std * N(0, 1) by Box-Muller of
    keyed uniforms, sample index floor(t rate)."""
    std = np.concatenate([np.asarray(getattr(p, "pose_std", np.zeros(3)), float),
                          np.asarray(getattr(p, "velocity_std", np.zeros(3)), float)])
    k = int(np.floor(t_sample * float(getattr(p, "sensor_rate", 100.0)) + 1e-6))
    seed = int(getattr(p, "sensor_seed", 0))
    out = np.zeros((n, 6))
    for i in range(n):
        for c in range(6):
            if std[c] > 0:
                u1 = _uniform(seed, i, k, 2 * c)
                u2 = _uniform(seed, i, k, 2 * c + 1)
                out[i, c] = std[c] * np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * np.pi * u2)
    return out


def qp_kkt(a0, G, b, tol=1e-9):
    """min |a - a0|^2 s.t. G a >= b (2 unknowns) by the KKT conditions: for each set S of at
    most 2 rows, a = a0 + G_S^T lam with G_S a = b_S; the answer is the one with lam >= 0 that
    meets every row (to tol of the row's scale). None when no set qualifies (infeasible)."""
    import itertools as it

    scale = 1.0 + np.abs(a0).max() + np.max(np.abs(b) / np.maximum(np.linalg.norm(G, axis=1),
                                                                1e-300), initial=0.0)
    rows = range(len(b))
    for size in (0, 1, 2):
        for S in it.combinations(rows, size):
            S = list(S)
            if size == 0:
                a = a0.copy()
                lam = np.zeros(0)
            else:
                GS = G[S]
                K = GS @ GS.T
                if abs(np.linalg.det(K)) < 1e-12 * np.max(np.abs(K)) ** size:
                    continue
                lam = np.linalg.solve(K, b[S] - GS @ a0)
                a = a0 + GS.T @ lam
            if np.all(lam >= -tol) and np.all(G @ a - b >= -tol * scale *
                                              np.linalg.norm(G, axis=1)):
                return a
    return None


def safety_on(p) -> bool:
    return int(getattr(p, "safety", 0)) == 1


def safety_filter(pose, nu, nu_hat, f_hat, mu, t, p):
    """The decentralised barrier filter (Wang, Ames, Egerstedt 2017; exponential CBF of
    relative degree 2) on the surge and sway command, written from docs/safety.md: per agent
    the QP min |a - a_nom|^2 over its half of every pair barrier and its obstacle barriers,
    a_nom = R(psi) (f_hat + d + M^-1 mu + r J nu) (d: the SPEM's correction with prediction
    'spem'); the agents it changes get mu_uv = M (R^T a - f_hat - d - r J nu)."""
    n = pose.shape[0]
    mass = np.broadcast_to(np.asarray(p.mass, float).reshape(-1, 3), (n, 3))
    x, psi = pose[:, :2], pose[:, 2]
    d = np.zeros((n, 3))
    if int(getattr(p, "safety_prediction", 0)) == 1:
        chi = nu - nu_hat
        d = p.k3 * chi + p.kc3 * p.lx ** p.kr * sig(chi, p.kr)
    spin = np.stack([-nu[:, 2] * nu[:, 1], nu[:, 2] * nu[:, 0]], axis=-1)  # r J [u, v]
    body = f_hat[:, :2] + d[:, :2] + mu[:, :2] / mass[:, :2] + spin
    v = rotate(psi, np.column_stack([nu[:, :2], np.zeros(n)]))[:, :2]
    a_nom = rotate(psi, np.column_stack([body, np.zeros(n)]))[:, :2]
    radius = np.broadcast_to(np.asarray(p.hull_radius, float), (n,))
    obs, w = obstacles_at(t, p)
    k0, k1, eps = p.safety_k0, p.safety_k1, p.safety_robust
    out = mu.copy()
    for i in range(n):
        G, b = [], []
        for j in range(n):
            if j != i:
                dx, dv = x[i] - x[j], v[i] - v[j]
                h = dx @ dx - (radius[i] + radius[j] + p.safety_margin) ** 2
                G.append(dx)
                b.append(-(dv @ dv + 0.5 * k1 * 2 * (dx @ dv) + 0.5 * k0 * h) / 2
                         + eps * np.linalg.norm(dx))
        if bool(getattr(p, "safety_obstacles", True)):
            for k in range(obs.shape[0]):
                dx, dv = x[i] - obs[k, :2], v[i] - w[k]
                h = dx @ dx - (obs[k, 2] + radius[i] + p.safety_margin) ** 2
                G.append(dx)
                b.append(-(dv @ dv + 0.5 * k1 * 2 * (dx @ dv) + 0.5 * k0 * h)
                         + eps * np.linalg.norm(dx))
        G, b = np.array(G).reshape(-1, 2), np.array(b)
        if np.all(G @ a_nom[i] >= b):
            continue  # the filter leaves this agent alone
        a = qp_kkt(a_nom[i], G, b)
        assert a is not None, "twin: infeasible safety QP (compare feasible states only)"
        body_a = rotate(np.array([-psi[i]]), np.array([[a[0], a[1], 0.0]]))[0, :2]
        out[i, :2] = mass[i, :2] * (body_a - f_hat[i, :2] - d[i, :2] - spin[i])
    return out


def sensors_on(p) -> bool:
    return bool(np.any(np.asarray(getattr(p, "pose_std", np.zeros(3))) > 0)
                or np.any(np.asarray(getattr(p, "velocity_std", np.zeros(3))) > 0)
                or np.any(np.asarray(getattr(p, "bias_std", np.zeros(6))) > 0))


def pose_rate(pose, nu):
    """eta_dot = R(psi) nu, eq. 41."""
    return rotate(pose[:, 2], nu)


def velocity_rate(f, mu, p):
    """nu_dot = f(nu) + M^-1 mu, eq. 41."""
    return f + mu / np.asarray(p.mass)


# ---------------------------------------------------------------------------
# Formation planning (eqs. 42-47)
# ---------------------------------------------------------------------------

def general_slots(p) -> bool:
    return (getattr(p, "path", None) is not None
            or np.asarray(getattr(p, "change_times", np.zeros(0))).size > 0)


def path_trp(t, p):
    """TRP on p.path (a table of pieces of cubic curvature in arc length, read as data):
    (q_r, v_r, a_r, psi, psi_dot, psi_ddot). Inside a piece the heading is the integral of
    the curvature polynomial (np.polyint) and the position the integral of [cos, sin] of it
    by adaptive quadrature (scipy.integrate.quad): independent of the engine's closed forms
    and Gauss-Legendre rule."""
    from scipy.integrate import quad

    tab, speed = p.path, float(p.path_speed)
    s = speed * t
    if s < tab.s0[0]:
        psi = tab.psi0[0]
        u = np.array([np.cos(psi), np.sin(psi)])
        return (np.array([tab.x0[0], tab.y0[0]]) + (s - tab.s0[0]) * u, speed * u,
                np.zeros(2), psi, 0.0, 0.0)
    i = int(np.searchsorted(tab.s0, s, side="right")) - 1
    sigma = s - tab.s0[i]
    kpoly = np.array([tab.k3[i], tab.k2[i], tab.k1[i], tab.k0[i]])  # highest power first
    heading = np.polyint(kpoly, k=tab.psi0[i])
    x = tab.x0[i] + quad(lambda z: np.cos(np.polyval(heading, z)), 0.0, sigma,
                         epsabs=1e-13, epsrel=1e-13, limit=200)[0]
    y = tab.y0[i] + quad(lambda z: np.sin(np.polyval(heading, z)), 0.0, sigma,
                         epsabs=1e-13, epsrel=1e-13, limit=200)[0]
    psi = np.polyval(heading, sigma)
    k, dk = np.polyval(kpoly, sigma), np.polyval(np.polyder(kpoly), sigma)
    u, nrm = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
    return np.array([x, y]), speed * u, speed ** 2 * k * nrm, psi, speed * k, speed ** 2 * dk


def formation_shape(t, p):
    """l(t), l'(t), l''(t) (N,2): the offsets, each change blending from the shape before it
    by the quintic smoothstep b(u) = 6u^5 - 15u^4 + 10u^3 (np.polyval, np.polyder)."""
    smooth = np.array([6.0, -15.0, 10.0, 0.0, 0.0, 0.0])
    l = np.asarray(p.offsets, float).copy()
    d1, d2 = np.zeros_like(l), np.zeros_like(l)
    for tc, tb, new in zip(np.asarray(p.change_times), np.asarray(p.change_blend),
                           np.asarray(p.change_offsets)):
        if t < tc:
            break
        u = min((t - tc) / tb, 1.0)
        jump = new - l
        d1 = np.polyval(np.polyder(smooth), u) / tb * jump if u < 1.0 else np.zeros_like(l)
        d2 = np.polyval(np.polyder(smooth, 2), u) / tb ** 2 * jump if u < 1.0 else 0 * l
        l = l + np.polyval(smooth, u) * jump
    return l, d1, d2


def slots(t, p):
    """Slots (N,2) q_ri, p_ri and their accelerations a_ri: on the paper's straight line
    q_r + R(psi_r) l, p_r, 0 (eq. 42); on a curved path or through a formation change, with
    R = R(psi(t)) and l = l(t): q = q_r + R l, p = v_r + d/dt(R l), a = a_r + d2/dt2(R l),
    d/dt(R l) = R l' + psi_dot R' l with R' = dR/dpsi, and
    d2/dt2(R l) = R l'' + 2 psi_dot R' l' + psi_ddot R' l - psi_dot^2 R l."""
    if not general_slots(p):
        q_r = np.asarray(p.ref_position) + np.asarray(p.ref_velocity) * t
        offsets = np.asarray(p.offsets, dtype=float)
        q_ri = q_r + offsets @ rot2(p.ref_heading).T
        p_ri = np.broadcast_to(np.asarray(p.ref_velocity, dtype=float), offsets.shape).copy()
        return q_ri, p_ri, np.zeros_like(q_ri)
    if getattr(p, "path", None) is not None:
        q_r, v_r, a_r, psi, w, wd = path_trp(t, p)
    else:
        q_r = np.asarray(p.ref_position) + np.asarray(p.ref_velocity) * t
        v_r, a_r, psi, w, wd = np.asarray(p.ref_velocity, float), np.zeros(2), \
            float(p.ref_heading), 0.0, 0.0
    l, d1, d2 = formation_shape(t, p)
    R = rot2(psi)
    dR = np.array([[-np.sin(psi), -np.cos(psi)], [np.cos(psi), -np.sin(psi)]])
    q = q_r + l @ R.T
    v = v_r + d1 @ R.T + w * (l @ dR.T)
    a = a_r + d2 @ R.T + 2.0 * w * (d1 @ dR.T) + wd * (l @ dR.T) - w * w * (l @ R.T)
    return q, v, a


def reference_slots(t, p):
    """Slots q_ri and their velocities p_ri (eq. 42; :func:`slots`)."""
    q_ri, p_ri, _ = slots(t, p)
    return q_ri, p_ri


def attraction(q, pv, q_ri, p_ri, p):
    """Attraction part of tau: c1 (q_ri - q) + c2 (p_ri - p), eq. 44."""
    return p.c1 * (q_ri - q) + p.c2 * (p_ri - pv)


def agent_repulsion(q, p):
    """s_i = -grad_{q_i} sum_{j!=i} phi(|q_j - q_i|), eq. 45.

    = sum over j with 0 < d_ij <= R_s of (k/2) (q_i - q_j) / d_ij^3.
    """
    diff = q[:, None, :] - q[None, :, :]             # (N, N, 2): q_i - q_j
    d = np.linalg.norm(diff, axis=-1)                # (N, N)
    active = (d > 0.0) & (d <= p.r_safe)
    d_safe = np.where(active, d, 1.0)
    gain = np.where(active, 0.5 * p.k_rep / d_safe ** 3, 0.0)
    return np.sum(gain[:, :, None] * diff, axis=1)


def obstacles_at(t, p):
    """Moving obstacles (K,3) centres and radii and (K,2) velocities at time t: linear
    interpolation of the waypoints in time (np.interp), then the last waypoint plus the
    constant velocity. Fixed obstacles: p.obstacles and zero velocity."""
    obs = np.asarray(p.obstacles, dtype=float).reshape(-1, 3).copy()
    wp = getattr(p, "obstacle_waypoints", None)
    if wp is None:
        return obs, np.zeros((obs.shape[0], 2))
    vel = np.zeros((obs.shape[0], 2))
    for k in range(obs.shape[0]):
        n = int(p.obstacle_points[k])
        times, pts = np.asarray(p.obstacle_times[k, :n]), np.asarray(wp[k, :n])
        if n > 1 and t < times[-1]:
            m = int(np.searchsorted(times, t, side="right")) - 1
            vel[k] = (pts[m + 1] - pts[m]) / (times[m + 1] - times[m])
            obs[k, :2] = [np.interp(t, times, pts[:, 0]), np.interp(t, times, pts[:, 1])]
        else:
            vel[k] = p.obstacle_velocity[k]
            obs[k, :2] = pts[-1] + vel[k] * (t - times[-1])
    return obs, vel


def braked_distance(d, n, pv, w, p):
    """Ge and Cui's (2002) braking term as flotilla states it: for an approaching VSP
    (v_RO = -(p_i - w_k).n_ik > 0) the distance is max(d - v_RO^2/(2 a_max), d/10)."""
    v_ro = -np.sum((pv[:, None, :] - w[None, :, :]) * n, axis=-1)
    rho_m = np.where(v_ro > 0.0, v_ro ** 2 / (2.0 * p.max_deceleration), 0.0)
    return np.where(d > 0.0, np.maximum(d - rho_m, 0.1 * d), d)


def obstacle_geometry(q, p):
    """Per (agent, obstacle): n_ik, d_ik = |q_i - O_k| - R_k, eq. 47.

    Returns (rel, rho, d, n, active) with rel = q_i - O_k (N,K,2),
    rho = |rel|, n = rel/rho and active = 0 < d <= R_s.
    """
    obs = np.asarray(p.obstacles, dtype=float).reshape(-1, 3)
    rel = q[:, None, :] - obs[None, :, :2]
    rho = np.linalg.norm(rel, axis=-1)
    d = rho - obs[None, :, 2]
    active = (d > 0.0) & (d <= p.r_safe)
    rho_safe = np.where(rho > 0.0, rho, 1.0)
    n = rel / rho_safe[..., None]
    return rel, rho, d, n, active


def obstacle_repulsion_printed(n, d, active, p):
    """Printed law s_ik = (k/2) n_ik / d_ik^2 per active obstacle, eq. 46.

    Returns the per-obstacle force F_r (N,K,2) (zero where inactive).
    """
    d_safe = np.where(active, d, 1.0)
    mag = np.where(active, 0.5 * p.k_rep / d_safe ** 2, 0.0)
    return mag[..., None] * n


def saddle_tangent(q, q_ri, p_ri, a, n, active, p):
    """Tangential saddle remedy per (agent, obstacle); NOT in the paper.

    Departure from eq. 46 documented in READING.md 2: on the upstream face
    (attraction a pointing at the centre within saddle_angle, and the normal n
    within saddle_angle of minus the flow direction) add
    saddle_gain * w * |F_r| * t_hat, t_hat tangent to the disc and turned
    toward the side of the flow on which the slot lies.  This returns the
    unit-scaled part w * t_hat (N,K,2); the caller multiplies by gain*|F_r|.
    """
    obs = np.asarray(p.obstacles, dtype=float).reshape(-1, 3)
    centre, radius = obs[None, :, :2], obs[None, :, 2]

    a_norm = np.linalg.norm(a, axis=-1)[:, None]                  # (N,1)
    a_safe = np.where(a_norm > 0.0, a_norm, 1.0)
    cos_t = -np.sum(a[:, None, :] * n, axis=-1) / a_safe          # (N,K)
    cos_on = np.cos(p.saddle_angle)
    w = np.clip((cos_t - cos_on) / (1.0 - cos_on), 0.0, 1.0)
    w = np.where(active & (a_norm > 0.0), w, 0.0)

    # flow direction: slot velocity, or the attraction if the slot is at rest
    pr_norm = np.linalg.norm(p_ri, axis=-1)[:, None]              # (N,1)
    u_flow = np.where(pr_norm >= 1e-12,
                      p_ri / np.where(pr_norm > 0, pr_norm, 1.0),
                      a / a_safe)                                 # (N,2)
    u_flow = np.broadcast_to(u_flow[:, None, :], n.shape)
    # upstream face only: n within saddle_angle of -u_flow
    cos_f = -np.sum(u_flow * n, axis=-1)
    w = w * np.clip((cos_f - cos_on) / (1.0 - cos_on), 0.0, 1.0)

    # side of the flow line through O_k: slot first, then VSP, then +1
    side_slot = cross2(u_flow, q_ri[:, None, :] - centre)
    side_vsp = cross2(u_flow, q[:, None, :] - centre)
    tol = 1e-9 * radius
    sgn = np.where(np.abs(side_slot) > tol, np.sign(side_slot),
                   np.where(np.abs(side_vsp) > tol, np.sign(side_vsp), 1.0))

    t_raw = sgn[..., None] * perp(u_flow)
    t_vec = t_raw - np.sum(t_raw * n, axis=-1, keepdims=True) * n
    t_len = np.linalg.norm(t_vec, axis=-1, keepdims=True)
    t_hat = np.where(t_len >= 1e-12,
                     t_vec / np.where(t_len > 0, t_len, 1.0),
                     sgn[..., None] * perp(n))
    return np.where((w > 0.0)[..., None], w[..., None] * t_hat, 0.0)


def obstacle_repulsion(q, pv, q_ri, p_ri, p, w=None):
    """s_ik of eq. 46 summed over obstacles, plus the optional remedy; with the braking term
    (p.moving_obstacle_term == 1) the distance of the obstacles (velocities w) is braked."""
    _, _, d, n, active = obstacle_geometry(q, p)
    if int(getattr(p, "moving_obstacle_term", 0)) == 1 and w is not None and np.any(w != 0):
        d = braked_distance(d, n, pv, w, p)
        active = (d > 0.0) & (d <= p.r_safe)
    force = obstacle_repulsion_printed(n, d, active, p)           # (N,K,2)
    if int(p.saddle_remedy) == 1:
        a = attraction(q, pv, q_ri, p_ri, p)
        mag = np.linalg.norm(force, axis=-1, keepdims=True)
        force = force + p.saddle_gain * mag * saddle_tangent(
            q, q_ri, p_ri, a, n, active, p)
    return np.sum(force, axis=1)


def vsp_input(t, q, pv, p):
    """tau_i = c1 (q_ri - q_i) + c2 (p_ri - p_i) + s_i + s_ik, eq. 44, with the obstacles
    where they are at t."""
    q_ri, p_ri, a_ri = slots(t, p)
    obs, w = obstacles_at(t, p)
    p_t = p._replace(obstacles=obs) if hasattr(p, "_replace") else p
    feedforward = a_ri if (general_slots(p) and bool(getattr(p, "feedforward", True))) else 0.0
    return (attraction(q, pv, q_ri, p_ri, p) + feedforward
            + agent_repulsion(q, p)
            + obstacle_repulsion(q, pv, q_ri, p_ri, p_t, w))


def heading_rate(pv, tau):
    """psi_d_dot = (p_x tau_y - p_y tau_x)/(p_x^2 + p_y^2), d/dt atan2(p_y, p_x)."""
    return cross2(pv, tau) / np.sum(pv * pv, axis=-1)


# ---------------------------------------------------------------------------
# Controller (eqs. 48-54)
# ---------------------------------------------------------------------------

def funnel(t, p):
    """m(t) = kb exp(-kl t) + kz and m_dot(t) (Remark 7, eq. 48)."""
    decay = p.funnel_kb * np.exp(-p.funnel_kl * t)
    return float(decay + p.funnel_kz), float(-p.funnel_kl * decay)


def tracking_error(pose, desired_pose):
    """e1 = eta - eta_d with the heading part wrapped into (-pi, pi], eq. 48."""
    e1 = pose - desired_pose
    e1[:, 2] = wrap(e1[:, 2])
    return e1


def transformed_error(e1, m):
    """z1 = atanh(e1/m) = 0.5 ln((1 + e1/m)/(1 - e1/m)), eq. 48."""
    return np.arctanh(e1 / m)


def funnel_gain(e1, m):
    """h = m / (m^2 - e1^2), element-wise diagonal of eq. 22."""
    return m / (m * m - e1 * e1)


def virtual_control(psi, eta_d_dot, e1, z1, h, m, m_dot, p):
    """nu_c = R^T [eta_d_dot + (m_dot/m) e1 + h^-1(-k1 z1 - kc1 sig(z1)^kr)].

    Eq. 49 with the sign erratum of READING.md 3 (+ h^-1, not - h^-1).
    """
    inner = (eta_d_dot + (m_dot / m) * e1
             + (-p.k1 * z1 - p.kc1 * sig(z1, p.kr)) / h)
    return rotate_T(psi, inner)


def levant(nu_e, nu_g, nu_c, p):
    """First-order Levant differentiator, eq. 51 (eq. 23), element-wise.

    nu_f = -ka sqrt|nu_e - nu_c| tanh(nu_e - nu_c) + nu_g,
    nu_e_dot = nu_f, nu_g_dot = -kb tanh(nu_g - nu_f).
    Returns (nu_f, nu_e_dot, nu_g_dot).
    """
    diff = nu_e - nu_c
    nu_f = -p.lev_ka * np.sqrt(np.abs(diff)) * np.tanh(diff) + nu_g
    return nu_f, nu_f, -p.lev_kb * np.tanh(nu_g - nu_f)


def rbf(nu, p):
    """phi_j = exp(-|nu - c_j|^2 / (2 J)) / sqrt(2 pi J), eq. 7. Shape (N,P)."""
    centres = np.asarray(p.rbf_centres, dtype=float)
    dist2 = np.sum((nu[:, None, :] - centres[None, :, :]) ** 2, axis=-1)
    J = p.rbf_width
    return np.exp(-dist2 / (2.0 * J)) / np.sqrt(2.0 * np.pi * J)


def nn_output(weights, phi):
    """Neural estimate W^T phi (N,3), eq. 6 / eq. 50."""
    return np.einsum("npk,np->nk", weights, phi)


def control_law(psi, f_hat, nu_f, z1, h, e2, p):
    """mu = M [-W^T phi + nu_f - R^T (h z1) - k2 e2 - kc2 sig(e2)^kr], eq. 50.

    R(psi)^T per the transpose erratum of READING.md 3.
    """
    inner = (-f_hat + nu_f - rotate_T(psi, h * z1)
             - p.k2 * e2 - p.kc2 * sig(e2, p.kr))
    return np.asarray(p.mass) * inner


def spem_rate(f_hat, mu, chi, p):
    """nu_hat_dot = W^T phi + M^-1 mu + k3 chi + kc3 lx^kr sig(chi)^kr, eq. 53."""
    return (f_hat + mu / np.asarray(p.mass) + p.k3 * chi
            + p.kc3 * p.lx ** p.kr * sig(chi, p.kr))


def weight_rate(weights, phi, e2, chi, p):
    """W_dot = lam [phi (e2 + composite lx chi)^T - k4 W], eq. 54.

    composite = 1 gives the composite law (CNL-FC, CNL); 0 gives NNL.
    """
    drive = e2 + p.composite * p.lx * chi
    return p.lam * (phi[:, :, None] * drive[:, None, :] - p.k4 * weights)


def integral_rates(t, e1, e_f):
    """d/dt [IAE_e, ITAE_e, IAE_f, ITAE_f] = [|e1|, t|e1|, |e_f|, t|e_f|] (sec. 6)."""
    ne1 = np.linalg.norm(e1, axis=-1)
    nef = np.linalg.norm(e_f, axis=-1)
    return np.stack([ne1, t * ne1, nef, t * nef], axis=-1)


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------

def rhs(t, s, p, t_sample=None):
    """Closed-loop right-hand side: returns (ds, out), see module docstring. With sensor
    noise (p.pose_std, p.velocity_std) the controller and the SPEM see the measured pose and
    velocity, with the noise sample held from ``t_sample`` (the step's start; default t);
    the measured error is kept 1e-3 of the funnel inside its wall."""
    pose_true, nu_true = s["pose"], s["velocity"]
    q, pv, psi_d = s["vsp_position"], s["vsp_velocity"], s["psi_d"]
    pose, nu = pose_true, nu_true  # what the controller sees
    if sensors_on(p):
        noise = measurement_noise(t if t_sample is None else t_sample, pose.shape[0], p)
        noise = noise + s["sensor_bias"]
        pose, nu = pose_true + noise[:, :3], nu_true + noise[:, 3:]
    psi = pose[:, 2]

    # formation planning (eqs. 42-47)
    tau = vsp_input(t, q, pv, p)
    psi_d_dot = heading_rate(pv, tau)
    desired_pose = np.column_stack([q, psi_d])
    eta_d_dot = np.column_stack([pv, psi_d_dot])

    # step 1: funnel, transformed error, virtual control (eqs. 48-49)
    m, m_dot = funnel(t, p)
    e_true = tracking_error(pose_true, desired_pose)
    e1 = tracking_error(pose, desired_pose)
    if sensors_on(p):
        e1 = np.clip(e1, -(1.0 - 1e-3) * m, (1.0 - 1e-3) * m)
    z1 = transformed_error(e1, m)
    h = funnel_gain(e1, m)
    nu_c = virtual_control(psi, eta_d_dot, e1, z1, h, m, m_dot, p)

    # Levant differentiator (eq. 51)
    nu_f, nu_e_dot, nu_g_dot = levant(s["nu_e"], s["nu_g"], nu_c, p)

    # step 2: neural control (eqs. 7, 50); with anti-windup the compensated z2 = e2 - zeta
    e2 = nu - nu_c
    if int(getattr(p, "anti_windup", 0)) >= 1:
        e2 = e2 - s["windup"]
    phi = rbf(nu, p)
    f_hat = nn_output(s["weights"], phi)
    mu = control_law(psi, f_hat, nu_f, z1, h, e2, p)
    if safety_on(p):  # the least change of the command that keeps the barriers
        mu = safety_filter(pose, nu, s["nu_hat"], f_hat, mu, t, p)

    # plant (eq. 41) in the current, with the thrusters' limits and lag; SPEM (eq. 53) with
    # the applied force; weights (eq. 54), indexes (sec. 6)
    f_true = plant_f_in_current(nu_true, pose_true[:, 2], p, current_over_ground(s, p))
    applied = applied_force(mu, p, s["thrust"])
    delta = (applied - mu) / np.asarray(p.mass)
    chi = nu - s["nu_hat"]
    ds = {
        "pose": pose_rate(pose_true, nu_true),
        "velocity": velocity_rate(f_true, applied, p),
        "vsp_position": pv.copy(),
        "vsp_velocity": tau,
        "psi_d": psi_d_dot,
        "nu_e": nu_e_dot,
        "nu_g": nu_g_dot,
        "nu_hat": spem_rate(f_hat, applied, chi, p),
        "weights": weight_rate(s["weights"], phi, e2, chi, p),
        "integrals": integral_rates(t, e_true, f_true - f_hat),
        "thrust": thrust_rate(mu, s["thrust"], p),
        "windup": windup_rate(e2, delta, s["windup"], p),
        "sensor_bias": np.zeros_like(s["sensor_bias"]),
        "current_offset": np.zeros_like(s["current_offset"]),
    }
    out = {
        "tau": tau,
        "desired_pose": desired_pose,
        "tracking_error": e_true,
        "z1": z1,
        "funnel": m,
        "nu_c": nu_c,
        "nu_f": nu_f,
        "e2": e2,
        "control": mu,
        "applied_control": applied,
        "f": f_true,
        "f_estimate": f_hat,
        "prediction_error": chi,
        "phi": phi,
    }
    return ds, out


def _advance(s, ds, h):
    """s + h * ds over the dict of arrays."""
    return {k: s[k] + h * ds[k] for k in s}


def rk4_step(t, s, dt, p):
    """One classic fourth-order Runge-Kutta step over the state dict."""
    k1, _ = rhs(t, s, p)
    k2, _ = rhs(t + 0.5 * dt, _advance(s, k1, 0.5 * dt), p, t_sample=t)
    k3, _ = rhs(t + 0.5 * dt, _advance(s, k2, 0.5 * dt), p, t_sample=t)
    k4, _ = rhs(t + dt, _advance(s, k3, dt), p, t_sample=t)
    new = {k: s[k] + (dt / 6.0) * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]) for k in s}
    return discrete_step(t, t + dt, new, p)


def simulate(s0, p, dt, n_steps):
    """Integrate from t = 0 with n_steps RK4 steps of dt; return final state."""
    s = {k: np.array(v, dtype=float, copy=True) for k, v in s0.items()}
    for step in range(n_steps):
        s = rk4_step(step * dt, s, dt, p)
    return s


# ---------------------------------------------------------------------------
# Paper parameters (section 6, READING.md)
# ---------------------------------------------------------------------------

def rbf_grid(n_rbf_grid=(7, 7, 3), ranges=((-2, 8), (-1, 1), (-1, 1))):
    """Regular grid of RBF centres over (u, v, r), u-major product order.

    Index = (iu * nv + iv) * nr + ir (itertools.product order).
    """
    axes = [np.linspace(lo, hi, n) for n, (lo, hi) in zip(n_rbf_grid, ranges)]
    return np.array(list(itertools.product(*axes)), dtype=float)


def paper_params(n_rbf_grid=(7, 7, 3), ranges=((-2, 8), (-1, 1), (-1, 1)),
                 J=1.0):
    """Parameters of section 6 with the READING.md errata (l6 = [-10, 40])."""
    offsets = np.array([[30.0, 0.0], [10.0, -20.0], [10.0, 20.0],
                        [-10.0, -40.0], [-10.0, 0.0], [-10.0, 40.0],
                        [-30.0, -60.0], [-30.0, -30.0], [-30.0, 30.0],
                        [-30.0, 60.0]])
    return types.SimpleNamespace(
        # plant (eq. 41)
        mass=np.array([215.0, 215.0, 80.0]),
        damp_lin=np.array([100.0, 200.0, 50.0]),
        damp_quad=np.array([100.0, 300.0, 50.0]),
        # planner (eqs. 42-47)
        c1=0.05, c2=0.5, k_rep=4.0, r_safe=5.0,
        offsets=offsets,
        ref_position=np.array([200.0, 150.0]),
        ref_velocity=np.array([1.0, 0.0]),
        ref_heading=0.0,
        obstacles=np.array([[500.0, 150.0, 40.0],
                            [300.0, 100.0, 20.0],
                            [300.0, 200.0, 10.0]]),
        saddle_remedy=1, saddle_gain=1.0, saddle_angle=0.2,
        # funnel (eq. 48)
        funnel_kb=10.0, funnel_kl=0.07, funnel_kz=1.0,
        # controller (eqs. 49-54)
        k1=5.0, kc1=0.5, kr=0.6, k2=5.0, kc2=0.5,
        lev_ka=100.0, lev_kb=1e-4,
        k3=0.1, lx=200.0, kc3=0.1, lam=0.1, k4=0.01,
        composite=1.0,
        # RBF network (eq. 7)
        rbf_centres=rbf_grid(n_rbf_grid, ranges),
        rbf_width=float(J),
    )
