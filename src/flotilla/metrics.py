"""Metrics of one run, as written to ``metrics.json``.

Every minimum is taken over *every integration step* (the compiled loop's monitors), not only
over the saved samples. Keys (documented in ``docs/results.md``):

``status``, ``failure``, ``method``, ``duration``, ``dt``, ``n_agents``,
``min_distance_to_obstacle_centre`` [K], ``min_distance_to_obstacle_centre_agent`` [K],
``min_inter_agent_distance``, ``min_inter_agent_pair``, ``obstacle_windows``,
``tracking_iae`` [N], ``tracking_itae`` [N], ``learning_iae`` [N], ``learning_itae`` [N],
``error_range`` [N][3][2], ``transient``, ``settling_time`` [N], ``funnel_margin``,
``wall_time_s``, and the extras listed in ``docs/results.md``.
"""

from __future__ import annotations

import math

import numpy as np


#: A run warns that velocities left the RBF grid only when some agent spent more than this
#: long outside it after ``simulation.transient``: start-up from rest off the slots drives
#: the velocities beyond any grid sized for cruising (the paper's run does so for 0.96 s in
#: its first second, every seed too), and that excursion is part of the transient the
#: error ranges already exclude. After the transient, the paper's run leaves the grid for
#: 0.3 s (agents 2 and 5 at their close pass near 13.7 s, each method); a second or more
#: outside means the network is not learning f where the vehicle actually goes. The times are
#: in metrics.json either way.
GRID_WARN_SECONDS = 1.0


def warning_kind(text: str) -> str:
    """The kind of a warning of metrics.json: its text with the numbers replaced by ``#`` and
    what follows the first ``(`` or ``;`` dropped (the kind, without agents and times)."""
    import re

    kind = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", text)
    return re.split(r"[(;]", kind, maxsplit=1)[0].strip()


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def windows(runs: list, dt: float) -> list[list[float]]:
    """[[t0, t1], ...] of step-index runs [[first, last], ...] (state k at time k dt)."""
    return [[round(first * dt, 10), round(last * dt, 10)] for first, last in runs]


def actuator_metrics(mon, t_end: float) -> dict:
    """max |tau| of the applied force, the fraction of the run at a thrust limit (a sum of dt
    over steps over their count times dt: to 1e-12) and the control energy, per agent."""
    return {
        "max_applied_control": [[float(x) for x in row] for row in mon.max_applied],
        "saturated_fraction": [round(min(1.0, float(x) / t_end), 12) if t_end > 0 else 0.0
                               for x in mon.saturated_time],
        "control_energy": [float(x) for x in mon.control_energy],
        "measured_outside_funnel_time": [float(x) for x in mon.measured_outside],
        "safety_active_fraction": [round(min(1.0, float(x) / t_end), 12) if t_end > 0 else 0.0
                                   for x in mon.safety_time],
        "safety_infeasible_time": [float(x) for x in mon.safety_infeasible],
    }


def collision_metrics(mon, radius) -> tuple[list[dict], list[str]]:
    """metrics.json ``collisions`` (one entry per hull overlap: both agents, 1-based, onset,
    least distance and its time, end time or None while still overlapping at the end) and
    their warning lines."""
    events, warnings = [], []
    count = int(mon.collision_count[0])
    for row in mon.collision_events[:count]:
        i, j = int(row[0]), int(row[1])
        end = None if np.isnan(row[5]) else round(float(row[5]), 10)
        events.append({"agents": [i + 1, j + 1], "time": round(float(row[2]), 10),
                       "distance": float(row[3]), "least_distance_time": round(float(row[4]), 10),
                       "end_time": end})
        warnings.append(f"collision: the hulls of agents {i + 1} and {j + 1} overlapped from "
                        f"t = {row[2]:.2f} s (least distance {row[3]:.3f} m < "
                        f"{radius[i] + radius[j]:.3g} m at t = {row[4]:.2f} s)")
    if count >= mon.collision_events.shape[0]:
        warnings.append(f"collision: more than {count} hull overlaps; only the first {count} "
                        "are listed")
    return events, warnings


def _warnings(mon, grid_late, stalls, sim) -> list[str]:
    """Warning lines for the RBF grid exits after the transient and the stalls."""
    warnings = []
    if max(grid_late, default=0.0) > GRID_WARN_SECONDS:
        worst = int(np.argmax(mon.grid_out_late))
        warnings.append(
            f"velocities left the RBF grid for up to {max(grid_late):.2f} s after the "
            f"transient (t >= {sim['transient']:g} s; agent {worst + 1}); f is not learnt "
            "there (see rbf.u_range/v_range/r_range)")
    for s in stalls:
        warnings.append(f"VSP of agent {s['agent']} stalled from t = {s['onset']:.2f} s")
    return warnings


def compute(raw, scenario, p, dt: float, status: str) -> dict:
    """metrics.json content for a :class:`~flotilla.engine.loop.RawRun`."""
    mon = raw.monitor
    n = p.offsets.shape[0]
    final_integrals = raw.final_state_integrals
    t_end = raw.steps * dt
    sim = scenario["simulation"]
    settling = []
    for i in range(n):
        last = mon.last_unsettled[i]
        if last < 0:
            settling.append(0.0)
        elif last >= t_end - 0.5 * dt:
            settling.append(None)
        else:
            settling.append(round(last + dt, 10))
    if np.all(np.isfinite(mon.error_min)):
        error_range = [[[float(mon.error_min[i, j]), float(mon.error_max[i, j])] for j in range(3)]
                       for i in range(n)]
    else:
        error_range = None
    grid_exit = [float(x) for x in mon.grid_out_time]
    grid_late = [float(x) for x in mon.grid_out_late]
    stalls = [{"agent": i + 1, "onset": float(t)} for i, t in enumerate(mon.stall_onset)
              if not np.isnan(t)]
    warnings = _warnings(mon, grid_late, stalls, sim)
    radius = np.broadcast_to(np.asarray(p.hull_radius, float), (n,))
    collisions, more = collision_metrics(mon, radius)
    k = p.obstacles.shape[0]
    iae = final_integrals[:, 0]
    return {
        "status": status,
        "failure": raw.failure.to_dict() if raw.failure is not None else None,
        "method": scenario.method,
        "duration": float(sim["duration"]),
        "dt": float(dt),
        "n_agents": int(n),
        "simulated_time": float(t_end),
        "steps": int(raw.steps),
        "min_distance_to_obstacle_centre": [_finite_or_none(mon.min_obstacle[j]) for j in range(k)],
        "min_distance_to_obstacle_centre_agent": [int(mon.min_obstacle_agent[j]) + 1
                                                  for j in range(k)],
        "min_inter_agent_distance": _finite_or_none(mon.min_pair[0]) if n > 1 else None,
        "min_inter_agent_pair": ([int(mon.min_pair_agents[0]) + 1, int(mon.min_pair_agents[1]) + 1]
                                 if n > 1 else None),
        "min_inter_agent_time": float(mon.min_pair_time[0]) if n > 1 else None,
        "obstacle_windows": windows(raw.active_runs, dt),
        "tracking_iae": [float(x) for x in iae],
        "tracking_itae": [float(x) for x in final_integrals[:, 1]],
        "learning_iae": [float(x) for x in final_integrals[:, 2]],
        "learning_itae": [float(x) for x in final_integrals[:, 3]],
        "tracking_iae_mean": float(np.mean(iae)),
        "tracking_itae_mean": float(np.mean(final_integrals[:, 1])),
        "learning_iae_mean": float(np.mean(final_integrals[:, 2])),
        "learning_itae_mean": float(np.mean(final_integrals[:, 3])),
        "error_range": error_range,
        "transient": float(sim["transient"]),
        "settling_time": settling,
        "settle_band": float(sim["settle_band"]),
        "funnel_margin": _finite_or_none(mon.funnel_margin[0]),
        "rbf_grid_exit_time": grid_exit,
        "rbf_grid_exit_time_after_transient": grid_late,
        "max_heading_rate_demand": [float(x) for x in mon.max_heading_rate],
        "max_control": [[float(x) for x in row] for row in mon.max_control],
        **actuator_metrics(mon, t_end),
        "collisions": collisions,
        "collision_count": len(collisions),
        "hull_radius": [float(r) for r in radius],
        "stalls": stalls,
        "saddle_remedy": scenario["planner"]["saddle_remedy"],
        "warnings": warnings + more,
        "wall_time_s": float(raw.wall_time_s),
        "saved_samples": int(raw.saved_samples if raw.saved_samples >= 0 else raw.record.time.size),
    }
