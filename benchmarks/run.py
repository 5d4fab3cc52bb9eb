"""flotilla benchmark suite: ``python benchmarks/run.py [--quick] [--json FILE]``.

For each case it prints flotilla's time, the baseline's time measured in the same run (the
plain NumPy twin of the closed loop, ``tests/twin.py``), their ratio and the peak memory of
each. Every measurement runs in its own child process (so peak memory is that case's, read
from ``getrusage``), and each flotilla child first makes one tiny call whose time is reported
apart as *first call* (loading the compiled code from Numba's cache, or compiling it when the
cache is cold) before the timed steady-state call.

Cases
  a  the paper scenario, CNL-FC, 10 agents, 500 s (quick: 20 s), dt = 0.01 s
  b  a batch of 64 paper scenarios with seeded initial poses (``flotilla.simulate_batch``),
     100 s each (quick: 2 s); reported as scenario-seconds simulated per wall-second
  c  lattice fleets (``flotilla.fleet_scenario``) of N = 10, 100, 300, 1000 agents, 100 s
     (quick: N = 10, 100, 300 for 0.5 s); the cost exponent is the slope of log(time) over
     log(N) from N = 100 up
  d  ``flotilla paper`` end to end (three methods, 500 s; quick: 2 s) in a fresh process,
     with a cold cache (a new ``NUMBA_CACHE_DIR``) and then warm (the same directory)
  e  memory: the paper scenario streamed into a run folder (``simulate(out=...)``, as
     ``flotilla run`` does) for 2,000 s and for 20,000 s (quick: 200 s and 2,000 s), and the
     long one kept in memory (``simulate()`` then ``Result.save``) as the baseline; the
     ratio is the peak RSS of the long streamed run over the short one's (target <= 1.2)
  f  the ocean and the vehicle: the paper run (500 s; quick: 20 s) with everything of
     docs/model.md's "Beyond the paper" on (a 0.5 m/s current across the path varying as a
     Gauss-Markov process, thrust limits of 5000 N / N m with a 0.1 s lag, rate limits and the
     auxiliary anti-windup system, navigation noise with a Gauss-Markov bias sampled at
     10 Hz), against the same run without them; the ratio is with / without (target <= 1.3)

The baseline integrates the same scenario with the twin's RK4 step (dynamics only: it checks
no failures and saves nothing). Its cost per step is constant, so for long or large cases it
runs for at most ``--twin-budget`` seconds (at least 3 steps) and its time is scaled linearly
to the case's number of steps (and, for b, times 64 scenarios); the output says so. Timings
are wall-clock (``time.perf_counter``) on whatever else the machine is doing: compare numbers
from one run only.

``--markdown FILE`` (``-`` for standard output) writes the table as Markdown for
``docs/performance.md``. No test asserts any of these times.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TAG = "BENCH_RESULT "

#: Targets of the engine issue (full mode only).
TARGETS = {"a": "steady <= 0.8 s", "b": ">= 1200 scenario-s per wall-s on 2 cores",
           "c": "N = 1000 <= 30 s; exponent (N = 100..1000) <= 1.1",
           "d": "cold <= 30 s, warm <= 8 s",
           "e": "peak RSS of the 20,000 s streamed run <= 1.2 x the 2,000 s run's",
           "f": "paper run with current and thrust limits <= 1.3 x without"}

FULL = {"a_duration": 500.0, "b_count": 64, "b_duration": 100.0,
        "c_sizes": [10, 100, 300, 1000], "c_duration": 100.0, "d_duration": None,
        "e_durations": [2000.0, 20000.0]}
QUICK = {"a_duration": 20.0, "b_count": 64, "b_duration": 2.0,
         "c_sizes": [10, 100, 300], "c_duration": 0.5, "d_duration": 2.0,
         "e_durations": [200.0, 2000.0]}


# ---------------------------------------------------------------------------------------------
# Workers (run in child processes)
# ---------------------------------------------------------------------------------------------

def _peak_mib() -> float:
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return kib / 1024.0


def _paper(duration):
    import flotilla

    return flotilla.load_scenario("paper").with_value("simulation.duration", float(duration))


def _fleet(n, duration):
    import flotilla

    return flotilla.fleet_scenario(int(n), duration=float(duration))


def worker_flotilla_single(scenario_of, args) -> dict:
    import flotilla

    sc = scenario_of(args)
    tiny = sc.with_value("simulation.duration", sc["simulation"]["dt"])
    t0 = time.perf_counter()
    flotilla.simulate(tiny)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = flotilla.simulate(sc)
    wall = time.perf_counter() - t0
    return {"first_call_s": first, "time_s": wall, "steps": r.metrics["steps"],
            "status": r.status, "n_agents": sc.n_agents,
            "simulated_s": r.metrics["simulated_time"]}


def worker_flotilla_batch(args) -> dict:
    import flotilla

    base = _paper(args["duration"])
    seeds = list(range(args["count"]))
    t0 = time.perf_counter()
    flotilla.simulate_batch(base.with_value("simulation.duration", 0.01), seeds[:2])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    br = flotilla.simulate_batch(base, seeds)
    wall = time.perf_counter() - t0
    simulated = sum(m["simulated_time"] for m in br.metrics)
    return {"first_call_s": first, "time_s": wall, "threads": br.info["threads"],
            "failed": br.n_failed, "scenario_seconds": simulated,
            "steps": sum(m["steps"] for m in br.metrics), "status": f"{br.n_failed} failed"}


def worker_twin(scenario_of, args) -> dict:
    """Per-step cost of the NumPy twin on the case's scenario, scaled to the case."""
    sys.path.insert(0, str(ROOT / "tests"))
    import twin  # noqa: E402
    from flotilla.engine.layout import unpack
    from flotilla.engine.loop import initial_state

    sc = scenario_of(args)
    p, _ = sc.params()
    ini = sc.initial()
    x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"], ini["vsp_velocity"])
    s = unpack(x0, p.offsets.shape[0], p.rbf_centres.shape[0])
    state = {k: getattr(s, k).copy() for k in twin.STATE_KEYS}
    state["weights"] = state["weights"].transpose(0, 2, 1).copy()  # engine W^T -> twin W
    dt = sc["simulation"]["dt"]
    n_case = int(round(sc["simulation"]["duration"] / dt))
    budget = float(args["budget"])
    twin.rk4_step(0.0, state, dt, p)  # first call outside the timing (imports, caches)
    k = 0
    t0 = time.perf_counter()
    while k < n_case and (k < 3 or time.perf_counter() - t0 < budget):
        state = twin.rk4_step(k * dt, state, dt, p)
        k += 1
    measured = time.perf_counter() - t0
    per_step = measured / k
    scale = args.get("scenarios", 1)
    return {"time_s": per_step * n_case * scale, "measured_steps": k, "measured_s": measured,
            "case_steps": n_case, "scenarios": scale, "scaled": k < n_case or scale > 1}


def worker_paper_cli(args) -> dict:
    from flotilla.cli import main

    with tempfile.TemporaryDirectory() as out:
        argv = ["paper", "--out", out, "--quiet"]
        if args.get("duration") is not None:
            argv += ["--duration", str(args["duration"])]
        t0 = time.perf_counter()
        rc = main(argv)
        wall = time.perf_counter() - t0
    return {"in_process_s": wall, "rc": rc}


def worker_memory(args) -> dict:
    """One paper run of args["duration"] s, streamed into a folder or kept in memory."""
    import flotilla

    sc = _paper(args["duration"])
    flotilla.simulate(sc.with_value("simulation.duration", 0.01))  # load the compiled code
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        if args["streamed"]:
            r = flotilla.simulate(sc, out=out)
        else:
            r = flotilla.simulate(sc)
            r.save(out)
        wall = time.perf_counter() - t0
        size = os.path.getsize(Path(out) / "result.nc")
    return {"time_s": wall, "status": r.status, "result_mib": size / 2**20,
            "samples": r.metrics["saved_samples"]}


#: Case f: every key of the ocean, actuator and sensor sections on (the run completes).
OCEAN = {"current.speed": 0.5, "current.direction": math.pi / 2, "current.speed_std": 0.1,
         "current.direction_std": 0.2, "current.time_constant": 300.0,
         "actuator.max_force": [5000.0, 5000.0, 5000.0], "actuator.time_constant": 0.1,
         "actuator.max_rate": [5e4, 5e4, 5e4], "actuator.anti_windup": "auxiliary",
         "sensors.pose_std": [0.1, 0.1, 0.005], "sensors.velocity_std": [0.005, 0.005, 0.001],
         "sensors.rate": 10.0, "sensors.bias_std": [0.1, 0.1, 0.002, 0.002, 0.002, 0.0],
         "sensors.bias_time_constant": 300.0}
# (noise a fifth of docs/robustness.md's "typical" levels: at those every paper run leaves the
# funnel of floor 1 m within a minute, and a timing of a failed run says nothing)


def _ocean(duration):
    s = _paper(duration)
    for key, value in OCEAN.items():
        s = s.with_value(key, value)
    return s


def run_worker(name: str, args: dict) -> dict:
    start = time.perf_counter()
    if name == "a_flotilla":
        out = worker_flotilla_single(lambda a: _paper(a["duration"]), args)
    elif name == "a_twin":
        out = worker_twin(lambda a: _paper(a["duration"]), args)
    elif name == "b_flotilla":
        out = worker_flotilla_batch(args)
    elif name == "c_flotilla":
        out = worker_flotilla_single(lambda a: _fleet(a["n"], a["duration"]), args)
    elif name == "c_twin":
        out = worker_twin(lambda a: _fleet(a["n"], a["duration"]), args)
    elif name == "d_paper":
        out = worker_paper_cli(args)
    elif name == "e_memory":
        out = worker_memory(args)
    elif name == "f_ocean":
        out = worker_flotilla_single(lambda a: _ocean(a["duration"]), args)
    else:
        raise SystemExit(f"unknown worker {name!r}")
    out["peak_mib"] = _peak_mib()
    out["process_s"] = time.perf_counter() - start
    return out


# ---------------------------------------------------------------------------------------------
# The parent: run children, assemble the table
# ---------------------------------------------------------------------------------------------

def _child_env(extra: dict | None = None) -> dict:
    env = dict(os.environ)
    src = str(ROOT / "src")
    if (ROOT / "src" / "flotilla").is_dir():  # a source checkout: measure this tree
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra or {})
    return env


def child(name: str, args: dict, env_extra: dict | None = None, timeout: float = 3600.0) -> dict:
    """Run one worker in a fresh interpreter; return its result and its wall time."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", name, json.dumps(args)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_child_env(env_extra),
                          timeout=timeout)
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(TAG)]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"benchmark worker {name} failed (rc {proc.returncode}): "
                           + " | ".join(tail))
    out = json.loads(lines[-1][len(TAG):])
    out["child_wall_s"] = wall
    return out


def cost_exponent(sizes, times) -> float | None:
    """Least-squares slope of log(time) against log(N) over the sizes >= 100."""
    pts = [(math.log(n), math.log(t)) for n, t in zip(sizes, times) if n >= 100 and t > 0]
    if len(pts) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


def _row(case, what, fl, tw, note="", extra=""):
    ratio = tw["time_s"] / fl["time_s"] if tw and fl.get("time_s") else None
    return {"case": case, "what": what, "flotilla_s": fl.get("time_s"),
            "first_call_s": fl.get("first_call_s"), "baseline_s": tw["time_s"] if tw else None,
            "ratio": ratio, "flotilla_peak_mib": fl.get("peak_mib"),
            "baseline_peak_mib": tw["peak_mib"] if tw else None,
            "status": fl.get("status", ""), "note": note, "extra": extra}


def _twin_note(tw) -> str:
    if not tw or not tw["scaled"]:
        return ""
    s = f"baseline: {tw['measured_steps']} steps measured, scaled to {tw['case_steps']}"
    if tw["scenarios"] > 1:
        s += f" x {tw['scenarios']} scenarios"
    return s


def run_cases(cases: str, cfg: dict, budget: float, log) -> dict:
    rows, summary = [], {}
    if "a" in cases:
        a = {"duration": cfg["a_duration"], "budget": budget}
        fl = child("a_flotilla", a)
        tw = child("a_twin", a)
        rows.append(_row("a", f"paper CNL-FC, 10 agents, {cfg['a_duration']:g} s", fl, tw,
                         _twin_note(tw)))
        log(rows[-1])
    if "b" in cases:
        b = {"duration": cfg["b_duration"], "count": cfg["b_count"], "budget": budget}
        fl = child("b_flotilla", b)
        tw = child("a_twin", {"duration": cfg["b_duration"], "budget": budget,
                              "scenarios": cfg["b_count"]})
        rate = fl["scenario_seconds"] / fl["time_s"]
        summary["b_scenario_seconds_per_second"] = rate
        summary["b_threads"] = fl["threads"]
        rows.append(_row("b", f"batch of {cfg['b_count']} seeds x {cfg['b_duration']:g} s", fl,
                         tw, _twin_note(tw),
                         f"{rate:.1f} scenario-s/s on {fl['threads']} threads"))
        log(rows[-1])
    if "c" in cases:
        sizes, times = [], []
        for n in cfg["c_sizes"]:
            c = {"n": n, "duration": cfg["c_duration"], "budget": budget}
            fl = child("c_flotilla", c)
            tw = child("c_twin", c)
            sizes.append(n)
            times.append(fl["time_s"])
            per_step = fl["time_s"] / max(fl["steps"], 1)
            rows.append(_row("c", f"fleet N = {n}, {cfg['c_duration']:g} s", fl, tw,
                             _twin_note(tw), f"{per_step * 1e3:.3g} ms/step"))
            log(rows[-1])
        summary["c_sizes"] = sizes
        summary["c_times_s"] = times
        summary["c_cost_exponent"] = cost_exponent(sizes, times)
    if "d" in cases:
        d = {"duration": cfg["d_duration"]}
        with tempfile.TemporaryDirectory(prefix="flotilla-bench-cache-") as cache:
            env = {"NUMBA_CACHE_DIR": cache}
            cold = child("d_paper", d, env)
            warm = child("d_paper", d, env)
        span = "500 s" if cfg["d_duration"] is None else f"{cfg['d_duration']:g} s"
        for label, r in (("cold", cold), ("warm", warm)):
            r["time_s"] = r["child_wall_s"]
            r["status"] = f"exit {r['rc']}"
            rows.append(_row("d", f"flotilla paper ({span}), {label} cache", r, None,
                             "whole process: interpreter start, imports, compile or cache "
                             "load, three runs, writing results"))
            log(rows[-1])
        summary["d_cold_s"] = cold["child_wall_s"]
        summary["d_warm_s"] = warm["child_wall_s"]
    if "e" in cases:
        short, long_ = cfg["e_durations"]
        runs = {}
        for label, duration, streamed in (("short", short, True), ("long", long_, True),
                                          ("memory", long_, False)):
            runs[label] = child("e_memory", {"duration": duration, "streamed": streamed})
        ratio = runs["long"]["peak_mib"] / runs["short"]["peak_mib"]
        summary["e_peak_ratio"] = ratio
        for label, duration in (("short", short), ("long", long_), ("memory", long_)):
            r = runs[label]
            how = "in memory, then saved" if label == "memory" else "streamed"
            rows.append({"case": "e", "what": f"paper {duration:g} s, {how}",
                         "flotilla_s": r["time_s"], "first_call_s": None, "baseline_s": None,
                         "ratio": ratio if label == "long" else None,
                         "flotilla_peak_mib": r["peak_mib"], "baseline_peak_mib": None,
                         "status": r["status"], "note": "ratio: peak RSS of the long "
                         "streamed run over the short one's",
                         "extra": f"result.nc {r['result_mib']:.0f} MiB"})
            log(rows[-1])
    if "f" in cases:
        f = {"duration": cfg["a_duration"], "budget": budget}
        still = child("a_flotilla", f)
        ocean = child("f_ocean", f)
        ratio = ocean["time_s"] / still["time_s"]
        summary["f_ratio"] = ratio
        for label, r in (("still water, unbounded thrust", still),
                         ("current, thrusters, noise on", ocean)):
            rows.append({"case": "f", "what": f"paper {cfg['a_duration']:g} s, {label}",
                         "flotilla_s": r["time_s"], "first_call_s": r["first_call_s"],
                         "baseline_s": None, "ratio": ratio if r is ocean else None,
                         "flotilla_peak_mib": r["peak_mib"], "baseline_peak_mib": None,
                         "status": r["status"], "note": "ratio: with / without",
                         "extra": ""})
            log(rows[-1])
    return {"rows": rows, "summary": summary}


def machine() -> dict:
    import numba
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "numba": numba.__version__,
            "numba_threads": numba.config.NUMBA_NUM_THREADS, "platform": platform.platform()}


def _fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


COLUMNS = (("case", "case"), ("what", "what"), ("flotilla_s", "flotilla [s]"),
           ("first_call_s", "first call [s]"), ("baseline_s", "NumPy twin [s]"),
           ("ratio", "ratio"), ("flotilla_peak_mib", "flotilla peak [MiB]"),
           ("baseline_peak_mib", "twin peak [MiB]"), ("status", "status"), ("extra", "extra"))


def text_table(rows) -> str:
    cells = [[_fmt(r[k]) for k, _ in COLUMNS] for r in rows]
    heads = [h for _, h in COLUMNS]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h)
              for i, h in enumerate(heads)]
    line = lambda cs: "  ".join(c.ljust(w) for c, w in zip(cs, widths)).rstrip()
    return "\n".join([line(heads), line(["-" * w for w in widths])] + [line(c) for c in cells])


def markdown_table(rows) -> str:
    heads = [h for _, h in COLUMNS]
    out = ["| " + " | ".join(heads) + " |", "|" + " --- |" * len(heads)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r[k]).replace("|", "/") for k, _ in COLUMNS) + " |")
    return "\n".join(out)


def notes(report) -> list[str]:
    out = []
    for r in report["rows"]:
        note = f"{r['case']} ({r['what'].split(',')[0]}): {r['note']}" if r["note"] else ""
        if note and note not in out:
            out.append(note)
    s = report["summary"]
    if s.get("c_cost_exponent") is not None:
        out.append(f"fleet cost exponent (log time over log N, N >= 100): "
                   f"{s['c_cost_exponent']:.2f}")
    if not report["quick"]:
        out += [f"target {k}: {v}" for k, v in TARGETS.items()]
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="benchmarks/run.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short horizons (a few minutes)")
    ap.add_argument("--json", metavar="FILE", help="also save the results as JSON")
    ap.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown "
                    "('-' for standard output)")
    ap.add_argument("--cases", default="abcdef", help="which cases to run (default abcdef)")
    ap.add_argument("--twin-budget", type=float, default=None, metavar="S",
                    help="seconds the NumPy twin runs per case before scaling (default 20, "
                         "quick 3)")
    ap.add_argument("--batch-duration", type=float, default=None, metavar="T",
                    help="override the horizon of case b (s)")
    ap.add_argument("--fleet-duration", type=float, default=None, metavar="T",
                    help="override the horizon of case c (s)")
    ap.add_argument("--paper-duration", type=float, default=None, metavar="T",
                    help="override the horizon of case d (s)")
    ap.add_argument("--worker", nargs=2, metavar=("NAME", "ARGS"), help=argparse.SUPPRESS)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.worker:
        out = run_worker(args.worker[0], json.loads(args.worker[1]))
        print(TAG + json.dumps(out))
        return 0
    bad = set(args.cases) - set("abcdef")
    if bad:
        print(f"benchmarks/run.py: --cases = {args.cases!r}: letters among a, b, c, d, e, f",
              file=sys.stderr)
        return 2
    cfg = dict(QUICK if args.quick else FULL)
    for key, value in (("b_duration", args.batch_duration), ("c_duration", args.fleet_duration),
                       ("d_duration", args.paper_duration)):
        if value is not None:
            cfg[key] = value
    budget = args.twin_budget if args.twin_budget is not None else (3.0 if args.quick else 20.0)
    command = "python benchmarks/run.py " + " ".join(argv if argv is not None else sys.argv[1:])
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    print(f"flotilla benchmarks ({'quick' if args.quick else 'full'}), {started}", flush=True)
    log = lambda r: print(f"  {r['case']}: {r['what']}: flotilla {_fmt(r['flotilla_s'])} s, "
                          f"twin {_fmt(r['baseline_s'])} s, ratio {_fmt(r['ratio'])}",
                          flush=True)
    report = run_cases(args.cases, cfg, budget, log)
    report.update(quick=args.quick, command=command.strip(), started=started, machine=machine(),
                  config=cfg, twin_budget_s=budget)
    print()
    print(text_table(report["rows"]))
    for n in notes(report):
        print("- " + n)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    if args.markdown:
        md = markdown_table(report["rows"]) + "\n\n" + "\n".join("- " + n for n in notes(report))
        if args.markdown == "-":
            print(md)
        else:
            Path(args.markdown).write_text(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
