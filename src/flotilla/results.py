"""Labelled results: :func:`simulate` runs a scenario and returns a :class:`Result` holding an
xarray Dataset (dims ``time``, ``agent``, ``axis``, ``xy``) and the metrics; :meth:`Result.save`
writes ``metrics.json`` and ``result.nc`` (NetCDF4) atomically; :func:`load` reads a result back.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from .dataset import (INTEGRAL_COLUMNS, RESULT_FORMAT, VARIABLES, Result, check_format, from_file,
                      scenario_attrs, to_dataset, upgrade)
from .engine.loop import initial_state, integrate
from .faults import describe
from .files import HDF5_LOCK
from .scenario import Scenario, load_scenario

if TYPE_CHECKING:
    import xarray as xr


#: A streamed run's result up to this size is read into memory at the end (and the file
#: closed); a larger one stays open, read lazily (``Result.close()`` closes it).
EAGER_BYTES = 256 * 2**20


def simulate(scenario: Scenario | str | Path, method: str | None = None,
             progress: Callable[[float, float], None] | None = None,
             chunk_steps: int = 2000, *, faults=(),
             stop: Callable[[], bool] | None = None,
             out: str | Path | None = None) -> Result:
    """Run a scenario (a :class:`Scenario`, a TOML path or a bundled name).

    ``method`` overrides ``simulation.method``. ``progress``: True shows a progress bar on
    stderr, False or None nothing, a callable ``progress(t, T)`` is called at every chunk
    boundary. Failures during the run
    are results: the returned :class:`Result` has ``status == "failed"`` and keeps everything
    up to the event. ``faults`` are injected faults (:mod:`flotilla.faults`). ``stop()`` is
    asked at every chunk boundary; True ends the run there with ``status == "interrupted"``.

    ``out``, when given, is the run's folder: the samples are streamed into it as the run
    goes and checkpoints written every ``simulation.checkpoint_interval`` seconds
    (:mod:`flotilla.stream`), so memory does not grow with the duration and a killed run
    loses at most the last flush; at the end ``result.nc`` and ``metrics.json`` are written
    there, and the result's dataset is read from that file when ``result.dataset`` is first
    used (into memory up to EAGER_BYTES = 256 MiB; a larger file is read lazily and kept open
    until ``Result.close()``): a caller that needs only ``result.metrics`` never imports
    xarray. Reading it after the file was removed or replaced (a resume of the folder, another
    run into it) raises :class:`~flotilla.errors.ResultError` instead of giving that file's
    data. :func:`resume` continues an unfinished folder.
    """
    from . import __version__

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if method is not None:
        scenario = scenario.with_method(method)
    p, w = scenario.params()
    ini = scenario.initial()
    with _compiling() as compile_s:
        x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"],
                           ini["vsp_velocity"])
    if out is None:
        raw = _integrate(scenario, p, w, x0, progress, chunk_steps, faults, stop)
        metrics = _metrics(raw, scenario, p, faults, __version__, compile_s[0])
        ds = to_dataset(raw.record, scenario, metrics, __version__)
        return Result(ds, metrics, raw.failure)
    from .stream import RunFolder

    folder = RunFolder.create(out, scenario, [describe(f) for f in faults], __version__)
    return _streamed(folder, scenario, p, w, x0, progress, chunk_steps, faults, stop, None,
                     compile_s[0])


def resume(folder: str | Path, progress: Callable[[float, float], None] | None = None,
           chunk_steps: int = 2000, *, faults=(), stop: Callable[[], bool] | None = None,
           scenario: Scenario | str | Path | None = None) -> Result:
    """Continue the run of a folder that a kill or a signal stopped (``metrics.json`` says
    running or interrupted), from its last checkpoint (from the start if it had none): the
    result equals that of a run that never stopped, bit for bit (but for wall times).

    The scenario comes from the folder; ``scenario``, when given, must be the same one (else
    :class:`~flotilla.errors.CheckpointError`), and so must ``faults``.
    """
    from . import __version__
    from .errors import CheckpointError
    from .stream import RunFolder, fingerprint

    rf = RunFolder.reopen(folder, __version__)
    sc = rf.scenario()
    described = [describe(f) for f in faults]
    if fingerprint(sc, described) != rf.header["fingerprint"]:
        raise CheckpointError(Path(folder) / "metrics.json", "faults", described,
                              f"{rf.header['faults']!r}, the faults the run was started with")
    if scenario is not None:
        given = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        given = given.with_method(sc.method)
        if fingerprint(given, described) != rf.header["fingerprint"]:
            raise CheckpointError(Path(folder) / "metrics.json", "scenario", given.source,
                                  f"the scenario the run was started with ({sc.name}, "
                                  f"{sc.source}, method {sc.method}); resume without naming "
                                  "a scenario, or start a new run in another folder")
    snap = rf.load_checkpoint()
    rf.restart(snap)
    p, w = sc.params()
    ini = sc.initial()
    with _compiling() as compile_s:  # also compiles (or loads) the engine before the run
        x0 = initial_state(p, ini["pose"], ini["velocity"], ini["vsp_position"],
                           ini["vsp_velocity"])
    return _streamed(rf, sc, p, w, None if snap is not None else x0, progress, chunk_steps,
                     faults, stop, snap, compile_s[0])


def _integrate(scenario, p, w, x0, progress, chunk_steps, faults, stop, **stream):
    from .progress import resolve

    sim = scenario["simulation"]
    update, close = resolve(progress, sim["duration"], f"{scenario.name} {scenario.method}")
    try:
        return integrate(p, w, x0, sim["dt"], sim["duration"], sim["save_interval"], update,
                         chunk_steps, faults=faults, stop=stop, **stream)
    finally:
        close()


class _compiling:
    """``with _compiling() as s:`` times the block into ``s[0]`` when the engine's compiled
    entry point is not yet loaded in this process (the block then compiles it, or loads it
    from Numba's on-disk cache); 0.0 otherwise."""

    def __enter__(self):
        from .engine.loop import run_chunk

        self.fresh = not run_chunk.signatures
        self.box = [0.0]
        self.t0 = time.perf_counter()
        return self.box

    def __exit__(self, *exc):
        if self.fresh:
            self.box[0] = time.perf_counter() - self.t0


def _metrics(raw, scenario, p, faults, version, compile_s: float = 0.0) -> dict:
    from .metrics import compute

    status = ("failed" if raw.failure is not None else "interrupted" if raw.interrupted
              else "completed")
    metrics = compute(raw, scenario, raw.params or p, scenario["simulation"]["dt"], status)
    metrics["faults"] = [describe(f) for f in faults]
    metrics["flotilla_version"] = version
    metrics["compile_time_s"] = float(compile_s)
    metrics["result_format"] = RESULT_FORMAT
    return metrics


def _streamed(folder, scenario, p, w, x0, progress, chunk_steps, faults, stop, snap,
              compile_s: float = 0.0) -> Result:
    """Run (or go on with) a run whose samples stream into ``folder`` (a RunFolder)."""
    sim = scenario["simulation"]
    steps = int(round(sim["checkpoint_interval"] / sim["dt"]))
    raw = _integrate(scenario, p, w, x0, progress, chunk_steps, faults, stop,
                     sink=folder.samples, checkpoint=folder.checkpoint, checkpoint_steps=steps,
                     resume=snap)
    metrics = _metrics(raw, scenario, p, faults, folder.header["flotilla_version"], compile_s)
    folder.finish(metrics, scenario)
    return Result(None, metrics, raw.failure,
                  read=partial(_read_streamed, folder.out, _identity(folder.out / "result.nc")))


def _identity(path: Path) -> tuple:
    """What tells one file from its replacement: inode, size and modification time."""
    st = path.stat()
    return st.st_ino, st.st_size, st.st_mtime_ns


def _read_streamed(out: Path, written: tuple) -> xr.Dataset:
    """The dataset of a streamed run's ``result.nc`` (``written``: its :func:`_identity` when
    the run wrote it): read into memory (and the file closed) up to EAGER_BYTES, else opened
    lazily. A file removed or replaced since (a resume, a rerun with --force) is refused
    rather than read as this run's."""
    import xarray as xr

    from .errors import ResultError

    path = out / "result.nc"
    try:
        now = _identity(path)
    except FileNotFoundError:
        raise ResultError(path, "removed since the run wrote it: this result's dataset is "
                          "read from its file on first use of result.dataset") from None
    if now != written:
        raise ResultError(path, "replaced since the run wrote it (a resume or another run "
                          "into the folder?): flotilla.load(folder) reads the file as it is "
                          "now") from None
    with HDF5_LOCK:  # flotilla.files: one HDF5 access at a time in this process
        ds = xr.open_dataset(path, engine="netcdf4", decode_times=False)
        if path.stat().st_size <= EAGER_BYTES:  # read it and close the file
            with ds:
                ds = ds.load()
    return from_file(ds)


def _warn_if_unfinished(folder: Path) -> None:
    """A result.nc beside a metrics.json that still says running: the run was killed while it
    wrote its final files (result.nc is whole; its metrics are not written)."""
    import json
    import warnings

    from .errors import IncompleteRunWarning

    try:
        status = json.loads((folder / "metrics.json").read_text()).get("status")
    except (OSError, ValueError):
        return
    if status == "running":
        warnings.warn(IncompleteRunWarning(
            f"{folder}: metrics.json still says running: the run was stopped while writing its "
            f"final files; result.nc is whole, flotilla run --resume {folder} writes the "
            "metrics"), stacklevel=3)


def load(path: str | Path) -> xr.Dataset:
    """Read a ``result.nc`` (or a folder holding one) back as an xarray Dataset.

    The folder of a run that did not finish (killed, or still running: no ``result.nc`` yet,
    part files in ``parts/``) loads too, with everything flushed so far, its ``status``
    attribute ``"killed"`` or ``"running"`` and an
    :class:`~flotilla.errors.IncompleteRunWarning`."""
    path = Path(path)
    if path.is_dir():
        if not (path / "result.nc").exists() and (path / "parts").is_dir():
            from .stream import load_unfinished, read_header, sample_axis

            if sample_axis(read_header(path)) == 1:
                from .batch import load_unfinished_batch

                return load_unfinished_batch(path)
            return load_unfinished(path)
        _warn_if_unfinished(path)
        if not (path / "result.nc").exists():
            from .errors import ResultError
            from .params import METHODS

            subs = [m for m in METHODS if (path / m / "result.nc").exists()]
            raise ResultError(path, (f"a flotilla paper folder: load {path / subs[0]} (or "
                                     f"{', '.join(subs[1:])})") if subs else
                              "no result.nc here (expected the folder of a flotilla run)")
        path = path / "result.nc"
    import xarray as xr

    with HDF5_LOCK, xr.open_dataset(path, engine="netcdf4", decode_times=False) as ds:
        check_format(ds.attrs, path)
        return upgrade(from_file(ds.load()))


__all__ = ["Result", "simulate", "resume", "load", "to_dataset", "scenario_attrs", "VARIABLES",
           "INTEGRAL_COLUMNS"]
