"""Command-line interface: a thin shell over the library.

Exit codes (``docs/cli.md``): 0 success; 2 invalid input (bad scenario, bad arguments, an
output folder that already holds results without ``--force``); 3 the run failed (a recorded
failure event: left_funnel, entered_obstacle, vsp_stalled, diverged); 4 the results could not
be written; 128 + N stopped by signal N (130 SIGINT, 143 SIGTERM) with the partial results saved.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .errors import ArgumentError, CheckpointError, ResultError, ScenarioError
from .interrupts import StopRequest
from .params import METHODS

EXIT_OK, EXIT_INPUT, EXIT_FAILED, EXIT_OUTPUT = 0, 2, 3, 4
#: The files a run writes; a folder holding any of them is not overwritten without --force
#: (parts/ and checkpoint.npz: a run that is still going, was killed or was interrupted).
RESULT_FILES = ("metrics.json", "result.nc", "parts", "checkpoint.npz")


class OutputExists(Exception):
    """The output folder already holds results (exit code 2 unless --force)."""


def _claim(folders: list[Path], force: bool) -> None:
    """Refuse output folders that hold results (or are files); with ``force`` delete the old
    result files instead, so that an interrupted run never leaves them beside new ones."""
    for d in folders:
        if d.exists() and not d.is_dir():
            raise OutputExists(f"--out {d}: exists and is not a folder")
        found = [name for name in RESULT_FILES if (d / name).exists()]
        if found and not force:
            unfinished = "parts" in found or "checkpoint.npz" in found
            raise OutputExists(f"--out {d}: already holds results ({', '.join(found)}); pass "
                               "--force to overwrite them, or choose another folder"
                               + (f" (flotilla run --resume {d} continues its unfinished run)"
                                  if unfinished else ""))
        for name in found:
            if (d / name).is_dir():
                import shutil

                shutil.rmtree(d / name)
            else:
                (d / name).unlink()


#: float64 numbers a saved sample holds per agent (the Record: 11 three-component variables,
#: the VSP position and velocity, the weight norm and the four running integrals).
SAMPLE_FLOATS_PER_AGENT = 42
#: Bytes of a result.nc beyond its samples (header, attributes, the HDF5 chunk index),
#: measured at 84-139 KiB for 2-2,000 s paper runs.
RESULT_OVERHEAD_BYTES = 100 * 1024
#: Results larger than this are announced before the run.
LARGE_RESULT_BYTES = 200 * 2**20


def result_bytes(scenario, runs: int = 1) -> int:
    """The size of the result.nc files of ``runs`` runs of ``scenario`` (uncompressed). A
    single run streams its samples to part files and then into result.nc, so it needs about
    twice this on disk for a moment at the end and little memory; a batch holds its samples
    in memory."""
    sim = scenario["simulation"]
    samples = int(round(sim["duration"] / sim["dt"])) // max(
        1, int(round(sim["save_interval"] / sim["dt"]))) + 1
    return runs * (samples * 8 * (SAMPLE_FLOATS_PER_AGENT * scenario.n_agents + 2)
                   + RESULT_OVERHEAD_BYTES)


def _check_room(out: Path, scenario, runs: int, quiet: bool, streamed: bool = True) -> None:
    """Refuse a run whose results would not fit on the disk of ``out`` (with the numbers), and
    announce a large one. A streamed run needs twice its result for a moment at the end
    (the part files and result.nc)."""
    import shutil

    need = result_bytes(scenario, runs) * (2 if streamed else 1)
    where = out
    while not where.exists() and where != where.parent:
        where = where.parent
    free = shutil.disk_usage(where).free
    mib = lambda b: f"{b / 2**20:,.0f} MiB"  # noqa: E731
    if need > free:
        raise OutputExists(f"--out {out}: the results need about {mib(need)} (the part files "
                           f"and result.nc at the end) and the disk has "
                           f"{mib(free)} free; choose another folder, a larger "
                           "--save-interval or a shorter --duration")
    if need > LARGE_RESULT_BYTES and not quiet:
        print(f"flotilla: the results will be about {mib(need)} ({mib(free)} free); "
              "--save-interval thins them", file=sys.stderr)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and the documented exit code
        self.print_usage(sys.stderr)
        print(f"flotilla: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def _progress(quiet: bool, total: float, label: str):
    """(callback, close) for a tqdm bar over simulated seconds, shown after 2 s of wall time."""
    if quiet:
        return None, lambda: None
    from .progress import bar

    return bar(total, label)


def _compiled(batch: bool = False) -> bool:
    """Whether the engine's compiled code is loaded in this process or in Numba's on-disk cache
    (an index written for the current sources may still be refreshed, which Numba decides)."""
    try:
        from .engine.loop import run_chunk

        functions = [run_chunk]
        if batch:
            from .batch import run_batch_chunk

            functions.append(run_batch_chunk)
        return all(f.signatures or os.path.exists(f._cache._cache_file._index_path)
                   for f in functions)
    except Exception:  # a Numba without these internals: say nothing rather than guess
        return True


class _CompileNotice:
    """Says so on stderr when the engine has to be compiled (no compiled code in this process
    or in the on-disk cache: a first run after installing) and the first chunk of the run has
    not finished after ``delay`` seconds. ``first()`` marks the first chunk as done."""

    def __init__(self, quiet: bool, delay: float = 1.5, batch: bool = False):
        import threading

        self._timer = (None if quiet or _compiled(batch) else
                       threading.Timer(delay, self._say))
        if self._timer is not None:
            self._timer.daemon = True
            self._timer.start()

    @staticmethod
    def _say():
        print("flotilla: compiling the simulator (first run only, about a minute)...",
              file=sys.stderr, flush=True)

    def first(self):
        timer, self._timer = self._timer, None  # runs in threads may call it at once
        if timer is not None:
            timer.cancel()


def _noticing(notice: _CompileNotice, update):
    """``update`` (a progress callback or None) that first cancels ``notice``."""
    def call(t, total):
        notice.first()
        if update is not None:
            update(t, total)
    return call


def _load(name: str, duration: float | None = None):
    from .scenario import load_scenario

    scenario = load_scenario(name)
    if duration is not None:
        scenario = scenario.with_value("simulation.duration", duration)
    return scenario


def _run_one(scenario, method, out: Path, quiet: bool, stop=None, resume: bool = False):
    """Run (or, with ``resume``, go on with) one scenario streamed into the folder ``out``."""
    from .results import resume as resume_run

    label = f"{scenario.name} {method or scenario.method}"
    update, close = _progress(quiet, scenario["simulation"]["duration"], label)
    notice = _CompileNotice(quiet)
    try:
        if resume:
            result = resume_run(out, progress=_noticing(notice, update), stop=stop,
                                scenario=scenario)
        else:
            result = _simulate_one(scenario, method, out, stop, _noticing(notice, update))
    finally:
        notice.first()
        close()
    _print_warnings(label, result)
    return result


def _simulate_one(scenario, method, out: Path, stop, progress):
    from .results import simulate

    return simulate(scenario, method=method, progress=progress, stop=stop, out=out)


def _print_warnings(label: str, result) -> None:
    for w in result.metrics["warnings"]:
        print(f"warning: {label}: {w}", file=sys.stderr)


def cmd_check(args) -> int:
    scenario = _load(args.scenario)
    print(f"{scenario.source}: ok ({scenario.n_agents} agents, {len(scenario.obstacles)} "
          f"obstacles, {scenario['simulation']['duration']:g} s at dt = "
          f"{scenario['simulation']['dt']:g} s, method {scenario.method})")
    return EXIT_OK


def cmd_run(args) -> int:
    if args.resume is not None:
        return _resume(args)
    if args.scenario is None:
        raise ArgumentError("scenario", None, "a scenario file or bundled name (e.g. paper), "
                            "or --resume DIR")
    scenario = _load(args.scenario, args.duration)
    method = args.method or scenario.method
    if args.save_interval is not None:
        scenario = scenario.with_value("simulation.save_interval", args.save_interval)
    if args.checkpoint_every is not None:
        if not args.checkpoint_every >= 0:
            raise ArgumentError("--checkpoint-every", args.checkpoint_every,
                                "seconds of simulated time >= 0 (0: no checkpoints)")
        scenario = scenario.with_value("simulation.checkpoint_interval", args.checkpoint_every)
    if args.seeds is not None:
        return _run_seeds(args, scenario, method)
    if args.metrics_only:
        raise ArgumentError("--metrics-only", True, "only with --seeds (a batch)")
    out = Path(args.out) if args.out else Path("results") / f"{scenario.name}-{method}"
    _claim([out], args.force)
    _check_room(out, scenario, 1, args.quiet)
    with StopRequest() as stop:
        result = _run_one(scenario, method, out, args.quiet, stop)
    return _report_run(args, result, stop, out, method)


#: Options of ``flotilla run`` that a resume does not take (the run goes on as it started).
_NOT_WITH_RESUME = ("method", "out", "duration", "force", "seeds", "save_interval",
                    "metrics_only", "checkpoint_every")


def _resume(args) -> int:
    """``flotilla run --resume DIR``: continue a killed or interrupted run (or batch)."""
    from .stream import read_header

    for name in _NOT_WITH_RESUME:
        value = getattr(args, name)
        if value not in (None, False):
            raise ArgumentError(f"--{name.replace('_', '-')}", value,
                                "not with --resume: the run goes on with the scenario and "
                                "options it was started with")
    out = Path(args.resume)
    head = read_header(out)
    if head.get("format") == "flotilla-batch" or "seeds" in head.get("resume", head):
        if args.scenario is not None:
            raise ArgumentError("SCENARIO", args.scenario, "not with --resume of a --seeds "
                                "batch: it goes on with the scenarios it was started with")
        return _run_seeds(args, None, None, resume=out)
    from . import __version__
    from .stream import RunFolder

    started = RunFolder.reopen(out, __version__).scenario()  # refuses what cannot resume
    if args.scenario is not None:  # compared with the run's own in resume()
        started = _load(args.scenario)
    _check_room(out, started, 1, args.quiet)
    with StopRequest() as stop:
        result = _run_one(started, None, out, args.quiet, stop, resume=True)
    return _report_run(args, result, stop, out, result.metrics["method"])


def _report_run(args, result, stop, out: Path, method: str) -> int:
    if stop.signum is not None and result.status == "interrupted":
        print(f"flotilla: interrupted by {stop.name} at t = {result.metrics['simulated_time']:g}"
              f" s; results up to then in {out} (status {result.status!r}; flotilla run "
              f"--resume {out} continues it)", file=sys.stderr)
        return stop.exit_code
    if result.failure is not None:
        print(f"flotilla: run failed: {result.failure.kind}: {result.failure.message} "
              f"(results up to then in {out})", file=sys.stderr)
        return EXIT_FAILED
    if not args.quiet:
        print(f"{method}: completed in {result.metrics['wall_time_s']:.1f} s; results in {out}")
        print(headline(result.metrics))
    return EXIT_OK


def headline(m: dict) -> str:
    """The headline numbers of one run (as the table of ``flotilla paper``), with the closest
    AUV pair and when."""
    text = metrics_table({m["method"]: m})
    if m["min_inter_agent_pair"] is not None:
        i, j = m["min_inter_agent_pair"]
        text += (f"\nclosest AUV pair: agents {i} and {j}, {m['min_inter_agent_distance']:.3f} m "
                 f"at t = {m['min_inter_agent_time']:.2f} s (every step monitored)")
    return text


def _run_seeds(args, scenario, method, resume: Path | None = None) -> int:
    """``flotilla run --seeds``: one batch of seeded initial poses into one result folder
    (streamed there, with checkpoints); with ``resume``, go on with the batch of that folder."""
    from .batch import parse_seeds, resume_batch, simulate_batch

    if resume is not None:
        from .stream import read_header

        head = read_header(resume)
        head = head.get("resume", head)
        seeds, out, duration, method = head["seeds"], resume, head["duration"], head["method"]
        label = f"{head['scenario_names'][0]} {head['method']} x{len(seeds)}"
    else:
        seeds = parse_seeds(args.seeds)
        out = (Path(args.out) if args.out else Path("results") /
               f"{scenario.name}-{method}-seeds-{args.seeds.replace(':', '-')}")
        _claim([out], args.force)
        if not args.metrics_only:
            _check_room(out, scenario, len(seeds), args.quiet)
        duration = scenario["simulation"]["duration"]
        label = f"{scenario.name} {method} x{len(seeds)}"
    update, close = _progress(args.quiet, duration, label)
    notice = _CompileNotice(args.quiet, batch=True)
    try:
        with StopRequest() as stop:
            if resume is not None:
                batch = resume_batch(out, threads=args.threads,
                                     progress=_noticing(notice, update), stop=stop)
            else:
                batch = simulate_batch(scenario, seeds, method=method,
                                       record=not args.metrics_only, threads=args.threads,
                                       progress=_noticing(notice, update), stop=stop, out=out)
    finally:
        notice.first()
        close()
    if stop.signum is not None and any(m["status"] == "interrupted" for m in batch.metrics):
        print(f"flotilla: interrupted by {stop.name}; results so far in {out} (status "
              f"'interrupted' for the runs not finished; flotilla run --resume {out} "
              "continues them)", file=sys.stderr)
        return stop.exit_code
    _batch_warnings(label, batch.metrics, out)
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


def _batch_warnings(label: str, metrics: list[dict], out: Path) -> None:
    """One stderr line per kind of warning of a batch, with how many runs have it."""
    import re

    from .metrics import warning_kind

    kinds: dict[str, list] = {}
    for m in metrics:
        for w in dict.fromkeys(m["warnings"]):
            kinds.setdefault(warning_kind(w), []).append((m.get("seed", -1), w))
    for kind, hits in kinds.items():
        first = [float(re.findall(r"[-+]?\d+(?:\.\d+)?", w)[0]) for _, w in hits]
        seeds = list(dict.fromkeys(s for s, _ in hits))  # a run with several lines once
        shown = ", ".join(str(s) for s in seeds[:8]) + (", ..." if len(seeds) > 8 else "")
        text = kind.replace("#", f"{min(first):g}-{max(first):g}" if min(first) != max(first)
                            else f"{first[0]:g}", 1).replace("#", "N")
        print(f"warning: {label}: {len(seeds)} of {len(metrics)} runs: {text} (seeds {shown}; "
              f"see {out / 'metrics.json'})", file=sys.stderr)


def _apply_threads(args) -> None:
    if getattr(args, "threads", None) is not None:
        from .batch import set_threads

        set_threads(args.threads)


def cmd_fleet(args) -> int:
    from .fleet import fleet_scenario

    scenario = fleet_scenario(args.n, args.spacing, seed=args.seed, duration=args.duration,
                              obstacles=not args.no_obstacles,
                              vehicle_spread=args.vehicle_spread)
    out = Path(args.out)
    _refuse_existing([out], args.force)
    if out.parent != Path(""):
        out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(scenario.text)
    if not args.quiet:
        print(f"{out}: {scenario.n_agents} agents on a {args.spacing:g} m lattice, "
              f"{len(scenario.obstacles)} obstacles, {args.duration:g} s")
    return EXIT_OK


def _refuse_existing(files: list[Path], force: bool) -> None:
    """The one overwrite policy of every command: an output file that exists is refused
    (exit 2, one line) unless ``--force``."""
    found = [str(f) for f in files if f.exists()]
    if found and not force:
        raise OutputExists(f"{found[0]}: exists; pass --force to overwrite it"
                           + (f" ({len(found)} files would be)" if len(found) > 1 else "")
                           + ", or choose another name")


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
    widths = [max([len(c)] + [len(r[k]) for r in rows]) for k, c in enumerate(cols)]
    line = lambda r: "  ".join(str(x).ljust(w) for x, w in zip(r, widths)).rstrip()
    return "\n".join([line(cols), line(["-" * w for w in widths])] + [line(r) for r in rows])


def cmd_paper(args) -> int:
    threads = _method_threads(args.method_threads)  # before _claim clears any folder
    scenario = _load("paper" if args.scenario is None else args.scenario, args.duration)
    if not args.no_figures:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise ArgumentError("matplotlib", None, "installed (a dependency of flotilla, "
                                "missing here: pip install matplotlib), or pass --no-figures "
                                "to run without the figures") from None
    out = Path(args.out)
    _claim([out / method for method in METHODS], args.force)
    from .plotting import FIGURES

    _refuse_existing([out / "report.md"] + ([] if args.no_figures else [
        out / "figures" / f"fig{n:02d}.{fmt}" for n in FIGURES for fmt in ("png", "pdf")]),
        args.force)
    _check_room(out, scenario, len(METHODS), args.quiet)
    with StopRequest() as stop:
        runs = _run_methods(scenario, out, args.quiet, stop, threads)
    results = {method: result.metrics for method, result in runs.items()}
    datasets = {method: result.dataset for method, result in runs.items()}
    failed = any(result.failure is not None for result in runs.values())
    figures = ()
    if stop.signum is None:  # an interrupted paper run stops without figures or report
        figures, note = ((), "Figures not written (--no-figures); flotilla plot on this "
                         "folder draws them.") if args.no_figures else \
            _write_figures(datasets, out / "figures")
        from .report import write_report

        write_report(out, scenario, results, datasets,
                     {n: f"figures/fig{n:02d}.png" for n in figures} if figures else None, note)
    print(f"{scenario.name} scenario, {scenario['simulation']['duration']:g} s, "
          f"saddle remedy {scenario['planner']['saddle_remedy']!r}; means over "
          f"{scenario.n_agents} agents; results in {out}/<method>/")
    print(metrics_table(results))
    if stop.signum is not None:
        print(_interrupted_line(stop.name, results), file=sys.stderr)
        return stop.exit_code
    if not args.quiet:
        print(f"report: {out / 'report.md'}" + (f"; figures: {out / 'figures'}/" if figures
                                                 else ""))
    return EXIT_FAILED if failed and args.strict else EXIT_OK


def _method_threads(threads: int | None) -> int:
    """How many of flotilla paper's methods run at once: ``threads`` (>= 1), else
    NUMBA_NUM_THREADS (by default the CPU cores); at most one per method."""
    if threads is None:
        from numba import config

        threads = config.NUMBA_NUM_THREADS
    elif threads < 1:
        raise ArgumentError("--threads", threads, "an integer >= 1 (1: the methods one after "
                            "another)")
    return min(threads, len(METHODS))


def _run_methods(scenario, out: Path, quiet: bool, stop, threads: int) -> dict:
    """Each method of METHODS streamed into ``out/<method>`` (method -> Result, in METHODS
    order). ``threads`` = 1: one after another, and a method is not started once ``stop()``
    is true. More: that many at once in threads (the compiled loop releases the GIL), one
    progress bar over all, each run's warnings printed when all have ended; a method not yet
    started when ``stop()`` is true is not started, and an exception in one run stops the
    others at their next chunk (saved as interrupted). The results do not depend on it."""
    if threads == 1:
        runs = {}
        for method in METHODS:
            if stop():
                break
            runs[method] = _run_one(scenario, method, out / method, quiet, stop)
        return runs
    import threading
    from concurrent.futures import ThreadPoolExecutor

    failed = threading.Event()
    halt = lambda: stop() or failed.is_set()  # noqa: E731
    update, close = _progress(quiet, scenario["simulation"]["duration"] * len(METHODS),
                              f"{scenario.name} {', '.join(METHODS)}")
    parts = _SharedProgress(update, len(METHODS))
    notice = _CompileNotice(quiet)

    def task(k, method):
        if halt():
            return None
        try:
            return _simulate_one(scenario, method, out / method, halt,
                                 _noticing(notice, parts.part(k)))
        except BaseException:
            failed.set()
            raise

    try:
        with ThreadPoolExecutor(threads, thread_name_prefix="flotilla-paper") as pool:
            futures = [pool.submit(task, k, method) for k, method in enumerate(METHODS)]
            got = [future.result() for future in futures]
    finally:
        notice.first()
        close()
    runs = {method: result for method, result in zip(METHODS, got) if result is not None}
    for method, result in runs.items():
        _print_warnings(f"{scenario.name} {method}", result)
    return runs


class _SharedProgress:
    """One progress callback over several runs at once: ``part(k)`` is run k's ``(t, T)``
    callback; the bar shows the sum of their simulated times."""

    def __init__(self, update, n: int):
        import threading

        self._update = update
        self._t = [0.0] * n
        self._lock = threading.Lock()

    def part(self, k: int):
        def call(t, _total):
            if self._update is None:
                return
            with self._lock:
                self._t[k] = t
                self._update(sum(self._t), None)
        return call


def _interrupted_line(name: str, results: dict) -> str:
    """flotilla paper's line after a signal: the methods it stopped (or the last one run), the
    times they reached, and the methods not started."""
    if not results:
        return f"flotilla: interrupted by {name} before any method started; not run: " \
               f"{', '.join(METHODS)}"
    stopped = [m for m in results if results[m]["status"] == "interrupted"] or [list(results)[-1]]
    during = ", ".join(f"{m} at t = {results[m]['simulated_time']:g} s" for m in stopped)
    skipped = [m for m in METHODS if m not in results]
    return (f"flotilla: interrupted by {name} during {during} (saved, status "
            f"{results[stopped[-1]]['status']!r}); not run: {', '.join(skipped) or 'none'}")


def _write_figures(runs: dict, out: Path):
    """(figure numbers written, None) or ((), reason) when matplotlib is missing."""
    from .errors import MissingDependencyError

    try:
        import matplotlib

        matplotlib.use("Agg")
        from .plotting import FIGURES, save_figures
    except (ImportError, MissingDependencyError):
        note = ("Figures not written: matplotlib is not installed "
                "(it is a dependency of flotilla: pip install matplotlib, then flotilla plot on this "
                "folder).")
        print(f"warning: {note}", file=sys.stderr)
        return (), note
    written = save_figures(runs, out, workers=min(4, os.cpu_count() or 1))
    return tuple(n for n in FIGURES if out / f"fig{n:02d}.png" in written), None


def _load_runs(path: Path) -> dict:
    """{method: Dataset} from a run folder (result.nc) or a paper folder (METHOD/result.nc);
    a run that did not finish (part files, no result.nc) loads what it flushed, with a
    warning line on stderr."""
    import warnings

    from .errors import IncompleteRunWarning, ResultError
    from .results import load

    def readable(d: Path) -> bool:
        return (d / "result.nc").is_file() or (d / "parts").is_dir()

    if readable(path):
        files = [path]
    else:
        files = [path / m for m in METHODS if readable(path / m)]
    if path.is_file() and path.suffix == ".nc":
        files = [path]
    if not files:
        raise ResultError(path, "no result.nc here nor in CNL-FC/, CNL/ or NNL/ below it; "
                          "expected the folder of flotilla run or flotilla paper")
    runs = {}
    for f in files:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", IncompleteRunWarning)
                ds = load(f)
        except (OSError, ValueError) as exc:
            raise ResultError(f, f"not a readable result file ({exc})") from None
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        if "scenario" in ds.dims:
            raise ResultError(f, "a batch (flotilla run --seeds) result: the figures are of one "
                              "run; in Python, flotilla.batch results give one with "
                              "BatchResult.result(b), or rerun one seed with flotilla run")
        if "position" not in ds.data_vars:
            raise ResultError(f, "holds no time series (a --metrics-only batch?)")
        name = f.parent.name if f.suffix == ".nc" else f.name
        runs[str(ds.attrs.get("method", name))] = ds
    return runs


def cmd_plot(args) -> int:
    from .errors import ArgumentError, MissingDependencyError, ResultError

    src = Path(args.result_dir)
    try:
        runs = _load_runs(src)
        import matplotlib

        matplotlib.use("Agg")
        from .plotting import FIGURES, save_figures

        out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / "figures"
        _refuse_existing([out / f"fig{n:02d}.{fmt}" for n in FIGURES for fmt in args.format],
                         args.force)
        written = save_figures(runs, out, agent=args.agent, formats=tuple(args.format))
    except (ResultError, MissingDependencyError, ArgumentError) as exc:
        print(f"flotilla: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except ImportError:
        print("flotilla: error: plotting needs matplotlib (a dependency of flotilla, missing "
              "here): pip install matplotlib",
              file=sys.stderr)
        return EXIT_INPUT
    if not args.quiet:
        print(f"{len(written)} files ({', '.join(runs)}) in {out}")
    return EXIT_OK


def cmd_animate(args) -> int:
    from .errors import ArgumentError, MissingDependencyError, ResultError

    try:
        runs = _load_runs(Path(args.result_dir))
        method = args.method or ("CNL-FC" if "CNL-FC" in runs else next(iter(runs)))
        if method not in runs:
            raise ResultError(args.result_dir, f"--method {method}: no result for it; have "
                              f"{', '.join(runs)}")
        _refuse_existing([Path(args.out)], args.force)
        import matplotlib

        matplotlib.use("Agg")
        from .plotting.animation import animate

        path = animate(runs[method], args.out, fps=args.fps, speed=args.speed, dpi=args.dpi,
                       progress=not args.quiet)
    except (ResultError, MissingDependencyError, ArgumentError) as exc:
        print(f"flotilla: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except ImportError:
        print("flotilla: error: animation needs matplotlib (a dependency of flotilla, missing "
              "here): pip install matplotlib",
              file=sys.stderr)
        return EXIT_INPUT
    if not args.quiet:
        print(f"{method}: animation in {path}")
    return EXIT_OK


def _studies(command):
    """A ``sweep`` or ``tune`` command with the errors of studies turned into one line and
    the exit code of the other commands (2: a bad study file, option or folder; 4: a task
    failed on the cluster)."""
    def call(args) -> int:
        from .errors import MissingDependencyError
        from .studies.cluster import ClusterError
        from .studies.spec import StudyError

        try:
            return command(args)
        except StudyError as exc:
            print(f"flotilla: invalid study: {exc}", file=sys.stderr)
        except MissingDependencyError as exc:
            print(f"flotilla: error: {exc}", file=sys.stderr)
        except ClusterError as exc:
            print(f"flotilla: error: {exc}; the points finished so far are kept (flotilla "
                  "sweep --resume continues)", file=sys.stderr)
            return EXIT_OUTPUT
        return EXIT_INPUT
    return call


def _scheduler(args):
    """--scheduler, else the DASK_SCHEDULER_ADDRESS environment variable, else None."""
    return args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


def cmd_sweep(args) -> int:
    """``flotilla sweep STUDY --out DIR`` and ``flotilla sweep --resume DIR [STUDY]``."""
    from .studies.sweeps import resume_sweep, sweep

    options = dict(scheduler=_scheduler(args), threads=args.threads, chunk=args.chunk,
                   progress=not args.quiet, figures=not args.no_figures)
    with StopRequest() as stop:
        if args.resume is not None:
            for name in ("out", "force"):
                if getattr(args, name):
                    raise ArgumentError(f"--{name}", getattr(args, name), "not with --resume: "
                                        "the sweep goes on in its folder")
            result = resume_sweep(args.resume, args.study, stop=stop, **options)
        else:
            if args.study is None:
                raise ArgumentError("STUDY", None, "a study file, or --resume DIR")
            out = Path(args.out) if args.out else Path("results") / Path(args.study).stem
            result = sweep(args.study, out, stop=stop, force=args.force, **options)
    if result.interrupted:
        print(f"flotilla: interrupted by {stop.name}; {result.n_done} of {result.n_points} "
              f"points done in {result.out} (flotilla sweep --resume {result.out} continues)",
              file=sys.stderr)
        return stop.exit_code or 130
    if not args.quiet:
        print(_sweep_line(result, args.no_figures))
    return EXIT_OK


def _sweep_line(result, no_figures: bool) -> str:
    """The summary line of a finished sweep."""
    from .studies.tables import success

    ds = result.dataset
    failed = int((~success(ds)).sum())
    n = lambda k, what: f"{k} {what}" + ("" if k == 1 else "s")  # noqa: E731
    computed = (f"{result.runs_computed} computed now, on {result.where}"
                if result.runs_computed else "none computed now")
    return (f"sweep: {n(result.n_points, 'point')} x {n(ds.sizes['method'], 'method')} x "
            f"{n(ds.sizes['seed'], 'seed')} = {n(int(ds['status'].size), 'run')} "
            f"({computed}) in {result.wall_time_s:.1f} s; {failed} failed or collided; "
            f"results in {result.out} (study.nc, summary.csv, runs.csv"
            + (")" if no_figures else ", figures/)"))


def cmd_tune(args) -> int:
    """``flotilla tune TUNE --out DIR``."""
    from .studies.tuning import tune

    out = Path(args.out) if args.out else Path("results") / Path(args.tune).stem
    with StopRequest() as stop:
        result = tune(args.tune, out, scheduler=_scheduler(args), threads=args.threads,
                      chunk=args.chunk, progress=not args.quiet, stop=stop, force=args.force,
                      figures=not args.no_figures)
    if result.interrupted:
        print(f"flotilla: interrupted by {stop.name}; the history so far is in "
              f"{out / 'history.csv'}", file=sys.stderr)
        return stop.exit_code or 130
    if not args.quiet:
        c = result.comparison
        rows = {r["gains"]: r for r in c["rows"]}
        gain = "n/a" if c["improvement"] is None else f"{100 * c['improvement']:.1f} %"
        print(f"tune: {len(result.history)} candidates in {result.wall_time_s:.1f} s on "
              f"{result.where}; tuned " + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                     result.tuned.items()))
        print(f"held-out seeds ({len(c['test_seeds'])}): mean {c['objective']} "
              f"{rows['scenario'][c['objective'] + '_mean']:.4g} -> "
              f"{rows['tuned'][c['objective'] + '_mean']:.4g} (paired improvement {gain}); "
              f"successful runs {rows['scenario']['success_rate']:.0%} -> "
              f"{rows['tuned']['success_rate']:.0%}; results in {out}")
    return EXIT_OK


def _add_study_options(p) -> None:
    """The options ``sweep`` and ``tune`` share: where the runs go and how they are shown."""
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster of this scheduler (tcp://HOST:PORT; default: "
                        "DASK_SCHEDULER_ADDRESS, else this machine); needs the distributed "
                        "extra")
    p.add_argument("--threads", type=int, metavar="N",
                   help="threads on this machine (default NUMBA_NUM_THREADS, else the CPU "
                        "cores)")
    p.add_argument("--chunk", type=int, metavar="RUNS",
                   help="runs per task (default: the file's chunk, else automatic); the "
                        "results do not depend on it")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def _add_sweep_parser(sub) -> None:
    """The ``flotilla sweep`` subcommand: a study of many runs."""
    p = sub.add_parser("sweep", help="run a study: a grid or random points of scenario keys, "
                       "over methods and seeds", description="Run one run per point x method "
                       "x seed of a study file (docs/studies.md) into DIR: study.nc, "
                       "summary.csv, runs.csv and figures; each point is kept as it finishes, "
                       "and --resume DIR finishes a killed sweep.")
    p.add_argument("study", nargs="?", help="study TOML file (with --resume: optional, "
                   "checked against the folder's)")
    p.add_argument("--out", help="output folder (default results/STUDY-NAME)")
    p.add_argument("--resume", metavar="DIR", help="go on with the sweep of DIR: only the "
                   "missing points run")
    p.add_argument("--force", action="store_true", help="replace a study already in --out")
    _add_study_options(p)
    p.set_defaults(func=_studies(cmd_sweep))


def _add_tune_parser(sub) -> None:
    """The ``flotilla tune`` subcommand: CMA-ES over named gains."""
    p = sub.add_parser("tune", help="tune gains by CMA-ES over training seeds",
                       description="Tune the gains of a tune file (docs/studies.md) by CMA-ES, "
                       "one batch per generation, and compare the tuned with the scenario's "
                       "gains on held-out seeds: DIR/history.csv, tuned.toml, comparison.csv, "
                       "comparison.json, objective.png.")
    p.add_argument("tune", help="tune TOML file")
    p.add_argument("--out", help="output folder (default results/TUNE-NAME)")
    p.add_argument("--force", action="store_true", help="replace a tuning already in --out")
    _add_study_options(p)
    p.set_defaults(func=_studies(cmd_tune))


def _add_run_parser(sub) -> None:
    """The ``flotilla run`` subcommand: one scenario, or a seeded batch with --seeds."""
    p = sub.add_parser("run", help="run one scenario", description="Run one scenario and write "
                       "metrics.json and result.nc into the output folder.")
    p.add_argument("scenario", nargs="?",
                   help="scenario TOML file or bundled name (e.g. paper); with --resume, "
                        "optional (checked against the run's)")
    p.add_argument("--method", choices=METHODS, help="override simulation.method")
    p.add_argument("--out", help="output folder (default results/NAME-METHOD)")
    p.add_argument("--duration", type=float, help="override simulation.duration (s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--force", action="store_true",
                   help="overwrite results already in the output folder")
    p.add_argument("--seeds", metavar="A:B",
                   help="run a batch, one run per seed of random initial poses (A:B = A..B-1, "
                        "A:B:S, or a list 1,5,9) into one result with a scenario dimension")
    p.add_argument("--threads", type=int, metavar="N",
                   help="threads for a batch (default NUMBA_NUM_THREADS, else the CPU cores)")
    p.add_argument("--save-interval", type=float, metavar="S",
                   help="override simulation.save_interval (s)")
    p.add_argument("--metrics-only", action="store_true",
                   help="with --seeds: keep only the metrics and initial poses, no time series")
    p.add_argument("--checkpoint-every", type=float, metavar="SECONDS",
                   help="override simulation.checkpoint_interval: simulated seconds between "
                        "checkpoints (default 100; 0: none)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the killed or interrupted run whose folder is DIR, from its "
                        "last checkpoint; the result equals an uninterrupted run's")
    p.set_defaults(func=cmd_run)


def _add_paper_parser(sub) -> None:
    """The ``flotilla paper`` subcommand: the three methods, the figures and report.md."""
    p = sub.add_parser("paper", help="reproduce the paper: CNL-FC, CNL and NNL",
                       description="Run the bundled paper scenario for the three methods into "
                       "OUT/CNL-FC, OUT/CNL and OUT/NNL, print the main metrics, and write the "
                       "figures (OUT/figures/fig02 ... fig13, png and pdf) and OUT/report.md.")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--scenario", help="another scenario instead of the bundled paper one")
    p.add_argument("--duration", type=float, help="override simulation.duration (s)")
    p.add_argument("--strict", action="store_true",
                   help="exit with code 3 if any method's run failed")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--threads", type=int, metavar="N", dest="method_threads",
                   help="methods run at once, in threads (default NUMBA_NUM_THREADS, else the "
                        "CPU cores; at most 3); 1: one after another, so that a signal stops "
                        "the method running and the later ones are not started")
    p.add_argument("--no-figures", action="store_true",
                   help="write the results and report.md without figures")
    p.add_argument("--force", action="store_true",
                   help="overwrite results already in the output folders")
    p.set_defaults(func=cmd_paper)


def _add_plot_parser(sub) -> None:
    """The ``flotilla plot`` subcommand: the paper's figures for saved results."""
    p = sub.add_parser("plot", help="the paper's figures 2-13 for saved results",
                       description="Write fig02 ... fig13 for a flotilla run folder (single-method "
                       "figures) or a flotilla paper folder (all methods).")
    p.add_argument("result_dir", help="folder with result.nc, or with CNL-FC/, CNL/, NNL/")
    p.add_argument("--out", help="output folder (default RESULT_DIR/figures)")
    p.add_argument("--agent", type=int, default=1, help="agent shown (1-based; default 1)")
    p.add_argument("--force", action="store_true",
                   help="overwrite figure files already in the output folder")
    p.add_argument("--format", nargs="+", default=["png", "pdf"],
                   choices=("png", "pdf", "svg"), help="file formats (default png pdf)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=cmd_plot)


def _add_animate_parser(sub) -> None:
    """The ``flotilla animate`` subcommand: a gif or mp4 of a saved run."""
    p = sub.add_parser("animate", help="animate the fleet of a saved run (gif or mp4)",
                       description="Animate the AUVs, their VSPs, the formation outline and the "
                       "obstacles of a saved run. .gif needs only matplotlib; .mp4 needs the "
                       "animate extra (imageio-ffmpeg).")
    p.add_argument("result_dir", help="folder with result.nc, or with CNL-FC/, CNL/, NNL/")
    p.add_argument("--out", required=True, help="output file, .gif or .mp4")
    p.add_argument("--method", choices=METHODS, help="which run of a paper folder "
                   "(default CNL-FC)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second (default 20)")
    p.add_argument("--speed", type=float, default=25.0,
                   help="simulated seconds per second of animation (default 25)")
    p.add_argument("--dpi", type=float, default=100.0, help="resolution (default 100)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=cmd_animate)


def _add_fleet_parser(sub) -> None:
    """The ``flotilla fleet`` subcommand: write a scenario of a large lattice fleet."""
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
    p.add_argument("--vehicle-spread", type=float, default=0.0, metavar="REL",
                   help="a heterogeneous fleet: mass and damping of each agent the paper's "
                        "times 1 + REL U(-1, 1), seeded (default 0)")
    p.add_argument("--out", required=True, help="the TOML file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=cmd_fleet)


def _add_check_parser(sub) -> None:
    """The ``flotilla check`` subcommand: validate a scenario without running it."""
    p = sub.add_parser("check", help="validate a scenario without running it",
                       description="Validate a scenario file; exit 0 if valid, 2 if not.")
    p.add_argument("scenario", help="scenario TOML file or bundled name")
    p.set_defaults(func=cmd_check)


def build_parser() -> argparse.ArgumentParser:
    """The ``flotilla`` argument parser with its subcommands, in the order of ``--help``."""
    from . import __version__

    parser = _Parser(prog="flotilla", description="Finite-time formation control with obstacle "
                     "avoidance for fleets of AUVs: run scenarios, reproduce the paper.")
    parser.add_argument("--version", action="version", version=f"flotilla {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_add_run_parser, _add_paper_parser, _add_plot_parser, _add_animate_parser,
                _add_fleet_parser, _add_check_parser, _add_sweep_parser, _add_tune_parser):
        add(sub)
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
    except OutputExists as exc:
        print(f"flotilla: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (CheckpointError, ResultError) as exc:
        print(f"flotilla: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:  # a second signal during a run, or Ctrl-C outside one
        print("flotilla: interrupted; stopped at once (files already written are whole)",
              file=sys.stderr)
        return 128 + 2
    except OSError as exc:
        print(f"flotilla: cannot write results: {exc}", file=sys.stderr)
        return EXIT_OUTPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
