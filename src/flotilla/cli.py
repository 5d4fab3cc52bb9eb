"""Command-line interface: a thin shell over the library.

Exit codes (``docs/cli.md``): 0 success; 2 invalid input (bad scenario, bad arguments);
3 the run failed (a recorded failure event: left_funnel, entered_obstacle, vsp_stalled,
diverged); 4 the results could not be written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import ArgumentError, ScenarioError
from .params import METHODS

EXIT_OK, EXIT_INPUT, EXIT_FAILED, EXIT_OUTPUT = 0, 2, 3, 4


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and the documented exit code
        self.print_usage(sys.stderr)
        print(f"flotilla: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def _progress(quiet: bool, total: float, label: str):
    """(callback, close) for a tqdm bar over simulated seconds, shown after 2 s of wall time."""
    if quiet:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=round(total, 6), unit="s", desc=label, delay=2.0, file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                          "[{elapsed}<{remaining}]")

    def update(t, _total):
        bar.update(round(t, 6) - bar.n)

    return update, bar.close


def _load(name: str, duration: float | None = None):
    from .scenario import load_scenario

    scenario = load_scenario(name)
    if duration is not None:
        scenario = scenario.with_value("simulation.duration", duration)
    return scenario


def _run_one(scenario, method, out: Path, quiet: bool):
    from .results import simulate

    label = f"{scenario.name} {method or scenario.method}"
    update, close = _progress(quiet, scenario["simulation"]["duration"], label)
    try:
        result = simulate(scenario, method=method, progress=update)
    finally:
        close()
    result.save(out)
    for w in result.metrics["warnings"]:
        print(f"warning: {label}: {w}", file=sys.stderr)
    return result


def cmd_check(args) -> int:
    scenario = _load(args.scenario)
    print(f"{scenario.source}: ok ({scenario.n_agents} agents, {len(scenario.obstacles)} "
          f"obstacles, {scenario['simulation']['duration']:g} s at dt = "
          f"{scenario['simulation']['dt']:g} s, method {scenario.method})")
    return EXIT_OK


def cmd_run(args) -> int:
    scenario = _load(args.scenario, args.duration)
    method = args.method or scenario.method
    if args.save_interval is not None:
        scenario = scenario.with_value("simulation.save_interval", args.save_interval)
    if args.seeds is not None:
        return _run_seeds(args, scenario, method)
    if args.metrics_only:
        raise ArgumentError("--metrics-only", True, "only with --seeds (a batch)")
    out = Path(args.out) if args.out else Path("results") / f"{scenario.name}-{method}"
    result = _run_one(scenario, method, out, args.quiet)
    if result.failure is not None:
        print(f"flotilla: run failed: {result.failure.kind}: {result.failure.message} "
              f"(results up to then in {out})", file=sys.stderr)
        return EXIT_FAILED
    if not args.quiet:
        print(f"{method}: completed in {result.metrics['wall_time_s']:.1f} s; results in {out}")
    return EXIT_OK


def _run_seeds(args, scenario, method) -> int:
    """``flotilla run --seeds``: one batch of seeded initial poses into one result folder."""
    from .batch import parse_seeds, simulate_batch

    seeds = parse_seeds(args.seeds)
    out = (Path(args.out) if args.out else
           Path("results") / f"{scenario.name}-{method}-seeds-{args.seeds.replace(':', '-')}")
    label = f"{scenario.name} {method} x{len(seeds)}"
    update, close = _progress(args.quiet, scenario["simulation"]["duration"], label)
    try:
        batch = simulate_batch(scenario, seeds, method=method, record=not args.metrics_only,
                               threads=args.threads, progress=update)
    finally:
        close()
    batch.save(out)
    warned = sum(bool(m["warnings"]) for m in batch.metrics)
    if warned:
        print(f"warning: {label}: {warned} of {len(seeds)} runs have warnings (see "
              f"{out / 'metrics.json'})", file=sys.stderr)
    kinds = batch.to_json()["failure_kinds"]
    if batch.n_failed:
        print(f"flotilla: {batch.n_failed} of {len(seeds)} runs failed ("
              + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())) + f"); results in {out}",
              file=sys.stderr)
        return EXIT_FAILED
    if not args.quiet:
        print(f"{method}: {len(seeds)} runs completed in {batch.info['wall_time_s']:.1f} s on "
              f"{batch.info['threads']} threads; results in {out}")
    return EXIT_OK


def _apply_threads(args) -> None:
    if getattr(args, "threads", None) is not None:
        from .batch import set_threads

        set_threads(args.threads)


def cmd_fleet(args) -> int:
    from .fleet import fleet_scenario

    scenario = fleet_scenario(args.n, args.spacing, seed=args.seed, duration=args.duration,
                              obstacles=not args.no_obstacles)
    out = Path(args.out)
    if out.parent != Path(""):
        out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(scenario.text)
    if not args.quiet:
        print(f"{out}: {scenario.n_agents} agents on a {args.spacing:g} m lattice, "
              f"{len(scenario.obstacles)} obstacles, {args.duration:g} s")
    return EXIT_OK


def metrics_table(results: dict) -> str:
    """Plain-text table of the main metrics, one row per method."""
    cols = ("method", "status", "min d(O_k) [m]", "min d(i,j) [m]", "IAE e1", "ITAE e1",
            "IAE e_f", "ITAE e_f", "wall [s]")
    rows = []
    for method, m in results.items():
        dmin = "/".join(f"{d:.2f}" if d is not None else "-"
                        for d in m["min_distance_to_obstacle_centre"])
        pair = m["min_inter_agent_distance"]
        rows.append((method, m["status"] if m["failure"] is None
                     else f"failed: {m['failure']['kind']} @ {m['failure']['time']:.1f} s",
                     dmin, f"{pair:.2f}" if pair is not None else "-",
                     f"{m['tracking_iae_mean']:.4g}", f"{m['tracking_itae_mean']:.4g}",
                     f"{m['learning_iae_mean']:.4g}", f"{m['learning_itae_mean']:.4g}",
                     f"{m['wall_time_s']:.1f}"))
    widths = [max(len(c), *(len(r[k]) for r in rows)) for k, c in enumerate(cols)]
    line = lambda r: "  ".join(str(x).ljust(w) for x, w in zip(r, widths)).rstrip()
    return "\n".join([line(cols), line(["-" * w for w in widths])] + [line(r) for r in rows])


def cmd_paper(args) -> int:
    scenario = _load("paper" if args.scenario is None else args.scenario, args.duration)
    out = Path(args.out)
    results = {}
    failed = False
    for method in METHODS:
        result = _run_one(scenario, method, out / method, args.quiet)
        results[method] = result.metrics
        failed |= result.failure is not None
    print(f"{scenario.name} scenario, {scenario['simulation']['duration']:g} s, "
          f"saddle remedy {scenario['planner']['saddle_remedy']!r}; means over "
          f"{scenario.n_agents} agents; results in {out}/<method>/")
    print(metrics_table(results))
    return EXIT_FAILED if failed and args.strict else EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="flotilla", description="Finite-time formation control with obstacle "
                     "avoidance for fleets of AUVs: run scenarios, reproduce the paper.")
    parser.add_argument("--version", action="version", version=f"flotilla {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("run", help="run one scenario", description="Run one scenario and write "
                       "metrics.json and result.nc into the output folder.")
    p.add_argument("scenario", help="scenario TOML file or bundled name (e.g. paper)")
    p.add_argument("--method", choices=METHODS, help="override simulation.method")
    p.add_argument("--out", help="output folder (default results/NAME-METHOD)")
    p.add_argument("--duration", type=float, help="override simulation.duration (s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--seeds", metavar="A:B",
                   help="run a batch, one run per seed of random initial poses (A:B = A..B-1, "
                        "A:B:S, or a list 1,5,9) into one result with a scenario dimension")
    p.add_argument("--threads", type=int, metavar="N",
                   help="threads for a batch (default NUMBA_NUM_THREADS, else the CPU cores)")
    p.add_argument("--save-interval", type=float, metavar="S",
                   help="override simulation.save_interval (s)")
    p.add_argument("--metrics-only", action="store_true",
                   help="with --seeds: keep only the metrics and initial poses, no time series")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("paper", help="reproduce the paper: CNL-FC, CNL and NNL",
                       description="Run the bundled paper scenario for the three methods into "
                       "OUT/CNL-FC, OUT/CNL and OUT/NNL and print the main metrics.")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--scenario", help="another scenario instead of the bundled paper one")
    p.add_argument("--duration", type=float, help="override simulation.duration (s)")
    p.add_argument("--strict", action="store_true",
                   help="exit with code 3 if any method's run failed")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser("fleet", help="write a scenario of a large lattice fleet",
                       description="Write a scenario TOML of N agents on a square lattice with "
                       "the paper's obstacles scaled to the fleet (flotilla.fleet).")
    p.add_argument("n", type=int, help="number of agents (1..100000)")
    p.add_argument("--spacing", type=float, default=20.0,
                   help="lattice spacing in m, > 2 R_s = 10 m (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial jitter (default 0)")
    p.add_argument("--duration", type=float, default=100.0,
                   help="simulation.duration in s (default 100)")
    p.add_argument("--no-obstacles", action="store_true", help="no obstacles")
    p.add_argument("--out", required=True, help="the TOML file to write")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=cmd_fleet)

    p = sub.add_parser("check", help="validate a scenario without running it",
                       description="Validate a scenario file; exit 0 if valid, 2 if not.")
    p.add_argument("scenario", help="scenario TOML file or bundled name")
    p.set_defaults(func=cmd_check)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "duration", None) is not None and not args.duration > 0:
        print(f"flotilla: error: --duration = {args.duration}: must be > 0", file=sys.stderr)
        return EXIT_INPUT
    try:
        _apply_threads(args)
        return args.func(args)
    except ArgumentError as exc:
        print(f"flotilla: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except ScenarioError as exc:
        print(f"flotilla: invalid scenario: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        print(f"flotilla: cannot write results: {exc}", file=sys.stderr)
        return EXIT_OUTPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
