"""Prescribed-performance funnel and error transformation (eqs. 18-22, 48).

Funnel (eq. 48, Remark 7 form; ``READING.md`` section 3: the paper prints exp(-k_l) without t)::

    m(t) = k_b exp(-k_l t) + k_z        (paper: 10 exp(-0.07 t) + 1, every axis)

Tracking error e1 = eta - eta_d (eq. 18) with the heading part wrapped into (-pi, pi].
Transformed error (eq. 19/48), finite only while |e1| < m::

    z1 = atanh(e1/m) = 0.5 ln((1 + e1/m)/(1 - e1/m))

Gain of eq. 22, element-wise (the diagonal of [M^2 - e^T e]^-1 M)::

    h = m / (m^2 - e1^2)
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def funnel(t, kb, kl, kz):
    """(m, m_dot) of the funnel m(t) = kb exp(-kl t) + kz (eq. 48), m and m/s."""
    decay = kb * np.exp(-kl * t)
    return decay + kz, -kl * decay


@njit(cache=True)
def wrap_angle(x):
    """Wrap an angle into (-pi, pi]."""
    return np.pi - np.mod(np.pi - x, 2.0 * np.pi)


@njit(cache=True)
def tracking_error(eta, eta_d):
    """e1 = eta - eta_d (eq. 18), heading component wrapped into (-pi, pi]."""
    e = eta - eta_d
    e[2] = wrap_angle(e[2])
    return e


@njit(cache=True)
def transformed_error(e1, m):
    """z1 = atanh(e1/m) (eq. 19/48); inf or NaN once |e1| >= m."""
    return np.arctanh(e1 / m)


@njit(cache=True)
def funnel_gain(e1, m):
    """h = m / (m^2 - e1^2) element-wise (eq. 22)."""
    return m / (m * m - e1 * e1)
