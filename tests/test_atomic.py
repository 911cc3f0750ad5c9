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


def test_a_full_disk_names_the_file_it_was_writing(tmp_path):
    """A write to a full disk raises an OSError that names no file (``ENOSPC``): it comes out naming the file,
    so that the command line's message says where, and the temporary file is gone."""
    import errno

    target = tmp_path / "smoothed.csv"
    with pytest.raises(OSError) as raised:
        with atomic_open(target) as handle:
            handle.write("half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert raised.value.errno == errno.ENOSPC and raised.value.filename == str(target)
    assert "No space left" in str(raised.value) and not list(tmp_path.iterdir())
    with pytest.raises(OSError) as raised:  # one that names its own file keeps it
        with atomic_open(target) as handle:
            raise OSError(errno.EACCES, os.strerror(errno.EACCES), "elsewhere.txt")
    assert raised.value.filename == "elsewhere.txt"


def test_a_full_disk_under_the_records_names_their_folder(tmp_path):
    """The filter's records of a long run go to temporary files: a write there that fails for want of room
    names the folder and what it is for (TMPDIR chooses it)."""
    import errno

    import numpy as np

    from vanpos.filter.records import RecordStore

    class Full:
        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def flush(self):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def close(self):
            pass

    store = RecordStore({"P": (float, (3,))}, budget=0, folder=tmp_path)
    store.append(P=np.ones((4, 3)))  # over the budget: on disk from here
    assert store.on_disk
    store._files = {"P": Full()}
    for act in (lambda: store.append(P=np.ones((2, 3))), lambda: store.read("P", 0, 2)):
        with pytest.raises(OSError) as raised:
            act()
        assert raised.value.errno == errno.ENOSPC and raised.value.filename == str(tmp_path)
        assert "the filter's records" in str(raised.value) and "TMPDIR" in str(raised.value)
