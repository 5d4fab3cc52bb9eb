"""An irrotational ocean current, constant in space and time (Fossen, *Handbook of Marine
Craft Hydrodynamics and Motion Control*, 2011, section 10.3: the relative-velocity model).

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

Arrays are (axis, agent), agents contiguous, as in :mod:`flotilla.vehicles.auv3dof`.
"""

from __future__ import annotations

from ..vmath import jit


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


__all__ = ["body_current", "relative_velocity", "add_frame_rotation"]
