"""Running chunks on a Dask distributed cluster (the ``distributed`` extra).

Each chunk is one task, ``client.submit(run_chunk, chunk)``: a worker builds the chunk's
scenarios and runs them in one call of the compiled batch on one thread (a worker with n
threads runs n chunks at once), then returns plain dicts of metrics; the results are
gathered as they finish (``distributed.as_completed``). Workers import flotilla themselves,
so they need the same flotilla (and Python packages) as the machine that starts the sweep;
Numba compiles for each worker's CPU (from its own on-disk cache), and the metrics are
bit-identical to a local run on the same CPU model (tested).
"""

from __future__ import annotations

import time
from typing import Callable, Iterator

from ..errors import ArgumentError, FlotillaError
from .runner import Chunk, run_chunk

#: Seconds to wait for the scheduler to answer and for a first worker.
CONNECT_TIMEOUT = 30.0


class ClusterError(FlotillaError, RuntimeError):
    """A task failed on the cluster (a worker died, or could not import flotilla); the
    points finished before it are kept."""


def _distributed(address: str):
    try:
        import distributed
    except ImportError:
        raise ArgumentError("--scheduler", address, "a Dask cluster needs the distributed "
                            "package, which is not installed here: pip install "
                            "'flotilla[distributed]'") from None
    return distributed


class DaskPool:
    """Chunks as tasks on the Dask cluster whose scheduler is at ``address``
    (``tcp://host:port``), or on an existing ``distributed.Client`` passed as ``client``."""

    def __init__(self, address: str | None = None, client=None,
                 timeout: float | None = None):
        self.address = address if client is None else client.scheduler.address
        self._distributed = _distributed(str(self.address))
        self._given = client
        self.client = client
        self.timeout = CONNECT_TIMEOUT if timeout is None else timeout
        self.slots = 0
        self.where = f"the Dask cluster at {self.address}"

    def __enter__(self) -> "DaskPool":
        if self.client is None:
            try:
                self.client = self._distributed.Client(self.address, timeout=self.timeout,
                                                       set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ArgumentError("--scheduler", self.address, "the address of a running "
                                    f"Dask scheduler, tcp://HOST:PORT ({exc})") from None
        try:
            self.client.wait_for_workers(1, timeout=self.timeout)
        except TimeoutError:
            self.__exit__()
            raise ArgumentError("--scheduler", self.address, "a scheduler with at least one "
                                f"worker (none joined in {self.timeout:g} s)") from None
        workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
        self.slots = sum(w["nthreads"] for w in workers)
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None and self._given is None:
            self.client.close()
            self.client = None

    def run(self, chunks: list[Chunk], stop: Callable[[], bool] | None = None) -> Iterator[dict]:
        """Each chunk's result as it finishes; after ``stop()`` the remaining tasks are
        cancelled."""
        d = self._distributed
        futures = [self.client.submit(run_chunk, c, 1, pure=False) for c in chunks]
        done = d.as_completed(futures, loop=self.client.loop)
        try:
            while not done.is_empty():
                if stop is not None and stop():
                    break
                if not done.has_ready():
                    time.sleep(0.05)
                    continue
                fut = next(done)
                try:
                    result = fut.result()
                except Exception as exc:  # the worker's error, re-raised here
                    raise ClusterError(f"a task failed on {self.where}: "
                                       f"{type(exc).__name__}: {exc}") from None
                fut.release()
                yield result
        finally:
            self.client.cancel([f for f in futures if not f.done()])


def open_pool(scheduler=None, threads: int | None = None):
    """The pool a study runs on: :class:`DaskPool` for a scheduler address (or a
    ``distributed.Client``), else :class:`~flotilla.studies.runner.LocalPool` with
    ``threads``."""
    from .runner import LocalPool

    if scheduler is None:
        return LocalPool(threads)
    if isinstance(scheduler, str):
        return DaskPool(scheduler)
    if hasattr(scheduler, "submit"):
        return DaskPool(client=scheduler)
    if hasattr(scheduler, "scheduler_address"):  # a LocalCluster or another deployed cluster
        return DaskPool(scheduler.scheduler_address)
    raise ArgumentError("scheduler", scheduler, "None (this machine), a scheduler address "
                        "tcp://HOST:PORT, a distributed.Client or a cluster object")
