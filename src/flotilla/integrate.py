"""Classic fixed-step RK4, written once: the tableau and the two array operations the engine
composes its step from (:mod:`flotilla.engine.step`).

For y_dot = F(t, y) and a step h from (t, y)::

    Y_1 = y,  Y_s = y + c_s h K_{s-1} (s = 2, 3, 4),  K_s = F(t + c_s h, Y_s),  c = (0, 1/2, 1/2, 1)
    y'  = y + (h/6) (K_1 + 2 K_2 + 2 K_3 + K_4)

The engine integrates blocks of the state (the VSPs, the vehicles) stage by stage with
:func:`rk4_stage` and :func:`rk4_combine`; one block's stages may be computed before another's
when its derivative does not depend on it (the planner does not see the vehicles), which is the
same RK4 step of the joint system.
"""

from __future__ import annotations

from .vmath import jit

#: Stage nodes c_s of the classic RK4 tableau.
RK4_NODES = (0.0, 0.5, 0.5, 1.0)


@jit
def rk4_stage(y, k_prev, fh, out):
    """Y_s = y + (c_s h) K_{s-1} into ``out``; arrays (R, N), ``fh`` = c_s h."""
    for a in range(y.shape[0]):
        for i in range(y.shape[1]):
            out[a, i] = y[a, i] + fh * k_prev[a, i]


@jit
def rk4_combine(y, k, h, out):
    """y' = y + (h/6)(K_1 + 2 K_2 + 2 K_3 + K_4) into ``out`` (may be ``y``); ``k`` (4, R, N)."""
    h6 = h / 6.0
    for a in range(y.shape[0]):
        for i in range(y.shape[1]):
            out[a, i] = y[a, i] + h6 * (k[0, a, i] + 2.0 * k[1, a, i] + 2.0 * k[2, a, i]
                                        + k[3, a, i])


__all__ = ["RK4_NODES", "rk4_stage", "rk4_combine"]
