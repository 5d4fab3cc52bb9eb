"""The robustness study of docs/robustness.md: CNL-FC, CNL and NNL over seeded random initial
draws, against the speed of a current across the path, thrust limits (with and without the
auxiliary anti-windup system), a thruster lag, navigation noise, and the planner gains that
let the start-up survive real thrusters.

    python tools/robustness_study.py [--seeds 64] [--duration 200] [--out docs]

For each method and each condition, one batch (``flotilla.simulate_batch``, metrics only) of
the bundled paper scenario with initial poses drawn from seeds 0..S-1: the fraction of runs
that complete, the mean tracking IAE over the completed runs, the failure kinds, the median
failure time, and the largest saturated fraction. Writes ``OUT/robustness.md`` (the tables,
the command, the machine, the run time) and ``OUT/figures/robustness_*.png``. Not part of CI.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

CURRENTS = [0.0, 0.25, 0.5, 0.75, 1.0]  # m/s, toward +y: across the path (+x)
LIMITS = [math.inf, 5000.0, 2000.0, 1000.0, 500.0]  # N for surge and sway, N m for yaw


#: Navigation noise at typical AUV levels (docs/robustness.md states the sources): a position
#: fix of 0.5 m std and a heading of 1 degree from a USBL-aided INS, DVL velocity of 1 cm/s and
#: a gyro yaw rate of 0.002 rad/s, sampled at 10 Hz; "biased" adds a Gauss-Markov drift of the
#: position (1 m, 300 s) and the heading (0.5 degree, 300 s).
TYPICAL = {"sensors.pose_std": [0.5, 0.5, 0.0175], "sensors.velocity_std": [0.01, 0.01, 0.002],
           "sensors.rate": 10.0}
BIASED = {**TYPICAL, "sensors.bias_std": [1.0, 1.0, 0.0087, 0.0, 0.0, 0.0],
          "sensors.bias_time_constant": 300.0}
NOISE = [("exact (the paper)", {}), ("typical", TYPICAL),
         ("2 x typical", {k: [2 * x for x in v] if isinstance(v, list) else v
                          for k, v in TYPICAL.items()}),
         ("typical + bias", BIASED)]
LAGS = [0.1, 0.5]  # s, thruster time constants at 5000 N / N m
#: The gentler planner of "what it takes": (label, limit, keys).
GENTLE = [("c1 = 0.01, 2000", 2000.0, {"planner.c1": 0.01}),
          ("c1 = 0.01, 1000", 1000.0, {"planner.c1": 0.01}),
          ("c1 = 0.01, 1000, anti-windup", 1000.0, {"planner.c1": 0.01,
                                                    "actuator.anti_windup": "auxiliary"}),
          ("c1 = 0.005, c2 = 0.3, 500", 500.0, {"planner.c1": 0.005, "planner.c2": 0.3})]


def conditions():
    for v in CURRENTS:
        yield "current", v, {"current.speed": v, "current.direction": math.pi / 2}
    for lim in LIMITS[1:]:
        yield "limit", lim, {"actuator.max_force": [lim, lim, lim]}
    for lim in LIMITS[1:]:
        yield "limit_aw", lim, {"actuator.max_force": [lim, lim, lim],
                                "actuator.anti_windup": "auxiliary"}
    for label, keys in NOISE[1:]:
        yield "noise", label, keys
    for lag in LAGS:
        yield "lag", lag, {"actuator.max_force": [5000.0] * 3, "actuator.time_constant": lag}
    for label, lim, keys in GENTLE:
        yield "gentle", label, {"actuator.max_force": [lim, lim, lim], **keys}


def run(seeds: int, duration: float, methods) -> list[dict]:
    import flotilla
    from flotilla.batch import simulate_batch

    base = flotilla.load_scenario("paper").with_value("simulation.duration", duration)
    rows = []
    for kind, value, keys in conditions():
        sc = base
        for k, v in keys.items():
            sc = sc.with_value(k, v)
        for method in methods:
            t0 = time.perf_counter()
            b = simulate_batch(sc, seeds=range(seeds), method=method, record=False)
            wall = time.perf_counter() - t0
            ms = b.metrics
            done = [m for m in ms if m["status"] == "completed"]
            kinds: dict[str, int] = {}
            times = []
            for m in ms:
                if m["failure"]:
                    kinds[m["failure"]["kind"]] = kinds.get(m["failure"]["kind"], 0) + 1
                    times.append(m["failure"]["time"])
            rows.append({
                "kind": kind, "value": value, "method": method, "runs": len(ms),
                "completed": len(done),
                "iae": float(np.mean([m["tracking_iae_mean"] for m in done])) if done else None,
                "learning_iae": (float(np.mean([m["learning_iae_mean"] for m in done]))
                                 if done else None),
                "failures": kinds,
                "median_failure_time": float(np.median(times)) if times else None,
                "saturated": float(np.max([max(m["saturated_fraction"]) for m in ms])),
                "max_control": float(np.median([max(max(r) for r in m["max_control"])
                                                for m in ms])),
                "wall_s": wall})
            print(f"{kind} {value} {method}: {len(done)}/{len(ms)} completed, "
                  f"IAE {rows[-1]['iae']}, failures {kinds}, {wall:.1f} s", flush=True)
    return rows


def of_kind(rows, kind):
    """The rows of one sweep; the unbounded-thrust point of the limit sweeps and the exact
    navigation of the noise sweep are the still-water run (current 0), which is the same
    run (anti-windup without limits changes nothing: tests/test_ocean.py)."""
    out = [r for r in rows if r["kind"] == kind]
    still = [r for r in rows if r["kind"] == "current" and r["value"] == 0.0]
    if kind in ("limit", "limit_aw"):
        out += [{**r, "kind": kind, "value": math.inf} for r in still]
    if kind == "noise":
        out = [{**r, "kind": kind, "value": NOISE[0][0]} for r in still] + out
    if kind == "lag":
        out = [{**r, "kind": kind, "value": 0.0} for r in rows
               if r["kind"] == "limit" and r["value"] == 5000.0] + out
    return out


LABELS = {"current": "current speed [m/s]", "limit": "thrust limit [N, N, N m]",
          "limit_aw": "thrust limit [N, N, N m], anti-windup", "noise": "navigation noise",
          "lag": "thruster lag T [s] at 5000", "gentle": "planner, thrust limit"}


def _order(kind, values):
    values = list(dict.fromkeys(values))  # one row per value, first seen first
    if kind in ("limit", "limit_aw"):
        return sorted(values, key=lambda v: -v)
    if kind in ("current", "lag"):
        return sorted(values)
    return values  # as run


def _fmt(x, digits=3):
    return "-" if x is None else f"{x:.{digits}g}"


def table(rows, kind, methods) -> str:
    label = LABELS[kind]
    rows = of_kind(rows, kind)
    values = _order(kind, [r["value"] for r in rows])
    head = f"| {label} | " + " | ".join(f"{m}: completed, mean IAE e1" for m in methods) + " |"
    lines = [head, "| --- |" + " --- |" * len(methods)]
    for v in values:
        cells = []
        for m in methods:
            r = next(r for r in rows if r["value"] == v and r["method"] == m)
            fail = ", ".join(f"{k} {n}" for k, n in sorted(r["failures"].items()))
            cells.append(f"{r['completed']}/{r['runs']}, {_fmt(r['iae'])}"
                         + (f" ({fail}; median at {r['median_failure_time']:.0f} s)"
                            if fail else ""))
        name = v if isinstance(v, str) else ("unbounded" if math.isinf(v) else f"{v:g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figures(rows, methods, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    names = []
    for kind in ("current", "limit", "noise"):
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
        for m in methods:
            rs = [r for r in of_kind(rows, kind) if r["method"] == m]
            if kind != "noise":
                rs = sorted(rs, key=lambda r: r["value"])
            xs = ([r["value"] if not math.isinf(r["value"]) else 1e4 for r in rs]
                  if kind != "noise" else list(range(len(rs))))
            a.plot(xs, [r["completed"] / r["runs"] for r in rs], "o-", label=m)
            b.plot(xs, [np.nan if r["iae"] is None else r["iae"] for r in rs], "o-", label=m)
        if kind == "limit":  # the anti-windup rows, dashed
            for m in methods:
                rs = sorted((r for r in of_kind(rows, "limit_aw") if r["method"] == m),
                            key=lambda r: r["value"])
                xs = [r["value"] if not math.isinf(r["value"]) else 1e4 for r in rs]
                a.plot(xs, [r["completed"] / r["runs"] for r in rs], "x--",
                       label=f"{m}, anti-windup")
                b.plot(xs, [np.nan if r["iae"] is None else r["iae"] for r in rs], "x--",
                       label=f"{m}, anti-windup")
        xl = {"current": "current speed across the path [m/s]",
              "limit": "thrust limit per axis [N, N m] (1e4: unbounded)",
              "noise": "navigation noise"}[kind]
        for ax in (a, b):
            ax.set_xlabel(xl)
            if kind == "limit":
                ax.set_xscale("log")
            if kind == "noise":
                ax.set_xticks(range(len(NOISE)), [n for n, _ in NOISE], fontsize=8)
        a.set_ylabel("fraction of runs completed")
        b.set_ylabel("mean tracking IAE, completed runs")
        a.legend()
        name = f"robustness_{kind}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--out", default="docs")
    args = ap.parse_args()
    import flotilla
    from flotilla.params import METHODS

    t0 = time.perf_counter()
    rows = run(args.seeds, args.duration, METHODS)
    wall = time.perf_counter() - t0
    out = Path(args.out)
    names = figures(rows, METHODS, out / "figures")
    import json

    (out / "robustness.json").write_text(json.dumps(rows, indent=1, default=str) + "\n")
    cmd = "python tools/robustness_study.py " + " ".join(sys.argv[1:])
    text = TEMPLATE.format(
        cmd=cmd.strip(), seeds=args.seeds, duration=args.duration, wall=wall / 60,
        version=flotilla.__version__, machine=platform.processor() or platform.machine(),
        date=time.strftime("%Y-%m-%d"), current=table(rows, "current", METHODS),
        limit=table(rows, "limit", METHODS), limit_aw=table(rows, "limit_aw", METHODS),
        noise=table(rows, "noise", METHODS), lag=table(rows, "lag", METHODS),
        gentle=table(rows, "gentle", METHODS),
        figs="\n".join(f"![{n}](figures/{n})" for n in names))
    (out / "robustness.md.generated").write_text(text)
    print(f"wrote {out / 'robustness.md.generated'} and {len(names)} figures in {wall:.0f} s")
    return 0


TEMPLATE = """<!-- tables generated by: {cmd} ({date}, flotilla {version}, {wall:.1f} min) -->

Runs: the bundled `paper` scenario cut to {duration:g} s (start-up, the passage between O2 and
O3 at 70-150 s and the approach to O1), {seeds} seeded initial draws (`initial.seed` 0..{seeds}-1,
the poses drawn as `flotilla run paper --seeds` draws them) for each method and condition,
metrics only. "completed" counts the runs that ran to the end; the mean IAE is over those.

### Current across the path (toward +y, the fleet moves along +x)

{current}

### Thrust limits (the same number for X and Y in N and for N in N m; no anti-windup)

{limit}

### Thrust limits with the auxiliary anti-windup system (`anti_windup = "auxiliary"`)

{limit_aw}

### Thruster lag (limits 5000 N, N, N m; T = 0: static saturation)

{lag}

### Navigation noise (levels in tools/robustness_study.py and the text)

{noise}

### What it takes to survive the start-up with real thrusters (a gentler planner)

{gentle}

{figs}
"""


if __name__ == "__main__":
    sys.exit(main())
