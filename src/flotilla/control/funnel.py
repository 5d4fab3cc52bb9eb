"""Prescribed-performance funnel and error transformation (eqs. 18-22, 48).

Funnel (eq. 48, Remark 7 form; docs/reading.md: the paper prints exp(-k_l) without t)::

    m(t) = k_b exp(-k_l t) + k_z        (paper: 10 exp(-0.07 t) + 1, every axis)

Tracking error e1 = eta - eta_d (eq. 18) with the heading part wrapped into (-pi, pi].
Transformed error (eq. 19/48), finite only while |e1| < m::

    z1 = atanh(e1/m) = 0.5 ln((1 + e1/m)/(1 - e1/m))

Gain of eq. 22, element-wise (the diagonal of [M^2 - e^T e]^-1 M)::

    h = m / (m^2 - e1^2)

The compiled functions work on all agents at once: arrays (3, N), axis first and agents
contiguous (so the loops over agents vectorise). The engine carries h^-1 = (m^2 - e1^2)/m,
which multiplies in eq. 49 and divides in eq. 50 (one division fewer than h itself).
"""

from __future__ import annotations

import numpy as np

from ..vmath import atanh, flat, jit, wrap_angle


@jit
def funnel(t, kb, kl, kz):
    """(m, m_dot) of the funnel m(t) = kb exp(-kl t) + kz (eq. 48), m and m/s."""
    decay = kb * np.exp(-kl * t)
    return decay + kz, -kl * decay


@jit
def tracking_error(pose, eta_d, e):
    """e1 = eta - eta_d (eq. 18) into ``e`` (3, N), heading part wrapped into (-pi, pi].
    ``pose`` and ``eta_d`` = [q_x, q_y, psi_d] are (3, N)."""
    for i in range(pose.shape[1]):
        e[0, i] = pose[0, i] - eta_d[0, i]
        e[1, i] = pose[1, i] - eta_d[1, i]
        e[2, i] = wrap_angle(pose[2, i] - eta_d[2, i])


@jit
def transformed_error(e, m, z, h_inv):
    """z1 = atanh(e1/m) (eq. 48) into ``z`` and h^-1 = (m^2 - e1^2)/m (eq. 22) into ``h_inv``,
    all (3, N). z1 is inf or NaN once |e1| >= m (the run has then left the funnel)."""
    inv_m = 1.0 / m
    ef = flat(e)
    zf = flat(z)
    hf = flat(h_inv)
    for k in range(ef.shape[0]):
        x = ef[k]
        zf[k] = atanh(x * inv_m)
        hf[k] = (m * m - x * x) * inv_m


__all__ = ["funnel", "tracking_error", "transformed_error"]
