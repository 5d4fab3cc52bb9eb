"""Named closed-loop state and its one packing function.

:class:`State` holds, agents on the leading axis (N agents, P RBF nodes):

==============  =========  ===============================================  ===========
field           shape      meaning                                          unit
==============  =========  ===============================================  ===========
pose            (N, 3)     eta = [x, y, psi]                                m, m, rad
velocity        (N, 3)     nu = [u, v, r] (body frame)                      m/s, rad/s
vsp_position    (N, 2)     q, VSP position                                  m
vsp_velocity    (N, 2)     p, VSP velocity                                  m/s
psi_d           (N,)       desired heading                                  rad
nu_e            (N, 3)     Levant state (eq. 51)                            m/s, rad/s
nu_g            (N, 3)     Levant state (eq. 51)                            m/s^2, rad/s^2
nu_hat          (N, 3)     SPEM estimate of nu (eq. 53)                     m/s, rad/s
weights         (N, P, 3)  RBF weights W (eq. 54)                           m/s^2
integrals       (N, 4)     [int|e1|, int t|e1|, int|e_f|, int t|e_f|] dt    mixed
==============  =========  ===============================================  ===========

The integrator works on one flat float64 vector; :func:`state_size` and :func:`unpack` are the
only places that know the layout, and :func:`unpack` returns views (no copy), so writing into a
:class:`State` from :func:`empty_state` fills the flat vector.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class State(NamedTuple):
    pose: np.ndarray
    velocity: np.ndarray
    vsp_position: np.ndarray
    vsp_velocity: np.ndarray
    psi_d: np.ndarray
    nu_e: np.ndarray
    nu_g: np.ndarray
    nu_hat: np.ndarray
    weights: np.ndarray
    integrals: np.ndarray


#: Integral columns of ``State.integrals``.
INTEGRALS = ("tracking_iae", "tracking_itae", "learning_iae", "learning_itae")


@njit(cache=True)
def state_size(n, n_rbf):
    """Length of the flat state vector for n agents and n_rbf nodes."""
    return n * (3 + 3 + 2 + 2 + 1 + 3 + 3 + 3 + 3 * n_rbf + 4)


@njit(cache=True)
def unpack(x, n, n_rbf):
    """Views of the flat vector x as a :class:`State`."""
    a = 0
    pose = x[a:a + 3 * n].reshape((n, 3))
    a += 3 * n
    velocity = x[a:a + 3 * n].reshape((n, 3))
    a += 3 * n
    q = x[a:a + 2 * n].reshape((n, 2))
    a += 2 * n
    p = x[a:a + 2 * n].reshape((n, 2))
    a += 2 * n
    psi_d = x[a:a + n]
    a += n
    nu_e = x[a:a + 3 * n].reshape((n, 3))
    a += 3 * n
    nu_g = x[a:a + 3 * n].reshape((n, 3))
    a += 3 * n
    nu_hat = x[a:a + 3 * n].reshape((n, 3))
    a += 3 * n
    weights = x[a:a + 3 * n_rbf * n].reshape((n, n_rbf, 3))
    a += 3 * n_rbf * n
    integrals = x[a:a + 4 * n].reshape((n, 4))
    return State(pose, velocity, q, p, psi_d, nu_e, nu_g, nu_hat, weights, integrals)


@njit(cache=True)
def empty_state(n, n_rbf):
    """A zero flat vector and its :class:`State` views."""
    x = np.zeros(state_size(n, n_rbf))
    return x, unpack(x, n, n_rbf)
