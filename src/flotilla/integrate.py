"""Classic fixed-step RK4, written once for every right-hand side ``rhs(t, x, p) -> x_dot``
on a flat float64 state vector.

``rk4(rhs)`` returns the compiled step ``step(t, x, dt, p)``; ``rk4_from_k1(rhs)`` the same
step taking the first stage ``k1 = rhs(t, x, p)`` as an argument, for a loop that has already
evaluated the right-hand side at (t, x) (the simulation loop does, to check the state after
each step). Both use the one tableau below. (Factories rather than functions taking ``rhs``
as an argument: Numba cannot cache a function whose arguments are other compiled functions,
so the simulation loop would recompile in every process. The loop that calls the returned
step is cached and carries the step's code with it.)
"""

from __future__ import annotations

from numba import njit


def rk4_from_k1(rhs):
    """The classic 4th-order Runge-Kutta step ``step(t, x, k1, dt, p)`` of
    x_dot = rhs(t, x, p), given k1 = rhs(t, x, p)."""

    @njit
    def step(t, x, k1, dt, p):
        k2 = rhs(t + 0.5 * dt, x + (0.5 * dt) * k1, p)
        k3 = rhs(t + 0.5 * dt, x + (0.5 * dt) * k2, p)
        k4 = rhs(t + dt, x + dt * k3, p)
        return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    return step


def rk4(rhs):
    """The classic 4th-order Runge-Kutta step ``step(t, x, dt, p)`` of x_dot = rhs(t, x, p)."""
    from_k1 = rk4_from_k1(rhs)

    @njit
    def step(t, x, dt, p):
        return from_k1(t, x, rhs(t, x, p), dt, p)

    return step
