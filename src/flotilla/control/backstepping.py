"""Finite-time backstepping: virtual control (eq. 21/49) and control law (eq. 26/50).

``sig(x)^a = |x|^a sign(x)`` element-wise; every gain is a scalar multiple of I (section 6).

Virtual control (eq. 49) with the sign erratum of docs/reading.md (the paper prints
``- h^-1(...)``, with which eq. 24 does not follow and the loop is unstable)::

    nu_c = R(psi)^T [ eta_d_dot + (m_dot/m) e1 + h^-1 (-k1 z1 - kc1 sig(z1)^kr) ]

Control law (eq. 50) with the transpose erratum (docs/reading.md: the cross term of
V = z1'z1/2 + e2'e2/2 cancels with g1^T h = R(psi)^T h, not h g1)::

    mu = M [ -W^T phi(nu) + nu_f - R(psi)^T (h z1) - k2 e2 - kc2 sig(e2)^kr ]

The functions work on all agents at once (arrays (3, N), agents contiguous). The control law
returns a = M^-1 mu, the acceleration the input gives (the plant and the SPEM use it; mu = M a
is what the record holds).
"""

from __future__ import annotations

from numba import njit

from ..vmath import flat, jit, sig


@jit
def virtual_control(cos_psi, sin_psi, eta_d_dot, e, z, h_inv, m, m_dot, k1, kc1, kr, nu_c):
    """nu_c of eq. 49 (body frame, m/s and rad/s) into ``nu_c`` (3, N). ``eta_d_dot`` =
    [p_x, p_y, psi_d_dot] (3, N); ``e``, ``z``, ``h_inv`` (3, N) from
    :func:`flotilla.control.funnel.transformed_error`. The bracket of eq. 49 is element-wise
    (lanes = axes x agents), then rotated by R(psi)^T per agent."""
    mdm = m_dot / m
    ed = flat(eta_d_dot)
    ef = flat(e)
    zf = flat(z)
    hf = flat(h_inv)
    wf = flat(nu_c)
    for k in range(ef.shape[0]):
        x = zf[k]
        wf[k] = ed[k] + mdm * ef[k] + (-k1 * x - kc1 * sig(x, kr)) * hf[k]
    for i in range(e.shape[1]):
        c = cos_psi[i]
        s = sin_psi[i]
        w0 = nu_c[0, i]
        w1 = nu_c[1, i]
        nu_c[0, i] = c * w0 + s * w1
        nu_c[1, i] = -s * w0 + c * w1


@jit
def control_law(nu, nu_c, f_hat, nu_f, cos_psi, sin_psi, z, h_inv, k2, kc2, kr, e2, acc):
    """Eq. 50 for every agent: e2 = nu - nu_c into ``e2`` and a = M^-1 mu into ``acc``, both
    (3, N). ``f_hat`` = W^T phi(nu), ``nu_f`` the estimate of nu_c_dot (eq. 51)."""
    for i in range(nu.shape[1]):  # acc holds R(psi)^T (h z1) for the element-wise pass
        hz0 = z[0, i] / h_inv[0, i]
        hz1 = z[1, i] / h_inv[1, i]
        c = cos_psi[i]
        s = sin_psi[i]
        acc[0, i] = c * hz0 + s * hz1
        acc[1, i] = -s * hz0 + c * hz1
        acc[2, i] = z[2, i] / h_inv[2, i]
    nf = flat(nu)
    cf = flat(nu_c)
    ff = flat(f_hat)
    df = flat(nu_f)
    ef = flat(e2)
    af = flat(acc)
    for k in range(nf.shape[0]):
        x = nf[k] - cf[k]
        ef[k] = x
        af[k] = -ff[k] + df[k] - af[k] - k2 * x - kc2 * sig(x, kr)


@njit(cache=True, error_model="numpy", inline="always")
def control_input(mass, acc, a, i):
    """mu = M a of eq. 50, axis ``a`` of agent ``i`` (N, N, N m), from the acceleration
    ``acc`` (3, N) that :func:`control_law` returns; ``mass`` (3, N): each agent's M."""
    return mass[a, i] * acc[a, i]


__all__ = ["virtual_control", "control_law", "control_input"]
