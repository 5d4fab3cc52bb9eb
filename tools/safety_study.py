"""The safety study of docs/missions.md: the paper scenario over seeded random initial draws,
each method, with and without the safety-barrier filter ([safety] filter = "barrier", its
defaults): collisions (hull overlaps at the default vehicle.radius), runs completed, the
closest AUV pass, and what the filter costs in tracking error and control energy.

    python tools/safety_study.py [--seeds 256] [--duration 60] [--out docs]
    python tools/safety_study.py --first-seed 256 --filter-only   (a check on unseen draws)

Writes OUT/safety.json and OUT/figures/safety_closest_pass.png (the distribution of the
closest pass with and without the filter) and prints a markdown table. Not part of CI.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def run(seeds: int, duration: float, robust: float | None = None, first: int = 0,
        filters=("none", "barrier")) -> list[dict]:
    import flotilla
    from flotilla.batch import simulate_batch
    from flotilla.params import METHODS

    base = flotilla.load_scenario("paper").with_value("simulation.duration", duration)
    rows = []
    for method in METHODS:
        for filt in (filters if robust is None else ("barrier",)):
            t0 = time.perf_counter()
            sc = base.with_value("safety.filter", filt)
            if robust is not None:
                sc = sc.with_value("safety.robust_margin", robust)
            b = simulate_batch(sc, seeds=range(first, first + seeds), method=method, record=False)
            ms = b.metrics
            done = [m for m in ms if m["status"] == "completed"]
            rows.append({
                "method": method, "filter": filt + ("" if robust is None else
                                                    f", robust_margin {robust:g}"),
                "seeds": [first, first + seeds], "runs": len(ms), "completed": len(done),
                "runs_with_collisions": sum(m["collision_count"] > 0 for m in ms),
                "collisions": sum(m["collision_count"] for m in ms),
                "closest_pass": [m["min_inter_agent_distance"] for m in ms],
                "failures": {k: sum(1 for m in ms if m["failure"] and m["failure"]["kind"] == k)
                             for k in {m["failure"]["kind"] for m in ms if m["failure"]}},
                "iae": float(np.mean([m["tracking_iae_mean"] for m in done])) if done else None,
                "energy": float(np.mean([np.mean(m["control_energy"]) for m in done]))
                if done else None,
                "safety_active": float(np.mean([max(m["safety_active_fraction"]) for m in ms])),
                "wall_s": time.perf_counter() - t0})
            r = rows[-1]
            print(f"{method} {filt}: {r['completed']}/{r['runs']} completed, "
                  f"{r['runs_with_collisions']} runs with collisions ({r['collisions']}), "
                  f"closest {min(r['closest_pass']):.3f} m, IAE {r['iae']}, "
                  f"{r['wall_s']:.0f} s", flush=True)
    return rows


def figure(rows, out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True, constrained_layout=True)
    for ax, method in zip(axes, ("CNL-FC", "CNL", "NNL")):
        for r in rows:
            if r["method"] == method:
                ax.hist(r["closest_pass"], bins=40, range=(0.0, 10.0), alpha=0.6,
                        label=f"filter {r['filter']}")
        ax.axvline(3.2, color="k", lw=0.8, ls="--", label="2 x hull radius")
        ax.set_title(method)
        ax.set_xlabel("closest AUV pass of a run [m]")
    axes[0].set_ylabel("runs")
    axes[0].legend(fontsize=7)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "safety_closest_pass.png", dpi=110)
    plt.close(fig)
    return "safety_closest_pass.png"


def _g(x, digits):
    return "-" if x is None else f"{x:.{digits}g}"


def table(rows) -> str:
    lines = ["| method | filter | completed | runs with collisions (overlaps) | closest pass [m] "
             "| mean IAE e1 (completed) | mean control energy [J] | failures |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        fail = ", ".join(f"{k} {n}" for k, n in sorted(r["failures"].items())) or "-"
        lines.append(f"| {r['method']} | {r['filter']} | {r['completed']}/{r['runs']} | "
                     f"{r['runs_with_collisions']} ({r['collisions']}) | "
                     f"{min(r['closest_pass']):.3f} | "
                     f"{_g(r['iae'], 3)} | {_g(r['energy'], 4)} | {fail} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=256)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--out", default="docs")
    ap.add_argument("--robust", type=float, default=None,
                    help="only the filter, with this robust_margin (m/s^2): safety_robust.json")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="draws first-seed .. first-seed + seeds - 1 (default 0); a first seed "
                    "other than 0 writes safety_seeds<first>.json and no figure")
    ap.add_argument("--filter-only", action="store_true",
                    help="only the runs with the filter")
    args = ap.parse_args()
    t0 = time.perf_counter()
    filters = ("barrier",) if args.filter_only else ("none", "barrier")
    rows = run(args.seeds, args.duration, args.robust, args.first_seed, filters)
    out = Path(args.out)
    if args.robust is None and args.first_seed == 0 and not args.filter_only:
        figure(rows, out / "figures")
    name = "safety.json" if args.robust is None else "safety_robust.json"
    if args.first_seed:
        name = name.replace(".json", f"_seeds{args.first_seed}.json")
    (out / name).write_text(json.dumps(rows, indent=1) + "\n")
    print(table(rows))
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
