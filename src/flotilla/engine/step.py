"""One RK4 step of the whole closed loop, composed from the equation modules.

The step (:func:`advance`) is the classic RK4 step of the joint state, taken block by block
(:mod:`flotilla.integrate`):

1. **VSPs first.** The planner (eqs. 42-47) does not depend on the vehicles, so the four
   stages of every VSP are computed first (:func:`vsp_stage`), then the first stage of the
   next step, which the vehicles' stages do not need.
2. **Vehicles.** Each stage (:func:`vehicle_stage`) evaluates, for all agents at once, the
   funnel (eqs. 18, 22, 48), the virtual control (eq. 49), the Levant differentiator (eq. 51),
   the RBF features (eq. 7), the network output (eq. 54 in closed form), the control law
   (eq. 50), the plant (eq. 41), the SPEM (eqs. 52-53) and the running performance indexes.
3. **Weights** are written once per step by the closed form of eq. 54
   (:func:`flotilla.learning.composite.weight_update`).

All stage arrays are (axis, agent): the loops over agents vectorise. After a step the work
buffers hold the first stage of the next step, whose outputs (tracking error, control, ...)
the monitors and the record read (:mod:`flotilla.engine.monitors`, :mod:`flotilla.engine.loop`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import typeof, types

from ..control.backstepping import control_input, control_law, virtual_control
from ..control.differentiator import levant
from ..control.funnel import funnel, tracking_error, transformed_error
from ..formation.cells import Cells, new_cells
from ..formation.obstacles import obstacle_state
from ..formation.paths import path_point
from ..formation.reference import slot_states
from ..formation.virtual_structure import vsp_input
from ..integrate import RK4_NODES, rk4_combine, rk4_stage
from ..learning.composite import (feature_dots, learning_signal, network_output,
                                  prediction_error, spem, spem_rate, weight_coefficients,
                                  weight_rate, weight_update)
from ..learning.rbf import axis_gaussians, features, tensor_features
from ..control.anti_windup import auxiliary_rate, compensated_virtual_control
from ..control.safety import safety_filter_robust, scratch_rows
from ..ocean.current import (add_frame_rotation, body_current, current_velocity,
                             relative_velocity, step_variation)
from ..vehicles.actuators import applied, lag_rate, saturate, saturate_thrust
from ..vehicles.auv3dof import dynamics, kinematics, uncertainty
from ..vehicles.sensors import add_bias, keep_inside, measure, measurement_noise, step_bias
from .calls import address_of, call_void_at, return_type
from ..vmath import cos_sin, jit, jit_alloc, jit_inner, jit_stage, view
from .layout import (INTEG, NU, NU_E, NU_G, NU_HAT, NV, NVSP, POSE, THRUST, VSP_P, VSP_PSI,
                     VSP_Q, WINDUP, agents_of, empty_state, load_vehicles, load_vsps,
                     store_vehicles, store_vsps, unpack)

#: Sub-steps of a step re-integrated after it turned the state non-finite (engine.loop).
SUBSTEPS = 16

#: The optional stages: called functions that run only with a feature of the scenario, called
#: through their addresses (:mod:`flotilla.engine.calls`), which the step finds in ws.calls
#: ([address, key] of stage i at 2 i, put there by engine.loop.hand_over), so that a run
#: without the feature neither compiles their code nor links it into the step
#: (:func:`optional_calls`).
OPTIONAL = ("safety_stage", "thrusters", "held_inputs", "step_discrete", "advance_blocks",
            "scatter_blocks")
SAFETY, THRUSTERS, HELD, DISCRETE, BLOCKED, SCATTER = range(0, 2 * len(OPTIONAL), 2)


class Work(NamedTuple):
    """Buffers of one chunk: stage index first where there are four RK4 stages, then
    (row, agent). Allocated once per chunk; nothing is allocated in the step loop."""

    vs: np.ndarray  #: (4, 5, N) VSP stage values [q_x, q_y, psi_d, p_x, p_y]: rows 0-2 = eta_d
    dv: np.ndarray  #: (4, 5, N) derivatives [p_x, p_y, psi_d_dot, tau_x, tau_y]: 0-2 = eta_d_dot
    rep: np.ndarray  #: (2, N) agent repulsion s_i
    y: np.ndarray  #: (NV, N) vehicle block at the start of the step (engine.layout rows)
    ys: np.ndarray  #: (NV, N) vehicle block at a stage
    kk: np.ndarray  #: (4, NV, N) its derivatives
    cos: np.ndarray  #: (N,) cos psi
    sin: np.ndarray  #: (N,) sin psi
    e: np.ndarray  #: (3, N) e1
    z: np.ndarray  #: (3, N) z1
    h_inv: np.ndarray  #: (3, N) 1/h
    nu_c: np.ndarray  #: (3, N)
    e2: np.ndarray  #: (3, N)
    acc: np.ndarray  #: (3, N) M^-1 mu
    f: np.ndarray  #: (3, N) f(nu)
    f_hat: np.ndarray  #: (3, N) W^T phi
    chi: np.ndarray  #: (3, N)
    gu: np.ndarray  #: (4, n_u, N) per-axis Gaussians of each stage (separable RBF)
    gv: np.ndarray
    gr: np.ndarray
    phi: np.ndarray  #: (4, N, P) features of each stage
    dots: np.ndarray  #: (4, N) phi_r . phi_s
    gvr: np.ndarray  #: (n_v n_r,) scratch of the separable features
    g: np.ndarray  #: (4, 3, N) learning signal of each stage
    cells: Cells
    wc: np.ndarray  #: (25,) weight_coefficients(dt)
    wc_sub: np.ndarray  #: (25,) weight_coefficients(dt / SUBSTEPS)
    acc_app: np.ndarray  #: (3, N) M^-1 tau, the applied force (= acc without limits)
    nu_cur: np.ndarray  #: (3, N) the current in the body frame
    nu_r: np.ndarray  #: (3, N) the velocity through the water
    noise: np.ndarray  #: (6, N) measurement noise held over the step (vehicles.sensors)
    pose_m: np.ndarray  #: (3, N) measured pose
    nu_m: np.ndarray  #: (3, N) measured velocity
    cos_m: np.ndarray  #: (N,) cos of the measured heading
    sin_m: np.ndarray  #: (N,)
    e_raw: np.ndarray  #: (3, N) measured error eta_m - eta_d
    e_m: np.ndarray  #: (3, N) the same kept inside the funnel: what the controller uses
    nu_cz: np.ndarray  #: (3, N) nu_c + zeta (anti-windup: the law's e2 becomes z2)
    current: np.ndarray  #: (2,) the current over ground held over the step (ocean.current)
    pair_i: np.ndarray  #: (4N + 16,) int64 pairs found by formation.cells.pairs_within
    pair_j: np.ndarray
    pair_d: np.ndarray  #: (4N + 16,) their distances
    obstacles: np.ndarray  #: (K, 3) obstacle centres and radii at the stage's time
    obstacle_velocity: np.ndarray  #: (K, 2) their velocities
    slot_q: np.ndarray  #: (2, N) slots at the stage's time (curved path, formation changes)
    slot_p: np.ndarray  #: (2, N) their velocities
    slot_a: np.ndarray  #: (2, N) their accelerations
    safe_x: np.ndarray  #: (2, N) earth-frame positions the safety filter sees, m
    safe_v: np.ndarray  #: (2, N) earth-frame velocities, m/s
    safe_a: np.ndarray  #: (2, N) nominal earth-frame accelerations, m/s^2
    safe_out: np.ndarray  #: (2, N) filtered accelerations
    safe_status: np.ndarray  #: (N,) int64 0 inactive, 1 active, 2 infeasible (control.safety)
    safe_G: np.ndarray  #: (M, 2) scratch rows of the filter's QPs
    safe_b: np.ndarray  #: (M,)
    safe_d: np.ndarray  #: (2, N) the SPEM's correction added to f_hat (safety.prediction)
    calls: np.ndarray  #: (2 len(OPTIONAL),) int64 [address, key] of each optional stage
    mass: np.ndarray  #: (3, N) the agents' M (ep.mass itself), what the plant reads
    inv_mass: np.ndarray  #: (3, N) M^-1
    damp_lin: np.ndarray  #: (3, N)
    damp_quad: np.ndarray  #: (3, N)
    blocks: "Blocks"  #: the buffers of each block of agents (:class:`Blocks`)


class Blocks(NamedTuple):
    """The vehicles' stage buffers of each block of B = ep.agent_block agents
    (engine.layout.agent_block): row b of ``buffers`` holds block b's arrays one after the
    other, seen as the :class:`Work` fields of the same names by :func:`block_view` (the
    order of :func:`block_arrays`). While a block's four RK4 stages and its weight update run
    (:func:`advance_blocks`), its stages, weights and features stay in the cache. Empty for a
    fleet of one block, which the step runs on the Work itself (:func:`advance`)."""

    starts: np.ndarray  #: (blocks,) int64 first agent of each block: min(b B, N - B)
    buffers: np.ndarray  #: (blocks, L) the blocks' arrays, L = block_length(ep, B)
    size: int  #: B


class BlockArrays(NamedTuple):
    """The arrays of one block (B agents), in their order in a row of Blocks.buffers."""

    vs: np.ndarray  #: (4, 5, B) the block's VSP stage values (copied from the fleet's)
    dv: np.ndarray  #: (4, 5, B)
    y: np.ndarray  #: (NV, B)
    ys: np.ndarray  #: (NV, B)
    kk: np.ndarray  #: (4, NV, B)
    cos: np.ndarray  #: (B,)
    sin: np.ndarray
    e: np.ndarray  #: (3, B)
    z: np.ndarray
    h_inv: np.ndarray
    nu_c: np.ndarray
    e2: np.ndarray
    acc: np.ndarray
    f: np.ndarray
    f_hat: np.ndarray
    chi: np.ndarray
    acc_app: np.ndarray
    nu_cur: np.ndarray
    nu_r: np.ndarray
    nu_cz: np.ndarray
    mass: np.ndarray  #: (3, B) the block's agents' M
    inv_mass: np.ndarray
    damp_lin: np.ndarray
    damp_quad: np.ndarray
    gu: np.ndarray  #: (4, n_u, B)
    gv: np.ndarray
    gr: np.ndarray
    phi: np.ndarray  #: (4, B, P)
    dots: np.ndarray  #: (4, B)
    g: np.ndarray  #: (4, 3, B)


@jit_stage
def block_length(n_u, n_v, n_r, n_p, b):
    """Length of a row of Blocks.buffers: the arrays of :class:`BlockArrays` for b agents."""
    return b * (2 * 4 * NVSP + 2 * NV + 4 * NV + 2 + 17 * 3 + 4 * (n_u + n_v + n_r) + 4 * n_p
                + 4 + 12)


@jit_stage
def block_arrays(row, n_u, n_v, n_r, n_p, b):
    """The :class:`BlockArrays` of b agents in ``row`` (a row of Blocks.buffers: views, no
    copy)."""
    o = np.int64(0)
    vs = view(row[o:o + 4 * NVSP * b], (4, NVSP, b))
    o += 4 * NVSP * b
    dv = view(row[o:o + 4 * NVSP * b], (4, NVSP, b))
    o += 4 * NVSP * b
    y = view(row[o:o + NV * b], (NV, b))
    o += NV * b
    ys = view(row[o:o + NV * b], (NV, b))
    o += NV * b
    kk = view(row[o:o + 4 * NV * b], (4, NV, b))
    o += 4 * NV * b
    cos = row[o:o + b]
    sin = row[o + b:o + 2 * b]
    o += 2 * b
    # the 17 arrays of (3, b)
    e = view(row[o:o + 3 * b], (3, b))
    z = view(row[o + 3 * b:o + 6 * b], (3, b))
    h_inv = view(row[o + 6 * b:o + 9 * b], (3, b))
    nu_c = view(row[o + 9 * b:o + 12 * b], (3, b))
    e2 = view(row[o + 12 * b:o + 15 * b], (3, b))
    acc = view(row[o + 15 * b:o + 18 * b], (3, b))
    f = view(row[o + 18 * b:o + 21 * b], (3, b))
    f_hat = view(row[o + 21 * b:o + 24 * b], (3, b))
    chi = view(row[o + 24 * b:o + 27 * b], (3, b))
    acc_app = view(row[o + 27 * b:o + 30 * b], (3, b))
    nu_cur = view(row[o + 30 * b:o + 33 * b], (3, b))
    nu_r = view(row[o + 33 * b:o + 36 * b], (3, b))
    nu_cz = view(row[o + 36 * b:o + 39 * b], (3, b))
    mass = view(row[o + 39 * b:o + 42 * b], (3, b))
    inv_mass = view(row[o + 42 * b:o + 45 * b], (3, b))
    damp_lin = view(row[o + 45 * b:o + 48 * b], (3, b))
    damp_quad = view(row[o + 48 * b:o + 51 * b], (3, b))
    o += 51 * b
    gu = view(row[o:o + 4 * n_u * b], (4, n_u, b))
    o += 4 * n_u * b
    gv = view(row[o:o + 4 * n_v * b], (4, n_v, b))
    o += 4 * n_v * b
    gr = view(row[o:o + 4 * n_r * b], (4, n_r, b))
    o += 4 * n_r * b
    phi = view(row[o:o + 4 * n_p * b], (4, b, n_p))
    o += 4 * n_p * b
    dots = view(row[o:o + 4 * b], (4, b))
    o += 4 * b
    g = view(row[o:o + 12 * b], (4, 3, b))
    return BlockArrays(vs, dv, y, ys, kk, cos, sin, e, z, h_inv, nu_c, e2, acc, f, f_hat, chi,
                       acc_app, nu_cur, nu_r, nu_cz, mass, inv_mass, damp_lin, damp_quad, gu,
                       gv, gr, phi, dots, g)


@jit_stage
def block_arrays_of(ws, b):
    """The :class:`BlockArrays` of block b of the Work ws."""
    k = ws.blocks
    return block_arrays(k.buffers[b], ws.gu.shape[1], ws.gv.shape[1], ws.gr.shape[1],
                        ws.phi.shape[2], k.size)


@jit_alloc
def new_work(ep, dt):
    """The :class:`Work` of a chunk for ep and the step dt, with its :class:`Blocks` (none for
    a fleet of one block). With blocks, the Work's per-agent arrays hold the fleet's first
    stage of a chunk (:func:`evaluate`, then copied into the blocks: :func:`scatter_blocks`)
    and, after each step, the signals the monitors and the record read (e1, nu_c, M^-1 mu,
    M^-1 tau, f, W^T phi, chi: :func:`gather_signals`); the others keep the chunk's first
    stage."""
    n = ep.slot_offset.shape[1]
    n_p = ep.centres.shape[0]
    z3 = np.zeros((3, n))
    leak = ep.lam * ep.k4
    return Work(np.zeros((4, NVSP, n)), np.zeros((4, NVSP, n)), np.zeros((2, n)), np.zeros((NV, n)),
                np.zeros((NV, n)), np.zeros((4, NV, n)), np.zeros(n), np.zeros(n), z3.copy(),
                z3.copy(), z3.copy(), z3.copy(), z3.copy(), z3.copy(), z3.copy(), z3.copy(),
                z3.copy(), np.zeros((4, ep.axis_u.shape[0], n)),
                np.zeros((4, ep.axis_v.shape[0], n)), np.zeros((4, ep.axis_r.shape[0], n)),
                np.zeros((4, n, n_p)), np.zeros((4, n)),
                np.zeros(ep.axis_v.shape[0] * ep.axis_r.shape[0]), np.zeros((4, 3, n)),
                new_cells(n),
                weight_coefficients(dt, leak), weight_coefficients(dt / SUBSTEPS, leak),
                z3.copy(), z3.copy(), z3.copy(), np.zeros((6, n)), z3.copy(), z3.copy(),
                np.zeros(n), np.zeros(n), z3.copy(), z3.copy(), z3.copy(), ep.current.copy(),
                np.zeros(4 * n + 16, np.int64), np.zeros(4 * n + 16, np.int64),
                np.zeros(4 * n + 16), ep.obstacles.copy(), np.zeros((ep.obstacles.shape[0], 2)),
                np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n)),
                np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n)),
                np.zeros(n, np.int64),
                np.zeros((scratch_rows(n, ep.obstacles.shape[0], True, np.inf), 2)),
                np.zeros(scratch_rows(n, ep.obstacles.shape[0], True, np.inf)),
                np.zeros((2, n)), np.zeros(2 * len(OPTIONAL), np.int64), ep.mass, ep.inv_mass,
                ep.damp_lin, ep.damp_quad, new_blocks(ep))


@jit
def copy_agents(src, first, dst):
    """dst[..., j] = src[..., first + j]: agents first .. first + B - 1 of src (rows, N) into
    dst (rows, B)."""
    for a in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[a, j] = src[a, first + j]


@jit_alloc
def new_blocks(ep):
    """The :class:`Blocks` of ep: ceil(N / B) blocks of B = ep.agent_block agents, the agents'
    masses and damping copied in; none (empty arrays) when B = N."""
    n = ep.slot_offset.shape[1]
    size = min(ep.agent_block, n)
    nb = 0 if size == n else (n + size - 1) // size
    starts = np.zeros(nb, np.int64)
    for b in range(nb):
        starts[b] = min(b * size, n - size)
    length = block_length(ep.axis_u.shape[0], ep.axis_v.shape[0], ep.axis_r.shape[0],
                          ep.centres.shape[0], size)
    blocks = Blocks(starts, np.zeros((nb, length if nb > 0 else 0)), size)
    for b in range(nb):
        k = block_arrays(blocks.buffers[b], ep.axis_u.shape[0], ep.axis_v.shape[0],
                         ep.axis_r.shape[0], ep.centres.shape[0], size)
        copy_agents(ep.mass, starts[b], k.mass)
        copy_agents(ep.inv_mass, starts[b], k.inv_mass)
        copy_agents(ep.damp_lin, starts[b], k.damp_lin)
        copy_agents(ep.damp_quad, starts[b], k.damp_quad)
    return blocks


@jit_stage
def block_view(ws, b):
    """The :class:`Work` of block b: its arrays from ws.blocks (:func:`block_arrays_of`), the
    fleet's from ws (VSP stages' cells, obstacles and slots, the sensors', the safety
    filter's: with more than one block no stage uses these, engine.layout.agent_block)."""
    k = block_arrays_of(ws, b)
    return Work(vs=k.vs, dv=k.dv, rep=ws.rep, y=k.y, ys=k.ys, kk=k.kk, cos=k.cos, sin=k.sin,
                e=k.e, z=k.z, h_inv=k.h_inv, nu_c=k.nu_c, e2=k.e2, acc=k.acc, f=k.f,
                f_hat=k.f_hat, chi=k.chi, gu=k.gu, gv=k.gv, gr=k.gr, phi=k.phi, dots=k.dots,
                gvr=ws.gvr, g=k.g, cells=ws.cells, wc=ws.wc, wc_sub=ws.wc_sub,
                acc_app=k.acc_app, nu_cur=k.nu_cur, nu_r=k.nu_r, noise=ws.noise,
                pose_m=ws.pose_m, nu_m=ws.nu_m, cos_m=ws.cos_m, sin_m=ws.sin_m, e_raw=ws.e_raw,
                e_m=ws.e_m, nu_cz=k.nu_cz, current=ws.current, pair_i=ws.pair_i,
                pair_j=ws.pair_j, pair_d=ws.pair_d, obstacles=ws.obstacles,
                obstacle_velocity=ws.obstacle_velocity, slot_q=ws.slot_q, slot_p=ws.slot_p,
                slot_a=ws.slot_a, safe_x=ws.safe_x, safe_v=ws.safe_v, safe_a=ws.safe_a,
                safe_out=ws.safe_out, safe_status=ws.safe_status, safe_G=ws.safe_G,
                safe_b=ws.safe_b, safe_d=ws.safe_d, calls=ws.calls, mass=k.mass,
                inv_mass=k.inv_mass, damp_lin=k.damp_lin, damp_quad=k.damp_quad,
                blocks=ws.blocks)


@jit_stage
def block_count(ws):
    """The number of blocks of agents the vehicles' stages run in."""
    return ws.blocks.starts.shape[0]


@jit_stage
def block_vsps(ws, wb, first):
    """The VSP stage values and derivatives of the four stages of the block wb's agents (from
    agent ``first``) from the fleet's ws."""
    for s in range(4):
        for r in range(NVSP):
            for j in range(wb.vs.shape[2]):
                wb.vs[s, r, j] = ws.vs[s, r, first + j]
                wb.dv[s, r, j] = ws.dv[s, r, first + j]


@jit_stage
def gather_signals(wb, ws, first):
    """The block wb's signals of its first stage that the monitors and the record read (e1,
    nu_c, M^-1 mu, M^-1 tau, f, W^T phi, chi) into the fleet's ws, from agent ``first``."""
    for a in range(3):
        for j in range(wb.e.shape[1]):
            i = first + j
            ws.e[a, i] = wb.e[a, j]
            ws.nu_c[a, i] = wb.nu_c[a, j]
            ws.acc[a, i] = wb.acc[a, j]
            ws.acc_app[a, i] = wb.acc_app[a, j]
            ws.f[a, i] = wb.f[a, j]
            ws.f_hat[a, i] = wb.f_hat[a, j]
            ws.chi[a, i] = wb.chi[a, j]


@jit_inner
def scatter_blocks(ws):
    """The fleet's first stage (:func:`evaluate` on the fleet's arrays of ws) into each block
    of ws.blocks: every per-agent array of :class:`BlockArrays` but the VSPs' (copied at each
    step) and the masses (constant). Called through its address (:data:`OPTIONAL`), and only
    with blocks."""
    for b in range(block_count(ws)):
        k = block_arrays_of(ws, b)
        i0 = ws.blocks.starts[b]
        copy_agents(ws.y, i0, k.y)
        copy_agents(ws.ys, i0, k.ys)
        for s in range(4):
            copy_agents(ws.kk[s], i0, k.kk[s])
            copy_agents(ws.gu[s], i0, k.gu[s])
            copy_agents(ws.gv[s], i0, k.gv[s])
            copy_agents(ws.gr[s], i0, k.gr[s])
            copy_agents(ws.g[s], i0, k.g[s])
            for j in range(k.phi.shape[1]):
                k.dots[s, j] = ws.dots[s, i0 + j]
                for p in range(k.phi.shape[2]):
                    k.phi[s, j, p] = ws.phi[s, i0 + j, p]
        for j in range(k.cos.shape[0]):
            k.cos[j] = ws.cos[i0 + j]
            k.sin[j] = ws.sin[i0 + j]
        for src, dst in ((ws.e, k.e), (ws.z, k.z), (ws.h_inv, k.h_inv), (ws.nu_c, k.nu_c),
                         (ws.e2, k.e2), (ws.acc, k.acc), (ws.f, k.f), (ws.f_hat, k.f_hat),
                         (ws.chi, k.chi), (ws.acc_app, k.acc_app), (ws.nu_cur, k.nu_cur),
                         (ws.nu_r, k.nu_r), (ws.nu_cz, k.nu_cz)):
            copy_agents(src, i0, dst)


@jit_inner
def obstacles_at(t, ep, ws):
    """Write the obstacles [O_x, O_y, R_k] (K, 3) at time t into ws.obstacles (velocities in
    ws.obstacle_velocity) when some move; nothing otherwise (ws.obstacles is then ep's copy,
    made by new_work and never written). A called function, and its callers skip the call
    when nothing moves: a call passes every array of ep and ws as arguments."""
    if ep.use_moving:
        obstacle_state(t, ep.obstacles[:, 2], ep.obstacle_waypoints, ep.obstacle_times,
                       ep.obstacle_points, ep.obstacle_velocity, ws.obstacles,
                       ws.obstacle_velocity)


@jit_inner
def slots_at(t, ep, ws):
    """The slots at time t into ws.slot_q, slot_p, slot_a: the TRP on its path
    (formation.paths) or on the line, the formation's shape through its changes
    (formation.reference.slot_states)."""
    if ep.use_path:
        qx, qy, vx, vy, ax, ay, psi, w, wd = path_point(t, ep.path_speed, ep.path)
    else:
        qx = ep.ref_position[0] + ep.ref_velocity[0] * t
        qy = ep.ref_position[1] + ep.ref_velocity[1] * t
        vx, vy, ax, ay, psi, w, wd = (ep.ref_velocity[0], ep.ref_velocity[1], 0.0, 0.0,
                                      ep.ref_heading, 0.0, 0.0)
    slot_states(t, qx, qy, vx, vy, ax, ay, psi, w, wd, ep.offsets, ep.change_times,
                ep.change_blend, ep.change_offsets, ws.slot_q, ws.slot_p, ws.slot_a)


@jit_stage
def stage_inputs(t, ep, ws):
    """What moves with time for the VSPs' stage at t: the moving obstacles into ws.obstacles
    (and their velocities) and the slots into ws.slot_q, slot_p, slot_a; nothing when
    nothing moves and the slots are the paper's. Inlined: its branches cost nothing, and the
    called functions (which receive every array of ep and ws as arguments) run only when on."""
    if ep.use_moving:
        obstacles_at(t, ep, ws)
    if ep.general_slots:
        slots_at(t, ep, ws)


@jit_stage
def vsp_stage(s, t, ep, ws):
    """Derivative dv[s] of the VSP block at stage values vs[s] and time t (eqs. 42-47), with
    the obstacles of ws.obstacles (ep's copy, or the moving ones at t) and the slots at t
    (:func:`stage_inputs`)."""
    stage_inputs(t, ep, ws)
    v = ws.vs[s]
    d = ws.dv[s]
    vsp_input(t, v[VSP_Q:VSP_Q + 2], v[VSP_P:VSP_P + 2], ep.slot_offset, ep.ref_position,
              ep.ref_velocity, ws.obstacles, ep.c1, ep.c2, ep.k_rep, ep.r_safe, ep.remedy,
              ep.saddle_gain, ep.cos_saddle, ep.use_cells, ws.rep, ws.cells, d[VSP_P:VSP_P + 2],
              d[VSP_PSI], ws.obstacle_velocity, ep.braking, ep.inv_2a, ep.general_slots,
              ws.slot_q, ws.slot_p, ws.slot_a, ep.feedforward)
    position_rate(v, d)


@jit_stage
def position_rate(v, d):
    """q_dot = p (eq. 42) into the VSP derivative d from the VSP stage values v."""
    for a in range(2):
        for i in range(v.shape[1]):
            d[VSP_Q + a, i] = v[VSP_P + a, i]


@jit_stage
def stage_features(s, nu, separable, width, centres, axis_u, axis_v, axis_r, gu, gv, gr, gvr,
                   phi, dots):
    """RBF features phi[s] (N, P) of eq. 7 at the stage velocities nu (3, N), and the dot
    products with the earlier stages (learning.composite.feature_dots). Takes the arrays it
    needs, not ep and ws."""
    if separable:
        inv_two_j = 1.0 / (2.0 * width)
        axis_gaussians(nu[0], axis_u, inv_two_j, gu[s])
        axis_gaussians(nu[1], axis_v, inv_two_j, gv[s])
        axis_gaussians(nu[2], axis_r, inv_two_j, gr[s])
        tensor_features(gu[s], gv[s], gr[s], 1.0 / np.sqrt(2.0 * np.pi * width), gvr, phi[s])
    else:
        features(nu, centres, width, phi[s])
    feature_dots(s, gu, gv, gr, 1.0 / (2.0 * np.pi * width), separable, phi, dots)


@jit_stage
def index_rates(t, e, f, f_hat, out):
    """Integrands of the performance indexes (section 6) into ``out`` (4, N): ||e1||,
    t ||e1||, ||e_f||, t ||e_f|| with e_f = f - W^T phi."""
    for i in range(e.shape[1]):
        en = np.sqrt(e[0, i] * e[0, i] + e[1, i] * e[1, i] + e[2, i] * e[2, i])
        q0 = f[0, i] - f_hat[0, i]
        q1 = f[1, i] - f_hat[1, i]
        q2 = f[2, i] - f_hat[2, i]
        efn = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        out[0, i] = en
        out[1, i] = t * en
        out[2, i] = efn
        out[3, i] = t * efn


class PlantParams(NamedTuple):
    """The fields of :class:`~flotilla.engine.layout.EngineParams` the vehicle stage's plant
    reads (:func:`plant_stage`; same names): a narrow tuple for :func:`thrusters`, a called
    function, which receives every field of its tuples as arguments (Numba flattens them:
    about 37 arrays in ep). The inlined stages could take ep and ws instead: that measured
    the same (0.891 s against 0.887 s for a paper run), and the command's narrow tuples were
    dropped for it; with the stages called, ep and ws had cost 1.08 s against 0.96 s."""

    mass: np.ndarray
    inv_mass: np.ndarray
    damp_lin: np.ndarray
    damp_quad: np.ndarray
    max_force: np.ndarray
    max_rate: np.ndarray
    kr: float
    k3: float
    kc3_lx: float
    c_lx: float
    use_sensors: bool
    use_windup: bool
    use_limits: bool
    use_lag: bool
    use_current: bool
    thrust_tau: float
    windup_gain: float
    windup_threshold: float
    windup_chen: bool


class PlantWork(NamedTuple):
    """The buffers of :class:`Work` the vehicle stage's plant uses (:func:`plant_stage`)."""

    kk: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    e: np.ndarray
    e2: np.ndarray
    acc: np.ndarray
    acc_app: np.ndarray
    f: np.ndarray
    f_hat: np.ndarray
    chi: np.ndarray
    g: np.ndarray
    nu_cur: np.ndarray
    nu_r: np.ndarray
    current: np.ndarray
    nu_m: np.ndarray
    calls: np.ndarray


@jit_stage
def plant_params(ep, ws):
    """The :class:`PlantParams` of ep (no copy), the agents' masses and damping those of the
    Work ws (those of its block of agents)."""
    return PlantParams(ws.mass, ws.inv_mass, ws.damp_lin, ws.damp_quad, ep.max_force,
                       ep.max_rate, ep.kr, ep.k3, ep.kc3_lx, ep.c_lx, ep.use_sensors,
                       ep.use_windup, ep.use_limits, ep.use_lag, ep.use_current, ep.thrust_tau,
                       ep.windup_gain, ep.windup_threshold, ep.windup_chen)


@jit_stage
def plant_work(ws):
    """The :class:`PlantWork` of ws (the same arrays)."""
    return PlantWork(ws.kk, ws.cos, ws.sin, ws.e, ws.e2, ws.acc, ws.acc_app, ws.f, ws.f_hat,
                     ws.chi, ws.g, ws.nu_cur, ws.nu_r, ws.current, ws.nu_m, ws.calls)


@jit_stage
def velocity_view(use_sensors, y, nu_m):
    """The velocity the controller sees at the stage values y: the true one or, with
    [sensors], the measured nu_m."""
    return nu_m if use_sensors else y[NU:NU + 3]


@jit_stage
def controller_view(use_sensors, y, pose_m, nu_m, cos_m, sin_m, e_m, cos, sin, e):
    """What the controller sees of the stage values y: the true pose, velocity, heading's cos
    and sin and error, or with [sensors] the measured ones (vehicles.sensors)."""
    pose_in = pose_m if use_sensors else y[POSE:POSE + 3]
    cos_in = cos_m if use_sensors else cos
    sin_in = sin_m if use_sensors else sin
    e_in = e_m if use_sensors else e
    return pose_in, velocity_view(use_sensors, y, nu_m), cos_in, sin_in, e_in


@jit_inner
def safety_stage(t, y, ep, ws):
    """The safety-barrier filter (control.safety) on the commanded motion, in place on
    ws.acc = M^-1 mu: each agent's earth-frame position, velocity and nominal acceleration
    as the controller sees them at the stage values y, a = R(psi) (f_hat + M^-1 mu + r J [u, v])
    with the network's f_hat for the unknown f (J = rotation by +90 deg), filtered, and the
    surge and sway command of an agent the filter changed turned back:
    M^-1 mu = R(psi)^T a - f_hat - r J nu. The yaw command is left alone; an agent the filter
    leaves (status 0) keeps its command bit for bit. Called through its address
    (:data:`OPTIONAL`), and only with the filter."""
    pose_in, nu_in, cos_in, sin_in, _ = controller_view(ep.use_sensors, y, ws.pose_m, ws.nu_m,
                                                        ws.cos_m, ws.sin_m, ws.e_m, ws.cos,
                                                        ws.sin, ws.e)
    nu_hat = y[NU_HAT:NU_HAT + 3]
    if ep.safety_spem:  # the SPEM's estimate of what f_hat misses (eq. 53)
        for a in range(2):
            for i in range(nu_in.shape[1]):
                x = nu_in[a, i] - nu_hat[a, i]
                ws.safe_d[a, i] = spem_rate(-0.0, x, ep.k3, ep.kc3_lx, ep.kr)
    for i in range(nu_in.shape[1]):
        c, sn = cos_in[i], sin_in[i]
        u, v, r = nu_in[0, i], nu_in[1, i], nu_in[2, i]
        ws.safe_x[0, i] = pose_in[0, i]
        ws.safe_x[1, i] = pose_in[1, i]
        ws.safe_v[0, i] = c * u - sn * v
        ws.safe_v[1, i] = sn * u + c * v
        bu = ws.f_hat[0, i] + ws.safe_d[0, i] + ws.acc[0, i] - r * v
        bv = ws.f_hat[1, i] + ws.safe_d[1, i] + ws.acc[1, i] + r * u
        ws.safe_a[0, i] = c * bu - sn * bv
        ws.safe_a[1, i] = sn * bu + c * bv
    if ep.safety_obstacles and ep.use_moving:
        obstacles_at(t, ep, ws)
    safety_filter_robust(ws.safe_x, ws.safe_v, ws.safe_a, ep.hull_radius, ep.safety_margin,
                         ws.obstacles, ws.obstacle_velocity, ep.safety_obstacles, ep.safety_k0,
                         ep.safety_k1, ws.safe_G, ws.safe_b, ws.safe_out, ws.safe_status,
                         ep.safety_robust, np.inf)
    for i in range(nu_in.shape[1]):
        if ws.safe_status[i] != 0:
            c, sn = cos_in[i], sin_in[i]
            ax, ay = ws.safe_out[0, i], ws.safe_out[1, i]
            ws.acc[0, i] = (c * ax + sn * ay - ws.f_hat[0, i] - ws.safe_d[0, i]
                            + nu_in[2, i] * nu_in[1, i])
            ws.acc[1, i] = (-sn * ax + c * ay - ws.f_hat[1, i] - ws.safe_d[1, i]
                            - nu_in[2, i] * nu_in[0, i])


@jit_stage
def vehicle_stage(s, t, m, m_dot, y, weights, wc, ep, ws):
    """Derivative kk[s] of the vehicle block at stage values y (NV, N), time t, funnel
    (m, m_dot), given the VSP stage s in ws and W^T = ``weights`` at the start of the step.
    Leaves the stage's signals (e1, nu_c, mu = M acc, f, W^T phi, chi) in ws. The controller
    sees the true pose and velocity, or with [sensors] the measured ones (ws.noise, held over
    the step; vehicles.sensors); the plant (eq. 41) moves with the true state of y and the
    applied force; ws.e (the true error) feeds the performance indexes. Inlined, as are
    :func:`control_stage` and :func:`plant_stage`. The safety filter (:func:`safety_stage`)
    is called through its address in ws.calls (:data:`OPTIONAL`)."""
    control_stage(s, t, m, m_dot, y, weights, wc, ep, ws)
    if ep.use_safety:  # the least change of the command that keeps the barriers
        call_void_at(safety_stage, ws.calls[SAFETY], ws.calls[SAFETY + 1], (t, y, ep, ws))
    plant_stage(s, t, y, plant_params(ep, ws), plant_work(ws))


@jit_stage
def control_stage(s, t, m, m_dot, y, weights, wc, sp, sw):
    """The command of the vehicle stage into sw.acc = M^-1 mu (sp: the EngineParams, sw: the
    Work; inlined into the step: 0.94 -> 0.89 s): tracking error (eq. 18), the
    sensors' view, funnel transform (eqs. 22, 48), virtual control (eq. 49), Levant
    differentiator (eq. 51), features (eq. 7), network output (eq. 54), control law (eq. 50)."""
    pose = y[POSE:POSE + 3]
    k = sw.kk[s]
    cos_sin(pose[2], sw.cos, sw.sin)
    tracking_error(pose, sw.vs[s, VSP_Q:VSP_Q + 3], sw.e)  # eq. 18, eta_d = [q, psi_d]
    if sp.use_sensors:
        measured_inputs(m, y, sw.vs[s, VSP_Q:VSP_Q + 3], sw.noise, sw.pose_m, sw.nu_m, sw.cos_m,
                        sw.sin_m, sw.e_raw, sw.e_m)
    pose_in, nu_in, cos_in, sin_in, e_in = controller_view(
        sp.use_sensors, y, sw.pose_m, sw.nu_m, sw.cos_m, sw.sin_m, sw.e_m, sw.cos, sw.sin, sw.e)
    transformed_error(e_in, m, sw.z, sw.h_inv)  # eqs. 22, 48
    virtual_control(cos_in, sin_in, sw.dv[s, VSP_Q:VSP_Q + 3], e_in, sw.z, sw.h_inv, m, m_dot,
                    sp.k1, sp.kc1, sp.kr, sw.nu_c)  # eq. 49, eta_d_dot = [p, psi_d_dot]
    nu_f = k[NU_E:NU_E + 3]  # nu_e_dot = nu_f
    levant(y[NU_E:NU_E + 3], y[NU_G:NU_G + 3], sw.nu_c, sp.lev_ka, sp.lev_kb, nu_f,
           k[NU_G:NU_G + 3])  # eq. 51
    stage_features(s, nu_in, sp.separable, sp.rbf_width, sp.centres, sp.axis_u, sp.axis_v,
                   sp.axis_r, sw.gu, sw.gv, sw.gr, sw.gvr, sw.phi, sw.dots)  # eq. 7
    network_output(s, weights, sw.phi, wc, sp.lam, sw.dots, sw.g, sw.f_hat)  # eq. 54
    if sp.use_windup:  # the law's e2 becomes z2 = e2 - zeta (control.anti_windup)
        compensated_virtual_control(sw.nu_c, y[WINDUP:WINDUP + 3], sw.nu_cz)
    control_law(nu_in, sw.nu_cz if sp.use_windup else sw.nu_c, sw.f_hat, nu_f, cos_in, sin_in,
                sw.z, sw.h_inv, sp.k2, sp.kc2, sp.kr, sw.e2, sw.acc)  # eq. 50


@jit_stage
def plant_stage(s, t, y, sp, sw):
    """The plant of the vehicle stage for the command in sw.acc (sp: :class:`PlantParams`,
    sw: :class:`PlantWork`): the applied force (:func:`thrusters`), the plant (eq. 41, in the
    current), the SPEM (eqs. 52-53), the learning signal (eq. 54) and the performance
    indexes' integrands, into kk[s]."""
    nu = y[NU:NU + 3]
    k = sw.kk[s]
    nu_in = velocity_view(sp.use_sensors, y, sw.nu_m)
    if sp.use_limits or sp.use_windup:
        call_void_at(thrusters, sw.calls[THRUSTERS], sw.calls[THRUSTERS + 1], (y, sp, sw, k))
    acc = applied(sp.use_limits, sw.acc, sw.acc_app)
    kinematics(nu, sw.cos, sw.sin, k[POSE:POSE + 3])  # eq. 41
    if sp.use_current:  # hydrodynamics on the velocity through the water (ocean.current)
        body_current(sw.current, sw.cos, sw.sin, sw.nu_cur)
        relative_velocity(nu, sw.nu_cur, sw.nu_r)
        uncertainty(sw.nu_r, sp.mass, sp.damp_lin, sp.damp_quad, sp.inv_mass, sw.f)
        add_frame_rotation(nu, sw.nu_cur, sw.f)
    else:
        uncertainty(nu, sp.mass, sp.damp_lin, sp.damp_quad, sp.inv_mass, sw.f)
    dynamics(sw.f, acc, k[NU:NU + 3])  # eq. 41
    prediction_error(nu_in, y[NU_HAT:NU_HAT + 3], sw.chi)  # eq. 52
    spem(sw.f_hat, acc, sw.chi, sp.k3, sp.kc3_lx, sp.kr, k[NU_HAT:NU_HAT + 3])  # eq. 53
    learning_signal(sw.e2, sw.chi, sp.c_lx, sw.g[s])  # eq. 54
    index_rates(t, sw.e, sw.f, sw.f_hat, k[INTEG:INTEG + 4])


@jit_stage
def measured_inputs(m, y, eta_d, noise, pose_m, nu_m, cos_m, sin_m, e_raw, e_m):
    """What the controller sees with [sensors] (vehicles.sensors): the measured pose and
    velocity of the stage values y with the held noise, the measured heading's cos and sin,
    and the measured error eta_m - eta_d kept inside the funnel m."""
    measure(y[POSE:POSE + 3], y[NU:NU + 3], noise, pose_m, nu_m)
    cos_sin(pose_m[2], cos_m, sin_m)
    tracking_error(pose_m, eta_d, e_raw)
    keep_inside(e_raw, m, e_m)


@jit_inner
def thrusters(y, sp, sw, k):
    """M^-1 tau, the acceleration the thrusters apply for the command sw.acc = M^-1 mu
    (vehicles.actuators), into sw.acc_app: sat(tau_a) with a lag (tau_a_dot into k), sat(mu)
    with limits (without, the caller uses sw.acc itself: vehicles.actuators.applied); with
    anti-windup the auxiliary system's zeta_dot into k. Called through its address
    (:data:`OPTIONAL`), not inlined, and only with
    limits, a lag or anti-windup; sp, sw: :class:`PlantParams`, :class:`PlantWork`. A lag
    implies ``use_limits`` (engine.layout.prepare sets it): the caller then applies
    sw.acc_app."""
    if sp.use_lag:
        lag_rate(sw.acc, sp.mass, y[THRUST:THRUST + 3], sp.thrust_tau, sp.max_rate,
                 k[THRUST:THRUST + 3])
        saturate_thrust(y[THRUST:THRUST + 3], sp.inv_mass, sp.max_force, sw.acc_app)
    elif sp.use_limits:
        saturate(sw.acc, sp.mass, sp.inv_mass, sp.max_force, sw.acc_app)
    if sp.use_windup:
        auxiliary_rate(sw.e2, sw.acc, applied(sp.use_limits, sw.acc, sw.acc_app),
                       y[WINDUP:WINDUP + 3], sp.windup_gain, sp.windup_threshold,
                       sp.windup_chen, k[WINDUP:WINDUP + 3])


@jit_inner
def evaluate(t, x, ep, ws):
    """The first stage of a step from (t, x): VSP derivative dv[0], vehicle derivative kk[0]
    and the signals at (t, x) in ws."""
    n = ep.slot_offset.shape[1]
    s = unpack(x, n, ep.centres.shape[0])
    first = np.int64(0)  # a run-time 0: a literal would compile a second version of the callee
    v = ws.vs[first]
    load_vsps(s, v[VSP_Q:VSP_Q + 2], v[VSP_P:VSP_P + 2], v[VSP_PSI])
    vsp_stage(first, t, ep, ws)
    m, m_dot = funnel(t, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
    if ep.use_sensors or ep.use_variation:
        call_void_at(held_inputs, ws.calls[HELD], ws.calls[HELD + 1], (t, s, ep, ws))
    load_vehicles(s, ws.y)
    vehicle_stage(first, t, m, m_dot, ws.y, s.weights, ws.wc, ep, ws)
    if ws.blocks.starts.shape[0] > 0:  # the first stage into the blocks, which the step uses
        call_void_at(scatter_blocks, ws.calls[SCATTER], ws.calls[SCATTER + 1], (ws,))


@jit_inner
def held_inputs(t, s, ep, ws):
    """What is held over the step from t: the sensors' noise sample (white + the state's bias;
    vehicles.sensors) and the current over ground (the state's variation; ocean.current).
    Called through its address (:data:`OPTIONAL`), and only with one of them
    (:func:`fleet_end`, :func:`evaluate`): inlined, with
    :func:`step_discrete`, a cold compile measured 62.7-64.6 s against 62.1 s called."""
    if ep.use_sensors:
        measurement_noise(t, ep.sensor_rate, ep.sensor_seed, ep.pose_std, ep.velocity_std,
                          ws.noise)
        if ep.use_bias:
            add_bias(s.sensor_bias, ws.noise)
    if ep.use_variation:
        current_velocity(ep.current_speed, ep.current_direction, s.current_offset, ws.current)


@jit_inner
def step_discrete(t, t_new, s_new, ep):
    """The discrete states from t to t_new in s_new (which holds them at t): the sensors'
    bias and the current's variation, stepped exactly when a new sample begins. Called
    through its address (:data:`OPTIONAL`), and only with one of them."""
    if ep.use_bias:
        step_bias(t, t_new, ep.sensor_rate, ep.sensor_seed, ep.bias_std, ep.bias_decay,
                  s_new.sensor_bias)
    if ep.use_variation:
        step_variation(t, t_new, ep.current_rate, ep.current_seed, ep.current_std,
                       ep.current_decay, s_new.current_offset)


@jit_inner
def advance(t, x, x_new, h, t_new, wc, ep, ws):
    """One RK4 step of length h from (t, x), given its first stage in ws (:func:`evaluate`),
    into x_new; then the first stage of the next step at (t_new, x_new) into ws (t_new = t + h
    as the loop computes it, (k + 1) dt). ``wc`` = weight_coefficients(h). A fleet in more
    than one block of agents (ws.blocks) is stepped by :func:`advance_blocks` instead, called
    through its address (:data:`OPTIONAL`)."""
    if ws.blocks.starts.shape[0] > 0:
        call_void_at(advance_blocks, ws.calls[BLOCKED], ws.calls[BLOCKED + 1],
                     (t, x, x_new, h, t_new, wc, ep, ws))
        return
    n = ep.slot_offset.shape[1]
    n_p = ep.centres.shape[0]
    s_old = unpack(x, n, n_p)
    s_new = unpack(x_new, n, n_p)
    vsp_steps(t, h, t_new, s_new, ep, ws)
    vehicles_step(t, h, t_new, wc, s_old, s_new, s_old, s_new, True, ep, ws, ws)


@jit_stage
def vsp_steps(t, h, t_new, s_new, ep, ws):
    """The VSPs' stages 1-3 of the step from t (their first in ws.dv[0]), their RK4
    combination into ws.vs[0] and s_new, and their first stage of the next step at t_new
    (eqs. 42-47 for the whole fleet: the potential fields couple the agents; the vehicles'
    stages read none of what the stage at t_new overwrites)."""
    for s in range(1, 4):
        rk4_stage(ws.vs[0], ws.dv[s - 1], RK4_NODES[s] * h, ws.vs[s])
        vsp_stage(s, t + RK4_NODES[s] * h, ep, ws)
    rk4_combine(ws.vs[0], ws.dv, h, ws.vs[0])
    v = ws.vs[0]
    store_vsps(v[VSP_Q:VSP_Q + 2], v[VSP_P:VSP_P + 2], v[VSP_PSI], s_new)
    first = np.int64(0)  # a run-time 0: a literal would compile a second version of the callee
    vsp_stage(first, t_new, ep, ws)


@jit_stage
def vehicles_step(t, h, t_new, wc, s_old, s_new, b_old, b_new, last, ep, ws, wb):
    """The vehicles' part of the step from t for the agents of the Work wb (b_old, b_new:
    their State views before and after; the whole fleet's s_old, s_new and ws): stages 1-3,
    the RK4 combination and weight update (:func:`block_end`), the fleet's discrete states
    and held inputs when ``last`` (:func:`fleet_end`), then the first stage of the next step
    at t_new. Given the VSP stages in wb."""
    for j in range(4):  # vehicle stages 1, 2, 3; then the first stage of the next step
        if j < 3:
            s = j + 1
            rk4_stage(wb.y, wb.kk[j], RK4_NODES[s] * h, wb.ys)
            ts, y, weights = t + RK4_NODES[s] * h, wb.ys, b_old.weights
        else:  # one copy of the stage's code for all four (compile time)
            s = j - 3
            block_end(h, wc, b_old, b_new, ep, wb)
            if last:
                fleet_end(t, t_new, s_old, s_new, ep, ws)
            ts, y, weights = t_new, wb.y, b_new.weights
        m, m_dot = funnel(ts, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
        vehicle_stage(s, ts, m, m_dot, y, weights, wc, ep, wb)


@jit_inner
def advance_blocks(t, x, x_new, h, t_new, wc, ep, ws):
    """:func:`advance` for a fleet in blocks of agents (:class:`Blocks`, from
    engine.layout.agent_block), so that each block's stages, weights and features stay in
    the cache: the VSPs' stages, their combination and the first VSP stage of the next step
    for the whole fleet; then, block by block, the vehicles' part of the step
    (:func:`vehicles_step`), whose signals the monitors and the record read go to the
    fleet's arrays (:func:`gather_signals`). The vehicles of different agents interact only
    through the VSPs, so every agent's numbers are those of :func:`advance` bit for bit
    (tests/test_blocks.py; the one exception, in a run already failing: vmath.cos_sin falls
    back to libm for a whole block when one of its headings is not finite or beyond
    TRIG_MAX). Called through its address (:data:`OPTIONAL`), and only with more than one
    block: a paper-sized fleet neither compiles nor links it."""
    n = ep.slot_offset.shape[1]
    n_p = ep.centres.shape[0]
    s_old = unpack(x, n, n_p)
    s_new = unpack(x_new, n, n_p)
    vsp_steps(t, h, t_new, s_new, ep, ws)
    nb = block_count(ws)
    size = ws.blocks.size
    for b in range(nb):
        wb, i0 = block_view(ws, b), ws.blocks.starts[b]
        block_vsps(ws, wb, i0)
        vehicles_step(t, h, t_new, wc, s_old, s_new, agents_of(s_old, i0, size),
                      agents_of(s_new, i0, size), b == nb - 1, ep, ws, wb)
        gather_signals(wb, ws, i0)


@jit_stage
def block_end(h, wc, s_old, s_new, ep, wb):
    """The end of a step of length h for the block of agents wb (s_old, s_new: its State
    views before and after): the vehicles' RK4 combination into wb.y and s_new and the
    weights' closed form (eq. 54)."""
    rk4_combine(wb.y, wb.kk, h, wb.y)
    weight_update(s_old.weights, s_new.weights, wb.phi, wb.g, wc, ep.lam)
    store_vehicles(wb.y, s_new)


@jit_stage
def fleet_end(t, t_new, s_old, s_new, ep, ws):
    """The end of the step from t to t_new for the whole fleet, after the (last block's)
    vehicles' RK4 combination: the discrete states carried and stepped, then the inputs held
    over the next step, which its first vehicle stage needs (with them, one block of agents:
    engine.layout.agent_block)."""
    n = ep.slot_offset.shape[1]
    for i in range(n):  # the discrete states, carried
        for a in range(6):
            s_new.sensor_bias[i, a] = s_old.sensor_bias[i, a]
    for a in range(2):
        s_new.current_offset[a] = s_old.current_offset[a]
    if ep.use_bias or ep.use_variation:
        call_void_at(step_discrete, ws.calls[DISCRETE], ws.calls[DISCRETE + 1],
                     (t, t_new, s_new, ep))
    if ep.use_sensors or ep.use_variation:
        call_void_at(held_inputs, ws.calls[HELD], ws.calls[HELD + 1], (t_new, s_new, ep, ws))


#: Numba's type of a state vector (float64, 1-d, C-contiguous).
VECTOR = types.Array(types.float64, 1, "C")


_OPTIONAL_CALLS: dict = {}  # (type of EngineParams, stages used) -> ws.calls


def optional_used(ep) -> tuple:
    """Which of the :data:`OPTIONAL` stages ep runs (bools, in that order)."""
    blocks = bool(ep.agent_block < ep.slot_offset.shape[1])
    return (bool(ep.use_safety), bool(ep.use_limits or ep.use_windup),
            bool(ep.use_sensors or ep.use_variation), bool(ep.use_bias or ep.use_variation),
            blocks, blocks)


def optional_calls(ep) -> np.ndarray:
    """ws.calls for ``ep`` (read-only, int64): [address, key] of each :data:`OPTIONAL` stage
    ep runs, compiled or loaded from the cache the first time for its type of EngineParams
    (:func:`flotilla.engine.calls.address_of`), and [0, 0] for each stage it does not run,
    whose code is then never compiled (the safety filter's QPs alone were about a tenth of
    the engine's compile). Valid in this process only, as every address."""
    used = optional_used(ep)
    ep_type = typeof(ep)
    got = _OPTIONAL_CALLS.get((ep_type, used))
    if got is None:
        calls = np.zeros(2 * len(OPTIONAL), np.int64)
        functions = (safety_stage, thrusters, held_inputs, step_discrete, advance_blocks,
                     scatter_blocks)
        for i, (function, argtypes) in enumerate(zip(functions, optional_signatures(ep_type))):
            if used[i]:
                calls[2 * i:2 * i + 2] = address_of(function, argtypes, returns_nothing=True)
        calls.flags.writeable = False
        got = _OPTIONAL_CALLS[(ep_type, used)] = calls
    return got


def optional_signatures(ep_type):
    """The argument types (Numba) of the :data:`OPTIONAL` stages as the step calls them."""
    f64 = types.float64
    ws_type = return_type(new_work, (ep_type, f64))
    y_type = ws_type.types[ws_type.fields.index("ys")]  # the (NV, N) stage values; kk[s] alike
    s_type = return_type(unpack, (VECTOR, types.int64, types.int64))
    sp_type = types.NamedTuple([(ws_type if f in ws_type.fields else ep_type).types[
        (ws_type if f in ws_type.fields else ep_type).fields.index(f)]
        for f in PlantParams._fields], PlantParams)
    sw_type = types.NamedTuple([ws_type.types[ws_type.fields.index(f)]
                                for f in PlantWork._fields], PlantWork)
    return ((f64, y_type, ep_type, ws_type), (y_type, sp_type, sw_type, y_type),
            (f64, s_type, ep_type, ws_type), (f64, f64, s_type, ep_type),
            step_signatures(ep_type)[0], (ws_type,))


def step_signatures(ep_type):
    """The argument types (Numba) of :func:`advance` and :func:`evaluate` as :func:`run_chunk`
    calls them, for EngineParams of type ``ep_type``."""
    ws_type = return_type(new_work, (ep_type, types.float64))
    wc_type = ws_type.types[ws_type.fields.index("wc")]
    f64 = types.float64
    return ((f64, VECTOR, VECTOR, f64, f64, wc_type, ep_type, ws_type),
            (f64, VECTOR, ep_type, ws_type))


class Outputs(NamedTuple):
    """Signals of one evaluation of the closed loop (agents on the leading axis)."""

    tau: np.ndarray  #: (N, 2) VSP input, m/s^2
    psi_d_dot: np.ndarray  #: (N,) desired yaw rate, rad/s
    desired_pose: np.ndarray  #: (N, 3) eta_d = [q, psi_d]
    tracking_error: np.ndarray  #: (N, 3) e1
    funnel: float  #: m(t), same every axis
    nu_c: np.ndarray  #: (N, 3) virtual control
    nu_f: np.ndarray  #: (N, 3) estimate of nu_c_dot
    e2: np.ndarray  #: (N, 3) nu - nu_c
    control: np.ndarray  #: (N, 3) mu, N, N, N m
    f: np.ndarray  #: (N, 3) true f(nu)
    f_estimate: np.ndarray  #: (N, 3) W^T phi(nu)
    prediction_error: np.ndarray  #: (N, 3) chi = nu - nu_hat
    applied_control: np.ndarray  #: (N, 3) tau = sat(mu), what the thrusters apply


def rhs(t, x, ep):
    """The closed-loop right-hand side x_dot = F(t, x) as a flat vector (the layout of x), and
    the signals at (t, x) (:class:`Outputs`): the first stage of :func:`advance` with the
    weight law (eq. 54) written as printed (:func:`flotilla.learning.composite.weight_rate`).
    For tests and for users who integrate the closed loop with a solver of their own. ``t`` is
    taken as a float and ``x`` as a writable float64 vector (copied when it is not one), the
    types the step's optional stages are compiled for. It evaluates the fleet as one block of
    agents (engine.layout.agent_block), the same numbers bit for bit."""
    x = np.asarray(x, dtype=np.float64)
    if not (x.flags.c_contiguous and x.flags.writeable):
        x = x.copy()
    n = ep.slot_offset.shape[1]
    if ep.agent_block != n:  # one block: every signal of the stage in the whole Work
        ep = ep._replace(agent_block=n)
    return _rhs_with(float(t), x, ep, optional_calls(ep))


@jit_alloc
def _rhs_with(t, x, ep, calls):
    """:func:`rhs` given ws.calls (:func:`optional_calls`; addresses of this process only)."""
    n = ep.slot_offset.shape[1]
    n_p = ep.centres.shape[0]
    ws = new_work(ep, 0.01)
    for i in range(calls.shape[0]):
        ws.calls[i] = calls[i]
    evaluate(t, x, ep, ws)
    s = unpack(x, n, n_p)
    x_dot, ds = empty_state(n, n_p)
    k = ws.kk[0]
    d = ws.dv[0]
    store_vehicles(k, ds)
    store_vsps(d[VSP_Q:VSP_Q + 2], d[VSP_P:VSP_P + 2], d[VSP_PSI], ds)  # discrete states: 0
    weight_rate(s.weights, ws.phi[0], ws.g[0], ep.lam, ep.k4, ds.weights)
    m, _ = funnel(t, ep.funnel_kb, ep.funnel_kl, ep.funnel_kz)
    mu = np.empty((3, n))
    tau = np.empty((3, n))
    for a in range(3):
        for i in range(n):
            mu[a, i] = control_input(ep.mass, ws.acc, a, i)
            tau[a, i] = control_input(ep.mass, applied(ep.use_limits, ws.acc, ws.acc_app), a, i)
    eta_d = ws.vs[0, VSP_Q:VSP_Q + 3].T.copy()
    out = Outputs(d[VSP_P:VSP_P + 2].T.copy(), d[VSP_PSI].copy(), eta_d, ws.e.T.copy(), m,
                  ws.nu_c.T.copy(), k[NU_E:NU_E + 3].T.copy(), ws.e2.T.copy(), mu.T.copy(),
                  ws.f.T.copy(), ws.f_hat.T.copy(), ws.chi.T.copy(), tau.T.copy())
    return x_dot, out


__all__ = ["Work", "Blocks", "BlockArrays", "new_work", "new_blocks", "block_arrays",
           "block_view", "block_end", "fleet_end", "vehicles_step", "vsp_steps", "advance_blocks",
           "scatter_blocks", "evaluate", "advance", "step_signatures", "VECTOR", "vsp_stage", "obstacles_at", "vehicle_stage",
           "PlantParams", "PlantWork", "control_stage", "plant_stage", "safety_stage",
           "stage_features", "index_rates", "rhs", "Outputs", "SUBSTEPS",
           "OPTIONAL", "optional_calls", "optional_used", "optional_signatures"]
