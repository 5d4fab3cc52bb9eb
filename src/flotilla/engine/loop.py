"""The compiled simulation loop and its Python driver: single runs and batches use the same
:func:`run_chunk`.

The loop integrates the closed loop of all agents with fixed-step RK4 for a *chunk* of steps
inside compiled code; Python only sees chunk boundaries (progress, early stop, faults,
saving). After every step it checks the state (:mod:`flotilla.engine.monitors`).

A step that turns the state non-finite is re-integrated from the last good state in
``SUBSTEPS`` (16) RK4 sub-steps, so that leaving the funnel inside a step is reported as
``left_funnel`` at the sub-step where it happened rather than as ``diverged``. Near the
funnel wall the barrier z1 = atanh(e1/m) is singular and the control demand unbounded, so a
sub-step that still turns non-finite from a state within ``BOUNDARY_MARGIN`` (2 %) of the
wall is also ``left_funnel``.
"""

from __future__ import annotations

import threading
import time as _time
from typing import Callable, NamedTuple

import numpy as np
from numba import typeof, types

from .. import faults as _faults
from ..control.backstepping import control_input
from ..control.funnel import funnel
from ..ocean.current import initial_variation
from ..vehicles.actuators import applied
from ..vehicles.sensors import initial_bias
from ..errors import FailureEvent
from ..params import Params, Watch
from ..vmath import jit, jit_entry, jit_inner, jit_stage, jit_sum
from .layout import (AXES, COLLISION, DIVERGED, ENTERED_OBSTACLE, KIND_NAMES, LEFT_FUNNEL, OK,
                     VSP_STALLED, Monitor, Record, concat_records, copy_into, empty_state,
                     new_monitor, new_record, prepare, truncate, unpack)
from .monitors import (all_finite, check, closest_to_funnel, extend_runs, first_nonfinite_agent,
                       observe)
from . import warmup
from .calls import NOT_PORTABLE, Address, address_of, call_at, call_void_at, return_type
from .step import (OPTIONAL, SUBSTEPS, VECTOR, advance, evaluate, new_work, optional_calls,
                   optional_used, step_signatures)

#: A non-finite step from a state whose smallest funnel margin (m - |e1|)/m is below this is
#: reported as ``left_funnel`` (the barrier z1 = atanh(e1/m) is singular at the wall).
BOUNDARY_MARGIN = 0.02


class Kernels(NamedTuple):
    """The compiled functions :func:`run_chunk` calls through their addresses
    (:mod:`flotilla.engine.calls`), for one type of
    :class:`~flotilla.engine.layout.EngineParams`, Watch and Monitor and one set of the
    step's optional stages: :func:`kernels_for`. The first three fields are
    :class:`~flotilla.engine.calls.Address` (address, key), the last the optional stages'
    addresses and keys. Valid in this process only (it refuses to be pickled; the array of
    ``optional`` alone does not, and must not be handed to another process either)."""

    advance: Address  #: :func:`~flotilla.engine.step.advance`, one RK4 step
    evaluate: Address  #: :func:`~flotilla.engine.step.evaluate`, the first stage at (t, x)
    loop: Address  #: :func:`chunk_loop`, the loop over a chunk's steps
    #: (2 len(OPTIONAL),) int64, read-only: [address, key] of each optional stage of the step
    #: (:data:`flotilla.engine.step.OPTIONAL`), [0, 0] for those ep does not run (never
    #: called, never compiled): :func:`~flotilla.engine.step.optional_calls`
    optional: np.ndarray

    def __reduce__(self):
        raise TypeError(NOT_PORTABLE)


_STEPS: dict = {}  # type of EngineParams -> (advance, evaluate)
_KERNELS: dict = {}  # (types of EngineParams, Watch, Monitor; optional stages used) -> Kernels
_NO_OPTIONAL = np.zeros(2 * len(OPTIONAL), np.int64)
_NO_OPTIONAL.flags.writeable = False
_KERNELS_TYPE = typeof(Kernels(Address(0, 0), Address(0, 0), Address(0, 0), _NO_OPTIONAL))
_KERNELS_LOCK = threading.Lock()  # threads of a study look up at once: one helper, not two


def kernels_for(ep, w=None, mon=None) -> Kernels:
    """The :class:`Kernels` of ``ep`` (EngineParams), the run's Watch ``w`` and Monitor
    ``mon`` in this process (those of a quiet Watch and an empty Monitor when not given: for
    calls of the step alone, :func:`advance_at`), compiled or loaded from the cache once per
    type: :func:`kernels_of`."""
    w_type = typeof(w) if w is not None else _QUIET_WATCH_TYPE
    mon_type = typeof(mon) if mon is not None else _MONITOR_TYPE
    return kernels_of(ep, w_type, mon_type)


def kernels_of(ep, w_type, mon_type) -> Kernels:
    """:func:`kernels_for` given the Numba types of the Watch and the Monitor (those a batch's
    wrapper hands :func:`run_chunk`).

    When the step is not cached, a helper process compiles :func:`advance` while this one
    compiles :func:`chunk_loop`, :func:`run_chunk`, then :func:`evaluate`, whose callees
    the helper has cached by then (:mod:`flotilla.engine.warmup`), and the optional stages
    ep runs (:func:`~flotilla.engine.step.optional_calls`)."""
    key = (typeof(ep), w_type, mon_type, optional_used(ep))
    got = _KERNELS.get(key)
    if got is not None:
        return got
    with _KERNELS_LOCK:
        got = _KERNELS.get(key)
        if got is None:
            got = _KERNELS[key] = _look_up(ep, *key[:3])
        return got


def _look_up(ep, ep_type, w_type, mon_type) -> Kernels:
    """:func:`kernels_of` the first time for these types and the optional stages ep runs
    (the step's addresses once per type of EngineParams: _STEPS)."""
    adv, ev = step_signatures(ep_type)
    f64, i64 = types.float64, types.int64
    step = _STEPS.get(ep_type)
    helper = warmup.start_step(ep, advance, adv) if step is None else None
    try:
        loop = address_of(chunk_loop, (VECTOR, VECTOR, VECTOR, VECTOR, i64, i64, f64, i64,
                                       ep_type, w_type, mon_type, adv[-1], _KERNELS_TYPE,
                                       return_type(new_record, (i64, i64)),
                                       types.boolean[::1]))
        if helper is not None:
            run_chunk.compile((VECTOR, i64, i64, f64, i64, ep_type, w_type, mon_type,
                               _KERNELS_TYPE))
        if step is None:
            ev_at = address_of(evaluate, ev, returns_nothing=True)  # callees: the helper's
        optional = optional_calls(ep)  # the stages ep runs, compiled while the helper works
        if helper is not None:
            helper.wait()
    except BaseException:  # an error or an interrupt here: the helper stops too
        if helper is not None:
            helper.stop()
        raise
    if step is None:
        step = _STEPS[ep_type] = (address_of(advance, adv, returns_nothing=True), ev_at)
    return Kernels(*step, loop, optional)


@jit_stage
def hand_over(kernels, ws):
    """The addresses of the step's optional stages into ws.calls, where the step reads them
    (``advance``, ``vehicle_stage``, ``plant_stage``, ``evaluate``, ``fleet_end`` of
    :mod:`flotilla.engine.step`): before the first stage of a chunk, and in
    :func:`advance_at`, :func:`evaluate_at`. A stage whose address is missing (a shorter
    array) keeps [0, 0], which its call refuses (``RuntimeError``)."""
    for i in range(min(ws.calls.shape[0], kernels.optional.shape[0])):
        ws.calls[i] = kernels.optional[i]


@jit_stage
def step_advance(kernels, t, x, x_new, h, t_new, wc, ep, ws):
    """:func:`~flotilla.engine.step.advance` (one RK4 step) through its address."""
    call_void_at(advance, kernels.advance.address, kernels.advance.key,
                 (t, x, x_new, h, t_new, wc, ep, ws))


@jit_stage
def step_evaluate(kernels, t, x, ep, ws):
    """:func:`~flotilla.engine.step.evaluate` (the first stage at (t, x)) through its
    address."""
    call_void_at(evaluate, kernels.evaluate.address, kernels.evaluate.key, (t, x, ep, ws))


@jit
def advance_at(kernels, t, x, x_new, h, t_new, wc, ep, ws):
    """:func:`~flotilla.engine.step.advance` for callers in Python (tests, tools), through its
    address: ``kernels`` = :func:`kernels_for` (ep). (The step's functions have no wrapper for
    Python: unboxing their two hundred arrays was compile time in every cold start.)"""
    hand_over(kernels, ws)
    step_advance(kernels, t, x, x_new, h, t_new, wc, ep, ws)


@jit
def evaluate_at(kernels, t, x, ep, ws):
    """:func:`~flotilla.engine.step.evaluate` for callers in Python, as :func:`advance_at`."""
    hand_over(kernels, ws)
    step_evaluate(kernels, t, x, ep, ws)


@jit_sum
def sum_of_squares(w):
    """The sum of w^2 over a C-contiguous (3, P) block (one agent's weights), for the
    record's ||W||_F. Reassociated (vmath.jit_sum): a sequential sum of 3P = 441 terms is
    bound by the latency of the additions (about 0.7 us per sample, 4 % of a paper run), and
    the recorded norm is a diagnostic the dynamics never read (rounding: ~1e-16 relative)."""
    acc = 0.0
    for a in range(w.shape[0]):
        for k in range(w.shape[1]):
            acc += w[a, k] * w[a, k]
    return acc


@jit_inner
def store(rec, j, t, x, ep, ws):
    """Save the state x at t and the signals in ws (the first stage at (t, x)) as sample j."""
    n = ep.slot_offset.shape[1]
    s = unpack(x, n, ep.centres.shape[0])
    m, _ = funnel(t, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
    rec.time[j] = t
    rec.funnel[j] = m
    for i in range(n):
        for a in range(3):
            rec.pose[j, i, a] = s.pose[i, a]
            rec.velocity[j, i, a] = s.velocity[i, a]
            rec.tracking_error[j, i, a] = ws.e[a, i]
            rec.virtual_control[j, i, a] = ws.nu_c[a, i]
            rec.control[j, i, a] = control_input(ep.mass, ws.acc, a, i)
            rec.applied_control[j, i, a] = control_input(
                ep.mass, applied(ep.use_limits, ws.acc, ws.acc_app), a, i)
            rec.measured_pose[j, i, a] = ws.pose_m[a, i] if ep.use_sensors else s.pose[i, a]
            rec.f[j, i, a] = ws.f[a, i]
            rec.f_estimate[j, i, a] = ws.f_hat[a, i]
            rec.prediction_error[j, i, a] = ws.chi[a, i]
        for a in range(2):
            rec.vsp_position[j, i, a] = s.vsp_position[i, a]
            rec.vsp_velocity[j, i, a] = s.vsp_velocity[i, a]
            rec.desired_pose[j, i, a] = s.vsp_position[i, a]
        rec.desired_pose[j, i, 2] = s.psi_d[i]
        rec.weight_norm[j, i] = np.sqrt(sum_of_squares(s.weights[i]))
        for a in range(4):
            rec.integrals[j, i, a] = s.integrals[i, a]


@jit_stage
def diagnose(t, x, x_new, dt, ep, w, mon, ws, kernels, xs, xn):
    """Re-integrate a step that turned the state non-finite in SUBSTEPS sub-steps (xs, xn:
    scratch states); (code, agent, axis, time) of what happened first. Inlined into
    :func:`chunk_loop`, its one caller."""
    n = ep.slot_offset.shape[1]
    h = dt / SUBSTEPS
    copy_into(xs, x)
    step_evaluate(kernels, t, xs, ep, ws)
    for sub in range(SUBSTEPS):
        t0 = t + sub * h
        t_sub = t + (sub + 1) * h
        step_advance(kernels, t0, xs, xn, h, t_sub, ws.wc_sub, ep, ws)
        code, agent, axis, _ = observe(t_sub, xn, 0.0, ep, w, mon, ws)
        if code == DIVERGED:
            step_evaluate(kernels, t0, xs, ep, ws)
            m, _ = funnel(t0, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
            i, a, margin = closest_to_funnel(ws.e, m)
            if margin < BOUNDARY_MARGIN:
                return LEFT_FUNNEL, i, a, t_sub
            return DIVERGED, agent, axis, t_sub
        if code == LEFT_FUNNEL:
            return code, agent, axis, t_sub
        xs, xn = xn, xs
    bad = first_nonfinite_agent(unpack(x_new, n, ep.centres.shape[0]))
    return DIVERGED, max(bad, 0), -1, t + dt


@jit_entry
def run_chunk(x, k0, n_steps, dt, save_every, ep, w, mon, kernels):
    """Advance x from step k0 by up to n_steps RK4 steps of the closed loop.

    Returns (x, steps_done, code, agent, axis, t_event, active flags (n_steps,), record).
    Samples are saved at every step index that is a multiple of ``save_every``; after a
    failure the last good state is appended when it is not on that grid (for ``vsp_stalled``
    that is the stalled state itself: the run ends at it).

    With ``n_steps == 0`` the state x at k0 dt is checked (as after a step, without advancing
    the timers) and recorded: the initial record, or the check of a state a fault edited.
    This is the one compiled entry point of a single run (so the engine compiles once).
    ``kernels`` = :func:`kernels_for` (ep): the step's functions, called through their
    addresses (:mod:`flotilla.engine.calls`).

    It allocates the chunk's buffers and hands them to :func:`chunk_loop`, which runs
    without reference counting (here every use of an array of the work tuple would count
    references: the function was a third of its module's compile time), through its
    address (linked, the loop was compiled a second time in this module: 6-7 s of a cold
    start).
    """
    n = ep.slot_offset.shape[1]
    ws = new_work(ep, dt)
    hand_over(kernels, ws)
    n_save = 0
    for k in range(k0 + 1, k0 + n_steps + 1):
        if k % save_every == 0:
            n_save += 1
    rec = new_record(n_save + 1, n)
    active = np.zeros(max(n_steps, 1), np.bool_)
    xa = x.copy()
    xb, xs, xn = np.empty_like(x), np.empty_like(x), np.empty_like(x)
    steps, code, agent, axis, t_event, jj, swapped, n_active = call_at(
        chunk_loop, kernels.loop.address, kernels.loop.key,
        (xa, xb, xs, xn, k0, n_steps, dt, save_every, ep, w, mon, ws, kernels, rec, active))
    return (xb if swapped else xa, steps, code, agent, axis, t_event, active[:n_active],
            truncate(rec, jj))


@jit_inner
def chunk_loop(xa, xb, xs, xn, k0, n_steps, dt, save_every, ep, w, mon, ws, kernels, rec,
               active):
    """The loop of :func:`run_chunk` from the state xa (xb, xs, xn: scratch states of its
    size), writing samples into rec and obstacle flags into active. Returns (steps done,
    code, agent, axis, t_event, samples written, whether the state returned is xb rather
    than xa, flags written)."""
    swapped = False
    step_evaluate(kernels, k0 * dt, xa, ep, ws)
    jj = np.int64(0)  # not a literal 0: that would compile store twice
    if n_steps == 0:
        code, agent, axis, act = observe(k0 * dt, xa, 0.0, ep, w, mon, ws)
        store(rec, jj, k0 * dt, xa, ep, ws)
        active[0] = act
        return 0, code, agent, axis, k0 * dt, 1, swapped, 1
    for step in range(n_steps):
        k = k0 + step
        t = k * dt
        t_new = (k + 1) * dt
        step_advance(kernels, t, xa, xb, dt, t_new, ws.wc, ep, ws)
        if all_finite(xb):
            code, agent, axis, act = check(t_new, xb, dt, ep, w, mon, ws)
            t_event = t_new
        else:
            code, agent, axis, t_event = diagnose(t, xa, xb, dt, ep, w, mon, ws, kernels, xs,
                                                  xn)
            act = False
        if code == VSP_STALLED:
            # A stall is a good state at which the run ends: keep it as the last sample.
            active[step] = act
            store(rec, jj, t_new, xb, ep, ws)
            return step + 1, code, agent, axis, t_event, jj + 1, not swapped, step + 1
        if code != OK:
            if k % save_every != 0:
                step_evaluate(kernels, t, xa, ep, ws)
                observe(t, xa, 0.0, ep, w, mon, ws)
                store(rec, jj, t, xa, ep, ws)
                jj += 1
            return step, code, agent, axis, t_event, jj, swapped, step
        active[step] = act
        xa, xb = xb, xa
        swapped = not swapped
        if (k + 1) % save_every == 0:
            store(rec, jj, t_new, xa, ep, ws)
            jj += 1
    return n_steps, OK, -1, -1, n_steps * dt + k0 * dt, jj, swapped, n_steps


def initial_record(x, ep, w, mon):
    """Check and record the state at t = 0: (code, agent, axis, active, record)."""
    _, _, code, agent, axis, _, active, rec = run_chunk(x, 0, 0, 0.01, 1, ep, w, mon,
                                                        kernels_for(ep, w, mon))
    return code, agent, axis, bool(active[0]), rec


def observe_state(k, dt, x, ep, w, mon):
    """The loop's check of the state x at step k (after a fault edited it): (code, agent,
    axis)."""
    return run_chunk(x, k, 0, dt, 1, ep, w, mon, kernels_for(ep, w, mon))[2:5]


def _quiet_watch():
    """A Watch that never fires (for evaluating a state outside a run)."""
    return Watch(0.0, 1.0, False, 0.0, 0.0, np.full(3, -np.inf), np.full(3, np.inf))


_QUIET_WATCH_TYPE = typeof(_quiet_watch())
_MONITOR_TYPE = typeof(new_monitor(1, 0))


def initial_state(p: Params, pose, velocity, vsp_position, vsp_velocity) -> np.ndarray:
    """Flat state at t = 0: psi_d = heading of the VSP velocity, nu_e = nu_c(0), nu_g = 0,
    nu_hat = nu(0), W = 0, integrals = 0, tau_a = 0 (thrusters at rest), zeta = 0; the sensors'
    bias and the current's variation drawn from their stationary laws (zero when off)."""
    n = p.offsets.shape[0]
    x, s = empty_state(n, p.rbf_centres.shape[0])
    initial_bias(int(p.sensor_seed), np.asarray(p.bias_std, float), s.sensor_bias)
    initial_variation(int(p.current_seed), np.asarray(p.current_std, float), s.current_offset)
    s.pose[:] = pose
    s.velocity[:] = velocity
    s.vsp_position[:] = vsp_position
    s.vsp_velocity[:] = vsp_velocity
    s.psi_d[:] = np.arctan2(vsp_velocity[:, 1], vsp_velocity[:, 0])
    s.nu_hat[:] = velocity
    # nu_c does not depend on nu_e: evaluate it at the state with nu_e = 0.
    mon = new_monitor(n, p.obstacles.shape[0])
    s.nu_e[:] = initial_record(x, prepare(p), _quiet_watch(), mon)[4].virtual_control[0]
    return x


def failure_event(code: int, agent: int, axis: int, t: float) -> FailureEvent:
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
    if code == COLLISION:
        a2 = int(axis) + 1
        msg = f"the hulls of agents {a1} and {a2} overlapped at t = {t:.3f} s"
        return FailureEvent(kind, a1, None, float(t), msg, other_agent=a2)
    msg = f"state of agent {a1} became non-finite at t = {t:.3f} s"
    return FailureEvent(kind, a1, None, float(t), msg)


class RawRun(NamedTuple):
    record: Record | None  #: the samples, or None when they went to a ``sink``
    monitor: Monitor
    #: [[first, last], ...] runs of step indices (state k at time k dt) during which some VSP's
    #: obstacle repulsion is active
    active_runs: list
    failure: FailureEvent | None
    steps: int
    wall_time_s: float
    final_state: np.ndarray
    final_state_integrals: np.ndarray  #: (N, 4) integrals at the last good state
    interrupted: bool = False  #: ``stop()`` ended the run early
    params: Params | None = None  #: the parameters at the end (faults may add obstacles)
    saved_samples: int = -1  #: samples saved (in ``record`` or given to the sink)


class Snapshot(NamedTuple):
    """Everything a run needs to go on from step ``steps`` exactly as if it had not stopped
    (a checkpoint): the flat state, the parameters (faults may have changed them), the
    monitors, the obstacle-flag runs so far, how many scheduled faults were applied, how many
    samples were saved and the wall time spent. Nothing in a run draws random numbers yet, so
    the step count is the whole random-number state (a counter-based stream keyed by it)."""

    steps: int
    state: np.ndarray
    params: Params
    monitor: Monitor
    active_runs: list
    faults_done: int
    saved_samples: int
    wall_time_s: float


def _begin(p: Params, w: Watch, x0, resume: Snapshot | None, emit):
    """Where a run starts: the fields of ``resume``, or step 0 with the initial state checked
    and its sample given to ``emit``; and the failure at t = 0 (or None)."""
    if resume is not None:
        k, x, p, mon, runs, faults_done, saved, wall0 = resume
        return k, x, p, mon, [list(r) for r in runs], faults_done, saved, wall0, None
    mon = new_monitor(p.offsets.shape[0], p.obstacles.shape[0])
    code, agent, axis, act0, rec0 = initial_record(x0, prepare(p), w, mon)
    emit(rec0)
    runs: list = []
    extend_runs(runs, [act0], 0)
    failure = None if code == OK else failure_event(code, agent, axis, 0.0)
    return 0, x0, p, mon, runs, 0, 1, 0.0, failure


def integrate(p: Params, w: Watch, x0: np.ndarray, dt: float, duration: float,
              save_interval: float, progress: Callable[[float, float], None] | None = None,
              chunk_steps: int = 2000, *, faults=(),
              stop: Callable[[], bool] | None = None,
              sink: Callable[[Record], None] | None = None,
              checkpoint: Callable[[Snapshot], None] | None = None,
              checkpoint_steps: int = 0, resume: Snapshot | None = None) -> RawRun:
    """Run the compiled loop chunk by chunk from x0 for ``duration`` seconds.

    ``progress(t, T)`` is called at every chunk boundary. ``faults`` (:mod:`flotilla.faults`)
    are applied at their steps, between chunks. ``stop()``, when given, is asked at every
    chunk boundary; True ends the run there with ``interrupted`` set (everything so far is
    kept).

    ``sink(record)``, when given, receives the samples of every chunk as they are made
    (the initial sample first) instead of the run keeping them (``RawRun.record`` is then
    None): memory then does not grow with the duration. ``checkpoint(snapshot)`` is called
    every ``checkpoint_steps`` steps (chunks end there; results do not depend on where chunks
    end) and when ``stop()`` ends the run. ``resume`` continues from such a snapshot (x0 is
    then unused): the samples, monitors and metrics equal those of a run that never stopped.
    """
    start = _time.perf_counter()
    dt = float(dt)  # the step is compiled for a float time (an int dt would type t as int64)
    n_total = int(round(duration / dt))
    save_every = max(1, int(round(save_interval / dt)))
    records: list = []
    emit = records.append if sink is None else sink
    k, x, p, mon, runs, faults_done, saved, wall0, failure = _begin(p, w, x0, resume, emit)
    ep = prepare(p)
    kernels = kernels_for(ep, w, mon)
    pending = _faults.schedule(faults, dt, n_total, p.offsets.shape[0])[faults_done:]
    every = checkpoint_steps if checkpoint is not None and checkpoint_steps > 0 else 0
    next_ck = (k // every + 1) * every if every else n_total + 1

    def snapshot():
        return Snapshot(k, x.copy(), p, Monitor(*[a.copy() for a in mon]),
                        [list(r) for r in runs], faults_done, saved,
                        wall0 + _time.perf_counter() - start)

    interrupted = False
    while failure is None and k < n_total:
        if stop is not None and stop():
            interrupted = True
            break
        if pending and pending[0][0] == k:  # a fault, then the loop's check of the new state
            x, p, mon = _faults.apply(pending.pop(0)[1], x, p, mon)
            faults_done += 1
            ep = prepare(p)  # a fault may change the parameters
            kernels = kernels_for(ep, w, mon)
            code, agent, axis = observe_state(k, dt, x, ep, w, mon)
            if code != OK:
                failure = failure_event(code, agent, axis, k * dt)
            continue
        n = min(chunk_steps, n_total - k, pending[0][0] - k if pending else n_total,
                next_ck - k)
        x, done, code, agent, axis, t_ev, act, rec = run_chunk(x, k, n, dt, save_every, ep, w,
                                                               mon, kernels)
        emit(rec)
        saved += rec.time.size
        extend_runs(runs, act, k + 1)
        k += done
        if progress is not None:
            progress(k * dt, n_total * dt)
        if code != OK:
            failure = failure_event(code, agent, axis, t_ev)
        elif k == next_ck:
            if k < n_total:
                checkpoint(snapshot())
            next_ck += every
    if interrupted and checkpoint is not None:
        checkpoint(snapshot())
    integrals = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0]).integrals.copy()
    record = concat_records(records) if sink is None else None
    return RawRun(record, mon, runs, failure, k, wall0 + _time.perf_counter() - start,
                  x, integrals, interrupted, p, saved)


__all__ = ["integrate", "initial_state", "run_chunk", "Kernels", "kernels_for", "kernels_of",
           "advance_at", "evaluate_at", "initial_record", "observe_state",
           "failure_event", "RawRun", "Snapshot", "BOUNDARY_MARGIN"]
