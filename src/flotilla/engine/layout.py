"""What the engine knows about memory: the state layout, the engine's parameters, the record,
the monitors and the failure codes. Nothing here computes an equation.

The state
---------
:class:`State` holds, agents on the leading axis (N agents, P RBF nodes):

==============  =========  ===============================================  ===========
field           shape      meaning                                          unit
==============  =========  ===============================================  ===========
pose            (N, 3)     eta = [x, y, psi]                                m, m, rad
velocity        (N, 3)     nu = [u, v, r] (body frame)                      m/s, rad/s
vsp_position    (N, 2)     q, VSP position                                  m
vsp_velocity    (N, 2)     p, VSP velocity                                  m/s
psi_d           (N,)       desired heading                                  rad
nu_e            (N, 3)     Levant state (eq. 51)                            m/s, rad/s
nu_g            (N, 3)     Levant state (eq. 51)                            m/s^2, rad/s^2
nu_hat          (N, 3)     SPEM estimate of nu (eq. 53)                     m/s, rad/s
weights         (N, 3, P)  RBF weights W^T (eq. 54): row a = output axis a  m/s^2
integrals       (N, 4)     [int|e1|, int t|e1|, int|e_f|, int t|e_f|] dt    see INTEGRALS
thrust          (N, 3)     tau_a, the thrusters' state (lag; actuators)     N, N, N m
windup          (N, 3)     zeta, the anti-windup auxiliary state            m/s, rad/s
sensor_bias     (N, 6)     Gauss-Markov bias of [eta, nu] (sensors)         SI of each
current_offset  (2,)       Gauss-Markov offsets [dV, dbeta] of the current  m/s, rad
==============  =========  ===============================================  ===========

The last four fields are zero and untouched unless their scenario sections switch them on
(``[actuator] time_constant``, ``anti_windup``, ``[sensors] bias_std``, ``[current]
speed_std`` / ``direction_std``); they sit after the paper's fields, so the paper's offsets do
not depend on them. ``thrust`` and ``windup`` are integrated with the rest of the vehicle
block (RK4); ``sensor_bias`` and ``current_offset`` are discrete: held over a sample period
and stepped exactly at its end (:mod:`flotilla.vehicles.sensors`, :mod:`flotilla.ocean.current`).

The integrator works on one flat float64 vector in this field order; :func:`unpack` is the
only place that knows the offsets and returns views (no copy), so writing into a
:class:`State` of :func:`empty_state` fills the flat vector. Inside a step the engine works
on structure-of-arrays copies (axis first, agents contiguous: lanes = agents), gathered and
scattered by :func:`load_vehicles` / :func:`store_vehicles` and :func:`load_vsps` /
:func:`store_vsps`; the rows of the vehicle block are the slices below.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..vmath import flat, jit, jit_alloc, jit_stage, view


class State(NamedTuple):
    pose: np.ndarray
    velocity: np.ndarray
    vsp_position: np.ndarray
    vsp_velocity: np.ndarray
    psi_d: np.ndarray
    nu_e: np.ndarray
    nu_g: np.ndarray
    nu_hat: np.ndarray
    weights: np.ndarray
    integrals: np.ndarray
    thrust: np.ndarray
    windup: np.ndarray
    sensor_bias: np.ndarray
    current_offset: np.ndarray


#: Integral columns of ``State.integrals`` (units m s, m s^2, m/s, m: the norms mix axes).
INTEGRALS = ("tracking_iae", "tracking_itae", "learning_iae", "learning_itae")

#: First rows of the fields of the vehicle block (NV, N) of a step, the per-agent state the
#: RK4 stages carry: pose, nu, nu_e, nu_g, nu_hat (3 rows each), the integrals (4 rows), the
#: thrusters' state tau_a and the anti-windup state zeta (3 rows each).
POSE, NU, NU_E, NU_G, NU_HAT, INTEG, THRUST, WINDUP, NV = 0, 3, 6, 9, 12, 15, 19, 22, 25
#: Rows of the VSP block (5, N): q (2 rows), psi_d, p (2 rows). Rows VSP_Q..VSP_Q + 3 are
#: eta_d = [q, psi_d]; in the block's derivative the same rows hold [p, psi_d_dot] = eta_d_dot
#: and rows VSP_P..VSP_P + 2 hold tau.
VSP_Q, VSP_PSI, VSP_P, NVSP = 0, 2, 3, 5


@jit
def state_size(n, n_rbf):
    """Length of the flat state vector for n agents and n_rbf nodes."""
    return n * (3 + 3 + 2 + 2 + 1 + 3 + 3 + 3 + 3 * n_rbf + 4 + 3 + 3 + 6) + 2


@jit_stage
def unpack(x, n, n_rbf):
    """Views of the flat vector x as a :class:`State`."""
    a = 0
    pose = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    velocity = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    q = view(x[a:a + 2 * n], (n, 2))
    a += 2 * n
    p = view(x[a:a + 2 * n], (n, 2))
    a += 2 * n
    psi_d = x[a:a + n]
    a += n
    nu_e = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    nu_g = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    nu_hat = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    weights = view(x[a:a + 3 * n_rbf * n], (n, 3, n_rbf))
    a += 3 * n_rbf * n
    integrals = view(x[a:a + 4 * n], (n, 4))
    a += 4 * n
    thrust = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    windup = view(x[a:a + 3 * n], (n, 3))
    a += 3 * n
    sensor_bias = view(x[a:a + 6 * n], (n, 6))
    a += 6 * n
    current_offset = x[a:a + 2]
    return State(pose, velocity, q, p, psi_d, nu_e, nu_g, nu_hat, weights, integrals, thrust,
                 windup, sensor_bias, current_offset)


@jit_stage
def agents_of(s, first, count):
    """The :class:`State` views of agents first .. first + count - 1 of s (the same memory; the
    fleet's discrete state ``current_offset`` as it is): a block of agents of the step
    (engine.step). Slices of the leading axis keep the views C-contiguous, so the block's
    State has the type of the whole one."""
    end = first + count
    return State(s.pose[first:end], s.velocity[first:end], s.vsp_position[first:end],
                 s.vsp_velocity[first:end], s.psi_d[first:end], s.nu_e[first:end],
                 s.nu_g[first:end], s.nu_hat[first:end], s.weights[first:end],
                 s.integrals[first:end], s.thrust[first:end], s.windup[first:end],
                 s.sensor_bias[first:end], s.current_offset)


@jit_alloc
def empty_state(n, n_rbf):
    """A zero flat vector and its :class:`State` views."""
    x = np.zeros(state_size(n, n_rbf))
    return x, unpack(x, n, n_rbf)


@jit
def copy_into(dst, src):
    """dst[...] = src for two C-contiguous arrays of the same shape, as one loop over their
    flat views (vmath.flat). Numba compiles a slice assignment as a general broadcasting copy
    with an overlap check (a batch's copy of one sample took 6 s of compile time that way),
    and without reference counting it cannot compile one at all."""
    d, s = flat(dst), flat(src)
    for k in range(s.shape[0]):
        d[k] = s[k]


@jit
def load_vehicles(s, y):
    """The vehicle block y (NV, N) from the State views s (rows: module constants)."""
    for i in range(s.pose.shape[0]):
        for a in range(3):
            y[POSE + a, i] = s.pose[i, a]
            y[NU + a, i] = s.velocity[i, a]
            y[NU_E + a, i] = s.nu_e[i, a]
            y[NU_G + a, i] = s.nu_g[i, a]
            y[NU_HAT + a, i] = s.nu_hat[i, a]
            y[THRUST + a, i] = s.thrust[i, a]
            y[WINDUP + a, i] = s.windup[i, a]
        for a in range(4):
            y[INTEG + a, i] = s.integrals[i, a]


@jit
def store_vehicles(y, s):
    """Write the vehicle block y (NV, N) into the State views s."""
    for i in range(s.pose.shape[0]):
        for a in range(3):
            s.pose[i, a] = y[POSE + a, i]
            s.velocity[i, a] = y[NU + a, i]
            s.nu_e[i, a] = y[NU_E + a, i]
            s.nu_g[i, a] = y[NU_G + a, i]
            s.nu_hat[i, a] = y[NU_HAT + a, i]
            s.thrust[i, a] = y[THRUST + a, i]
            s.windup[i, a] = y[WINDUP + a, i]
        for a in range(4):
            s.integrals[i, a] = y[INTEG + a, i]


@jit
def load_vsps(s, q, p, psi_d):
    """VSP positions q, velocities p (2, N) and psi_d (N,) from the State views s."""
    for i in range(s.pose.shape[0]):
        for a in range(2):
            q[a, i] = s.vsp_position[i, a]
            p[a, i] = s.vsp_velocity[i, a]
        psi_d[i] = s.psi_d[i]


@jit
def store_vsps(q, p, psi_d, s):
    """Write VSP positions, velocities and psi_d into the State views s."""
    for i in range(s.pose.shape[0]):
        for a in range(2):
            s.vsp_position[i, a] = q[a, i]
            s.vsp_velocity[i, a] = p[a, i]
        s.psi_d[i] = psi_d[i]


# ---------------------------------------------------------------------------------------------
# Failure codes
# ---------------------------------------------------------------------------------------------

OK, LEFT_FUNNEL, ENTERED_OBSTACLE, VSP_STALLED, DIVERGED, COLLISION = 0, 1, 2, 3, 4, 5
KIND_NAMES = {LEFT_FUNNEL: "left_funnel", ENTERED_OBSTACLE: "entered_obstacle",
              VSP_STALLED: "vsp_stalled", DIVERGED: "diverged", COLLISION: "collision"}
AXES = ("x", "y", "psi")


# ---------------------------------------------------------------------------------------------
# Monitors and record
# ---------------------------------------------------------------------------------------------

class Monitor(NamedTuple):
    """Running extrema and timers over every integration step (mutated by the loop)."""

    min_obstacle: np.ndarray  #: (K,) min |eta_xy - O_k| over agents and steps, m
    min_obstacle_agent: np.ndarray  #: (K,) int, 0-based agent of that minimum
    min_pair: np.ndarray  #: (1,) min inter-agent distance of the AUVs, m
    min_pair_agents: np.ndarray  #: (2,) int, 0-based pair
    min_pair_time: np.ndarray  #: (1,) time of that minimum, s
    error_min: np.ndarray  #: (N, 3) min e1 over t >= transient
    error_max: np.ndarray  #: (N, 3) max e1 over t >= transient
    last_unsettled: np.ndarray  #: (N,) last time some |e1_j| > band (-1: never)
    funnel_margin: np.ndarray  #: (1,) min (m - |e1|)/m
    grid_out_time: np.ndarray  #: (N,) time with nu outside the RBF grid box, s
    stall_timer: np.ndarray  #: (N,) current time below stall_speed, s
    stall_onset: np.ndarray  #: (N,) time a stall event began (NaN: none)
    max_heading_rate: np.ndarray  #: (N,) max |psi_d_dot|, rad/s
    max_control: np.ndarray  #: (N, 3) max |mu|
    grid_out_late: np.ndarray  #: (N,) time with nu outside the RBF grid box at t >= transient
    saturated_time: np.ndarray  #: (N,) time with some axis of the applied force at its limit, s
    max_applied: np.ndarray  #: (N, 3) max |tau| (applied force)
    control_energy: np.ndarray  #: (N,) sum over steps of |tau . nu| dt, J
    measured_outside: np.ndarray  #: (N,) time the measured error was at the funnel wall, s
    #: (COLLISION_CAPACITY, 6) the first hull overlaps: [agent i, agent j (i < j, 0-based),
    #: onset time, least distance, its time, end time (NaN while the hulls still overlap)]
    collision_events: np.ndarray
    collision_count: np.ndarray  #: (1,) int64 overlaps begun (also beyond the capacity)
    collision_seen: np.ndarray  #: (COLLISION_CAPACITY,) bool scratch of one step's check
    safety_time: np.ndarray  #: (N,) time the safety filter changed the agent's command, s
    safety_infeasible: np.ndarray  #: (N,) time its barriers could not all be met, s


#: How many hull overlaps a run keeps in detail (metrics.json ``collisions``); more are
#: counted (``collision_count``) but not listed.
COLLISION_CAPACITY = 256


def new_monitor(n: int, k: int) -> Monitor:
    return Monitor(
        np.full(k, np.inf), np.zeros(k, np.int64), np.full(1, np.inf), np.zeros(2, np.int64),
        np.zeros(1), np.full((n, 3), np.inf), np.full((n, 3), -np.inf), np.full(n, -1.0),
        np.full(1, np.inf), np.zeros(n), np.zeros(n), np.full(n, np.nan), np.zeros(n),
        np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros(n), np.zeros(n),
        np.full((COLLISION_CAPACITY, 6), np.nan), np.zeros(1, np.int64),
        np.zeros(COLLISION_CAPACITY, np.bool_), np.zeros(n), np.zeros(n))


class Record(NamedTuple):
    """Saved samples of one chunk (time on the leading axis, then agents)."""

    time: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    desired_pose: np.ndarray
    tracking_error: np.ndarray
    funnel: np.ndarray
    control: np.ndarray
    virtual_control: np.ndarray
    vsp_position: np.ndarray
    vsp_velocity: np.ndarray
    f: np.ndarray
    f_estimate: np.ndarray
    prediction_error: np.ndarray
    weight_norm: np.ndarray
    integrals: np.ndarray
    applied_control: np.ndarray  #: tau = sat(mu), the force the thrusters apply
    measured_pose: np.ndarray  #: eta_m, the pose the controller sees (vehicles.sensors)


@jit_alloc
def new_record(n_save, n):
    z3 = np.zeros((n_save, n, 3))
    return Record(np.zeros(n_save), z3.copy(), z3.copy(), z3.copy(), z3.copy(), np.zeros(n_save),
                  z3.copy(), z3.copy(), np.zeros((n_save, n, 2)), np.zeros((n_save, n, 2)),
                  z3.copy(), z3.copy(), z3.copy(), np.zeros((n_save, n)), np.zeros((n_save, n, 4)),
                  z3.copy(), z3.copy())


@jit_alloc
def truncate(rec, j):
    """The first j samples of a record (views)."""
    return Record(rec.time[:j], rec.pose[:j], rec.velocity[:j], rec.desired_pose[:j],
                  rec.tracking_error[:j], rec.funnel[:j], rec.control[:j], rec.virtual_control[:j],
                  rec.vsp_position[:j], rec.vsp_velocity[:j], rec.f[:j], rec.f_estimate[:j],
                  rec.prediction_error[:j], rec.weight_norm[:j], rec.integrals[:j],
                  rec.applied_control[:j], rec.measured_pose[:j])


def concat_records(records: list) -> Record:
    return Record(*[np.concatenate([getattr(r, f) for r in records]) for f in Record._fields])


# ---------------------------------------------------------------------------------------------
# The engine's parameters
# ---------------------------------------------------------------------------------------------

#: Fleets with at least this many agents use the cell list (below it all pairs are cheaper).
CELL_MIN = 64


class EngineParams(NamedTuple):
    """:class:`~flotilla.params.Params` as the compiled step reads it (:func:`prepare`):
    derived values computed once (M^-1, R2(psi_r) l_i, cos of the remedy angle, kc3 lx^kr,
    the RBF grid axes), arrays in the engine's (axis, agent) layout. SI units."""

    mass: np.ndarray  #: (3, N) kg, kg, kg m^2: each agent's diagonal of M
    inv_mass: np.ndarray  #: (3, N) 1/mass
    damp_lin: np.ndarray  #: (3, N)
    damp_quad: np.ndarray  #: (3, N)
    slot_offset: np.ndarray  #: (2, N) R2(psi_r) l_i, m
    ref_position: np.ndarray  #: (2,) q_r(0), m
    ref_velocity: np.ndarray  #: (2,) p_r, m/s
    obstacles: np.ndarray  #: (K, 3) [O_x, O_y, R_k], m
    c1: float
    c2: float
    k_rep: float
    r_safe: float
    remedy: bool
    saddle_gain: float
    cos_saddle: float  #: cos(saddle_angle)
    funnel_kb: float
    funnel_kl: float
    funnel_kz: float
    k1: float
    kc1: float
    kr: float
    k2: float
    kc2: float
    lev_ka: float
    lev_kb: float
    k3: float
    kc3_lx: float  #: kc3 lx^kr (eq. 53)
    c_lx: float  #: composite * lx (eq. 54)
    lam: float
    k4: float
    rbf_width: float
    centres: np.ndarray  #: (P, 3) RBF centres
    separable: bool  #: the centres are a u-major tensor grid (learning.rbf)
    axis_u: np.ndarray  #: grid axes of the centres, or length 1 (unused) when not separable
    axis_v: np.ndarray
    axis_r: np.ndarray
    use_cells: bool  #: N >= cell_min: cell list for the repulsion and the min distance
    current: np.ndarray  #: (2,) water velocity over ground, m/s (ocean.current)
    use_current: bool  #: the current is not zero (or varies)
    max_force: np.ndarray  #: (3,) thrust limits, N, N, N m (vehicles.actuators)
    use_limits: bool  #: the applied force is not the command: some limit is finite, or a lag
    pose_std: np.ndarray  #: (3,) measurement noise (vehicles.sensors)
    velocity_std: np.ndarray  #: (3,)
    sensor_rate: float  #: noise samples per second
    sensor_seed: int
    use_sensors: bool  #: some std (white or bias) is not zero
    bias_std: np.ndarray  #: (6,) stationary std of the Gauss-Markov bias of [eta, nu]
    bias_decay: float  #: a = exp(-1 / (rate T_b)), the bias's factor per sample
    use_bias: bool  #: some bias_std is not zero
    current_speed: float  #: mean V, m/s
    current_direction: float  #: mean beta, rad
    current_std: np.ndarray  #: (2,) stationary std of [dV, dbeta]
    current_decay: float  #: exp(-1 / (rate T_c)), the variation's factor per sample
    current_rate: float  #: variation samples per second
    current_seed: int
    use_variation: bool  #: the current varies (some current_std is not zero)
    thrust_tau: float  #: thruster lag T, s
    max_rate: np.ndarray  #: (3,) |d tau_a/dt| limits
    use_lag: bool  #: T > 0: the thrusters' state tau_a is integrated
    use_windup: bool  #: the anti-windup auxiliary system is on
    windup_gain: float  #: K_zeta, 1/s
    windup_threshold: float  #: sigma, m/s
    windup_chen: bool  #: with Chen, Ge and Ren's nonlinear term (anti_windup = "chen")
    hull_radius: np.ndarray  #: (N,) radius of the disc containing each hull, m (0: unchecked)
    hull_max: float  #: the largest hull radius, m
    use_collisions: bool  #: some hull radius is > 0: overlaps are monitored every step
    obstacle_waypoints: np.ndarray  #: (K, P, 2) obstacle tracks (formation.obstacles)
    obstacle_times: np.ndarray  #: (K, P)
    obstacle_points: np.ndarray  #: (K,) int64
    obstacle_velocity: np.ndarray  #: (K, 2)
    use_moving: bool  #: some obstacle moves: its centre is evaluated at every stage's time
    braking: bool  #: Ge and Cui's braking-distance term (formation.potential)
    inv_2a: float  #: 1 / (2 a_max), s^2/m
    general_slots: bool  #: a curved path or formation changes: slots by slot_states
    use_path: bool  #: the TRP follows ``path`` (formation.paths), not the straight line
    path: tuple  #: formation.paths.PathTable (a line's table when unused)
    path_speed: float  #: m/s
    ref_heading: float  #: psi_r of the straight line, rad
    offsets: np.ndarray  #: (N, 2) l_i in the formation frame (unrotated), m
    change_times: np.ndarray  #: (C,) times of the formation changes, s
    change_blend: np.ndarray  #: (C,) their blend times, s
    change_offsets: np.ndarray  #: (C, N, 2) the offsets after each change, m
    feedforward: bool  #: the slot's acceleration enters eq. 44
    use_safety: bool  #: the safety-barrier filter on the commanded motion (control.safety)
    safety_margin: float  #: m
    safety_k0: float  #: 1/s^2
    safety_k1: float  #: 1/s
    safety_obstacles: bool
    safety_robust: float  #: m/s^2
    safety_spem: bool  #: predict the acceleration with the SPEM's correction (eq. 53) too
    #: agents per block of the vehicles' stages (engine.step, :func:`agent_block`); N: one block
    agent_block: int


#: The most bytes a block of agents should touch in one step (:func:`agent_block`): within the
#: last-level cache of one core's share (measured on the 2-core AMD EPYC before blocks: a
#: fleet of 300, 3.9 MB a step, ran at 3.8 us per agent and step, one of 1000 at 5.8 us).
BLOCK_BYTES = 2 * 2 ** 20


def agent_block(n: int, n_rbf: int, whole_fleet: bool) -> int:
    """Agents per block of the vehicles' stages (engine.step): N (one block) when the fleet's
    step touches at most :data:`BLOCK_BYTES` or a feature needs the whole fleet at once
    (``whole_fleet``: the safety filter couples the agents' commands; the sensors' noise and the
    current's variation are drawn for all agents between two steps); otherwise the fewest
    blocks within it (at least 32 agents a block, which is more than the budget for P > 800),
    of equal size: ceil(N / blocks) (the last block ends at agent N and may
    overlap the one before it, whose agents it then computes again, bit for bit). An agent's
    step touches about 8 (10 P + 150) bytes: the features of four stages (4 P), its weights
    before and after (6 P) and some 150 rows of stage signals."""
    if whole_fleet:
        return n
    largest = max(32, BLOCK_BYTES // (8 * (10 * n_rbf + 150)))
    blocks = -(-n // largest)
    return -(-n // blocks)


def prepare(p, cell_min: int = CELL_MIN, separable: bool = True,
            block: int | None = None) -> EngineParams:
    """The :class:`EngineParams` of ``p`` (Params). ``cell_min``: fleets this large use the
    cell list; ``separable=False`` forces the direct RBF form (tests); ``block``: agents per
    block of the vehicles' stages instead of :func:`agent_block`'s (tests: any block gives the
    same numbers bit for bit), at most N."""
    from ..learning.grid import grid_axes

    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    axes = grid_axes(p.rbf_centres) if separable else None
    one = np.zeros(1)
    au, av, ar = axes if axes is not None else (one, one, one)
    n = p.offsets.shape[0]
    agents = lambda a: f64(np.broadcast_to(np.asarray(a, np.float64).reshape(-1, 3),  # noqa: E731
                                           (n, 3)).T)  # (3, N): one column per agent
    mass = agents(p.mass)
    with np.errstate(divide="ignore", over="ignore"):  # a zero or tiny mass gives inf (diverges)
        inv_mass = f64(1.0 / mass)
    world = _world_fields(p, f64)
    ep = EngineParams(*_paper_fields(p, f64, agents, mass, inv_mass, axes, au, av, ar,
                                     cell_min, n), *world, 0)
    whole = ep.use_safety or ep.use_sensors or ep.use_variation
    if block is None:
        block = agent_block(n, p.rbf_centres.shape[0], whole)
    elif not (1 <= block <= n) or (whole and block != n):
        raise ValueError(f"block = {block}: agents per block must be 1..{n}, and {n} with the "
                         "safety filter, sensors or a varying current")
    return writable(ep._replace(agent_block=int(block)))


def writable(value):
    """``value`` with every array in it (in nested tuples too) writable: Numba types a
    read-only array apart from a writable one (``readonly array``), so one read-only field (a
    broadcast view: one agent, or a radius given per agent) would compile the whole engine
    again for that run (a minute)."""
    if isinstance(value, np.ndarray):
        return value if value.flags.writeable else np.require(value, requirements="W")
    if isinstance(value, tuple):
        items = [writable(v) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value


def _paper_fields(p, f64, agents, mass, inv_mass, axes, au, av, ar, cell_min, n):
    """The fields of the paper's closed loop."""
    from ..formation.reference import slot_offsets

    return (
        mass, inv_mass, agents(p.damp_lin), agents(p.damp_quad),
        slot_offsets(f64(p.offsets), float(p.ref_heading)), f64(p.ref_position),
        f64(p.ref_velocity), f64(p.obstacles).reshape(-1, 3),
        float(p.c1), float(p.c2), float(p.k_rep), float(p.r_safe), bool(p.saddle_remedy == 1),
        float(p.saddle_gain), float(np.cos(p.saddle_angle)), float(p.funnel_kb),
        float(p.funnel_kl), float(p.funnel_kz), float(p.k1), float(p.kc1), float(p.kr),
        float(p.k2), float(p.kc2), float(p.lev_ka), float(p.lev_kb), float(p.k3),
        float(p.kc3 * p.lx ** p.kr), float(p.composite * p.lx), float(p.lam), float(p.k4),
        float(p.rbf_width), f64(p.rbf_centres), axes is not None, f64(au), f64(av), f64(ar),
        bool(n >= cell_min))


def _world_fields(p, f64):
    """The fields of the ocean, actuator and sensor sections (each off by default)."""
    variation = bool(np.any(np.asarray(p.current_std) > 0.0))
    lag = float(p.thrust_time_constant) > 0.0
    bias = bool(np.any(np.asarray(p.bias_std) > 0.0))
    return (
        f64(p.current), bool(np.any(np.asarray(p.current) != 0.0) or variation),
        f64(p.max_force), bool(np.any(np.isfinite(p.max_force)) or lag), f64(p.pose_std),
        f64(p.velocity_std), float(p.sensor_rate), int(p.sensor_seed),
        bool(np.any(np.asarray(p.pose_std) > 0) or np.any(np.asarray(p.velocity_std) > 0)
             or bias),
        f64(p.bias_std), float(np.exp(-1.0 / (p.sensor_rate * p.bias_time_constant))), bias,
        float(p.current_speed), float(p.current_direction), f64(p.current_std),
        float(np.exp(-1.0 / (p.current_rate * p.current_time_constant))),
        float(p.current_rate), int(p.current_seed), variation,
        float(p.thrust_time_constant), f64(p.max_rate), lag, bool(p.anti_windup >= 1),
        float(p.anti_windup_gain), float(p.anti_windup_threshold), bool(p.anti_windup == 2),
        *_hull_fields(p, f64), *_obstacle_fields(p, f64), *_slot_fields(p, f64))


def _hull_fields(p, f64):
    n = p.offsets.shape[0]
    radius = f64(np.broadcast_to(np.asarray(p.hull_radius, np.float64), (n,)))
    return radius, float(radius.max(initial=0.0)), bool(np.any(radius > 0.0))


def _obstacle_fields(p, f64):
    k = np.asarray(p.obstacles).reshape(-1, 3).shape[0]
    if p.obstacle_waypoints is None:  # fixed: a track of one waypoint, the centre
        wp = f64(np.asarray(p.obstacles, np.float64).reshape(-1, 3)[:, None, :2])
        times, counts, vel = np.zeros((k, 1)), np.ones(k, np.int64), np.zeros((k, 2))
    else:
        wp, times = f64(p.obstacle_waypoints), f64(p.obstacle_times)
        counts = np.ascontiguousarray(p.obstacle_points, np.int64)
        vel = f64(p.obstacle_velocity)
    moving = bool(np.any(counts > 1) or np.any(vel != 0.0))
    return (wp, f64(times), counts, vel, moving, bool(p.moving_obstacle_term == 1 and moving),
            float(0.5 / p.max_deceleration))


def _slot_fields(p, f64):
    from ..formation.paths import build_line

    n = p.offsets.shape[0]
    use_path = p.path is not None
    table = p.path if use_path else build_line([0.0, 0.0], 0.0)[0]
    times = f64(np.asarray(p.change_times, np.float64).reshape(-1))
    changes = f64(np.asarray(p.change_offsets, np.float64).reshape(times.size, n, 2))
    general = bool(use_path or times.size > 0)
    return (general, use_path, type(table)(*[f64(a) for a in table]), float(p.path_speed),
            float(p.ref_heading), f64(p.offsets), times,
            f64(np.asarray(p.change_blend, np.float64).reshape(-1)), changes,
            bool(p.feedforward), bool(p.safety == 1), float(p.safety_margin),
            float(p.safety_k0), float(p.safety_k1), bool(p.safety_obstacles),
            float(p.safety_robust), bool(p.safety_prediction == 1))


__all__ = ["State", "agents_of", "agent_block", "BLOCK_BYTES", "writable", "copy_into", "INTEGRALS", "state_size", "unpack", "empty_state", "Monitor", "new_monitor",
           "Record", "new_record", "truncate", "concat_records", "EngineParams", "prepare",
           "OK", "LEFT_FUNNEL", "ENTERED_OBSTACLE", "VSP_STALLED", "DIVERGED", "COLLISION",
           "KIND_NAMES", "COLLISION_CAPACITY",
           "AXES", "CELL_MIN", "POSE", "NU", "NU_E", "NU_G", "NU_HAT", "INTEG", "THRUST", "WINDUP", "NV", "VSP_Q",
           "VSP_PSI", "VSP_P", "NVSP"]
