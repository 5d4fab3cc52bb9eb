"""Writing files so that nothing is lost: a temporary file and a rename (a crash of the
process never leaves a truncated file), the mode the umask gives a new file, and fsync of the
file and its folder (a crash of the machine keeps it too)."""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

#: Every file access of flotilla through netCDF4 or xarray holds it: the HDF5 library under
#: netCDF4 is not thread-safe, and netCDF4 releases the GIL in its calls, so runs streamed
#: into folders from threads of one process (``flotilla paper``'s methods) crashed writing
#: their files at the same moment. Calls through netCDF4 alone take it with
#: :func:`hdf5_lock`; calls through xarray (which takes its own lock for HDF5 inside) take
#: this lock alone.
HDF5_LOCK = threading.RLock()
_DEPTH = threading.local()


def umask() -> int:
    """The process's file-mode creation mask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Write ``path`` through ``write(tmp)`` into a temporary file beside it, then rename: a
    crash of the process never leaves a truncated file. The file gets the mode a new file
    gets under the umask (0644 under 022; ``mkstemp`` alone would leave 0600), and the file
    and its folder are fsynced before and after the rename, so a crash of the machine does
    not lose it either."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~umask())
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def fsync_dir(folder: Path) -> None:
    """fsync a folder (its entry of a renamed file); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


__all__ = ["atomic_write", "fsync_dir", "umask", "HDF5_LOCK", "hdf5_lock"]


@contextmanager
def hdf5_lock():
    """Hold :data:`HDF5_LOCK` for calls through netCDF4 alone, and, in the outermost such
    block of a thread, xarray's lock for HDF5 as well when xarray is loaded (so that a lazy
    read of a dataset through xarray in another thread waits too; xarray's lock is not
    reentrant). xarray is not imported for it. Do not call xarray inside it."""
    with HDF5_LOCK:
        depth = getattr(_DEPTH, "n", 0)
        locks = sys.modules.get("xarray.backends.locks") if depth == 0 else None
        _DEPTH.n = depth + 1
        try:
            if locks is None:
                yield
            else:
                with locks.HDF5_LOCK:
                    yield
        finally:
            _DEPTH.n = depth

