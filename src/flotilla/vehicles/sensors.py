"""Navigation sensors: the controller sees a measured pose and velocity, the plant moves with
the true ones (``[sensors]``; off by default).

Measurement model (white noise, sampled and held)::

    eta_m = eta + n_eta,   nu_m = nu + n_nu,   n ~ N(0, diag(std^2)), per agent and component

A new noise sample is drawn every sample period 1 / ``rate`` (``rate = 0``: every step) and
held over the RK4 stages and steps of that period; the noise is added to the state at each
stage. Sample k of agent i comes from a counter-based generator keyed by (``seed``, i, k,
component): splitmix64 (Steele, Lea and Flood, OOPSLA 2014) of a combination of the key, two
53-bit uniforms, and the Box-Muller transform (Box and Muller, 1958). So a run's numbers depend
only on its seed and on time, never on how the work is chunked, batched or resumed: no
generator state is carried (the step count is the counter).

Optional Gauss-Markov bias (``bias_std``, ``bias_time_constant`` T_b): each of the six
components carries a first-order Gauss-Markov (Ornstein-Uhlenbeck) bias b, added to the white
noise. It is stepped exactly at every new sample k (period Delta = 1 / rate):

    b_k = a b_{k-1} + sqrt(1 - a^2) sigma_b w_k,   a = exp(-Delta / T_b),   w_k ~ N(0, 1)

(the exact discretisation of b_dot = -b / T_b + sqrt(2 / T_b) sigma_b white noise), with b_0
drawn from the stationary law N(0, sigma_b^2), so the bias has std sigma_b and correlation
time T_b from the start. w_k comes from the same keyed stream (components 6-11), and b is part
of the state (``State.sensor_bias``), so checkpoints carry it and a resumed run goes on with
the same numbers.

The controller's funnel transformation z1 = atanh(e1/m) is defined only inside the funnel. A
measured error that reaches the wall while the true error is inside (or not) is clipped to
(1 - MEASURED_MARGIN) m before the controller uses it, so the control stays finite; the time
this happens is monitored (``measured_outside_funnel_time``). The failure check
(``left_funnel``) and the performance indexes use the true error.

Arrays are (axis, agent), agents contiguous.
"""

from __future__ import annotations

import numpy as np

from ..vmath import jit

#: The controller's measured error is kept this fraction inside the funnel wall.
MEASURED_MARGIN = 1e-3

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_K_AGENT = np.uint64(0xD1B54A32D192ED03)
_K_SAMPLE = np.uint64(0x8CB92BA72F3D8DD7)
_K_COMP = np.uint64(0xABC98388FB8FAC03)


@jit
def splitmix64(z):
    """The splitmix64 output function of a 64-bit word (a bijection with good mixing)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@jit
def uniform(seed, agent, sample, comp):
    """A uniform number in [0, 1) (53 bits) for the key (seed, agent, sample, comp)."""
    z = splitmix64(np.uint64(seed))
    z = splitmix64(z ^ (np.uint64(agent) * _K_AGENT))
    z = splitmix64(z ^ (np.uint64(sample) * _K_SAMPLE))
    z = splitmix64(z ^ (np.uint64(comp) * _K_COMP))
    return np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit
def gaussian(seed, agent, sample, comp):
    """A standard normal number for the key (Box-Muller of two keyed uniforms)."""
    u1 = uniform(seed, agent, sample, 2 * comp)
    u2 = uniform(seed, agent, sample, 2 * comp + 1)
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * np.pi * u2)


@jit
def sample_index(t, rate):
    """The noise sample held at time t: floor(t rate) (rate = 1/dt: the step index)."""
    return np.int64(np.floor(t * rate + 1e-6))


@jit
def measurement_noise(t, rate, seed, pose_std, velocity_std, noise):
    """The white noise held at t into ``noise`` (6, N): rows 0-2 pose, 3-5 velocity."""
    k = sample_index(t, rate)
    for i in range(noise.shape[1]):
        for a in range(3):
            noise[a, i] = pose_std[a] * gaussian(seed, i, k, a) if pose_std[a] > 0.0 else 0.0
            noise[3 + a, i] = (velocity_std[a] * gaussian(seed, i, k, 3 + a)
                               if velocity_std[a] > 0.0 else 0.0)


@jit
def add_bias(bias, noise):
    """noise += b, the Gauss-Markov bias ``bias`` (N, 6) of the state, into ``noise`` (6, N)."""
    for c in range(6):
        for i in range(noise.shape[1]):
            noise[c, i] += bias[i, c]


@jit
def initial_bias(seed, bias_std, bias):
    """b_0 ~ N(0, sigma_b^2) (stationary) into ``bias`` (N, 6), sample 0 of the stream."""
    for i in range(bias.shape[0]):
        for c in range(6):
            bias[i, c] = bias_std[c] * gaussian(seed, i, 0, 6 + c) if bias_std[c] > 0.0 else 0.0


@jit
def step_bias(t, t_new, rate, seed, bias_std, decay, bias):
    """b_k = a b_{k-1} + sqrt(1 - a^2) sigma_b w_k in place on ``bias`` (N, 6) when a new
    sample k begins in (t, t_new] (at most one: rate <= 1/dt); a = ``decay``."""
    k = sample_index(t_new, rate)
    if k == sample_index(t, rate):
        return
    gain = np.sqrt(1.0 - decay * decay)
    for i in range(bias.shape[0]):
        for c in range(6):
            if bias_std[c] > 0.0:
                bias[i, c] = decay * bias[i, c] + gain * bias_std[c] * gaussian(seed, i, k,
                                                                                 6 + c)


@jit
def measure(pose, nu, noise, pose_m, nu_m):
    """eta_m = eta + n_eta, nu_m = nu + n_nu into ``pose_m``, ``nu_m`` (3, N)."""
    for a in range(3):
        for i in range(pose.shape[1]):
            pose_m[a, i] = pose[a, i] + noise[a, i]
            nu_m[a, i] = nu[a, i] + noise[3 + a, i]


@jit
def keep_inside(e, m, e_out):
    """The measured error e (3, N) clipped to +-(1 - MEASURED_MARGIN) m into ``e_out``;
    returns how many components were clipped."""
    lim = (1.0 - MEASURED_MARGIN) * m
    clipped = 0
    for a in range(3):
        for i in range(e.shape[1]):
            x = e[a, i]
            if x > lim:
                x = lim
                clipped += 1
            elif x < -lim:
                x = -lim
                clipped += 1
            e_out[a, i] = x
    return clipped


__all__ = ["splitmix64", "uniform", "gaussian", "sample_index", "measurement_noise", "add_bias",
           "initial_bias", "step_bias", "measure", "keep_inside", "MEASURED_MARGIN"]
