"""Gaussian RBF network (eq. 7) on the body velocity nu = [u, v, r].

    phi_j(nu) = exp(-|nu - c_j|^2 / (2 J)) / sqrt(2 pi J)

The paper gives 147 nodes but no centres or width (docs/reading.md). flotilla puts the
centres on a regular grid (default 7 x 7 x 3 over u in [-2, 8] m/s, v in [-2.5, 2.5] m/s,
r in [-2, 2] rad/s, J = 1, chosen by the study in docs/rbf_study.md to cover the bundled
scenario's velocity envelope after start-up), u-major order: node (iu, iv, ir) has index
(iu*nv + iv)*nr + ir.

Separable form (an exact identity, used whenever the centres are such a grid): with the
per-axis Gaussians g_u,a = exp(-(u - c_u,a)^2 / (2J)) (and g_v, g_r alike),

    phi_(a,b,e) = g_u,a g_v,b g_r,e / sqrt(2 pi J),
    phi(nu) . phi(nu') = (g_u . g_u')(g_v . g_v')(g_r . g_r') / (2 pi J),

so 7 + 7 + 3 exponentials make the 147 features, and the dot product of two feature vectors
(the closed-form weight law, :mod:`flotilla.learning.composite`) costs 17 products. Other
centres take the direct form (one exponential per node).

Compiled functions work on all agents at once; the features of a stage are (N, P).
"""

from __future__ import annotations

import numpy as np

from ..vmath import exp, flat, jit
from .grid import grid_axes, grid_centres  # noqa: F401 (the grid of the centres)


@jit
def axis_gaussians(x, axis, inv_two_j, out):
    """out[k, i] = exp(-(x_i - c_k)^2 / (2J)) for the nodes c_k of one grid axis and the
    values x (N,) of every agent: the per-axis factors of eq. 7 (module docstring); the
    exponentials run over the flat (node x agent) lanes."""
    for k in range(axis.shape[0]):
        for i in range(x.shape[0]):
            out[k, i] = x[i] - axis[k]
    of = flat(out)
    for k in range(of.shape[0]):
        d = of[k]
        of[k] = exp(-(d * d) * inv_two_j)


@jit
def tensor_features(gu, gv, gr, norm, gvr, phi):
    """phi (N, P) of eq. 7 from the per-axis Gaussians gu (nu, N), gv (nv, N), gr (nr, N):
    phi[i, (a nv + b) nr + e] = norm gu[a, i] gv[b, i] gr[e, i], norm = 1/sqrt(2 pi J);
    ``gvr`` (nv nr,) scratch for the (v, r) products of one agent."""
    nv = gv.shape[0]
    nr = gr.shape[0]
    nvr = nv * nr
    for i in range(phi.shape[0]):
        for b in range(nv):
            for e in range(nr):
                gvr[b * nr + e] = gv[b, i] * gr[e, i]
        for a in range(gu.shape[0]):
            g_a = gu[a, i] * norm
            for t in range(nvr):
                phi[i, a * nvr + t] = g_a * gvr[t]


@jit
def features(nu, centres, width, phi):
    """phi (N, P) of eq. 7 directly, one exponential per node and agent (``nu`` (3, N))."""
    inv_two_j = 1.0 / (2.0 * width)
    den = np.sqrt(2.0 * np.pi * width)
    for i in range(phi.shape[0]):
        for j in range(centres.shape[0]):
            du = nu[0, i] - centres[j, 0]
            dv = nu[1, i] - centres[j, 1]
            dr = nu[2, i] - centres[j, 2]
            phi[i, j] = exp(-(du * du + dv * dv + dr * dr) * inv_two_j) / den


__all__ = ["grid_centres", "grid_axes", "axis_gaussians", "tensor_features", "features"]
