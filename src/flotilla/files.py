"""Writing files so that nothing is lost: a temporary file and a rename (a crash of the
process never leaves a truncated file), the mode the umask gives a new file, and fsync of the
file and its folder (a crash of the machine keeps it too)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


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


__all__ = ["atomic_write", "fsync_dir", "umask"]
