"""The missions study of docs/missions.md: the paper's 10-AUV formation surveying a lawnmower
pattern among the paper's three obstacles and a vessel crossing its legs (with the safety
filter), and the formation's shape error on a circle. Figures and an animation.

    python tools/missions_study.py [--out docs]

Writes OUT/figures/missions_survey.png, missions_survey.gif, missions_circle_shape.png and
OUT/missions.json, and prints the numbers docs/missions.md quotes. The distribution of the
closest pass over 256 draws is tools/safety_study.py. Not part of CI.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

SURVEY = {"kind": "lawnmower", "origin": [150.0, 150.0], "heading": 0.0, "leg_length": 500.0,
          "spacing": 150.0, "legs": 4, "speed": 1.0}
VESSEL = {"path": [[450.0, 750.0], [450.0, -150.0]], "speed": 1.5, "radius": 12.0}
CIRCLE = {"kind": "circle", "center": [200.0, 400.0], "radius": 250.0,
          "start_angle": -1.5707963267948966, "speed": 1.0}


def scenario(ref: dict, duration: float, obstacles=None, safety=True):
    import flotilla
    from flotilla.scenario import from_dict

    base = flotilla.load_scenario("paper")
    d = copy.deepcopy(base.given)
    d["reference"] = ref
    d["initial"] = {"seed": 0}
    d["simulation"] = dict(d.get("simulation", {}), duration=duration, save_interval=0.5)
    if obstacles is not None:
        d["obstacle"] = obstacles
    if safety:
        d["safety"] = {"filter": "barrier"}
    return from_dict(d, name="survey")


def shape_error(ds, offsets) -> np.ndarray:
    """Per saved sample, the largest | |x_i - x_j| - |l_i - l_j| | over the pairs (m)."""
    pos = ds.position.values
    off = np.asarray(offsets, float)
    n = off.shape[0]
    out = np.zeros(pos.shape[0])
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
            out = np.maximum(out, np.abs(d - np.linalg.norm(off[i] - off[j])))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    args = ap.parse_args()
    import flotilla
    from flotilla.plotting import figures
    from flotilla.plotting.animation import animate

    t0 = time.perf_counter()
    out = Path(args.out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paper = flotilla.load_scenario("paper")
    obstacles = [{"center": [o[0], o[1]], "radius": o[2]} for o in paper.obstacles] + [VESSEL]
    survey = scenario(SURVEY, 2400.0, obstacles, safety=False)
    r = flotilla.simulate(survey)
    m = r.metrics
    filtered = {}
    for label, obstacle_barriers in (("filter", True), ("filter, no obstacle barriers", False)):
        rf = flotilla.simulate(scenario(SURVEY, 2400.0, obstacles).with_value(
            "safety.include_obstacles", obstacle_barriers))
        filtered[label] = {k: rf.metrics[k] for k in ("status", "failure", "collision_count",
                                                       "min_inter_agent_distance",
                                                       "tracking_iae_mean")}
    fig = figures.fig02_trajectories({"CNL-FC": r.dataset})
    fig.savefig(out / "figures" / "missions_survey.png", dpi=110)
    animate({"CNL-FC": r.dataset}, out / "figures" / "missions_survey.gif", fps=8, speed=60.0,
            dpi=60)
    circle = scenario(CIRCLE, 1200.0, [], safety=False)
    rc = flotilla.simulate(circle)
    err = shape_error(rc.dataset, circle["formation"]["offsets"])
    t = rc.dataset.time.values
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f2, ax = plt.subplots(figsize=(6.5, 2.6), constrained_layout=True)
    ax.semilogy(t, np.maximum(err, 1e-6))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("largest pair-distance error [m]")
    ax.set_title("10-AUV formation on a circle of radius 250 m (CNL-FC)")
    f2.savefig(out / "figures" / "missions_circle_shape.png", dpi=110)
    summary = {
        "survey": {k: m[k] for k in ("status", "collision_count", "min_inter_agent_distance",
                                     "min_distance_to_obstacle_centre", "tracking_iae_mean",
                                     "safety_active_fraction", "wall_time_s")},
        "survey_failure": m["failure"],
        "survey_collisions": m["collisions"],
        "survey_filtered": filtered,
        "circle": {"status": rc.metrics["status"], "shape_error_after_200s_max":
                   float(err[t >= 200.0].max()), "shape_error_after_200s_mean":
                   float(err[t >= 200.0].mean()), "collision_count":
                   rc.metrics["collision_count"]},
        "wall_s": time.perf_counter() - t0}
    (out / "missions.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
