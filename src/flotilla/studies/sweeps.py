"""Sweeps: one run per point x method x seed of a study, durable point by point.

:func:`sweep` plans the points still missing from the folder, groups their runs by shape
into chunks (:mod:`flotilla.studies.runner`), runs the chunks on this machine or on a Dask
cluster, writes each point's file as soon as its last run finishes, and at the end assembles
``study.nc``, ``summary.csv``, ``runs.csv`` and the figures from the point files.
:func:`resume_sweep` goes on with the folder of a killed or interrupted sweep: only the
missing points are computed, and the results equal those of a sweep that never stopped.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import ArgumentError
from .spec import Study, load_study
from .store import StudyFolder

#: Seconds of wall time before the progress bar appears (a short sweep shows none).
PROGRESS_DELAY = 2.0


@dataclass
class SweepResult:
    """What a sweep did: its folder, the points in all and done, the runs computed by this
    call, whether a signal stopped it, its wall time, where it ran, and the Dataset of
    ``study.nc`` (None until every point is done)."""

    out: Path
    n_points: int
    n_done: int
    runs_computed: int
    interrupted: bool
    wall_time_s: float
    where: str
    dataset: object = field(default=None, repr=False)

    @property
    def complete(self) -> bool:
        return self.n_done == self.n_points


def sweep(study: Study | str | Path, out: str | Path, *, scheduler=None,
          threads: int | None = None, chunk: int | None = None, progress: bool = False,
          stop: Callable[[], bool] | None = None, figures: bool = True,
          force: bool = False) -> SweepResult:
    """Run a study into the folder ``out``.

    Parameters
    ----------
    study : Study or path of a study file
    out : the folder (refused if it holds a study, unless ``force``)
    scheduler : None (this machine, ``threads`` threads), the address of a Dask scheduler
        (``tcp://HOST:PORT``), a ``distributed.Client`` or a cluster object
    chunk : runs per task (default: the study's ``chunk``, else automatic)
    progress : a progress bar (points done, total, time left) on stderr
    stop : polled as chunks finish (e.g. :class:`flotilla.interrupts.StopRequest`); True
        stops the sweep there, with the finished points kept
    figures : write the figures (matplotlib)
    """
    from .cluster import open_pool

    if not isinstance(study, Study):
        study = load_study(study)
    _check_chunk(chunk)
    with open_pool(scheduler, threads) as pool:  # refused before the folder is made
        folder = StudyFolder.create(out, study, force)
        return _run(study, folder, pool, chunk, progress, stop, figures)


def resume_sweep(out: str | Path, study: Study | str | Path | None = None, *, scheduler=None,
                 threads: int | None = None, chunk: int | None = None, progress: bool = False,
                 stop: Callable[[], bool] | None = None, figures: bool = True) -> SweepResult:
    """Go on with the sweep of the folder ``out`` (killed, interrupted or finished): the
    study is rebuilt from the copied study file and the stored base scenario; with
    ``study``, refuses unless it is the same study. Only the missing points run."""
    from .cluster import open_pool

    folder = StudyFolder.open(out)
    stored = folder.study()
    if study is not None:
        given = study if isinstance(study, Study) else load_study(study)
        folder.check(given, given.file)
    _check_chunk(chunk)
    with open_pool(scheduler, threads) as pool:
        return _run(stored, folder, pool, chunk, progress, stop, figures)


def _check_chunk(chunk) -> None:
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int)
                              or chunk < 1):
        raise ArgumentError("--chunk", chunk, "an integer >= 1 (runs per task)")


def _run(study: Study, folder: StudyFolder, pool, chunk, progress, stop,
         figures) -> SweepResult:
    """Run the points missing from ``folder`` on ``pool`` (an open pool); write the results
    when every point is there."""
    from .runner import auto_chunk, plan_chunks

    t0 = time.perf_counter()
    rpp = study.runs_per_point
    done = folder.done(rpp)
    missing = [p for p in range(study.n_points) if p not in done]
    computed, n_done = 0, len(done)
    if missing:
        size = chunk or study.chunk or auto_chunk(len(missing) * rpp, pool.slots)
        chunks = plan_chunks({p: study.scenarios[p] for p in missing},
                             lambda p: _runs_of(study, p), size)
        tracker = _Points(study, folder, len(done), progress)
        try:
            for result in pool.run(chunks, stop):
                computed += tracker.add(result)
        finally:
            tracker.close()
        n_done = tracker.n_done
    interrupted = bool(stop is not None and stop() and n_done < study.n_points)
    result = SweepResult(folder.out, study.n_points, n_done, computed, interrupted,
                         time.perf_counter() - t0, pool.where if missing else "nothing to run")
    if n_done == study.n_points:
        from .outputs import write_outputs

        result.dataset = write_outputs(study, folder, figures)
    return result


def _runs_of(study: Study, p: int) -> list:
    return [(p, m, s) for m in study.methods for s in study.seeds]


def check_version(result: dict) -> None:
    """Refuse the result of a chunk that a worker with another flotilla version computed."""
    from .. import __version__
    from .cluster import ClusterError

    if result["flotilla_version"] != __version__:
        raise ClusterError(f"a worker on {result['host']} runs flotilla "
                           f"{result['flotilla_version']}, this machine {__version__}: "
                           "install the same version everywhere")


class _Points:
    """Collects the runs of each point as chunks return them, writes a point's file when its
    last run is in, and moves the progress bar (points done, total, time left)."""

    def __init__(self, study: Study, folder: StudyFolder, n_done: int, progress: bool):
        self.study, self.folder, self.n_done = study, folder, n_done
        self.pending: dict = {}
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=study.n_points, initial=n_done, unit="point", file=sys.stderr,
                            delay=PROGRESS_DELAY,
                            desc=f"sweep {Path(study.file).stem}", dynamic_ncols=True,
                            bar_format="{desc}: {n}/{total} points |{bar}| "
                                       "[{elapsed} elapsed, {remaining} left]")

    def add(self, result: dict) -> int:
        """Take one chunk's result; the number of its runs that finished."""
        check_version(result)
        n = 0
        for p, m, s, metrics in result["runs"]:
            if metrics["status"] == "interrupted":
                continue  # stopped by a signal: computed again on resume
            runs = self.pending.setdefault(p, {})
            runs[(m, s)] = metrics
            n += 1
            if len(runs) == self.study.runs_per_point:
                self._write(p, runs, result)
        return n

    def _write(self, p: int, runs: dict, result: dict) -> None:
        ordered = [{"method": m, "seed": s, **runs[(m, s)]}
                   for m in self.study.methods for s in self.study.seeds]
        values = self.study.overrides(p)
        self.folder.write_point(p, {"values": values, "runs": ordered,
                                    "host": result["host"],
                                    "chunk_wall_time_s": result["wall_time_s"]})
        del self.pending[p]
        self.n_done += 1
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
