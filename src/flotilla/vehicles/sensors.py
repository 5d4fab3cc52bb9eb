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
    """The noise held at t into ``noise`` (6, N): rows 0-2 pose, 3-5 velocity."""
    k = sample_index(t, rate)
    for i in range(noise.shape[1]):
        for a in range(3):
            noise[a, i] = pose_std[a] * gaussian(seed, i, k, a) if pose_std[a] > 0.0 else 0.0
            noise[3 + a, i] = (velocity_std[a] * gaussian(seed, i, k, 3 + a)
                               if velocity_std[a] > 0.0 else 0.0)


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


__all__ = ["splitmix64", "uniform", "gaussian", "sample_index", "measurement_noise", "measure",
           "keep_inside", "MEASURED_MARGIN"]
