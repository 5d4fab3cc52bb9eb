"""The compiled simulation loop and its Python driver.

The loop integrates the closed loop of all agents with fixed-step RK4 for a *chunk* of steps
inside compiled code; Python only sees chunk boundaries (progress, early stop, saving).
After every step the loop checks for failures (computed as flags, never raised):

===================  =========================================================================
kind                 condition (checked on the state after every integration step)
===================  =========================================================================
``diverged``         a non-finite number in the state
``left_funnel``      some |e1 component| >= m(t) (the output constraint of eq. 48)
``entered_obstacle`` a VSP inside an obstacle disc, |q_i - O_k| <= R_k
``vsp_stalled``      a VSP slower than ``stall_speed`` for ``stall_time`` seconds in a row
                     (ends the run only if ``stall_ends_run``; else recorded and the run goes on)
===================  =========================================================================

A step that turns the state non-finite is re-integrated from the last good state in 16 RK4
sub-steps, so that leaving the funnel inside a step is reported as ``left_funnel`` at the
sub-step where it happened rather than as ``diverged``. Near the funnel wall the barrier
z1 = atanh(e1/m) is singular and the control demand unbounded, so a sub-step that still turns
non-finite from a state within ``BOUNDARY_MARGIN`` (2 %) of the wall is also ``left_funnel``.
"""

from __future__ import annotations

import time as _time
from typing import Callable, NamedTuple

import numpy as np
from numba import njit

from .closed_loop import Outputs, closed_loop, rhs
from . import faults as _faults
from .errors import FailureEvent
from .formation.potential import obstacle_distances
from .integrate import rk4, rk4_from_k1
from .params import Params, Watch
from .state import empty_state, unpack

OK, LEFT_FUNNEL, ENTERED_OBSTACLE, VSP_STALLED, DIVERGED = 0, 1, 2, 3, 4
KIND_NAMES = {LEFT_FUNNEL: "left_funnel", ENTERED_OBSTACLE: "entered_obstacle",
              VSP_STALLED: "vsp_stalled", DIVERGED: "diverged"}
AXES = ("x", "y", "psi")
SUBSTEPS = 16
#: A non-finite step from a state whose smallest funnel margin (m - |e1|)/m is below this is
#: reported as ``left_funnel`` (the barrier z1 = atanh(e1/m) is singular at the wall).
BOUNDARY_MARGIN = 0.02

#: The RK4 step of the closed loop (cached inside :func:`run_chunk`), and the same step given
#: its first stage, which :func:`observe` has already computed at the end of the last step.
rk4_step = rk4(rhs)
rk4_step_from_k1 = rk4_from_k1(rhs)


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


def new_monitor(n: int, k: int) -> Monitor:
    return Monitor(
        np.full(k, np.inf), np.zeros(k, np.int64), np.full(1, np.inf), np.zeros(2, np.int64),
        np.zeros(1), np.full((n, 3), np.inf), np.full((n, 3), -np.inf), np.full(n, -1.0),
        np.full(1, np.inf), np.zeros(n), np.zeros(n), np.full(n, np.nan), np.zeros(n),
        np.zeros((n, 3)))


class Record(NamedTuple):
    """Saved samples of one chunk (time on the leading axis)."""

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


@njit(cache=True)
def new_record(n_save, n):
    z3 = np.zeros((n_save, n, 3))
    return Record(np.zeros(n_save), z3.copy(), z3.copy(), z3.copy(), z3.copy(), np.zeros(n_save),
                  z3.copy(), z3.copy(), np.zeros((n_save, n, 2)), np.zeros((n_save, n, 2)),
                  z3.copy(), z3.copy(), z3.copy(), np.zeros((n_save, n)), np.zeros((n_save, n, 4)))


@njit(cache=True)
def store(rec, j, t, s, out):
    rec.time[j] = t
    rec.pose[j] = s.pose
    rec.velocity[j] = s.velocity
    rec.desired_pose[j] = out.desired_pose
    rec.tracking_error[j] = out.tracking_error
    rec.funnel[j] = out.funnel
    rec.control[j] = out.control
    rec.virtual_control[j] = out.nu_c
    rec.vsp_position[j] = s.vsp_position
    rec.vsp_velocity[j] = s.vsp_velocity
    rec.f[j] = out.f
    rec.f_estimate[j] = out.f_estimate
    rec.prediction_error[j] = out.prediction_error
    for i in range(s.pose.shape[0]):
        rec.weight_norm[j, i] = np.sqrt(np.sum(s.weights[i] ** 2))
    rec.integrals[j] = s.integrals


@njit(cache=True)
def first_nonfinite_agent(s):
    for i in range(s.pose.shape[0]):
        if not (np.all(np.isfinite(s.pose[i])) and np.all(np.isfinite(s.velocity[i]))
                and np.all(np.isfinite(s.vsp_position[i])) and np.all(np.isfinite(s.vsp_velocity[i]))
                and np.isfinite(s.psi_d[i]) and np.all(np.isfinite(s.nu_e[i]))
                and np.all(np.isfinite(s.nu_g[i])) and np.all(np.isfinite(s.nu_hat[i]))
                and np.all(np.isfinite(s.weights[i])) and np.all(np.isfinite(s.integrals[i]))):
            return i
    return -1


@njit(cache=True)
def funnel_violation(out):
    """(agent, axis) of the first |e1| >= m, or (-1, -1)."""
    e = out.tracking_error
    for i in range(e.shape[0]):
        for j in range(3):
            if not (abs(e[i, j]) < out.funnel):
                return i, j
    return -1, -1


@njit(cache=True)
def closest_to_funnel(out):
    """(agent, axis, margin) of the smallest funnel margin (m - |e1|)/m."""
    best = np.inf
    bi, bj = 0, 0
    for i in range(out.tracking_error.shape[0]):
        for j in range(3):
            margin = (out.funnel - abs(out.tracking_error[i, j])) / out.funnel
            if margin < best:
                best, bi, bj = margin, i, j
    return bi, bj, best


@njit(cache=True)
def observe(t, x, dt, p, w, mon):
    """Check one state for failures and update the monitors.

    Returns (code, agent, axis, obstacle_active, outputs, x_dot). ``obstacle_active`` is True
    when some VSP is within R_s of an obstacle boundary (its repulsion acts); ``x_dot`` is the
    right-hand side at (t, x), the first RK4 stage of the next step.
    """
    n = p.offsets.shape[0]
    s = unpack(x, n, p.rbf_centres.shape[0])
    bad = first_nonfinite_agent(s)
    x_dot, out = closed_loop(t, s, p)
    if bad >= 0:
        return DIVERGED, bad, -1, False, out, x_dot
    i, j = funnel_violation(out)
    if i >= 0:
        return LEFT_FUNNEL, i, j, False, out, x_dot
    active = False
    d_vsp = obstacle_distances(s.vsp_position, p.obstacles)
    for i in range(n):
        for k in range(p.obstacles.shape[0]):
            if d_vsp[i, k] <= 0.0:
                return ENTERED_OBSTACLE, i, k, False, out, x_dot
            if d_vsp[i, k] <= p.r_safe:
                active = True
    # AUV distances to obstacle centres and to each other.
    for k in range(p.obstacles.shape[0]):
        for i in range(n):
            dx = s.pose[i, 0] - p.obstacles[k, 0]
            dy = s.pose[i, 1] - p.obstacles[k, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < mon.min_obstacle[k]:
                mon.min_obstacle[k] = d
                mon.min_obstacle_agent[k] = i
    for i in range(n):
        for jj in range(i + 1, n):
            dx = s.pose[i, 0] - s.pose[jj, 0]
            dy = s.pose[i, 1] - s.pose[jj, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < mon.min_pair[0]:
                mon.min_pair[0] = d
                mon.min_pair_agents[0] = i
                mon.min_pair_agents[1] = jj
                mon.min_pair_time[0] = t
    e = out.tracking_error
    m = out.funnel
    stalled = -1
    for i in range(n):
        unsettled = False
        for j in range(3):
            a = abs(e[i, j])
            margin = (m - a) / m
            if margin < mon.funnel_margin[0]:
                mon.funnel_margin[0] = margin
            if a > w.settle_band:
                unsettled = True
            if t >= w.transient:
                mon.error_min[i, j] = min(mon.error_min[i, j], e[i, j])
                mon.error_max[i, j] = max(mon.error_max[i, j], e[i, j])
            mon.max_control[i, j] = max(mon.max_control[i, j], abs(out.control[i, j]))
        if unsettled:
            mon.last_unsettled[i] = t
        nu = s.velocity[i]
        for j in range(3):
            if nu[j] < w.grid_lo[j] or nu[j] > w.grid_hi[j]:
                mon.grid_out_time[i] += dt
                break
        mon.max_heading_rate[i] = max(mon.max_heading_rate[i], abs(out.psi_d_dot[i]))
        speed = np.sqrt(s.vsp_velocity[i, 0] ** 2 + s.vsp_velocity[i, 1] ** 2)
        if speed < w.stall_speed:
            mon.stall_timer[i] += dt
            if mon.stall_timer[i] >= w.stall_time and np.isnan(mon.stall_onset[i]):
                mon.stall_onset[i] = t - mon.stall_timer[i]
                if stalled < 0:
                    stalled = i
        else:
            mon.stall_timer[i] = 0.0
    if stalled >= 0 and w.stall_ends_run:
        return VSP_STALLED, stalled, -1, active, out, x_dot
    return OK, -1, -1, active, out, x_dot


@njit(cache=True)
def run_chunk(x, k0, n_steps, dt, save_every, p, w, mon):
    """Advance x from step k0 by up to n_steps RK4 steps of the closed loop.

    Returns (x, steps_done, code, agent, axis, t_event, active flags (n_steps,), record).
    Samples are saved at every step index that is a multiple of ``save_every``.
    """
    n = p.offsets.shape[0]
    n_save = 0
    for k in range(k0 + 1, k0 + n_steps + 1):
        if k % save_every == 0:
            n_save += 1
    rec = new_record(n_save + 1, n)  # + 1: the last good state when a failure ends the run
    active = np.zeros(n_steps, np.bool_)
    jj = 0
    k1 = rhs(k0 * dt, x, p)
    for step in range(n_steps):
        k = k0 + step
        t = k * dt
        x_new = rk4_step_from_k1(t, x, k1, dt, p)
        t_new = (k + 1) * dt
        if np.all(np.isfinite(x_new)):
            code, agent, axis, act, out, k1 = observe(t_new, x_new, dt, p, w, mon)
            t_event = t_new
        else:
            code, agent, axis, t_event = diagnose_step(t, x, x_new, dt, p, w, mon)
        if code != OK:
            recs = keep_last(rec, jj, k, x, dt, save_every, p, w, mon)
            return x, step, code, agent, axis, t_event, active[:step], recs
        active[step] = act
        x = x_new
        if (k + 1) % save_every == 0:
            store(rec, jj, t_new, unpack(x, n, p.rbf_centres.shape[0]), out)
            jj += 1
    return x, n_steps, OK, -1, -1, n_steps * dt + k0 * dt, active, truncate(rec, jj)


@njit(cache=True)
def diagnose_step(t, x, x_new, dt, p, w, mon):
    """Re-integrate a step that turned the state non-finite in ``SUBSTEPS`` sub-steps and
    return (code, agent, axis, time) of what happened first."""
    h = dt / SUBSTEPS
    xs = x
    for sub in range(SUBSTEPS):
        t_sub = t + (sub + 1) * h
        xs_new = rk4_step(t + sub * h, xs, h, p)
        code, agent, axis, _, _, _ = observe(t_sub, xs_new, 0.0, p, w, mon)
        if code == DIVERGED:
            # At the funnel wall z1 = atanh(e1/m) is singular: a state this close to it that
            # cannot be integrated further has left the funnel numerically.
            last = observe(t + sub * h, xs, 0.0, p, w, mon)[4]
            i, j, margin = closest_to_funnel(last)
            if margin < BOUNDARY_MARGIN:
                return LEFT_FUNNEL, i, j, t_sub
            return DIVERGED, agent, axis, t_sub
        if code == LEFT_FUNNEL:
            return code, agent, axis, t_sub
        xs = xs_new
    # The sub-steps went through: report the agent whose full step was non-finite.
    bad = first_nonfinite_agent(unpack(x_new, p.offsets.shape[0], p.rbf_centres.shape[0]))
    return DIVERGED, max(bad, 0), -1, t + dt


@njit(cache=True)
def keep_last(rec, jj, k, x, dt, save_every, p, w, mon):
    """Record the last good state (step k) unless it was saved already, and truncate."""
    if k % save_every != 0:
        out = observe(k * dt, x, 0.0, p, w, mon)[4]
        store(rec, jj, k * dt, unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0]), out)
        jj += 1
    return truncate(rec, jj)


@njit(cache=True)
def truncate(rec, j):
    return Record(rec.time[:j], rec.pose[:j], rec.velocity[:j], rec.desired_pose[:j],
                  rec.tracking_error[:j], rec.funnel[:j], rec.control[:j], rec.virtual_control[:j],
                  rec.vsp_position[:j], rec.vsp_velocity[:j], rec.f[:j], rec.f_estimate[:j],
                  rec.prediction_error[:j], rec.weight_norm[:j], rec.integrals[:j])


@njit(cache=True)
def initial_record(x, p, w, mon):
    """Observe and record the state at t = 0."""
    code, agent, axis, act, out, _ = observe(0.0, x, 0.0, p, w, mon)
    rec = new_record(1, p.offsets.shape[0])
    store(rec, 0, 0.0, unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0]), out)
    return code, agent, axis, act, rec


@njit(cache=True)
def virtual_control_at(t, x, p):
    """nu_c of every agent at (t, x), used to start the differentiator at nu_e = nu_c(0)."""
    _, out = closed_loop(t, unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0]), p)
    return out.nu_c.copy()


def initial_state(p: Params, pose, velocity, vsp_position, vsp_velocity,
                  engine: str = "fast") -> np.ndarray:
    """Flat state at t = 0 with the defaults of the core issue: psi_d = heading of the VSP
    velocity, nu_e = nu_c(0), nu_g = 0, nu_hat = nu(0), W = 0, integrals = 0.

    ``engine`` ("fast" or "clear", see :func:`integrate`) computes nu_c(0), so that a run
    compiles only the engine it uses."""
    n = p.offsets.shape[0]
    x, s = empty_state(n, p.rbf_centres.shape[0])
    s.pose[:] = pose
    s.velocity[:] = velocity
    s.vsp_position[:] = vsp_position
    s.vsp_velocity[:] = vsp_velocity
    s.psi_d[:] = np.arctan2(vsp_velocity[:, 1], vsp_velocity[:, 0])
    s.nu_hat[:] = velocity
    if engine == "fast":
        from .fast import prepare, virtual_control_fast
        s.nu_e[:] = virtual_control_fast(0.0, x, prepare(p))
    else:
        _engine(engine, p)  # validates the name
        s.nu_e[:] = virtual_control_at(0.0, x, p)
    return x


def failure_event(code: int, agent: int, axis: int, t: float, p: Params) -> FailureEvent:
    kind = KIND_NAMES[code]
    a1 = int(agent) + 1
    if code == LEFT_FUNNEL:
        ax = AXES[axis]
        msg = f"agent {a1} left the performance funnel on axis {ax} at t = {t:.3f} s"
        return FailureEvent(kind, a1, ax, float(t), msg)
    if code == ENTERED_OBSTACLE:
        msg = f"VSP of agent {a1} entered obstacle {int(axis) + 1} at t = {t:.3f} s"
        return FailureEvent(kind, a1, None, float(t), msg)
    if code == VSP_STALLED:
        msg = f"VSP of agent {a1} stalled (speed below the stall threshold) by t = {t:.3f} s"
        return FailureEvent(kind, a1, None, float(t), msg)
    msg = f"state of agent {a1} became non-finite at t = {t:.3f} s"
    return FailureEvent(kind, a1, None, float(t), msg)


def _engine(name: str, p: Params):
    """(initial_record, run_chunk) functions of the engine ``name`` ("fast" or "clear")."""
    if name == "clear":
        return initial_record, run_chunk
    if name == "fast":
        from .fast import engine_functions
        return engine_functions(p)
    raise ValueError(f"engine = {name!r}: expected 'fast' or 'clear'")


def _concat(records: list[Record]) -> Record:
    return Record(*[np.concatenate([getattr(r, f) for r in records]) for f in Record._fields])


class RawRun(NamedTuple):
    record: Record
    monitor: Monitor
    active_steps: np.ndarray  #: bool per integration step 1..n (obstacle repulsion active)
    failure: FailureEvent | None
    steps: int
    wall_time_s: float
    final_state: np.ndarray
    final_state_integrals: np.ndarray  #: (N, 4) integrals at the last good state
    interrupted: bool = False  #: ``stop()`` ended the run early
    params: Params | None = None  #: the parameters at the end (faults may add obstacles)


def integrate(p: Params, w: Watch, x0: np.ndarray, dt: float, duration: float,
              save_interval: float, progress: Callable[[float, float], None] | None = None,
              chunk_steps: int = 2000, engine: str = "fast", *, faults=(),
              stop: Callable[[], bool] | None = None) -> RawRun:
    """Run the compiled loop chunk by chunk from x0 for ``duration`` seconds.

    ``progress(t, T)`` is called at every chunk boundary. ``engine`` selects the chunk
    function: "fast" (:func:`flotilla.fast.run_chunk_fast`, the default) or "clear"
    (:func:`run_chunk`, the readable reference); both return the same records, monitors and
    failure events (tests/test_fast.py states to what tolerance). ``faults``
    (:mod:`flotilla.faults`) are applied at their steps, between chunks. ``stop()``, when
    given, is asked at every chunk boundary; True ends the run there with ``interrupted`` set
    (everything so far is kept).
    """
    start = _time.perf_counter()
    first_record, chunk = _engine(engine, p)
    n_total = int(round(duration / dt))
    save_every = max(1, int(round(save_interval / dt)))
    mon = new_monitor(p.offsets.shape[0], p.obstacles.shape[0])
    code, agent, axis, _, rec0 = first_record(x0, p, w, mon)
    records = [rec0]
    actives = []
    failure = None
    x = x0
    k = 0
    if code != OK:
        failure = failure_event(code, agent, axis, 0.0, p)
    pending = _faults.schedule(faults, dt, n_total, p.offsets.shape[0])
    interrupted = False
    while failure is None and k < n_total:
        if stop is not None and stop():
            interrupted = True
            break
        if pending and pending[0][0] == k:  # a fault, then the loop's check of the new state
            x, p, mon = _faults.apply(pending.pop(0)[1], x, p, mon)
            first_record, chunk = _engine(engine, p)  # a fault may change the parameters
            code, agent, axis = observe(k * dt, x, 0.0, p, w, mon)[:3]
            if code != OK:
                failure = failure_event(code, agent, axis, k * dt, p)
            continue
        n = min(chunk_steps, n_total - k, pending[0][0] - k if pending else n_total)
        x, done, code, agent, axis, t_ev, act, rec = chunk(x, k, n, dt, save_every, p, w, mon)
        records.append(rec)
        actives.append(act)
        k += done
        if progress is not None:
            progress(k * dt, n_total * dt)
        if code != OK:
            failure = failure_event(code, agent, axis, t_ev, p)
    active = np.concatenate(actives) if actives else np.zeros(0, bool)
    integrals = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0]).integrals.copy()
    return RawRun(_concat(records), mon, active, failure, k, _time.perf_counter() - start, x,
                  integrals, interrupted, p)


__all__ = ["integrate", "initial_state", "run_chunk", "Monitor", "Record", "RawRun", "Outputs"]
