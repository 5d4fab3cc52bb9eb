"""An irrotational ocean current, uniform in space, constant or slowly varying in time (Fossen,
*Handbook of Marine Craft Hydrodynamics and Motion Control*, 2011, section 10.3: the
relative-velocity model, and its first-order Gauss-Markov current speed and direction).

The water moves over ground with V_c = V [cos beta, sin beta] (earth frame; ``[current]
speed`` V and ``direction`` beta, the direction the water flows toward). The vehicle's state
nu = [u, v, r] stays its velocity over ground in the body frame, so the kinematics are
eq. 41's, eta_dot = R(psi) nu. The hydrodynamic forces act on the velocity through the water

    nu_r = nu - nu_c,   nu_c = R(psi)^T [V_cx, V_cy, 0]            (body frame)

and, since the body frame turns with r, nu_c_dot = [r v_c, -r u_c, 0] for a current constant
in the earth frame, so

    nu_dot = M^-1 (tau - C(nu_r) nu_r - D(nu_r) nu_r) + [r v_c, -r u_c, 0].

The controller does not know the current. What the network learns, f = nu_dot - M^-1 tau, is
then f(nu_r) + [r v_c, -r u_c, 0]: it depends on the heading too, which the network's inputs
(u, v, r) do not include. With V = 0 the engine does not call these functions at all, so a
run without ``[current]`` is the run of the paper's still water, bit for bit.

Variation (``speed_std``, ``direction_std``, ``time_constant`` T_c, ``seed``): V = max(V_0 + dV,
0) and beta = beta_0 + dbeta, where dV and dbeta are first-order Gauss-Markov processes of
stationary std sigma and correlation time T_c, stepped exactly once per step (Delta = dt):

    d_k = a d_{k-1} + sqrt(1 - a^2) sigma w_k,   a = exp(-Delta / T_c),   d_0 ~ N(0, sigma^2)

with w_k from the counter-based stream of :mod:`flotilla.vehicles.sensors` keyed by (seed, k)
(components of its own, independent of the sensors' even with the same seed).
The current is held over the RK4 stages of a step, and the frame term above keeps only the
turning of the body frame: the term R^T dV_c/dt of the current's own change is dropped, the
usual approximation for a current that changes slowly against the vehicle's dynamics (exact
only for a constant current). The offsets are part of the state (``State.current_offset``).

Arrays are (axis, agent), agents contiguous, as in :mod:`flotilla.vehicles.auv3dof`.
"""

from __future__ import annotations

import numpy as np

from ..vehicles.sensors import gaussian, sample_index
from ..vmath import jit

#: Components of the keyed stream the current's variation draws (the sensors use 0-11), so a
#: current and the sensors given the same seed still draw independent numbers.
_COMP = 16


@jit
def initial_variation(seed, std, offset):
    """d_0 ~ N(0, sigma^2) (stationary) into ``offset`` (2,) = [dV, dbeta]."""
    for c in range(2):
        offset[c] = std[c] * gaussian(seed, 0, 0, _COMP + c) if std[c] > 0.0 else 0.0


@jit
def step_variation(t, t_new, rate, seed, std, decay, offset):
    """d_k = a d_{k-1} + sqrt(1 - a^2) sigma w_k in place on ``offset`` (2,) when a new sample
    k begins in (t, t_new]; a = ``decay``."""
    k = sample_index(t_new, rate)
    if k == sample_index(t, rate):
        return
    gain = np.sqrt(1.0 - decay * decay)
    for c in range(2):
        if std[c] > 0.0:
            offset[c] = decay * offset[c] + gain * std[c] * gaussian(seed, 0, k, _COMP + c)


@jit
def current_velocity(speed, direction, offset, out):
    """V_c = max(V_0 + dV, 0) [cos(beta_0 + dbeta), sin(beta_0 + dbeta)] into ``out`` (2,)."""
    v = max(speed + offset[0], 0.0)
    beta = direction + offset[1]
    out[0] = v * np.cos(beta)
    out[1] = v * np.sin(beta)


@jit
def body_current(current, cos_psi, sin_psi, nu_c):
    """nu_c = R(psi)^T [V_cx, V_cy, 0] into ``nu_c`` (3, N): the current in the body frame."""
    vx = current[0]
    vy = current[1]
    for i in range(cos_psi.shape[0]):
        c = cos_psi[i]
        s = sin_psi[i]
        nu_c[0, i] = c * vx + s * vy
        nu_c[1, i] = (-s) * vx + c * vy
        nu_c[2, i] = 0.0


@jit
def relative_velocity(nu, nu_c, nu_r):
    """nu_r = nu - nu_c into ``nu_r`` (3, N): the velocity through the water."""
    for a in range(3):
        for i in range(nu.shape[1]):
            nu_r[a, i] = nu[a, i] - nu_c[a, i]


@jit
def add_frame_rotation(nu, nu_c, f):
    """f += nu_c_dot = [r v_c, -r u_c, 0] (the body frame turning under a current that is
    constant over ground), in place on ``f`` (3, N)."""
    for i in range(nu.shape[1]):
        r = nu[2, i]
        f[0, i] += r * nu_c[1, i]
        f[1, i] -= r * nu_c[0, i]


__all__ = ["body_current", "relative_velocity", "add_frame_rotation", "initial_variation",
           "step_variation", "current_velocity"]
