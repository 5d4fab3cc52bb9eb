"""Classic fixed-step RK4, written once for every right-hand side ``rhs(t, x, p) -> x_dot``
on a flat float64 state vector.

``rk4(rhs)`` returns the compiled step for that right-hand side. (A factory rather than a
function taking ``rhs`` as an argument: Numba cannot cache a function whose arguments are
other compiled functions, so the simulation loop would recompile in every process. The loop
that calls the returned step is cached and carries the step's code with it.)
"""

from __future__ import annotations

from numba import njit


def rk4(rhs):
    """The classic 4th-order Runge-Kutta step ``step(t, x, dt, p)`` of x_dot = rhs(t, x, p)."""

    @njit
    def step(t, x, dt, p):
        k1 = rhs(t, x, p)
        k2 = rhs(t + 0.5 * dt, x + (0.5 * dt) * k1, p)
        k3 = rhs(t + 0.5 * dt, x + (0.5 * dt) * k2, p)
        k4 = rhs(t + dt, x + dt * k3, p)
        return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    return step
