"""Small dense products for the compiled core.

Numba lowers ``a @ x`` to BLAS, which needs SciPy at run time and costs a library call for a
3 x 3 product; these loops need neither.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def matvec(a, x):
    """a @ x for a (m, n) matrix and an (n,) vector."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[i] += a[i, j] * x[j]
    return out


@njit(cache=True)
def tmatvec(a, x):
    """a.T @ x for a (m, n) matrix and an (m,) vector."""
    out = np.zeros(a.shape[1])
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[j] += a[i, j] * x[i]
    return out
