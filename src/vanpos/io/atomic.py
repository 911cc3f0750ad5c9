"""Atomic output: write to a temporary name beside the target, then rename, so no half-written file."""

import contextlib
import os
import tempfile
from pathlib import Path


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path, mode="w", **kwargs):
    """Open a temporary file beside ``path``; on success it replaces ``path``, on error it vanishes. The file
    gets the mode a plain ``open`` would give it (0666 less the umask), not the temporary file's 0600. An
    ``OSError`` that names no file (a write to a full disk: ``ENOSPC``) is raised again naming ``path``, so
    that the message says where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            os.fchmod(handle.fileno(), 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            raise named_os_error(exc, path) from exc
        raise


def named_os_error(exc, path, what=None):
    """``exc`` (an ``OSError`` that names no file) as the same error naming ``path``, ``what`` it is written
    for after its reason (``No space left on device (the filter's records)``)."""
    reason = exc.strerror or str(exc)
    return type(exc)(exc.errno, f"{reason} ({what})" if what else reason, str(path))


class BlockWriter:
    """A binary file written block by block (a long run's trajectory is never whole in memory), appearing
    atomically when its ``with`` block ends without an error (:func:`atomic_open`). Subclasses define
    ``write(traj, ...)``, appending to :attr:`handle`, and may override :meth:`opened` / :meth:`finish`;
    :meth:`week_of` gives the GPS week the file's times count from (its first sample's)."""

    def __init__(self, path):
        self.path = Path(path)
        self.week = None
        self.handle = None

    def __enter__(self):
        self._context = atomic_open(self.path, "wb")
        self.handle = self._context.__enter__()
        self.opened()
        return self

    def __exit__(self, kind, value, traceback):
        if kind is None:
            self.finish()
        return self._context.__exit__(kind, value, traceback)

    def opened(self):
        """Called once the file is open (a header, a format's writer)."""

    def finish(self):
        """Called before a complete file is closed (a footer)."""

    def week_of(self, time):
        """The file's GPS week, fixed by the first times written: one week's count, increasing across a rollover."""
        if self.week is None:
            from vanpos.timescale import week_tow

            self.week = int(week_tow(time[0])[0]) if len(time) else 0
        return self.week
