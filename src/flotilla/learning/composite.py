"""Serial-parallel estimation model (SPEM, eq. 29/53) and composite weight law (eq. 30/54).

Prediction error chi = nu - nu_hat (eq. 52); SPEM (eq. 53)::

    nu_hat_dot = W^T phi(nu) + M^-1 mu + k3 chi + kc3 lx^kr sig(chi)^kr

Weight law (eq. 54), W of shape (P, 3)::

    W_dot = lam [ phi(nu) g^T - k4 W ],   g = e2 + c lx chi

with c = 1 for the composite law (CNL-FC, CNL) and c = 0 for NNL, which learns from the
tracking error alone (section 6). The engine stores W^T, (N, 3, P) for the fleet, so that each
output axis is one contiguous row of P weights.

Closed-form RK4 of the weight law (an exact identity): eq. 54 is linear in W,
W_dot = A(t) - L W with L = lam k4 and A = lam phi g^T, so every RK4 stage value is
W_s = a_s W + sum_{r<s} b_sr A_r and the step end W' = alpha W + sum_r beta_r A_r, with the
numbers a, b, alpha, beta of :func:`weight_coefficients`. A stage then needs only

    W_s^T phi_s = a_s W^T phi_s + sum_{r<s} b_sr lam (phi_r . phi_s) g_r

(:func:`network_output`): no P x 3 matrix is formed per stage, and W is written once per step
(:func:`weight_update`).
"""

from __future__ import annotations

import numpy as np

from ..vmath import flat, fma, jit, jit_alloc, jit_stage, jit_sum, sig


@jit
def prediction_error(nu, nu_hat, chi):
    """chi = nu - nu_hat (eq. 52) into ``chi`` (3, N)."""
    nf = flat(nu)
    hf = flat(nu_hat)
    cf = flat(chi)
    for k in range(nf.shape[0]):
        cf[k] = nf[k] - hf[k]


@jit_stage  # inlined into the loop over agents: a call would stop its vectorisation
def spem_rate(base, x, k3, kc3_lx, kr):
    """One component of eq. 53, base + k3 chi + kc3 lx^kr sig(chi)^kr, summed left to right,
    for chi = ``x`` and base = W^T phi + M^-1 mu. With base = -0.0 (the exact additive identity
    of IEEE arithmetic) it is the SPEM's correction k3 chi + kc3 lx^kr sig(chi)^kr alone, bit
    for bit: the running estimate of what the network misses (the safety filter's prediction,
    control.safety)."""
    return base + k3 * x + kc3_lx * sig(x, kr)


@jit
def spem(f_hat, acc, chi, k3, kc3_lx, kr, nu_hat_dot):
    """nu_hat_dot of eq. 53 into ``nu_hat_dot`` (3, N); ``acc`` = M^-1 mu and ``kc3_lx`` =
    kc3 lx^kr."""
    ff = flat(f_hat)
    af = flat(acc)
    cf = flat(chi)
    of = flat(nu_hat_dot)
    for k in range(cf.shape[0]):
        of[k] = spem_rate(ff[k] + af[k], cf[k], k3, kc3_lx, kr)


@jit
def learning_signal(e2, chi, c_lx, g):
    """g = e2 + c lx chi of eq. 54 into ``g`` (3, N); ``c_lx`` = c lx (0 for NNL)."""
    ef = flat(e2)
    cf = flat(chi)
    gf = flat(g)
    for k in range(ef.shape[0]):
        gf[k] = ef[k] + c_lx * cf[k]


@jit
def weight_rate(weights, phi, g, lam, k4, out):
    """W_dot of eq. 54 written as it is printed, for W^T (N, 3, P) into ``out`` (N, 3, P):
    ``phi`` (N, P), ``g`` (3, N). (The engine integrates eq. 54 through the closed form of
    :func:`weight_coefficients`; this states the law it integrates.)"""
    for i in range(weights.shape[0]):
        for a in range(3):
            for j in range(weights.shape[2]):
                out[i, a, j] = lam * (phi[i, j] * g[a, i] - k4 * weights[i, a, j])


@jit_alloc
def weight_coefficients(h, leak):
    """RK4 of W_dot = A(t) - L W (eq. 54, L = lam k4, A = lam phi g^T) in closed form:
    stage values W_s = a_s W + sum_{r<s} b_sr A_r and the step end W' = alpha W +
    sum_r beta_r A_r. Returns [a (4), b (4 x 4 row-major), alpha, beta (4)]."""
    # Element-wise code only: array literals and slice assignments pull in the compiled
    # formatting of shape-mismatch errors, several seconds of cold compile.
    f = (0.0, 0.5 * h, 0.5 * h, h)
    wts = (1.0, 2.0, 2.0, 1.0)
    out = np.zeros(25)
    out[0] = 1.0
    for s in range(1, 4):
        out[s] = 1.0 - f[s] * leak * out[s - 1]
        for r in range(s - 1):
            out[4 + 4 * s + r] = -f[s] * leak * out[4 + 4 * (s - 1) + r]
        out[4 + 4 * s + s - 1] = f[s]
    acc = 0.0
    for s in range(4):
        acc += wts[s] * out[s]
    out[20] = 1.0 - (h / 6.0) * leak * acc
    for r in range(4):
        acc = 0.0
        for s in range(r + 1, 4):
            acc += wts[s] * out[4 + 4 * s + r]
        out[21 + r] = (h / 6.0) * (wts[r] - leak * acc)
    return out


@jit
def feature_dots(s, gu, gv, gr, inv_2pij, separable, phi, dots):
    """dots[r, i] = phi_r . phi_s of agent i for the earlier stages r < s: by the separable
    identity (:mod:`flotilla.learning.rbf`) from the per-axis Gaussians gu, gv, gr (4, n_a, N)
    with inv_2pij = 1/(2 pi J), else from the features ``phi`` (4, N, P)."""
    n = dots.shape[1]
    for r in range(s):
        if separable:
            for i in range(n):
                du = 0.0
                for a in range(gu.shape[1]):
                    du += gu[r, a, i] * gu[s, a, i]
                dv = 0.0
                for a in range(gv.shape[1]):
                    dv += gv[r, a, i] * gv[s, a, i]
                dw = 0.0
                for a in range(gr.shape[1]):
                    dw += gr[r, a, i] * gr[s, a, i]
                dots[r, i] = du * dv * dw * inv_2pij
        else:
            for i in range(n):
                acc = 0.0
                for j in range(phi.shape[2]):
                    acc += phi[r, i, j] * phi[s, i, j]
                dots[r, i] = acc


@jit_sum
def network_output(s, weights, phi, wc, lam, dots, g, f_hat):
    """W_s^T phi_s (module docstring) of every agent at RK4 stage s into ``f_hat`` (3, N):
    ``weights`` W^T (N, 3, P) at the start of the step, ``phi`` (4, N, P) the stage features,
    ``wc`` from :func:`weight_coefficients`, ``dots`` from :func:`feature_dots`, ``g``
    (4, 3, N) the learning signals of the stages. The sums over the P nodes are the
    reductions compiled with reassociation (vmath.jit_sum)."""
    a_s = wc[s]
    for i in range(weights.shape[0]):
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        for j in range(weights.shape[2]):
            p = phi[s, i, j]
            acc0 += weights[i, 0, j] * p
            acc1 += weights[i, 1, j] * p
            acc2 += weights[i, 2, j] * p
        f_hat[0, i] = acc0
        f_hat[1, i] = acc1
        f_hat[2, i] = acc2
        if s > 0:
            for a in range(3):
                acc = f_hat[a, i] * a_s
                for r in range(s):
                    acc += wc[4 + 4 * s + r] * lam * dots[r, i] * g[r, a, i]
                f_hat[a, i] = acc


@jit
def weight_update(weights, new_weights, phi, g, wc, lam):
    """The step end W' = alpha W + sum_r beta_r lam phi_r g_r^T of the closed-form RK4
    (module docstring) for W^T (N, 3, P) into ``new_weights``."""
    alpha = wc[20]
    for i in range(weights.shape[0]):
        for a in range(3):
            c0 = wc[21] * lam * g[0, a, i]
            c1 = wc[22] * lam * g[1, a, i]
            c2 = wc[23] * lam * g[2, a, i]
            c3 = wc[24] * lam * g[3, a, i]
            for j in range(weights.shape[2]):  # fused multiply-adds (vmath.fma): 5 flops, not 9
                w = fma(phi[0, i, j], c0, alpha * weights[i, a, j])
                w = fma(phi[1, i, j], c1, w)
                w = fma(phi[2, i, j], c2, w)
                new_weights[i, a, j] = fma(phi[3, i, j], c3, w)


__all__ = ["prediction_error", "spem", "learning_signal", "weight_rate", "weight_coefficients",
           "feature_dots", "network_output", "weight_update"]
