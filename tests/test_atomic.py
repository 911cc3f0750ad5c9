"""Atomic output: the finished file has a plain file's mode, a failed one leaves nothing behind."""

import os

import pytest

from vanpos.io.atomic import atomic_open


def test_finished_file_has_the_umask_mode_and_failed_leaves_nothing(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_open(tmp_path / "a.txt") as handle:
            handle.write("x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        with atomic_open(tmp_path / "b.txt") as handle:
            handle.write("x")
        assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)
    with pytest.raises(RuntimeError):
        with atomic_open(tmp_path / "c.txt") as handle:
            handle.write("half")
            raise RuntimeError("stopped")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]
