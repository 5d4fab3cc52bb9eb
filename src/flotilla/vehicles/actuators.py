"""Thrusters that cannot give every force: saturation and a first-order lag.

``[actuator] max_force = [X, Y, N]`` (N, N, N m; inf: no limit, the paper's vehicle). The
controller commands mu (eq. 50). Without a lag (``time_constant`` T = 0) the thrusters apply

    tau = sat(mu) = clip(mu, -max_force, max_force)        (per axis)

evaluated with the control law at every RK4 stage (a static function of the command). With a
lag (T > 0) the thrusters have a state tau_a, integrated with the rest of the state, and apply
its saturation:

    tau_a_dot = clip((mu - tau_a) / T, -max_rate, max_rate),     tau = sat(tau_a)

(``max_rate`` per axis, N/s, N/s, N m/s; inf: none). RK4 on tau_a_dot = -tau_a / T is stable
only for dt < 2.785 T, so the scenario refuses T < dt. The applied force drives the plant
(eq. 41) and the serial-parallel estimation model (eq. 53, which models the plant); mu stays
the controller's command, recorded as ``control`` beside ``applied_control``. With every limit
infinite and T = 0 the engine calls none of these functions, so a run without ``[actuator]``
is the paper's, bit for bit.

Arrays are (axis, agent), agents contiguous.
"""

from __future__ import annotations

from numba import njit

from ..vmath import jit


@jit
def saturate(acc, mass, inv_mass, max_force, acc_applied):
    """M^-1 sat(M acc) into ``acc_applied`` (3, N), from the commanded acceleration
    ``acc`` = M^-1 mu (3, N); ``mass``, ``inv_mass`` (3, N): each agent's."""
    for a in range(3):
        lim = max_force[a]
        for i in range(acc.shape[1]):
            mu = mass[a, i] * acc[a, i]
            if mu > lim:
                acc_applied[a, i] = lim * inv_mass[a, i]
            elif mu < -lim:
                acc_applied[a, i] = -lim * inv_mass[a, i]
            else:  # inside the limits: the command exactly
                acc_applied[a, i] = acc[a, i]


@jit
def lag_rate(acc, mass, thrust, time_constant, max_rate, out):
    """tau_a_dot = clip((mu - tau_a) / T, -max_rate, max_rate) into ``out`` (3, N), from the
    commanded acceleration ``acc`` = M^-1 mu and the thrusters' state ``thrust`` = tau_a."""
    inv_t = 1.0 / time_constant
    for a in range(3):
        lim = max_rate[a]
        for i in range(acc.shape[1]):
            rate = (mass[a, i] * acc[a, i] - thrust[a, i]) * inv_t
            out[a, i] = min(max(rate, -lim), lim)


@jit
def saturate_thrust(thrust, inv_mass, max_force, acc_applied):
    """M^-1 sat(tau_a) into ``acc_applied`` (3, N): what lagging thrusters apply."""
    for a in range(3):
        lim = max_force[a]
        for i in range(thrust.shape[1]):
            acc_applied[a, i] = min(max(thrust[a, i], -lim), lim) * inv_mass[a, i]


@njit(cache=True, error_model="numpy", inline="always")
def applied(use_limits, acc, acc_applied):
    """M^-1 tau, the acceleration the thrusters give: ``acc_applied`` (from :func:`saturate`)
    with limits, the command ``acc`` itself without (then saturate is never called)."""
    return acc_applied if use_limits else acc


__all__ = ["saturate", "lag_rate", "saturate_thrust", "applied"]
