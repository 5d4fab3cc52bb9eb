"""The closed loop of all agents: planner, controller, learning and vehicle, assembled from
the one-equation functions of the subpackages.

:func:`closed_loop` returns the state derivative and the signals a result records
(:class:`Outputs`); :func:`rhs` is the flat-vector form the integrator takes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .control.backstepping import control_law, virtual_control
from .control.differentiator import levant
from .control.funnel import funnel, funnel_gain, tracking_error, transformed_error
from .formation.reference import slots
from .formation.virtual_structure import heading_rate, vsp_input
from .learning.composite import spem, weight_law
from .learning.rbf import features
from .linalg import tmatvec
from .state import State, empty_state, unpack
from .vehicles.auv3dof import dynamics, kinematics, uncertainty


class Outputs(NamedTuple):
    """Signals of one evaluation of the closed loop (agents on the leading axis)."""

    tau: np.ndarray  #: (N, 2) VSP input, m/s^2
    psi_d_dot: np.ndarray  #: (N,) desired yaw rate, rad/s
    desired_pose: np.ndarray  #: (N, 3) eta_d = [q, psi_d]
    tracking_error: np.ndarray  #: (N, 3) e1
    funnel: float  #: m(t), same every axis
    nu_c: np.ndarray  #: (N, 3) virtual control
    nu_f: np.ndarray  #: (N, 3) estimate of nu_c_dot
    e2: np.ndarray  #: (N, 3) nu - nu_c
    control: np.ndarray  #: (N, 3) mu, N, N, N m
    f: np.ndarray  #: (N, 3) true f(nu)
    f_estimate: np.ndarray  #: (N, 3) W^T phi(nu)
    prediction_error: np.ndarray  #: (N, 3) chi = nu - nu_hat


@njit(cache=True)
def closed_loop(t, s, p):
    """(State derivative, Outputs) of the whole fleet at time t."""
    n = s.pose.shape[0]
    n_rbf = p.rbf_centres.shape[0]
    x_dot, ds = empty_state(n, n_rbf)

    # Formation planner (eqs. 42-47): independent of the vehicles.
    q_slot, p_slot = slots(t, p.ref_position, p.ref_velocity, p.ref_heading, p.offsets)
    tau = vsp_input(s.vsp_position, s.vsp_velocity, q_slot, p_slot, p.obstacles, p.c1, p.c2,
                    p.k_rep, p.r_safe, p.saddle_remedy, p.saddle_gain, p.saddle_angle)
    psi_d_dot = heading_rate(s.vsp_velocity, tau)
    ds.vsp_position[:] = s.vsp_velocity
    ds.vsp_velocity[:] = tau
    ds.psi_d[:] = psi_d_dot

    m, m_dot = funnel(t, p.funnel_kb, p.funnel_kl, p.funnel_kz)
    desired = np.empty((n, 3))
    e1_all = np.empty((n, 3))
    nu_c_all = np.empty((n, 3))
    nu_f_all = np.empty((n, 3))
    e2_all = np.empty((n, 3))
    mu_all = np.empty((n, 3))
    f_all = np.empty((n, 3))
    fhat_all = np.empty((n, 3))
    chi_all = np.empty((n, 3))
    for i in range(n):
        eta = s.pose[i]
        nu = s.velocity[i]
        psi = eta[2]
        eta_d = np.array([s.vsp_position[i, 0], s.vsp_position[i, 1], s.psi_d[i]])
        eta_d_dot = np.array([s.vsp_velocity[i, 0], s.vsp_velocity[i, 1], psi_d_dot[i]])

        e1 = tracking_error(eta, eta_d)  # eq. 18
        z1 = transformed_error(e1, m)  # eq. 48
        h = funnel_gain(e1, m)  # eq. 22
        nu_c = virtual_control(psi, eta_d_dot, e1, z1, h, m, m_dot, p.k1, p.kc1, p.kr)  # eq. 49
        nu_f, nu_e_dot, nu_g_dot = levant(s.nu_e[i], s.nu_g[i], nu_c, p.lev_ka, p.lev_kb)  # eq. 51
        e2 = nu - nu_c
        phi = features(nu, p.rbf_centres, p.rbf_width)  # eq. 7
        w = s.weights[i]
        f_hat = tmatvec(w, phi)
        mu = control_law(p.mass, f_hat, nu_f, psi, h, z1, e2, p.k2, p.kc2, p.kr)  # eq. 50
        chi = nu - s.nu_hat[i]  # eq. 52
        f_true = uncertainty(nu, p.mass, p.damp_lin, p.damp_quad)

        ds.pose[i] = kinematics(eta, nu)  # eq. 41
        ds.velocity[i] = dynamics(nu, mu, p.mass, p.damp_lin, p.damp_quad)  # eq. 41
        ds.nu_e[i] = nu_e_dot
        ds.nu_g[i] = nu_g_dot
        ds.nu_hat[i] = spem(f_hat, mu, p.mass, chi, p.k3, p.kc3, p.lx, p.kr)  # eq. 53
        ds.weights[i] = weight_law(w, phi, e2, chi, p.lam, p.k4, p.lx, p.composite)  # eq. 54
        e_norm = np.sqrt(np.sum(e1 * e1))
        ef = f_true - f_hat
        ef_norm = np.sqrt(np.sum(ef * ef))
        ds.integrals[i, 0] = e_norm
        ds.integrals[i, 1] = t * e_norm
        ds.integrals[i, 2] = ef_norm
        ds.integrals[i, 3] = t * ef_norm

        desired[i] = eta_d
        e1_all[i] = e1
        nu_c_all[i] = nu_c
        nu_f_all[i] = nu_f
        e2_all[i] = e2
        mu_all[i] = mu
        f_all[i] = f_true
        fhat_all[i] = f_hat
        chi_all[i] = chi
    out = Outputs(tau, psi_d_dot, desired, e1_all, m, nu_c_all, nu_f_all, e2_all, mu_all, f_all,
                  fhat_all, chi_all)
    return x_dot, out


@njit(cache=True)
def rhs(t, x, p):
    """Flat-vector right-hand side x_dot = rhs(t, x, p) for :func:`flotilla.integrate.rk4`."""
    s = unpack(x, p.offsets.shape[0], p.rbf_centres.shape[0])
    x_dot, _ = closed_loop(t, s, p)
    return x_dot
