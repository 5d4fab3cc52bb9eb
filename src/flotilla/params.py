"""Numerical parameters of the closed loop, as seen by the compiled core.

:class:`Params` is a frozen NamedTuple of float64 scalars and arrays (Numba takes it as one
argument). It is built from a validated :class:`flotilla.scenario.Scenario`; derived values
(RBF centres) are computed there, never stored as defaults. The three methods of the paper
are three values of this tuple (:func:`method_params`), not three code paths.

:class:`Watch` holds what the loop monitors but the dynamics do not use.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

METHODS = ("CNL-FC", "CNL", "NNL")
#: ``saddle_remedy`` codes (formation.potential): the printed law, or the tangential remedy.
REMEDY_NONE = 0
REMEDY_TANGENTIAL = 1


class Params(NamedTuple):
    """Closed-loop parameters. SI units; agents on the leading axis of ``offsets``."""

    mass: np.ndarray  #: (3,) [m11, m22, m33], kg, kg, kg m^2
    damp_lin: np.ndarray  #: (3,) linear damping, N s/m, N s/m, N m s/rad
    damp_quad: np.ndarray  #: (3,) quadratic damping, N s^2/m^2, ..., N m s^2/rad^2
    c1: float  #: VSP position gain, 1/s^2 (eq. 44)
    c2: float  #: VSP velocity gain, 1/s (eq. 44)
    k_rep: float  #: potential strength k_s, m^3/s^2 (eq. 13)
    r_safe: float  #: potential radius R_s, m (eq. 13)
    offsets: np.ndarray  #: (N, 2) formation offsets l_i, m (eq. 42)
    ref_position: np.ndarray  #: (2,) q_r at t = 0, m
    ref_velocity: np.ndarray  #: (2,) p_r, m/s
    ref_heading: float  #: psi_r, rad (constant)
    obstacles: np.ndarray  #: (K, 3) rows [O_x, O_y, R_k], m
    saddle_remedy: int  #: 0 = printed law, 1 = tangential remedy (formation.potential)
    saddle_gain: float  #: tangential / radial magnitude ratio of the remedy
    saddle_angle: float  #: half-angle of the cone where the remedy acts, rad
    funnel_kb: float  #: funnel amplitude, m (eq. 48)
    funnel_kl: float  #: funnel decay rate, 1/s
    funnel_kz: float  #: funnel floor, m
    k1: float  #: eq. 49 linear gain, 1/s
    kc1: float  #: eq. 49 finite-time gain
    kr: float  #: finite-time exponent, 0 < kr < 1
    k2: float  #: eq. 50 linear gain, 1/s
    kc2: float  #: eq. 50 finite-time gain
    lev_ka: float  #: Levant gain kappa_1 (eq. 51)
    lev_kb: float  #: Levant gain kappa_2 (eq. 51)
    k3: float  #: SPEM linear gain, 1/s (eq. 53)
    lx: float  #: prediction-error weight lambda_chi (eqs. 53-54)
    kc3: float  #: SPEM finite-time gain (eq. 53)
    lam: float  #: learning rate lambda (eq. 54)
    k4: float  #: weight leakage (eq. 54)
    composite: float  #: 1.0: weight law with e2 + lx chi; 0.0: e2 only (NNL)
    rbf_centres: np.ndarray  #: (P, 3) RBF centres on (u, v, r)
    rbf_width: float  #: RBF width J (eq. 7)
    #: (2,) water velocity over ground V [cos beta, sin beta], m/s (earth frame; ocean.current)
    current: np.ndarray = np.zeros(2)
    #: (3,) thrust limits [X, Y, N], N, N, N m; inf: none (vehicles.actuators)
    max_force: np.ndarray = np.full(3, np.inf)
    #: (3,) std of the pose measurement noise, m, m, rad; 0: exact (vehicles.sensors)
    pose_std: np.ndarray = np.zeros(3)
    #: (3,) std of the velocity measurement noise, m/s, m/s, rad/s
    velocity_std: np.ndarray = np.zeros(3)
    sensor_rate: float = 100.0  #: noise samples per second (the scenario's rate, or 1/dt)
    sensor_seed: int = 0  #: key of the counter-based noise
    #: (6,) stationary std of the Gauss-Markov bias of [eta, nu]; 0: none (vehicles.sensors)
    bias_std: np.ndarray = np.zeros(6)
    bias_time_constant: float = 100.0  #: correlation time of the bias, s
    current_speed: float = 0.0  #: mean speed V of the current, m/s (ocean.current)
    current_direction: float = 0.0  #: mean direction beta, rad
    #: (2,) stationary std of the Gauss-Markov offsets of [V, beta], m/s, rad; 0: constant
    current_std: np.ndarray = np.zeros(2)
    current_time_constant: float = 600.0  #: correlation time of the current's variation, s
    current_seed: int = 0  #: key of the current's variation
    current_rate: float = 100.0  #: variation samples per second (1/dt: every step)
    thrust_time_constant: float = 0.0  #: first-order thruster lag T, s; 0: none
    #: (3,) limit on |d tau_a/dt|, N/s, N/s, N m/s; inf: none (needs T > 0)
    max_rate: np.ndarray = np.full(3, np.inf)
    #: 0: plain clipping; 1: the auxiliary system; 2: with Chen, Ge and Ren's nonlinear term
    #: (control.anti_windup)
    anti_windup: int = 0
    anti_windup_gain: float = 1.0  #: K_zeta of the auxiliary system, 1/s
    anti_windup_threshold: float = 1e-3  #: sigma of the auxiliary system, m/s
    #: radius of the disc containing each hull, m: a scalar or (N,); 0: no collision check
    hull_radius: np.ndarray = np.zeros(1)
    #: obstacle tracks (formation.obstacles): (K, P, 2) waypoints (the first: the centre at
    #: t = 0), (K, P) the times they are reached, (K,) how many, (K, 2) the velocity after
    #: the last one. None: every obstacle fixed (the paper).
    obstacle_waypoints: np.ndarray | None = None
    obstacle_times: np.ndarray | None = None
    obstacle_points: np.ndarray | None = None
    obstacle_velocity: np.ndarray | None = None
    moving_obstacle_term: int = 0  #: 0: none; 1: Ge and Cui's braking distance
    max_deceleration: float = 0.5  #: a_max of the braking distance, m/s^2
    #: the TRP's path (formation.paths.PathTable); None: the straight line of ref_position,
    #: ref_velocity and ref_heading (the paper)
    path: tuple | None = None
    path_speed: float = 1.0  #: speed along the path, m/s
    feedforward: bool = True  #: the slot's acceleration enters eq. 44 (curved path, changes)
    safety: int = 0  #: 1: the safety-barrier filter (control.safety)
    safety_margin: float = 0.5  #: m, added to r_i + r_j
    safety_k0: float = 25.0  #: 1/s^2
    safety_k1: float = 10.0  #: 1/s
    safety_obstacles: bool = True  #: the obstacle discs are barriers too
    safety_robust: float = 0.0  #: robust margin, m/s^2
    safety_prediction: int = 1  #: 0: f_hat (the network); 1: f_hat + the SPEM's correction
    #: formation changes: (C,) times, (C,) blend times, (C, N, 2) offsets after each change
    change_times: np.ndarray = np.zeros(0)
    change_blend: np.ndarray = np.zeros(0)
    change_offsets: np.ndarray = np.zeros((0, 0, 2))


class Watch(NamedTuple):
    """What the compiled loop monitors (not part of the dynamics)."""

    stall_speed: float  #: m/s; a VSP slower than this is stalling
    stall_time: float  #: s; stalling this long is a stall event
    stall_ends_run: bool  #: whether a stall event ends the run
    transient: float  #: s; error ranges are taken over t >= transient
    settle_band: float  #: settling band on |e1| components (m, m, rad)
    grid_lo: np.ndarray  #: (3,) lower corner of the RBF grid
    grid_hi: np.ndarray  #: (3,) upper corner of the RBF grid
    collision_ends_run: bool = False  #: a hull overlap is a failure that ends the run


def method_params(p: Params, method: str) -> Params:
    """The paper's three methods as parameter settings (section 6; docs/reading.md, section 7).

    ``CNL-FC``: unchanged. ``CNL``: finite-time terms off (kc1 = kc2 = kc3 = 0).
    ``NNL``: weights learn from the tracking error only (composite = 0).
    """
    if method == "CNL-FC":
        return p
    if method == "CNL":
        return p._replace(kc1=0.0, kc2=0.0, kc3=0.0)
    if method == "NNL":
        return p._replace(composite=0.0)
    raise ValueError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
