"""Thrusters that cannot give every force: static saturation of the commanded force.

``[actuator] max_force = [X, Y, N]`` (N, N, N m; inf: no limit, the paper's vehicle). The
controller commands mu (eq. 50); the thrusters apply

    tau = sat(mu) = clip(mu, -max_force, max_force)        (per axis)

evaluated with the control law at every RK4 stage (a static function of the command). The
applied force drives the plant (eq. 41) and the serial-parallel estimation model (eq. 53,
which models the plant); mu stays the controller's command, recorded as ``control`` beside
``applied_control``. With every limit infinite the engine does not call this function, so a
run without ``[actuator]`` is the paper's, bit for bit.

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


@njit(cache=True, error_model="numpy", inline="always")
def applied(use_limits, acc, acc_applied):
    """M^-1 tau, the acceleration the thrusters give: ``acc_applied`` (from :func:`saturate`)
    with limits, the command ``acc`` itself without (then saturate is never called)."""
    return acc_applied if use_limits else acc


__all__ = ["saturate", "applied"]
