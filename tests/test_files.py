"""Result files follow the umask and are synced to disk (issue: nothing lost)."""

from __future__ import annotations

import os
import stat

import pytest

from flotilla.files import atomic_write as _atomic_write


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_follows_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        _atomic_write(tmp_path / "metrics.json", lambda p: open(p, "w").write("{}\n"))
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "metrics.json").st_mode) == mode
    assert (tmp_path / "metrics.json").read_text() == "{}\n"
    assert sorted(os.listdir(tmp_path)) == ["metrics.json"]  # no temporary file left


def test_atomic_write_syncs_file_and_folder(tmp_path, monkeypatch):
    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append(os.path.realpath(f"/proc/self/fd/{fd}"))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    _atomic_write(tmp_path / "result.nc", lambda p: open(p, "wb").write(b"x"))
    assert len(synced) == 2
    assert os.path.basename(synced[0]).startswith(".result.nc.")  # the file, before the rename
    assert synced[1] == os.path.realpath(tmp_path)  # then its folder


def test_failed_write_leaves_the_old_file_whole(tmp_path):
    (tmp_path / "metrics.json").write_text("old\n")

    def broken(p):
        open(p, "w").write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        _atomic_write(tmp_path / "metrics.json", broken)
    assert (tmp_path / "metrics.json").read_text() == "old\n"
    assert sorted(os.listdir(tmp_path)) == ["metrics.json"]
