"""The auxiliary anti-windup system of Chen, Ge and Ren (Automatica 47(3), 452-465, 2011),
adapted to the velocity step of the backstepping (``[actuator] anti_windup = "auxiliary"``).

When the thrusters cannot apply the command (saturation, lag), the difference between the
applied and the commanded acceleration

    Delta = M^-1 (tau - mu)                                   (3 per agent)

drives an auxiliary state zeta (same units as e2, m/s and rad/s) that is subtracted from the
velocity error: the control law (eq. 50) and the learning signal (eq. 54) use the compensated
error z2 = e2 - zeta = nu - (nu_c + zeta) in place of e2.

``anti_windup = "auxiliary"`` (the default form) integrates the first-order auxiliary system

    zeta_dot = -K zeta + Delta

``anti_windup = "chen"`` adds Chen, Ge and Ren's nonlinear term outside a ball of radius sigma:

    zeta_dot = -K zeta - (|z2 . Delta| + |Delta|^2 / 2) / |zeta|^2 zeta + Delta    (|zeta| >= sigma)
    zeta_dot = -K zeta + Delta                                                       (|zeta| <  sigma)

with K = ``anti_windup_gain`` (1/s) and sigma = ``anti_windup_threshold`` (m/s). Chen, Ge and
Ren set zeta_dot = 0 inside the ball, which started from zeta(0) = 0 would never leave it, so
inside the ball this module keeps the linear part (our choice). Their term is what their
Lyapunov proof needs to bound the cross term z2 . Delta, but it is stiff at this vehicle's
scale: near its equilibrium |zeta| ~ 2 / |Delta| it decays at a rate ~ |Delta|^4 / 8, about
10^3-10^5 1/s for the 5-25 m/s^2 a saturated start-up leaves (Delta = M^-1 (tau - mu)), past
RK4's stability bound 2.785 / dt at dt = 0.01 s; docs/model.md gives the measurements. With
the thrusters applying the command (Delta = 0) zeta decays to 0 and the law is eq. 50 again.
Arrays are (axis, agent), agents contiguous.
"""

from __future__ import annotations

from ..vmath import jit


@jit
def compensated_virtual_control(nu_c, zeta, out):
    """nu_c + zeta into ``out`` (3, N): with it, eq. 50's e2 = nu - nu_c becomes z2."""
    for a in range(3):
        for i in range(nu_c.shape[1]):
            out[a, i] = nu_c[a, i] + zeta[a, i]


@jit
def auxiliary_rate(z2, acc, acc_applied, zeta, gain, threshold, nonlinear, out):
    """zeta_dot of the auxiliary system into ``out`` (3, N), from the compensated error z2,
    the commanded and the applied accelerations (Delta = acc_applied - acc); ``nonlinear``:
    with Chen, Ge and Ren's term outside the ball |zeta| < threshold."""
    for i in range(zeta.shape[1]):
        d0 = acc_applied[0, i] - acc[0, i]
        d1 = acc_applied[1, i] - acc[1, i]
        d2 = acc_applied[2, i] - acc[2, i]
        q0, q1, q2 = zeta[0, i], zeta[1, i], zeta[2, i]
        norm2 = q0 * q0 + q1 * q1 + q2 * q2
        c = gain
        if nonlinear and norm2 >= threshold * threshold:
            cross = abs(z2[0, i] * d0 + z2[1, i] * d1 + z2[2, i] * d2)
            c += (cross + 0.5 * (d0 * d0 + d1 * d1 + d2 * d2)) / norm2
        out[0, i] = -c * q0 + d0
        out[1, i] = -c * q1 + d1
        out[2, i] = -c * q2 + d2


__all__ = ["compensated_virtual_control", "auxiliary_rate"]
