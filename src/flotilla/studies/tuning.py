"""Tuning gains by CMA-ES (the ``cmaes`` package, ask and tell).

Every gain of the tune file's ``[gains]`` is mapped to [0, 1] by its bounds (log-linearly
where the lower bound is > 0); CMA-ES (seeded by the file's ``seed``) searches that box,
starting at the base scenario's gains. Each generation is one batch: every candidate on
every training seed, chunked and run like a sweep's runs (this machine or a Dask cluster).

**The objective** of a candidate is the mean over the training seeds of the run's cost:

- a run that completed without collisions costs J = ``objective`` metric (default
  ``tracking_itae_mean``) + ``energy_weight`` x ``control_energy_mean``;
- a run that failed, or collided, costs P (2 - t / T): t the time of its failure (or first
  collision; T when not known), T the duration, and P = (n + 1) J_max, with n the number of
  training seeds and J_max the largest J of the generation's completed runs (of the
  previous generation's when none completed, 1 at first).

So a failed run costs more than any completed one (P > J_max), failing later costs less
than failing sooner, and (as the mean of n runs exceeds J_max as soon as one run costs P) a
candidate with any failed training run ranks below every candidate whose runs all complete:
the search cannot gain by failing early. CMA-ES uses only the ranking within a generation,
which this rule makes consistent. The *tuned* gains are those of the failure-free candidate
of lowest objective over all generations, the scenario's own gains (generation 0) included.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import MissingDependencyError, ScenarioError
from ..files import atomic_write
from .spec import Tune, load_tune, with_values
from .store import claim, write_json

TUNE_FILES = ("tune.toml", "history.csv", "tuned.toml", "comparison.csv", "comparison.json",
              "objective.png")


def run_cost(run: dict, tune: Tune, duration: float) -> tuple[float | None, float | None]:
    """(J, t_fail): J for a run that completed without collisions (t_fail None), else J None
    and the time it failed or first collided (``duration`` when not known)."""
    collided = run.get("collisions") is not None and run["collisions"] > 0
    value = run.get(tune.objective)
    if run["status"] == "completed" and not collided and value is not None \
            and math.isfinite(value):
        return value + tune.energy_weight * (run.get("control_energy_mean") or 0.0), None
    t = run.get("failure_time") if run["status"] == "failed" else run.get("first_collision_time")
    return None, float(duration if t is None else t)


def objectives(costs: list[list[tuple]], n_train: int, duration: float,
               j_ref: float) -> tuple[list[float], float]:
    """Each candidate's objective from its runs' (J, t_fail), by the rule of the module's
    docstring; also the J_max used (the reference for the next generation)."""
    completed = [j for runs in costs for j, _ in runs if j is not None]
    j_max = max(completed) if completed else j_ref
    penalty = (n_train + 1) * max(j_max, 1e-300)
    out = []
    for runs in costs:
        total = sum(j if j is not None else penalty * (2.0 - min(max(t / duration, 0.0), 1.0))
                    for j, t in runs)
        out.append(total / len(runs))
    return out, j_max


@dataclass
class TuneResult:
    """A tuning's outcome: the tuned gains, the history rows, the comparison on the test
    seeds, and whether a signal stopped it."""

    out: Path
    tuned: dict
    history: list
    comparison: dict | None
    interrupted: bool
    wall_time_s: float
    where: str


def _cmaes():
    try:
        import cmaes
    except ImportError:
        raise MissingDependencyError("cmaes", "tune", "flotilla tune") from None
    return cmaes


def tune(spec: Tune | str | Path, out: str | Path, *, scheduler=None,
         threads: int | None = None, chunk: int | None = None,
         progress: bool = False, stop: Callable[[], bool] | None = None,
         figures: bool = True, force: bool = False) -> TuneResult:
    """Tune the gains of a tune file into the folder ``out``: ``history.csv`` (every
    candidate), ``tuned.toml`` (the base scenario with the tuned gains), ``comparison.csv``
    and ``comparison.json`` (tuned against the scenario's gains on the test seeds) and
    ``objective.png``. ``scheduler``, ``threads``, ``chunk``, ``stop`` as for
    :func:`flotilla.studies.sweep`; a stopped tuning keeps its history and writes nothing
    else."""
    import numpy as np

    from .cluster import open_pool

    cmaes = _cmaes()
    if not isinstance(spec, Tune):
        spec = load_tune(spec)
    out = Path(out)
    t0 = time.perf_counter()
    with open_pool(scheduler, threads) as pool:  # refused before the folder is made
        claim(out, force, TUNE_FILES, resume_hint=False)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "tune.toml",
                     lambda tmp: Path(tmp).write_text(spec.text, encoding="utf-8"))
        es = cmaes.CMA(mean=np.array(spec.to_unit(spec.start)), sigma=spec.sigma,
                       bounds=np.array([[0.0, 1.0]] * len(spec.gains)), seed=spec.seed,
                       population_size=spec.population)
        search = _Search(spec, pool, chunk, stop, out, progress)
        interrupted = search.generations(es)
        best = search.best()
        comparison = None if interrupted else compare(spec, pool, chunk, best, stop)
    if comparison is not None:
        _write_results(spec, out, best, comparison, search.history, figures)
    return TuneResult(out, best, search.history, comparison, interrupted or comparison is None,
                      time.perf_counter() - t0, pool.where)


def evaluate(spec: Tune, pool, chunk: int | None, candidates: list[dict], seeds,
             stop=None) -> list[list[dict]] | None:
    """The reduced metrics of every candidate (gains dict) on every seed, in one batch of
    chunks on ``pool``; None when ``stop()`` ended it first. A candidate whose gains the
    scenario refuses in combination counts as failed at t = 0 on every seed."""
    from ..batch import with_seed
    from .runner import auto_chunk, plan_chunks
    from .sweeps import check_version

    scenarios, invalid = {}, {}
    for c, gains in enumerate(candidates):
        try:
            s = with_values(spec.base, gains)
            for seed in seeds:
                with_seed(s, seed)
            scenarios[c] = s
        except ScenarioError as exc:
            invalid[c] = str(exc)
    size = chunk or spec.chunk or auto_chunk(len(scenarios) * len(seeds), pool.slots)
    chunks = plan_chunks(scenarios, lambda c: [(c, spec.method, s) for s in seeds], size)
    got = {}
    for result in pool.run(chunks, stop):
        check_version(result)
        for c, _, s, metrics in result["runs"]:
            got[(c, s)] = metrics
    if len(got) < len(scenarios) * len(seeds) or any(
            m["status"] == "interrupted" for m in got.values()):
        return None
    bad = {"status": "failed", "failure_kind": "invalid_scenario", "failure_time": 0.0}
    return [[got[(c, s)] if c in scenarios else dict(bad, message=invalid[c]) for s in seeds]
            for c in range(len(candidates))]


class _Search:
    """The generations of one tuning, their history rows (written to history.csv after
    every generation) and the progress bar."""

    def __init__(self, spec: Tune, pool, chunk, stop, out: Path, progress: bool):
        self.spec, self.pool, self.chunk, self.stop, self.out = spec, pool, chunk, stop, out
        self.duration = float(spec.base["simulation"]["duration"])
        self.history: list[dict] = []
        self.costs: list[list[tuple]] = []  #: each history row's runs' (J, t_fail)
        self.j_ref = 1.0
        self.bar = None
        if progress:
            import sys

            from tqdm import tqdm

            from .sweeps import PROGRESS_DELAY

            self.bar = tqdm(total=spec.generations, unit="gen", file=sys.stderr,
                            delay=PROGRESS_DELAY,
                            desc=f"tune {Path(spec.file).stem}",
                            bar_format="{desc}: generation {n}/{total} |{bar}| "
                                       "[{elapsed} elapsed, {remaining} left]{postfix}")

    def generations(self, es) -> bool:
        """Run every generation (ask, one batch, tell); True if ``stop()`` ended it."""
        try:
            for g in range(1, self.spec.generations + 1):
                xs = [es.ask() for _ in range(es.population_size)]
                candidates = [self.spec.from_unit(x) for x in xs]
                if g == 1:  # the scenario's own gains, as generation 0, in the same batch
                    candidates.insert(0, dict(self.spec.start))
                runs = evaluate(self.spec, self.pool, self.chunk, candidates,
                                self.spec.train_seeds, self.stop)
                if runs is None:
                    return True
                costs = [[run_cost(r, self.spec, self.duration) for r in rs] for rs in runs]
                objs, self.j_ref = objectives(costs, len(self.spec.train_seeds),
                                              self.duration, self.j_ref)
                offset = 1 if g == 1 else 0
                if g == 1:
                    self._row(0, 0, candidates[0], objs[0], runs[0])
                es.tell([(x, o) for x, o in zip(xs, objs[offset:])])
                for k, (gains, o, rs) in enumerate(zip(candidates[offset:], objs[offset:],
                                                       runs[offset:])):
                    self._row(g, k, gains, o, rs)
                self._save()
                if self.bar is not None:
                    best = self.best_row()
                    self.bar.set_postfix_str(
                        f"best {best[f'{self.spec.objective}_completed']:.4g}, "
                        f"{best['failed_runs']}/{best['runs']} failed")
                    self.bar.update(1)
            return False
        finally:
            if self.bar is not None:
                self.bar.close()

    def _row(self, generation: int, k: int, gains: dict, objective: float,
             runs: list[dict]) -> None:
        spec = self.spec
        costs = [run_cost(r, spec, self.duration) for r in runs]
        ok = [r for r, (j, _) in zip(runs, costs) if j is not None]
        kinds = sorted({r.get("failure_kind") or "collision" for r, (j, _) in zip(runs, costs)
                        if j is None})
        row = {"generation": generation, "candidate": k, **gains, "objective": objective,
               f"{spec.objective}_completed": _mean([r[spec.objective] for r in ok]),
               "control_energy_mean_completed": _mean([r.get("control_energy_mean")
                                                       for r in ok]),
               "failed_runs": len(runs) - len(ok), "runs": len(runs),
               "failure_kinds": ";".join(kinds)}
        self.history.append(row)
        self.costs.append(costs)

    def _save(self) -> None:
        text = table_text(self.history)
        atomic_write(self.out / "history.csv", lambda tmp: Path(tmp).write_text(text))

    def best_row(self) -> dict:
        """The row of lowest objective over all generations, every candidate's objective
        taken again with one penalty P for all (J_max the largest J of every completed
        training run so far): a failure-free candidate of lowest mean J when there is one;
        else the fewest failed runs, failing latest. (The objectives told to CMA-ES use each
        generation's own P, which orders a generation but not two.)"""
        objs, _ = objectives(self.costs, len(self.spec.train_seeds), self.duration, 1.0)
        return self.history[min(range(len(objs)), key=objs.__getitem__)]

    def best(self) -> dict:
        """The tuned gains (the scenario's when no generation finished)."""
        if not self.history:
            return dict(self.spec.start)
        row = self.best_row()
        return {key: row[key] for key in self.spec.gains}


def _mean(values) -> float:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else math.nan


def table_text(rows: list[dict]) -> str:
    """CSV text of dict rows (floats as repr: they read back exactly)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def compare(spec: Tune, pool, chunk, tuned: dict, stop=None) -> dict | None:
    """The scenario's gains against the tuned gains on the held-out test seeds, one batch:
    per set of gains the success rate (runs that completed without collisions), the mean
    objective metric and control energy of those runs; and ``improvement``, 1 - tuned /
    scenario of the summed objective metric over the seeds where both succeeded (None if
    there are none). None if stopped."""
    runs = evaluate(spec, pool, chunk, [dict(spec.start), tuned], spec.test_seeds, stop)
    if runs is None:
        return None
    duration = float(spec.base["simulation"]["duration"])
    rows, per_seed = [], {}
    for name, gains, rs in zip(("scenario", "tuned"), (spec.start, tuned), runs):
        js = [run_cost(r, spec, duration)[0] for r in rs]
        ok = [r for r, j in zip(rs, js) if j is not None]
        rows.append({"gains": name, **gains, "test_runs": len(rs),
                     "success_rate": len(ok) / len(rs),
                     f"{spec.objective}_mean": _mean([r[spec.objective] for r in ok]),
                     "control_energy_mean": _mean([r.get("control_energy_mean") for r in ok]),
                     "objective_mean": _mean(js)})
        per_seed[name] = [r.get(spec.objective) if j is not None else None
                          for r, j in zip(rs, js)]
    both = [(a, b) for a, b in zip(per_seed["scenario"], per_seed["tuned"])
            if a is not None and b is not None]
    improvement = (1.0 - sum(b for _, b in both) / sum(a for a, _ in both)) if both else None
    return {"objective": spec.objective, "method": spec.method,
            "test_seeds": list(spec.test_seeds), "rows": rows, "per_seed": per_seed,
            "paired_seeds": len(both), "improvement": improvement}


def _write_results(spec: Tune, out: Path, best: dict, comparison: dict, history: list,
                   figures: bool) -> None:
    """tuned.toml, comparison.csv, comparison.json and objective.png."""
    tuned = with_values(spec.base, best)
    gains = ", ".join(f"{k} = {v!r}" for k, v in best.items())
    head = (f"# tuned by flotilla tune {spec.file} ({spec.method}, objective "
            f"{spec.objective}, CMA-ES seed {spec.seed}): {gains}\n")
    text = head + tuned.to_toml()
    atomic_write(out / "tuned.toml", lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    csv_text = table_text(comparison["rows"])
    atomic_write(out / "comparison.csv", lambda tmp: Path(tmp).write_text(csv_text))
    write_json(out / "comparison.json", json.loads(json.dumps(comparison, default=float)))
    if figures:
        import pandas as pd

        from .figures import tune_figure

        tune_figure(pd.DataFrame(history), out / "objective.png", spec.objective)
