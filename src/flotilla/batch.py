"""Batches: many scenarios of one shape in one call, parallel over cores.

:func:`simulate_batch` runs B scenarios that share their shape (number of agents, obstacles
and RBF nodes, dt, duration, save interval) and may differ in every value (initial poses,
gains, obstacles, method). Each scenario's :class:`~flotilla.params.Watch` and
:class:`~flotilla.engine.layout.Monitor` fields are stacked on a leading *scenario* axis and
its :class:`~flotilla.engine.layout.EngineParams` kept in a list; the compiled
:func:`run_batch_chunk` advances one scenario by one chunk of steps through the same chunk
function a single run uses (:func:`flotilla.engine.loop.run_chunk`), with the GIL released, so
a pool of Python threads runs one scenario per thread on all cores (a ``numba.prange`` kernel
would compile a second copy of the whole engine: about 35 s more on a cold cache, for the same
speed). So a scenario of a batch follows
exactly the arithmetic of the same scenario run alone (the tests check bit-identity), each
scenario carries its own failure status, and one that fails only stops itself.

Memory: a full record costs about 42 float64 per agent and saved sample (17 MB for one 500 s
paper run saved every 0.1 s, 0.9 GB for 64). ``save_interval`` thins the record and
``record=False`` keeps only the metrics (and the initial poses).

Threads: ``threads=None`` uses Numba's current thread count, which defaults to the
``NUMBA_NUM_THREADS`` environment variable or else the number of CPU cores; ``threads=n``
(``1 <= n <= NUMBA_NUM_THREADS``) uses n for the call only. Results do not depend on it.
"""

from __future__ import annotations

import copy
import json
import math
import time as _time
from pathlib import Path
from typing import Callable, Iterable, NamedTuple, Sequence

import numba
import numpy as np
import xarray as xr
from numba import njit, typeof, types

from .errors import ArgumentError, FailureEvent, ScenarioError
from .params import Params, Watch
from .scenario import Scenario, from_dict, load_scenario
from .engine.calls import Address, address_of, call_at, return_type
from .engine.layout import OK, Monitor, Record, copy_into, new_monitor, prepare, unpack
from .engine.loop import (RawRun, failure_event, initial_record, initial_state, kernels_of,
                          run_chunk)
from .engine.monitors import extend_runs
from .engine.step import VECTOR

#: Scalar metrics that make up the columns of ``metrics.csv`` (besides scenario, seed and the
#: failure fields); list-valued metrics stay in ``metrics.json``.
TABLE_COLUMNS = ("status", "method", "simulated_time", "steps", "min_inter_agent_distance",
                 "min_inter_agent_time", "tracking_iae_mean", "tracking_itae_mean",
                 "learning_iae_mean", "learning_itae_mean", "funnel_margin", "saved_samples",
                 "wall_time_s")


# ---------------------------------------------------------------------------------------------
# Stacking: one NamedTuple whose fields carry a leading scenario axis
# ---------------------------------------------------------------------------------------------

def _stack(items: Sequence[NamedTuple], kind: type, names: dict, sources: Sequence[str]):
    fields = []
    for f in kind._fields:
        values = [np.asarray(getattr(it, f)) for it in items]
        for b, v in enumerate(values):
            if v.shape != values[0].shape:
                key = names.get(f, f)
                raise ScenarioError(sources[b], key, f"<shape {v.shape}>",
                                    f"shape {values[0].shape} as in scenario 0 (a batch needs "
                                    "scenarios of one shape)")
        fields.append(np.ascontiguousarray(np.stack(values)))
    return kind(*fields)


#: The scenario key behind a Params / Watch field whose shape can differ between scenarios.
_SHAPE_KEYS = {"offsets": "formation.offsets", "obstacles": "obstacle",
               "rbf_centres": "rbf.nodes", "grid_lo": "rbf.nodes", "grid_hi": "rbf.nodes"}


def stack_params(params: Sequence[Params], sources: Sequence[str] | None = None) -> Params:
    """Params of B scenarios as one Params whose fields have a leading scenario axis."""
    return _stack(params, Params, _SHAPE_KEYS, sources or ["<scenario>"] * len(params))


def stack_watch(watches: Sequence[Watch], sources: Sequence[str] | None = None) -> Watch:
    """Watch of B scenarios stacked on a leading scenario axis."""
    return _stack(watches, Watch, _SHAPE_KEYS, sources or ["<scenario>"] * len(watches))


@njit(cache=True, _nrt=True)
def watch_at(W, b):
    """Scenario b of a stacked Watch."""
    return Watch(W.stall_speed[b], W.stall_time[b], W.stall_ends_run[b], W.transient[b],
                 W.settle_band[b], W.grid_lo[b], W.grid_hi[b], W.collision_ends_run[b])


@njit(cache=True, _nrt=True)
def monitor_at(M, b):
    """Scenario b of a stacked Monitor (views: the loop's updates land in M)."""
    return Monitor(M.min_obstacle[b], M.min_obstacle_agent[b], M.min_pair[b],
                   M.min_pair_agents[b], M.min_pair_time[b], M.error_min[b], M.error_max[b],
                   M.last_unsettled[b], M.funnel_margin[b], M.grid_out_time[b],
                   M.stall_timer[b], M.stall_onset[b], M.max_heading_rate[b], M.max_control[b],
                   M.grid_out_late[b], M.saturated_time[b], M.max_applied[b],
                   M.control_energy[b], M.measured_outside[b], M.collision_events[b],
                   M.collision_count[b], M.collision_seen[b], M.safety_time[b],
                   M.safety_infeasible[b])


def _at(stacked: NamedTuple, b: int) -> NamedTuple:
    """Python-side views of scenario b (scalars come out as NumPy scalars)."""
    return type(stacked)(*[f[b] for f in stacked])


@njit(cache=True, _nrt=True)
def copy_sample(rec, b, j, r, i):
    """rec[b, j] = r[i] for every field of a Record (rec has the scenario axis)."""
    rec.time[b, j] = r.time[i]
    rec.funnel[b, j] = r.funnel[i]
    copy_into(rec.pose[b, j], r.pose[i])
    copy_into(rec.velocity[b, j], r.velocity[i])
    copy_into(rec.desired_pose[b, j], r.desired_pose[i])
    copy_into(rec.tracking_error[b, j], r.tracking_error[i])
    copy_into(rec.control[b, j], r.control[i])
    copy_into(rec.virtual_control[b, j], r.virtual_control[i])
    copy_into(rec.vsp_position[b, j], r.vsp_position[i])
    copy_into(rec.vsp_velocity[b, j], r.vsp_velocity[i])
    copy_into(rec.f[b, j], r.f[i])
    copy_into(rec.f_estimate[b, j], r.f_estimate[i])
    copy_into(rec.prediction_error[b, j], r.prediction_error[i])
    copy_into(rec.weight_norm[b, j], r.weight_norm[i])
    copy_into(rec.integrals[b, j], r.integrals[i])
    copy_into(rec.applied_control[b, j], r.applied_control[i])
    copy_into(rec.measured_pose[b, j], r.measured_pose[i])


@njit(cache=True, _nrt=True)
def absorb(b, k0, save_every, x, done, c, a, ax, t_ev, act, r, X, steps, code, agent, axis,
           t_event, active, rec, n_saved):
    """Write what one chunk of scenario b returned (state, step count, the chunk's obstacle
    flags, the samples on the save grid, the event) into the batch arrays."""
    cap = rec.time.shape[1]
    copy_into(X[b], x)
    steps[b] = k0 + done
    copy_into(active[b, :done], act)
    m = (k0 + done) // save_every - k0 // save_every  # grid samples in (k0, k0 + done]
    j0 = n_saved[b]
    for i in range(min(m, cap - j0)):
        copy_sample(rec, b, j0 + i, r, i)
    n_saved[b] = min(j0 + m, cap)
    code[b] = c
    agent[b] = a
    axis[b] = ax
    t_event[b] = t_ev


@njit(cache=True, nogil=True, _nrt=True)
def run_batch_chunk(b, X, steps, n_steps, n_total, dt, save_every, W, M, code, agent, axis,
                    t_event, active, rec, n_saved, ep, kernels, runner):
    """Advance scenario b, if it is still running (code[b] == OK, steps[b] < n_total), by up
    to n_steps RK4 steps from its own step count, without the GIL (a thread of the pool).

    Mutates row b of X (B, S) states, steps (B,), the stacked monitors M, the event arrays
    code, agent, axis, t_event (B,), active (B, chunk) the chunk's obstacle flags (index j:
    the state after step k0 + j + 1), and rec (a Record with arrays (B, n_grid, ...)) with
    n_saved (B,) samples each.
    ``ep`` is the scenario's :class:`~flotilla.engine.layout.EngineParams`, ``kernels`` its
    :func:`~flotilla.engine.loop.kernels_of`, ``runner`` = :func:`chunk_runner`: run_chunk
    is called through its address (flotilla.engine.calls; linked, this wrapper compiled the
    whole engine again, 21-30 s). Only samples on the
    save grid (step index a multiple of save_every) are kept; the extra last-good-state sample
    that :func:`~flotilla.engine.loop.run_chunk` appends after a failure is not.
    """
    if code[b] != OK or steps[b] >= n_total:
        return
    k0 = steps[b]
    n = min(n_steps, n_total - k0)
    x, done, c, a, ax, t_ev, act, r = call_at(
        run_chunk, runner[0], runner[1],
        (X[b].copy(), k0, n, dt, save_every, ep, watch_at(W, b), monitor_at(M, b), kernels))
    absorb(b, k0, save_every, x, done, c, a, ax, t_ev, act, r, X, steps, code, agent, axis,
           t_event, active, rec, n_saved)


# ---------------------------------------------------------------------------------------------
# Seeds, threads
# ---------------------------------------------------------------------------------------------

def member_types(W, M):
    """The Numba types of the Watch and the Monitor of one scenario as :func:`run_batch_chunk`
    hands them to run_chunk (:func:`watch_at`, :func:`monitor_at` of the stacked W, M)."""
    i64 = types.int64
    return (return_type(watch_at, (typeof(W), i64)), return_type(monitor_at, (typeof(M), i64)))


def chunk_runner(ep, W, M, kernels) -> Address:
    """(address, key) of :func:`~flotilla.engine.loop.run_chunk` for the types
    :func:`run_batch_chunk` calls it with (ep: EngineParams; W, M: the stacked Watch and
    Monitor; kernels: :func:`~flotilla.engine.loop.kernels_of` (ep, *member_types(W, M))).
    Valid in this process only."""
    i64, f64 = types.int64, types.float64
    return address_of(run_chunk, (VECTOR, i64, i64, f64, i64, typeof(ep), *member_types(W, M),
                                  typeof(kernels)))


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """The scenario with its initial poses drawn from ``seed`` (``initial.pose`` dropped,
    ``initial.seed = seed``; see :func:`flotilla.scenario.random_initial_poses`, with
    ``initial.spread`` and 2 R_s separation). VSP positions and velocities given in the file
    are kept."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise ArgumentError("seed", seed, "an integer in [0, 2**63)")
    data = copy.deepcopy(scenario.given)
    ini = data.setdefault("initial", {})
    ini.pop("pose", None)
    ini["seed"] = int(seed)
    return from_dict(data, file=scenario.source, text=scenario.text, name=scenario.name)


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``A:B`` (A..B-1), ``A:B:S`` (step S) or a comma list ``1,5,9``."""
    allowed = "a range A:B (A < B), A:B:S, or a comma list of integers >= 0"
    try:
        if ":" in text:
            parts = [int(x) for x in text.split(":")]
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0):
                raise ValueError
            seeds = list(range(*parts))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise ArgumentError("--seeds", text, allowed) from None
    if not seeds or min(seeds) < 0 or max(seeds) >= 2**63 or len(set(seeds)) != len(seeds):
        raise ArgumentError("--seeds", text, allowed + ", distinct")
    return seeds


def _thread_count(threads: int | None) -> int:
    """The number of threads a batch uses: ``threads`` (validated) or Numba's count."""
    limit = numba.config.NUMBA_NUM_THREADS
    if threads is None:
        return numba.get_num_threads()
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) \
            or not 1 <= threads <= limit:
        raise ArgumentError("threads", threads, f"an integer from 1 to NUMBA_NUM_THREADS = "
                            f"{limit} (set that environment variable to allow more)")
    return int(threads)


def set_threads(threads: int | None) -> int:
    """Set Numba's thread count for this thread (None: leave it); return the count in force
    (the default size of a batch's thread pool)."""
    if threads is not None:
        numba.set_num_threads(_thread_count(threads))
    return numba.get_num_threads()


# ---------------------------------------------------------------------------------------------
# The batch driver and its result
# ---------------------------------------------------------------------------------------------

class BatchResult:
    """B runs: ``dataset`` (xarray, leading ``scenario`` dimension, ``seed`` coordinate),
    ``metrics`` (one metrics.json dict per scenario, as :func:`flotilla.simulate` gives),
    ``failures`` (FailureEvent or None per scenario) and ``table`` (pandas, one row per
    scenario)."""

    def __init__(self, dataset: xr.Dataset, metrics: list[dict],
                 failures: list[FailureEvent | None], info: dict,
                 scenarios: list[Scenario] | None = None, records: list[Record] | None = None):
        self.dataset = dataset
        self.metrics = metrics
        self.failures = failures
        self.info = info
        self.scenarios = scenarios
        self._records = records

    def result(self, b: int):
        """Scenario b as a single-run :class:`~flotilla.results.Result` (the dataset and
        metrics that ``flotilla.simulate`` gives for it, without the off-grid last good state
        of a failed run, and with the batch's wall time)."""
        from .dataset import Result, to_dataset

        if self._records is None or self.scenarios is None:
            raise ArgumentError("record", False, "a batch run with record=True")
        m = self.metrics[b]
        single = {k: v for k, v in m.items() if k != "seed"}
        ds = to_dataset(self._records[b], self.scenarios[b], single, self.info["flotilla_version"])
        return Result(ds, single, self.failures[b])

    @property
    def seeds(self) -> list[int]:
        return [int(s) for s in self.dataset.seed.values]

    @property
    def n_failed(self) -> int:
        return sum(f is not None for f in self.failures)

    @property
    def table(self):
        """pandas DataFrame of the scalar metrics, one row per scenario (metrics.csv)."""
        import pandas as pd

        return pd.DataFrame(table_rows(self.metrics)).set_index("scenario")

    def to_json(self) -> dict:
        """The content of the batch ``metrics.json`` (``docs/results.md``)."""
        kinds: dict[str, int] = {}
        for f in self.failures:
            if f is not None:
                kinds[f.kind] = kinds.get(f.kind, 0) + 1
        return {"format": "flotilla-batch", **self.info,
                "n_scenarios": len(self.metrics), "seeds": self.seeds,
                "completed": len(self.metrics) - self.n_failed, "failed": self.n_failed,
                "failure_kinds": kinds, "scenarios": self.metrics}

    def save(self, out_dir: str | Path, folder=None) -> Path:
        """Write ``result.nc``, ``metrics.json`` and ``metrics.csv`` into ``out_dir``, each
        through a temporary file and a rename. ``folder``: the batch's RunFolder when it
        streamed there (its parts and checkpoint are then deleted, or kept with the header
        in ``metrics.json`` under ``resume`` when the batch was interrupted)."""
        import shutil

        from .files import HDF5_LOCK, atomic_write as _atomic_write

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        from .dataset import encoding, for_file

        with HDF5_LOCK:  # flotilla.files: one HDF5 access at a time in this process
            _atomic_write(out / "result.nc", lambda path: for_file(self.dataset).to_netcdf(
                path, engine="netcdf4", format="NETCDF4", encoding=encoding(self.dataset)))
        content = self.to_json()
        unfinished = any(m["status"] == "interrupted" for m in self.metrics)
        if folder is not None and unfinished:
            content["resume"] = {k: v for k, v in folder.header.items() if k != "status"}
        text = json.dumps(content, indent=2, allow_nan=False)
        _atomic_write(out / "metrics.json", lambda path: Path(path).write_text(text + "\n"))
        _atomic_write(out / "metrics.csv", lambda path: self.table.to_csv(path))
        if folder is not None and not unfinished:
            shutil.rmtree(folder.parts, ignore_errors=True)
            (out / "checkpoint.npz").unlink(missing_ok=True)
        return out

    def __repr__(self) -> str:
        return (f"BatchResult(scenarios={len(self.metrics)}, failed={self.n_failed}, "
                f"threads={self.info['threads']})")


def table_rows(metrics: list[dict]) -> list[dict]:
    """Flat rows (scalars only) of per-scenario metrics dicts."""
    rows = []
    for b, m in enumerate(metrics):
        f = m["failure"] or {}
        row = {"scenario": b, "seed": m["seed"]}
        for c in TABLE_COLUMNS:
            row[c] = m[c]
        row.update(failure_kind=f.get("kind"), failure_agent=f.get("agent"),
                   failure_axis=f.get("axis"), failure_time=f.get("time"))
        for k, d in enumerate(m["min_distance_to_obstacle_centre"]):
            row[f"min_distance_to_obstacle_centre_{k + 1}"] = d
        rows.append(row)
    return rows


def _scenarios(scenarios, seeds, method) -> tuple[list[Scenario], list[int]]:
    if isinstance(scenarios, (str, Path, Scenario)):
        base = scenarios if isinstance(scenarios, Scenario) else load_scenario(scenarios)
        if seeds is None:
            raise ArgumentError("seeds", None, "a list of seeds when one scenario is given "
                                "(or pass a list of scenarios)")
        seeds = [int(s) for s in seeds]
        if not seeds:
            raise ArgumentError("seeds", seeds, "at least one seed")
        if method is not None:
            base = base.with_method(method)
        out = [with_seed(base, s) for s in seeds]
        return out, seeds
    out = [s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios]
    if not out:
        raise ArgumentError("scenarios", [], "at least one scenario")
    if seeds is not None:
        seeds = [int(s) for s in seeds]
        if len(seeds) != len(out):
            raise ArgumentError("seeds", f"<{len(seeds)} seeds>",
                                f"one seed per scenario ({len(out)})")
        out = [with_seed(s, seed) for s, seed in zip(out, seeds)]
    else:
        seeds = [-1 if "pose" in s.given.get("initial", {}) else int(s["initial"]["seed"])
                 for s in out]
    if method is not None:
        out = [s.with_method(method) for s in out]
    return out, seeds


def _common(scenarios: list[Scenario], key: str) -> float:
    section, _, name = key.partition(".")
    v0 = scenarios[0][section][name]
    for s in scenarios[1:]:
        if s[section][name] != v0:
            raise ScenarioError(s.source, key, s[section][name],
                                f"{v0!r} as in scenario 0 (a batch shares {key})")
    return v0


def simulate_batch(scenarios, seeds: Iterable[int] | None = None, *, method: str | None = None,
                   record: bool = True, save_interval: float | None = None,
                   threads: int | None = None,
                   progress: Callable[[float, float], None] | None = None,
                   chunk_steps: int = 2000,
                   stop: Callable[[], bool] | None = None,
                   out: str | Path | None = None) -> BatchResult:
    """Run many scenarios of one shape in one call, parallel over cores.

    Parameters
    ----------
    scenarios : Scenario, path or bundled name, or a list of them
        One scenario with ``seeds``: one run per seed, initial poses drawn by
        :func:`with_seed`. A list: one run per scenario (with ``seeds``, one seed each).
        All must share the number of agents, obstacles and RBF nodes, ``simulation.dt``,
        ``simulation.duration`` and the save interval.
    seeds : iterable of int, optional
        Seeds for the initial poses (the ``seed`` coordinate of the result; -1 for a listed
        scenario whose file gives ``initial.pose``).
    method : str, optional
        Override ``simulation.method`` for every scenario.
    record : bool
        False keeps only the metrics and the initial poses (no time series).
    save_interval : float, optional
        Override ``simulation.save_interval`` (s).
    threads : int, optional
        Numba threads for this call (default: the current count, ``NUMBA_NUM_THREADS`` or the
        number of cores). The result does not depend on it.
    progress : bool or callable, optional
        True: a progress bar on stderr; a callable:
        ``progress(t, T)`` at every chunk boundary, t = the least simulated time of the
        scenarios still running.
    chunk_steps : int
        Steps per compiled call (between progress reports).
    stop : callable, optional
        Polled at every chunk boundary (e.g. :class:`flotilla.interrupts.StopRequest`); True
        ends the batch there: the scenarios still running get ``status = "interrupted"`` and
        keep their results so far.

    out : path, optional
        The batch's folder: samples stream into part files as the batch goes and a
        checkpoint is written every ``simulation.checkpoint_interval`` seconds
        (:mod:`flotilla.stream`); at the end the files of :meth:`BatchResult.save` are
        written there. :func:`resume_batch` continues such a folder after a kill or signal.

    Failures are results: a scenario that fails stops at its event (recorded in its metrics,
    ``status = "failed"``), the others go on.
    """
    from . import __version__

    start = _time.perf_counter()
    scs, seeds = _scenarios(scenarios, seeds, method)
    if save_interval is not None:
        if not (isinstance(save_interval, (int, float)) and math.isfinite(save_interval)
                and save_interval > 0):
            raise ArgumentError("save_interval", save_interval, "a finite number > 0 (s)")
        scs = [s.with_value("simulation.save_interval", float(save_interval)) for s in scs]
    folder = None
    if out is not None:
        from .stream import RunFolder

        folder = RunFolder.start(out, batch_header(scs, seeds, record, __version__))
    return _execute(scs, seeds, record, threads, progress, chunk_steps, stop, folder, None,
                    start)


def resume_batch(folder: str | Path, *, threads: int | None = None,
                 progress: Callable[[float, float], None] | None = None,
                 chunk_steps: int = 2000, stop: Callable[[], bool] | None = None) -> BatchResult:
    """Continue the batch of a folder that a kill or a signal stopped, from its last
    checkpoint (from the start without one): the result equals an uninterrupted batch's, bit
    for bit (but for wall times)."""
    from . import __version__
    from .stream import RunFolder

    start = _time.perf_counter()
    rf = RunFolder.reopen(folder, __version__)
    h = rf.header
    scs = _rebuild(h)
    got = rf.read_checkpoint()
    rf.restart(None if got is None else _Saved(got[0]["saved_samples"]))
    return _execute(scs, h["seeds"], h["record"], threads, progress, chunk_steps, stop, rf, got,
                    start)


def _rebuild(h: dict) -> list[Scenario]:
    """The scenarios of a batch folder's header."""
    return [from_dict(g, file=src, text=text, name=name) for g, src, text, name in
            zip(h["scenarios_given"], h["scenario_sources"], h["scenario_texts"],
                h["scenario_names"])]


def load_unfinished_batch(folder: str | Path) -> xr.Dataset:
    """The samples of a batch that did not finish (killed, or still running), as the Dataset
    of a finished batch up to its last flushed part: NaN after a scenario's failure, every
    scenario's ``status`` ``"killed"`` (or ``"running"``), ``steps`` -1 (not known); warns
    (:class:`~flotilla.errors.IncompleteRunWarning`)."""
    from .stream import unfinished_parts

    h, rec, status = unfinished_parts(Path(folder))
    scs = _rebuild(h)
    metrics = [{"status": status, "failure": None, "steps": -1} for _ in scs]
    n_saved = np.isfinite(rec.time).sum(axis=1)
    save_every = max(1, int(round(scs[0]["simulation"]["save_interval"] / h["dt"])))
    ds = to_batch_dataset(rec, n_saved, scs, h["seeds"], metrics, [s.initial() for s in scs],
                          save_every, h["dt"], h["flotilla_version"])
    ds.attrs["status"] = status
    return ds


class _Saved(NamedTuple):
    saved_samples: int


def batch_header(scs: list[Scenario], seeds: list[int], record: bool, version: str) -> dict:
    """The running ``metrics.json`` of a batch folder: what a resume rebuilds it from."""
    import hashlib

    given = [s.given for s in scs]
    sim = scs[0]["simulation"]
    key = json.dumps({"scenarios": given, "seeds": list(seeds), "record": bool(record)},
                     sort_keys=True)
    return {"format": "flotilla-batch", "flotilla_version": version,
            "n_scenarios": len(scs), "seeds": [int(x) for x in seeds], "record": bool(record),
            "method": scs[0].method, "n_agents": scs[0].n_agents,
            "duration": float(sim["duration"]), "dt": float(sim["dt"]),
            "checkpoint_interval": float(sim["checkpoint_interval"]),
            "scenarios_given": given, "scenario_sources": [s.source for s in scs],
            "scenario_texts": [s.text for s in scs], "scenario_names": [s.name for s in scs],
            "fingerprint": hashlib.sha256(key.encode()).hexdigest()}


def _execute(scs, seeds, record, threads, progress, chunk_steps, stop, folder, got,
             start) -> BatchResult:
    """Run (or go on with) a batch; with ``folder`` (a RunFolder) its samples stream there,
    checkpoints are written, and the final files too."""
    from . import __version__

    dt = _common(scs, "simulation.dt")
    duration = _common(scs, "simulation.duration")
    _common(scs, "simulation.save_interval")
    every = int(round(_common(scs, "simulation.checkpoint_interval") / dt))
    pws = [s.params() for s in scs]
    inis = [s.initial() for s in scs]
    t0 = _time.perf_counter()
    fresh = not run_chunk.signatures or not run_batch_chunk.signatures
    bs = _start_batch(scs, pws, inis, int(round(duration / dt)), dt, record, chunk_steps)
    if not run_batch_chunk.signatures:  # compile (or load) it: n_total = 0 returns at once
        run_batch_chunk(0, bs.X, bs.steps, 1, 0, dt, bs.save_every, bs.W, bs.M, bs.code,
                        bs.agent, bs.axis, bs.t_event, bs.active, bs.rec, bs.n_saved, bs.EP[0],
                        bs.KN[0], bs.RUN[0])
    compile_s = _time.perf_counter() - t0 if fresh else 0.0
    start += compile_s  # wall times are the runs' own
    wall0 = 0.0
    if got is not None:
        wall0 = _restore(bs, got[0], got[1], folder)
    elif folder is not None and folder.received == 0:
        folder.samples(_slice(bs.rec, 0, int(bs.n_saved.max())))
    from .progress import resolve

    update, close = resolve(progress, duration, f"{scs[0].name} x{len(scs)}")
    try:
        used, interrupted = _run_batch(bs, dt, chunk_steps, threads, update, stop, folder,
                                       every, start - wall0)
    finally:
        close()
    wall = wall0 + _time.perf_counter() - start
    metrics, failures = _batch_metrics(bs, scs, pws, seeds, dt, wall, interrupted, __version__)
    from .dataset import RESULT_FORMAT

    for m in metrics:
        m["compile_time_s"] = compile_s
        m["result_format"] = RESULT_FORMAT
    info = {"flotilla_version": __version__, "result_format": RESULT_FORMAT,
            "threads": used, "wall_time_s": wall,
            "compile_time_s": compile_s,
            "duration": float(duration), "dt": float(dt), "n_agents": scs[0].n_agents,
            "record": bool(record),
            "save_interval": float(scs[0]["simulation"]["save_interval"]) if record else None}
    ds = to_batch_dataset(bs.rec, bs.n_saved, scs, seeds, metrics, inis, bs.save_every, dt,
                          __version__)
    records = ([Record(*[f[b, :bs.n_saved[b]] for f in bs.rec]) for b in range(len(scs))]
               if record else None)
    result = BatchResult(ds, metrics, failures, info, scs, records)
    if folder is not None:
        result.save(folder.out, folder=folder)
    return result


def _slice(rec: Record, j0: int, j1: int) -> Record:
    return Record(*[f[:, j0:j1] for f in rec])


def _restore(bs: "_Batch", head: dict, arrays: dict, folder) -> float:
    """Put a batch checkpoint and the samples of its parts back into ``bs``; the wall time
    spent before."""
    from .stream import read_parts

    for name in ("X", "steps", "code", "agent", "axis", "t_event", "n_saved"):
        getattr(bs, name)[...] = arrays[name]
    for name in Monitor._fields:
        getattr(bs.M, name)[...] = arrays[f"monitor.{name}"]
    for runs in bs.runs:
        runs.clear()
    for b, first, last in arrays["active_runs"]:
        bs.runs[int(b)].append([int(first), int(last)])
    rec, _ = read_parts(folder.out, axis=1)
    j = head["saved_samples"]
    if rec is not None and j:
        for name in Record._fields:
            getattr(bs.rec, name)[:, :j] = getattr(rec, name)[:, :j]
    return float(head["wall_time_s"])


def _batch_checkpoint(bs: "_Batch", folder, emitted: int, wall: float) -> None:
    arrays = {name: getattr(bs, name) for name in
              ("X", "steps", "code", "agent", "axis", "t_event", "n_saved")}
    arrays.update({f"monitor.{k}": v for k, v in bs.M._asdict().items()})
    arrays["active_runs"] = np.array([[b, f, l] for b, runs in enumerate(bs.runs)
                                      for f, l in runs], np.int64).reshape(-1, 3)
    head = {"steps": int(bs.steps.max()), "saved_samples": int(emitted), "wall_time_s": wall,
            "random_state": {"counter": [int(k) for k in bs.steps]}}
    folder.save_checkpoint(head, arrays)


class _Batch(NamedTuple):
    """The arrays a batch run mutates (leading scenario axis) and its fixed sizes."""

    X: np.ndarray  #: (B, S) states
    steps: np.ndarray  #: (B,) steps done
    W: Watch  #: stacked
    M: Monitor  #: stacked
    code: np.ndarray
    agent: np.ndarray
    axis: np.ndarray
    t_event: np.ndarray
    active: np.ndarray  #: (B, chunk_steps) obstacle flags of the last chunk of each scenario
    runs: list  #: per scenario, [[first, last], ...] step runs with those flags set
    rec: Record  #: arrays (B, n_grid, ...)
    n_saved: np.ndarray
    EP: list  #: EngineParams of each scenario
    KN: list  #: their engine.loop.Kernels
    RUN: list  #: their chunk_runner
    n_total: int
    save_every: int


def _start_batch(scs, pws, inis, n_total: int, dt: float, record: bool,
                 chunk_steps: int) -> _Batch:
    """Initial states, stacked monitors and the record of B scenarios, each observed at t = 0."""
    sources = [s.source for s in scs]
    stack_params([pw[0] for pw in pws], sources)  # refuses scenarios of different shapes
    W = stack_watch([pw[1] for pw in pws], sources)
    B, n = len(scs), scs[0].n_agents
    save_every = max(1, int(round(scs[0]["simulation"]["save_interval"] / dt)))
    n_grid = n_total // save_every + 1 if record else 0
    if not record:
        save_every = n_total + 1  # run_chunk then saves nothing
    X = np.ascontiguousarray(np.stack([
        initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"], ini["vsp_velocity"])
        for (p, _), ini in zip(pws, inis)]))
    EP = [prepare(p) for p, _ in pws]
    k_obstacles = pws[0][0].obstacles.shape[0]
    M = Monitor(*[np.ascontiguousarray(np.stack(f)) for f in
                  zip(*[new_monitor(n, k_obstacles) for _ in range(B)])])
    KN = [kernels_of(ep, *member_types(W, M)) for ep in EP]
    rec = Record(*[np.full((B, n_grid) + getattr(r0, f).shape[1:], np.nan)
                   for r0 in [_empty_record(n)] for f in Record._fields])
    bs = _Batch(X, np.zeros(B, np.int64), W, M, np.zeros(B, np.int64), np.full(B, -1, np.int64),
                np.full(B, -1, np.int64), np.zeros(B), np.zeros((B, max(chunk_steps, 1)), np.bool_),
                [[] for _ in range(B)], rec, np.zeros(B, np.int64), EP, KN,
                [chunk_runner(ep, W, M, kn) for ep, kn in zip(EP, KN)], n_total, save_every)
    for b in range(B):
        c, a, ax, act0, r0 = initial_record(X[b], EP[b], _at(W, b), _at(M, b))
        bs.code[b], bs.agent[b], bs.axis[b] = c, a, ax
        extend_runs(bs.runs[b], [act0], 0)
        if record:
            for f in Record._fields:
                getattr(rec, f)[b, 0] = getattr(r0, f)[0]
            bs.n_saved[b] = 1
    return bs


def _run_batch(bs: _Batch, dt: float, chunk_steps: int, threads, progress, stop,
               folder=None, every: int = 0, start: float = 0.0):
    """Advance every running scenario chunk by chunk until all end (or ``stop()``), one
    scenario per thread of a pool; returns (threads used, interrupted). With ``folder``, the
    samples of every round go to it and a checkpoint is written every ``every`` steps and
    when ``stop()`` ends the batch (``start``: the perf_counter origin of the wall time)."""
    from concurrent.futures import ThreadPoolExecutor

    used = _thread_count(threads)
    interrupted = False
    n_total = bs.n_total
    every = every if folder is not None else 0
    emitted = folder.received if folder is not None else 0
    size = [chunk_steps]

    def advance(b):
        run_batch_chunk(b, bs.X, bs.steps, size[0], n_total, dt, bs.save_every, bs.W, bs.M,
                        bs.code, bs.agent, bs.axis, bs.t_event, bs.active, bs.rec, bs.n_saved,
                        bs.EP[b], bs.KN[b], bs.RUN[b])

    def emit():
        nonlocal emitted
        j1 = int(bs.n_saved.max())
        if j1 > emitted:
            folder.samples(_slice(bs.rec, emitted, j1))
            emitted = j1

    # The pool hands scenarios to threads one at a time (not in equal blocks up front): a
    # scenario that fails early frees its thread for the others.
    with ThreadPoolExecutor(max_workers=used) as pool:
        while np.any((bs.code == OK) & (bs.steps < n_total)):
            if stop is not None and stop():
                interrupted = True
                break
            running = np.flatnonzero((bs.code == OK) & (bs.steps < n_total))
            k = int(bs.steps[running].min())
            next_ck = (k // every + 1) * every if every else n_total + 1
            size[0] = min(chunk_steps, next_ck - k)
            before = bs.steps.copy()
            list(pool.map(advance, running.tolist()))
            for b in running:
                extend_runs(bs.runs[b], bs.active[b, :bs.steps[b] - before[b]], before[b] + 1)
            if folder is not None:
                emit()
                still = (bs.code == OK) & (bs.steps < n_total)
                if every and still.any() and int(bs.steps[still].min()) == next_ck:
                    _batch_checkpoint(bs, folder, emitted, _time.perf_counter() - start)
            if progress is not None:
                running = (bs.code == OK) & (bs.steps < n_total)
                progress((bs.steps[running].min() if running.any() else n_total) * dt,
                         n_total * dt)
    if interrupted and folder is not None:
        _batch_checkpoint(bs, folder, emitted, _time.perf_counter() - start)
    return used, interrupted


def _batch_metrics(bs: _Batch, scs, pws, seeds, dt, wall, interrupted, version):
    """(metrics dicts, failure events) of every scenario of a finished batch."""
    from .metrics import compute

    metrics, failures = [], []
    for b, s in enumerate(scs):
        p = pws[b][0]
        failure = (None if bs.code[b] == OK else
                   failure_event(int(bs.code[b]), int(bs.agent[b]), int(bs.axis[b]),
                                 float(bs.t_event[b])))
        k = int(bs.steps[b])
        recb = Record(*[f[b, :bs.n_saved[b]] for f in bs.rec])
        integrals = unpack(bs.X[b], s.n_agents, p.rbf_centres.shape[0]).integrals.copy()
        raw = RawRun(recb, _at(bs.M, b), bs.runs[b], failure, k, wall, bs.X[b],
                     integrals)
        status = ("failed" if failure is not None else
                  "interrupted" if interrupted and k < bs.n_total else "completed")
        m = compute(raw, s, p, dt, status)
        m["flotilla_version"] = version
        m["faults"] = []  # as in a single run's metrics.json; a batch injects none
        m["seed"] = int(seeds[b])
        metrics.append(m)
        failures.append(failure)
    return metrics, failures


def _empty_record(n: int) -> Record:
    z3 = np.zeros((1, n, 3))
    return Record(np.zeros(1), z3, z3, z3, z3, np.zeros(1), z3, z3, np.zeros((1, n, 2)),
                  np.zeros((1, n, 2)), z3, z3, z3, np.zeros((1, n)), np.zeros((1, n, 4)), z3, z3)


def to_batch_dataset(rec: Record, n_saved, scs: list[Scenario], seeds, metrics: list[dict],
                     inis: list[dict], save_every: int, dt: float, version: str) -> xr.Dataset:
    """Labelled Dataset of a batch: the variables of a single result.nc with a leading
    ``scenario`` dimension on a common ``time`` grid (NaN after a scenario's failure), plus
    per-scenario ``seed``, ``status``, ``method``, failure fields, ``initial_position``,
    ``initial_heading`` and
    ``scenario_data`` (the scenario as given, JSON)."""
    from .dataset import VARIABLES, coordinates, record_values, variable_attrs

    B, n = len(scs), scs[0].n_agents
    n_grid = rec.time.shape[1]
    # (j save_every) dt, computed as the loop computes sample times
    coords = coordinates((np.arange(n_grid) * save_every) * dt, n)
    coords.update({"scenario": ("scenario", np.arange(B, dtype=np.int32),
                                {"long_name": "scenario index"}),
                   "seed": ("scenario", np.asarray(seeds, np.int64),
                            {"long_name": "seed of the initial poses (-1: poses given)"})})
    data = {}
    if n_grid:
        for name, spec in VARIABLES.items():
            data[name] = (("scenario", "time") + spec[0], record_values(rec, name),
                          variable_attrs(name))
    fail = [m["failure"] or {} for m in metrics]
    data.update({
        "status": ("scenario", np.array([m["status"] for m in metrics], dtype=object),
                   {"description": "completed or failed"}),
        "method": ("scenario", np.array([s.method for s in scs], dtype=object),
                   {"description": "controller variant"}),
        "failure_kind": ("scenario", np.array([f.get("kind", "") for f in fail], dtype=object),
                         {"description": "kind of the event that ended the run ('' if none)"}),
        "failure_time": ("scenario", np.array([f.get("time", np.nan) for f in fail], float),
                         {"units": "s", "description": "time of that event (NaN if none)"}),
        "steps": ("scenario", np.array([m["steps"] for m in metrics], np.int64),
                  {"description": "integration steps done"}),
        "saved_samples": ("scenario", np.asarray(n_saved, np.int64),
                          {"description": "samples of the time grid holding data"}),
        "initial_position": (("scenario", "agent", "xy"),
                             np.stack([i["pose"] for i in inis])[..., :2],
                             {"units": "m", "long_name": "initial AUV position"}),
        "initial_heading": (("scenario", "agent"), np.stack([i["pose"] for i in inis])[..., 2],
                            {"units": "rad", "long_name": "initial AUV heading"}),
        "scenario_data": ("scenario", np.array([json.dumps(s.given) for s in scs], dtype=object),
                          {"description": "the scenario as given (JSON; defaults not filled)"}),
    })
    from .dataset import RESULT_FORMAT, scenario_attrs

    s0 = scs[0]
    attrs = {
        "title": "flotilla batch of formation-control runs",
        "flotilla_version": version,
        **scenario_attrs(s0),
        "note": "attributes describe scenario 0; scenario_data holds each scenario",
        "Conventions": "CF-1.10",
        "history": f"written by flotilla {version}",
        "result_format": RESULT_FORMAT,
    }
    for spec in data.values():
        spec[2].setdefault("long_name", spec[2].get("description", ""))
    return xr.Dataset(data, coords=coords, attrs=attrs)


__all__ = ["simulate_batch", "resume_batch", "BatchResult", "with_seed", "parse_seeds",
           "set_threads", "stack_params", "stack_watch", "run_batch_chunk", "chunk_runner",
           "member_types"]
