"""Run folders that lose nothing: streamed part files, checkpoints, resume, consolidation.

A run into a folder (``flotilla run``, ``simulate(..., out=DIR)``) writes, while it runs:

``metrics.json``
    ``status: "running"`` and what is needed to resume (the scenario as given, the method,
    the faults, the flotilla version, the process id), from the first moment.
``parts/part-NNNNNNNNNN.npz``
    the saved samples, in pieces: NNNNNNNNNN is the index of a piece's first sample. A piece
    is written to a hidden temporary file and renamed, so every ``part-*.npz`` present is
    whole whatever happens to the process. Samples are flushed at least every
    :data:`FLUSH_SECONDS` of wall time, before every checkpoint and at the end.
``checkpoint.npz``
    the complete state of the run every ``simulation.checkpoint_interval`` simulated seconds
    and when a signal stops it (:class:`flotilla.engine.loop.Snapshot`: engine state,
    parameters, monitors, obstacle-flag runs, step count, faults applied, samples saved, wall
    time), written atomically and fsynced together with the parts before it.

Why part files and not appending to one NetCDF/HDF5 file: HDF5 updates its metadata in place,
so a process killed in the middle of an append can leave the whole file unreadable; a part
that is renamed into place is either absent or whole, and NumPy's ``.npz`` is cheap to write
and needs nothing beyond NumPy. At the end the parts are consolidated into ``result.nc``
(one NetCDF4 file, written part by part so memory stays bounded, then renamed), and
``metrics.json`` gets the final metrics. The parts and the checkpoint are then deleted,
except after an interruption (``status: "interrupted"``): they stay so that
``flotilla run --resume DIR`` can continue.

A killed run's folder (``metrics.json`` still says running, no ``result.nc``) loads with
:func:`load_unfinished` (called by :func:`flotilla.load`): everything in the parts, with an
:class:`~flotilla.errors.IncompleteRunWarning` and ``status`` ``"killed"`` (or
``"running"`` while the process that writes it is alive).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import socket
import time as _time
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np

from .dataset import VARIABLES, record_values, to_dataset, write_file
from .engine.layout import Monitor, Record
from .engine.loop import Snapshot
from .errors import CheckpointError, IncompleteRunWarning, ResultError
from .files import atomic_write, fsync_dir, hdf5_lock
from .params import Params

PARTS = "parts"
CHECKPOINT = "checkpoint.npz"
METRICS = "metrics.json"
RESULT = "result.nc"
#: The header format of a checkpoint (refused when it differs).
CHECKPOINT_FORMAT = "flotilla-checkpoint-1"
#: Samples are written out at least this often (seconds of wall time) ...
FLUSH_SECONDS = 0.5
#: ... and whenever this many bytes of samples wait in memory.
FLUSH_BYTES = 16 * 2**20
#: Samples per HDF5 chunk along time in result.nc: at most this many, and at most
#: CHUNK_BYTES in the largest variable.
CHUNK_SAMPLES = 1024
CHUNK_BYTES = 4 * 2**20


def fingerprint(scenario, faults_described: list) -> str:
    """sha256 of what makes a run: the scenario as given (with the method) and the faults.
    ``simulation.checkpoint_interval`` is left out: it does not change the results."""
    given = json.loads(json.dumps(scenario.given))
    given.get("simulation", {}).pop("checkpoint_interval", None)
    text = json.dumps({"scenario": given, "method": scenario.method, "faults": faults_described},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _write_npz(path: Path, arrays: dict, sync: bool) -> None:
    """Write arrays to ``path`` through a hidden temporary file and a rename."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = buf.getvalue()
    if sync:
        atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
        return
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunFolder:
    """The folder of one run while it runs: :meth:`samples` is the loop's sink,
    :meth:`checkpoint` its checkpoint callback, :meth:`finish` writes the final files."""

    def __init__(self, out: Path, header: dict):
        self.out = Path(out)
        self.header = header
        #: the samples' axis of a part: 0, or 1 for a batch (scenario, time, ...)
        self.axis = sample_axis(header)
        self.parts = self.out / PARTS
        self._buffer: list = []
        self._bytes = 0
        self._last_flush = _time.perf_counter()
        self._unsynced: list[Path] = []
        self.saved = 0  # samples written to parts

    # -- starting and reopening ---------------------------------------------------------------

    @classmethod
    def start(cls, out, header: dict) -> "RunFolder":
        """Start a run folder: ``metrics.json`` = ``header`` (status running), an empty
        ``parts/``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if (out / PARTS).exists():
            shutil.rmtree(out / PARTS)
        (out / CHECKPOINT).unlink(missing_ok=True)
        (out / RESULT).unlink(missing_ok=True)
        (out / PARTS).mkdir()
        header = {"status": "running", **header, "pid": os.getpid(),
                  "host": socket.gethostname(), "started": _time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        text = json.dumps(header, indent=2, allow_nan=False)
        atomic_write(out / METRICS, lambda path: Path(path).write_text(text + "\n"))
        return cls(out, header)

    @classmethod
    def create(cls, out, scenario, faults_described: list, version: str) -> "RunFolder":
        """Start the folder of a single run."""
        sim = scenario["simulation"]
        header = {
            "status": "running", "format": "flotilla-run", "flotilla_version": version,
            "method": scenario.method, "n_agents": scenario.n_agents,
            "duration": float(sim["duration"]), "dt": float(sim["dt"]),
            "save_interval": float(sim["save_interval"]),
            "checkpoint_interval": float(sim["checkpoint_interval"]),
            "scenario_name": scenario.name, "scenario_source": scenario.source,
            "scenario_text": scenario.text, "scenario_given": scenario.given,
            "faults": faults_described, "fingerprint": fingerprint(scenario, faults_described),
        }
        return cls.start(out, header)

    @classmethod
    def reopen(cls, out, version: str) -> "RunFolder":
        """The folder of a killed or interrupted run, to resume it (refuses what cannot be)."""
        out = Path(out)
        metrics = read_header(out)
        if "resume" in metrics:  # an interrupted run (or batch) keeps its header there
            status, header = "interrupted", metrics["resume"]
        else:
            status, header = metrics.get("status"), metrics
        if status not in ("running", "interrupted"):
            raise CheckpointError(out / METRICS, "status", status,
                                  "'running' (killed) or 'interrupted': only an unfinished run "
                                  "can be resumed")
        if "scenario_given" not in header and "scenarios_given" not in header:
            raise CheckpointError(out / METRICS, "resume", "<missing>",
                                  "the run header a streamed run writes (this folder was "
                                  "written by Result.save or an older flotilla)")
        if not (out / PARTS).is_dir():
            raise CheckpointError(out / PARTS, "parts", "<missing>",
                                  "the folder of the part files the run wrote")
        have = header.get("flotilla_version")
        if have != version:
            raise CheckpointError(out / METRICS, "flotilla_version", have,
                                  f"{version!r} (this flotilla): a run resumes only with the "
                                  "version that started it; run it again from the start")
        if status == "running" and unfinished_status(header) == "running" \
                and header.get("pid") != os.getpid():
            raise CheckpointError(out / METRICS, "pid", header["pid"],
                                  "a process that is no longer running (this run is still "
                                  "being written by it)")
        rf = cls(out, header)
        return rf

    def scenario(self):
        """The scenario of the run, rebuilt from the header."""
        from .scenario import from_dict

        h = self.header
        return from_dict(h["scenario_given"], file=h["scenario_source"],
                         text=h["scenario_text"], name=h["scenario_name"])

    def restart(self, snapshot: Snapshot | None) -> None:
        """Drop the parts after ``snapshot`` (all of them without one) and mark the folder
        running again (the new process's id)."""
        keep = snapshot.saved_samples if snapshot is not None else 0
        remove_temporaries(self.out)
        count = 0
        for part in part_files(self.out):
            if first_sample(part) >= keep:
                part.unlink()
                continue
            try:
                with np.load(part, allow_pickle=False) as z:
                    count += int(z["time"].shape[self.axis])
            except UNREADABLE as exc:
                raise CheckpointError(part, "<file>", "<unreadable>",
                                      f"a readable part file ({type(exc).__name__}: {exc}); "
                                      "run again from the start") from None
        if count != keep:
            raise CheckpointError(self.out / CHECKPOINT, "saved_samples", keep,
                                  f"{count} (the samples in the part files before it); the "
                                  "parts do not match the checkpoint: run again from the start")
        self.saved = keep
        for name in (RESULT, "metrics.csv"):  # an interrupted run's: the parts hold it
            (self.out / name).unlink(missing_ok=True)
        if snapshot is None:
            (self.out / CHECKPOINT).unlink(missing_ok=True)
        self.header.update(status="running", pid=os.getpid(), host=socket.gethostname())
        self.header.pop("resumed", None)
        text = json.dumps(self.header, indent=2, allow_nan=False)
        atomic_write(self.out / METRICS, lambda path: Path(path).write_text(text + "\n"))

    # -- while running ------------------------------------------------------------------------

    @property
    def received(self) -> int:
        """Samples given to :meth:`samples` so far (written or waiting in memory)."""
        return self.saved + sum(r.time.shape[self.axis] for r in self._buffer)

    def samples(self, rec: Record) -> None:
        """The loop's sink: keep ``rec`` and flush when due."""
        if rec.time.shape[self.axis]:
            self._buffer.append(rec)
            self._bytes += sum(a.nbytes for a in rec)
        if (self._bytes >= FLUSH_BYTES
                or _time.perf_counter() - self._last_flush >= FLUSH_SECONDS):
            self.flush()

    def flush(self) -> None:
        """Write the samples waiting in memory as one part file."""
        self._last_flush = _time.perf_counter()
        if not self._buffer:
            return
        rec = (_concat(self._buffer, self.axis) if len(self._buffer) > 1 else self._buffer[0])
        path = self.parts / f"part-{self.saved:010d}.npz"
        _write_npz(path, rec._asdict(), sync=False)
        self._unsynced.append(path)
        self.saved += rec.time.shape[self.axis]
        self._buffer, self._bytes = [], 0

    def checkpoint(self, snap: Snapshot) -> None:
        """The loop's checkpoint callback: :meth:`save_checkpoint` of a Snapshot."""
        head = {"steps": int(snap.steps), "faults_done": int(snap.faults_done),
                "saved_samples": int(snap.saved_samples),
                "wall_time_s": float(snap.wall_time_s),
                "random_state": {"counter": int(snap.steps)}}
        arrays = {"state": snap.state,
                  "active_runs": np.array(snap.active_runs, np.int64).reshape(-1, 2)}
        arrays.update({f"monitor.{k}": v for k, v in snap.monitor._asdict().items()})
        arrays.update(_params_arrays(snap.params))
        self.save_checkpoint(head, arrays)

    def save_checkpoint(self, head: dict, arrays: dict) -> None:
        """Flush, fsync the parts, then write ``checkpoint.npz`` (``head`` as JSON beside the
        arrays, with the format, version and fingerprint that a resume checks) atomically and
        fsynced."""
        self.flush()
        for path in self._unsynced:
            fsync_dir(path)
        if self._unsynced:
            fsync_dir(self.parts)
        self._unsynced = []
        head = {"format": CHECKPOINT_FORMAT, "flotilla_version": self.header["flotilla_version"],
                "fingerprint": self.header["fingerprint"], **head}
        _write_npz(self.out / CHECKPOINT, {"header": np.array(json.dumps(head)), **arrays},
                   sync=True)

    def read_checkpoint(self) -> tuple[dict, dict] | None:
        """(header, arrays) of the folder's checkpoint, checked to belong to its run (None
        when it was killed before its first checkpoint)."""
        path = self.out / CHECKPOINT
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                head = json.loads(str(z["header"]))
                arrays = {k: z[k] for k in z.files}
        except UNREADABLE as exc:
            raise CheckpointError(path, "<file>", "<unreadable>",
                                  f"a readable checkpoint ({type(exc).__name__}: {exc}); "
                                  "delete it to run again from the start") from None
        for key, want in (("format", CHECKPOINT_FORMAT),
                          ("flotilla_version", self.header["flotilla_version"]),
                          ("fingerprint", self.header["fingerprint"])):
            if head.get(key) != want:
                raise CheckpointError(path, key, head.get(key),
                                      f"{want!r} (the run of this folder): this checkpoint "
                                      "belongs to another run or another flotilla version")
        return head, arrays

    def load_checkpoint(self) -> Snapshot | None:
        """The run's checkpoint as a Snapshot (None when it has none yet)."""
        got = self.read_checkpoint()
        if got is None:
            return None
        head, arrays = got
        params = _params_of(arrays)
        monitor = Monitor(*[arrays[f"monitor.{k}"] for k in Monitor._fields])
        runs = [[int(a), int(b)] for a, b in arrays["active_runs"]]
        return Snapshot(head["steps"], arrays["state"], params, monitor, runs,
                        head["faults_done"], head["saved_samples"], head["wall_time_s"])

    # -- the end ------------------------------------------------------------------------------

    def finish(self, metrics: dict, scenario) -> None:
        """Write ``result.nc`` from the parts and the final ``metrics.json``; delete the
        parts and the checkpoint unless the run was interrupted (then they allow resuming)."""
        self.flush()
        try:
            atomic_write(self.out / RESULT, lambda path: consolidate(self.out, path, scenario,
                                                                      metrics))
        except RuntimeError as exc:  # netCDF4 reports a full disk as "NetCDF: HDF error"
            raise OSError(f"{self.out / RESULT}: {exc} (is the disk full? the part files are "
                          f"kept: flotilla run --resume {self.out} writes it again)") from exc
        if metrics["status"] == "interrupted":  # what --resume needs, kept with the metrics
            metrics = {**metrics, "resume": {k: v for k, v in self.header.items()
                                             if k != "status"}}
        text = json.dumps(metrics, indent=2, allow_nan=False)
        atomic_write(self.out / METRICS, lambda path: Path(path).write_text(text + "\n"))
        if metrics["status"] != "interrupted":
            shutil.rmtree(self.parts, ignore_errors=True)
            (self.out / CHECKPOINT).unlink(missing_ok=True)
        remove_temporaries(self.out)


#: What reading a damaged .npz can raise (a truncated zip, an empty file, a missing array).
UNREADABLE = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)
_PART_NAME = re.compile(r"part-(\d{10})\.npz")


def sample_axis(header: dict) -> int:
    """The samples' axis in the parts of a folder: 1 for a batch (scenario first), else 0."""
    return 1 if header.get("format") == "flotilla-batch" else 0


def _concat(records: list, axis: int) -> Record:
    return Record(*[np.concatenate([getattr(r, f) for r in records], axis=axis)
                    for f in Record._fields])


def _scalar(a: np.ndarray):
    return a.item() if a.ndim == 0 else a


def _params_arrays(p: Params) -> dict:
    """The checkpoint's arrays of Params: ``params.<field>``; a field that is None is left
    out (its default comes back), the path table (a NamedTuple) is stacked as (9, n)."""
    out = {}
    for k, v in p._asdict().items():
        if v is None:
            continue
        out[f"params.{k}"] = np.stack([np.asarray(a) for a in v]) if k == "path" else \
            np.asarray(v)
    return out


def _params_of(arrays) -> Params:
    """Params back from :func:`_params_arrays`."""
    from .formation.paths import PathTable

    values = {}
    for k in Params._fields:
        key = f"params.{k}"
        if key not in arrays:
            continue  # None in the run
        a = arrays[key]
        values[k] = PathTable(*[np.ascontiguousarray(r) for r in a]) if k == "path" else \
            _scalar(a)
    return Params(**values)


def part_files(out: Path) -> list[Path]:
    """The part files of a folder in order (names not of the form part-NNNNNNNNNN.npz are
    not parts and are left alone)."""
    return sorted(p for p in (Path(out) / PARTS).glob("part-*.npz")
                  if _PART_NAME.fullmatch(p.name))


def first_sample(part: Path) -> int:
    return int(_PART_NAME.fullmatch(part.name).group(1))


def remove_temporaries(out: Path) -> None:
    """Delete the hidden temporary files a killed write leaves (``.NAME.*.tmp``) in the
    folder and in its parts/."""
    for folder in (Path(out), Path(out) / PARTS):
        if folder.is_dir():
            for tmp in folder.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)


def _read_part(path: Path) -> Record:
    with np.load(path, allow_pickle=False) as z:
        return Record(*[z[f] for f in Record._fields])


def read_parts(out: Path, axis: int = 0) -> tuple[Record | None, list[str]]:
    """(all samples of the part files, problems): stops at the first part that is unreadable
    or does not follow on from the one before. ``axis``: the samples' axis (1 for a batch)."""
    records, problems, count = [], [], 0
    for part in part_files(out):
        first = first_sample(part)
        if first != count:
            problems.append(f"{part.name}: starts at sample {first}, expected {count}")
            break
        try:
            rec = _read_part(part)
        except UNREADABLE as exc:
            problems.append(f"{part.name}: unreadable ({type(exc).__name__}: {exc})")
            break
        records.append(rec)
        count += rec.time.shape[axis]
    return (_concat(records, axis) if records else None), problems


def consolidate(out: Path, path: str, scenario, metrics: dict) -> None:
    """Write the parts of ``out`` into one NetCDF4 file at ``path``, one part at a time (the
    first with the variables and their attributes, :func:`~flotilla.dataset.write_file`; the
    rest appended along the unlimited ``time`` dimension), so memory holds one part at most.
    netCDF4 alone writes it: no xarray (whose import costs 0.5 s) in a run that needs only
    the file."""
    import netCDF4

    parts = part_files(out)
    total = 0
    for part in parts:
        with np.load(part) as z:
            total += z["time"].shape[0]
    first = _read_part(parts[0])
    # Chunks of up to CHUNK_SAMPLES samples along time: the library's default for an
    # unlimited dimension makes small chunks, whose index costs more than the data in a
    # short run.
    per_sample = 8 * 3 * scenario.n_agents  # bytes of one sample of the largest variable
    most = max(1, min(CHUNK_SAMPLES, CHUNK_BYTES // per_sample))
    pieces = max(1, -(-total // most))
    chunk = max(1, -(-total // pieces))  # equal chunks: the last one is not mostly empty
    write_file(path, first, scenario, metrics, metrics["flotilla_version"], chunk)
    j = first.time.size
    with hdf5_lock(), netCDF4.Dataset(path, "a") as nc:
        # HDF5 keeps written chunks in a cache of 64 MiB per variable by default, so a long
        # run's result would sit in memory until the file is closed: two chunks suffice for
        # writing along time.
        for name in ["time", *VARIABLES]:
            nc[name].set_var_chunk_cache(size=2 * chunk * per_sample + 4096, nelems=61,
                                         preemption=1.0)
        for part in parts[1:]:
            rec = _read_part(part)
            m = rec.time.size
            nc["time"][j:j + m] = rec.time
            for name in VARIABLES:
                nc[name][j:j + m] = record_values(rec, name)
            j += m


def read_header(out: Path) -> dict:
    path = Path(out) / METRICS
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultError(path, "missing: not the folder of a flotilla run") from None
    except (OSError, ValueError) as exc:
        raise ResultError(path, f"not readable as JSON ({exc})") from None


def unfinished_status(header: dict) -> str:
    """``"running"`` while the process that writes the folder is alive, else ``"killed"``."""
    pid = header.get("pid")
    if (isinstance(pid, int) and pid > 0 and header.get("host") == socket.gethostname()
            and _process_alive(pid)):
        return "running"
    return "killed"


def unfinished_parts(out: Path) -> tuple[dict, Record, str]:
    """(header, samples of the part files, status) of a run that did not finish; warns
    (:class:`~flotilla.errors.IncompleteRunWarning`) with what was found."""
    out = Path(out)
    header = read_header(out)
    header = header.get("resume", header)  # killed while resuming an interrupted run
    axis = sample_axis(header)
    rec, problems = read_parts(out, axis)
    if rec is None:
        raise ResultError(out, "the run did not finish and wrote no samples yet "
                          + (f"({'; '.join(problems)})" if problems else "(parts/ is empty)"))
    status = unfinished_status(header)
    has_ck = (out / CHECKPOINT).exists()
    last = float(np.nanmax(rec.time[..., -1]))
    warnings.warn(IncompleteRunWarning(
        f"{out}: the run did not finish (status {status!r}); loaded {rec.time.shape[axis]} "
        f"samples up to t = {last:g} s of {header['duration']:g} s from the part files"
        + (f" ({'; '.join(problems)})" if problems else "")
        + (f"; flotilla run --resume {out} continues it" if status == "killed" else "")
        + ("" if has_ck or status != "killed" else " (from the start: no checkpoint yet)")),
        stacklevel=4)
    return header, rec, status


def load_unfinished(out: Path):
    """The samples of a run that did not finish (killed, or still running) as the Dataset a
    finished run would give up to its last flushed part, with status ``"killed"`` or
    ``"running"``; warns (:class:`~flotilla.errors.IncompleteRunWarning`)."""
    header, rec, status = unfinished_parts(out)
    metrics = {"status": status, "failure": None, "faults": header.get("faults", [])}
    return to_dataset(rec, RunFolder(out, header).scenario(), metrics,
                      header["flotilla_version"])


__all__ = ["RunFolder", "load_unfinished", "unfinished_parts", "read_parts", "consolidate", "fingerprint",
           "FLUSH_SECONDS", "FLUSH_BYTES"]
