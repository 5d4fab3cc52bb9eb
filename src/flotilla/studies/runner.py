"""Running many (point, method, seed) runs in chunks, on this machine or on a cluster.

A *chunk* is a list of runs of one shape (same number of agents, obstacles and RBF nodes,
dt, duration, save and checkpoint intervals): :func:`run_chunk` builds their scenarios and
runs them in one call of the compiled batch (:func:`flotilla.simulate_batch`, metrics only),
and returns each run's metrics reduced to the scalars a study keeps (:func:`reduce_metrics`).
A scenario inside a batch is bit-identical to the same run alone whatever the batch holds
(``docs/results.md``), so the metrics do not depend on how runs are chunked nor on where a
chunk runs.

A *pool* runs chunks and yields their results as they finish: :class:`LocalPool` on a pool
of threads of this process (each chunk a single-thread batch: the compiled code releases the
GIL, so chunks run in parallel on all cores), :class:`~flotilla.studies.cluster.DaskPool` on a
Dask distributed cluster.
"""

from __future__ import annotations

import math
import os
import socket
import time
from typing import Callable, Iterator, NamedTuple

#: Scalar metrics of metrics.json kept for every run, under their own names.
SCALARS = ("simulated_time", "steps", "min_inter_agent_distance", "min_inter_agent_time",
           "tracking_iae_mean", "tracking_itae_mean", "learning_iae_mean",
           "learning_itae_mean", "funnel_margin")
#: Scalar metrics of metrics.json not kept: timings (they differ from run to run) and what
#: the study's dimensions or its scenario already say.
NOT_KEPT = ("wall_time_s", "compile_time_s", "seed", "duration", "dt", "n_agents",
            "transient", "settle_band", "result_format", "saved_samples")
#: Most runs of a chunk chosen automatically: bounds what a kill loses.
MAX_AUTO_CHUNK = 64


class Chunk(NamedTuple):
    """Runs of one shape: ``points`` maps a point index to its scenario as given (plain data,
    cheap to send to a worker); ``runs`` lists (point, method, seed)."""

    points: dict
    runs: list
    source: str
    text: str
    name: str


def reduce_metrics(m: dict) -> dict:
    """The scalars a study keeps of one run's metrics.json dict: status, failure kind, time
    and agent, the scalar metrics of :data:`SCALARS`, the closest AUV pair, the minimum
    distance to each obstacle centre, the fleet's largest ``saturated_fraction``, the mean
    over agents of ``control_energy`` (J) and, where the metrics have it, the number of
    ``collisions``; and every other scalar number of the metrics but those of
    :data:`NOT_KEPT`, under its own name."""
    f = m.get("failure") or {}
    out = {"status": m["status"], "failure_kind": f.get("kind", ""),
           "failure_time": f.get("time"), "failure_agent": f.get("agent")}
    out.update({k: m.get(k) for k in SCALARS})
    out["min_inter_agent_pair"] = m.get("min_inter_agent_pair")
    out["min_distance_to_obstacle_centre"] = m.get("min_distance_to_obstacle_centre")
    sat = m.get("saturated_fraction")
    if sat is not None:
        out["saturated_fraction"] = max(sat) if sat else 0.0
    energy = m.get("control_energy")
    if energy is not None:
        out["control_energy_mean"] = sum(energy) / len(energy) if energy else 0.0
    if "collisions" in m:
        c = m["collisions"]
        count = len(c) if isinstance(c, (list, tuple)) else int(c)
        out["collisions"] = int(m.get("collision_count", count))
        out["first_collision_time"] = _first_collision_time(c)
    for k, v in m.items():  # any other scalar metric, under its name
        if k not in out and k not in NOT_KEPT and isinstance(v, (int, float)) \
                and not isinstance(v, bool):
            out[k] = v
    out["flotilla_version"] = m.get("flotilla_version")
    return out


def _first_collision_time(c) -> float | None:
    """The time of the first collision of a ``collisions`` metric (a list of events with a
    ``time``), None when there is none or it gives no time."""
    if isinstance(c, (list, tuple)):
        times = [e["time"] for e in c if isinstance(e, dict) and e.get("time") is not None]
        return min(times) if times else None
    return None


def run_chunk(chunk: Chunk, threads: int = 1, stop: Callable[[], bool] | None = None) -> dict:
    """Run the runs of ``chunk`` in one call of the compiled batch (``threads`` threads,
    metrics only). Returns ``{"runs": [(point, method, seed, reduced metrics), ...],
    "wall_time_s", "host", "pid", "flotilla_version"}``; a run that ``stop()`` interrupted
    has status ``"interrupted"``. Runs in a worker process too: plain data in, plain data
    out."""
    from .. import __version__
    from ..batch import simulate_batch

    t0 = time.perf_counter()
    scs = [run_scenario(chunk, p, m, s) for p, m, s in chunk.runs]
    batch = simulate_batch(scs, record=False, threads=threads, stop=stop)
    runs = [(p, m, s, reduce_metrics(metrics))
            for (p, m, s), metrics in zip(chunk.runs, batch.metrics)]
    return {"runs": runs, "wall_time_s": time.perf_counter() - t0, "host": socket.gethostname(),
            "pid": os.getpid(), "flotilla_version": __version__}


def run_scenario(chunk: Chunk, p: int, method: str, seed: int):
    """The scenario of one run: point ``p``'s scenario with ``method`` and its initial poses
    drawn from ``seed`` (a validated seed of the study), validated once: the same Scenario as
    ``with_seed(point.with_method(method), seed)`` (the same data: the method set, then
    ``initial.pose`` dropped and ``initial.seed`` set), for a third of the validations
    (``tests/test_studies_sweep.py`` compares every run with simulate_batch's)."""
    import copy

    from ..scenario import from_dict

    data = copy.deepcopy(chunk.points[p])
    data.setdefault("simulation", {})["method"] = method
    initial = data.setdefault("initial", {})
    initial.pop("pose", None)
    initial["seed"] = seed
    return from_dict(data, file=chunk.source, text=chunk.text, name=chunk.name)


def shape_key(scenario) -> tuple:
    """What must be equal for scenarios to share a batch: the shapes of every parameter
    array, dt, duration, and the save and checkpoint intervals."""
    import numpy as np

    params, watch = scenario.params()
    sim = scenario["simulation"]
    return (tuple(np.shape(f) for f in params), tuple(np.shape(f) for f in watch),
            sim["dt"], sim["duration"], sim["save_interval"], sim["checkpoint_interval"])


def auto_chunk(n_runs: int, slots: int) -> int:
    """Runs per chunk when the study does not say: about four chunks per slot (a thread of
    this machine or of the cluster), so that slots stay busy to the end, and at most
    :data:`MAX_AUTO_CHUNK`."""
    return max(1, min(MAX_AUTO_CHUNK, math.ceil(n_runs / (4 * max(1, slots)))))


def plan_chunks(scenarios: dict, runs_of: Callable[[int], list], size: int) -> list[Chunk]:
    """Chunks of at most about ``size`` runs: ``scenarios`` maps each point to run to its
    Scenario, ``runs_of(p)`` gives the point's (point, method, seed) runs. Points are grouped
    by :func:`shape_key`; a chunk holds whole points (as many as fit in ``size``), or, for a
    point with more runs than ``size``, a near-equal part of them."""
    groups: dict = {}
    for p, s in scenarios.items():
        groups.setdefault(shape_key(s), []).append(p)
    chunks = []
    for points in groups.values():
        s0 = scenarios[points[0]]
        pending, queued = [], []
        for p in points:
            runs = runs_of(p)
            if len(runs) > size:  # a point of many runs: near-equal parts of it
                parts = math.ceil(len(runs) / size)
                step = math.ceil(len(runs) / parts)
                chunks += [_chunk(scenarios, [p], runs[i:i + step], s0)
                           for i in range(0, len(runs), step)]
                continue
            if pending and len(queued) + len(runs) > size:
                chunks.append(_chunk(scenarios, pending, queued, s0))
                pending, queued = [], []
            pending.append(p)
            queued += runs
        if pending:
            chunks.append(_chunk(scenarios, pending, queued, s0))
    return chunks


def _chunk(scenarios: dict, points: list, runs: list, s0) -> Chunk:
    return Chunk({p: scenarios[p].given for p in points}, list(runs), s0.source, s0.text,
                 s0.name)


class LocalPool:
    """Chunks on a pool of ``threads`` threads of this process (default: Numba's thread
    count, ``NUMBA_NUM_THREADS`` or the number of cores), each a single-thread batch."""

    where = "this machine"

    def __init__(self, threads: int | None = None):
        from ..batch import _thread_count

        self.slots = _thread_count(threads)
        self._pool = None

    def __enter__(self) -> "LocalPool":
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=self.slots)
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, chunks: list[Chunk], stop: Callable[[], bool] | None = None) -> Iterator[dict]:
        """Each chunk's result as it finishes; once ``stop()`` is true the chunks not started
        are dropped, and those running stop at their next boundary of compiled steps (their
        results still come: the runs that finished are kept, the others are marked
        interrupted)."""
        from concurrent.futures import as_completed

        self.warm()
        futures = [self._pool.submit(run_chunk, c, 1, stop) for c in chunks]
        try:
            for fut in as_completed(futures):
                if fut.cancelled():
                    continue
                yield fut.result()
                if stop is not None and stop():
                    for other in futures:
                        other.cancel()
        finally:
            for fut in futures:
                fut.cancel()

    @staticmethod
    def warm() -> None:
        """Load (or compile) the compiled batch once in this thread, before the pool's threads
        call it."""
        from ..batch import run_batch_chunk, simulate_batch
        from ..scenario import load_scenario

        if not run_batch_chunk.signatures:
            tiny = load_scenario("paper").with_value("simulation.duration", 0.01)
            simulate_batch([tiny], record=False, threads=1)
