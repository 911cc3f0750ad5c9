"""Per-epoch and per-sample records of a run, kept in memory up to a budget and on disk beyond it.

A long mission's filter records (two packed covariances and the transition per epoch, the navigation
state per IMU sample) outgrow memory: 8 h of 200 Hz IMU with a 10 Hz epoch rate hold ~2 GB of them. A
:class:`RecordStore` takes them in blocks as the compiled forward pass produces them, keeps them in
memory while the store is under its budget, and beyond it moves them to unnamed temporary files (gone
when the store is, even after a kill) from which the smoother and the output writers read row ranges
back with positional reads (no shared file offset: a forked writer reads beside its parent).
"""

import os
import tempfile

import numpy as np

MEMORY_BUDGET = 128 * 2**20
"""[bytes] a store holds this much in memory before it moves to disk."""


class RecordStore:
    """Rows of named fields (``fields``: name -> (dtype, row shape)), appended in blocks."""

    def __init__(self, fields, budget=None, folder=None):
        self.fields = {name: (np.dtype(dtype), tuple(shape)) for name, (dtype, shape) in fields.items()}
        self._sizes = {name: dtype.itemsize * int(np.prod(shape, dtype=np.int64))
                       for name, (dtype, shape) in self.fields.items()}
        self.budget = MEMORY_BUDGET if budget is None else budget
        self.folder = folder
        self.rows = 0
        self._blocks = {name: [] for name in self.fields}
        self._starts = []  # first row of each block in memory
        self._files = None
        self._bytes = 0

    def __len__(self):
        return self.rows

    def _row_bytes(self, name):
        return self._sizes[name]

    @property
    def on_disk(self):
        """Whether the rows are in temporary files rather than in memory."""
        return self._files is not None

    def append(self, own=False, **blocks):
        """Append one block of rows: an array per field, all with the same number of rows. ``own``: the
        arrays are the store's from now on (the caller writes no more to them), kept without a copy while in
        memory."""
        counts = {len(v) for v in blocks.values()}
        if len(counts) != 1 or set(blocks) != set(self.fields):
            raise ValueError("a block gives every field the same number of rows")
        count = counts.pop()
        if count == 0:
            return
        try:
            self._append(count, own, blocks)
        except OSError as exc:
            raise self._named(exc) from exc

    def _named(self, exc):
        """``exc``, an error of the temporary files, naming their folder where it names no file (a full disk)."""
        if exc.filename is not None or exc.errno is None:
            return exc
        from vanpos.io.atomic import named_os_error

        return named_os_error(exc, self.folder or tempfile.gettempdir(),
                              "the filter's records of a long run, which TMPDIR puts elsewhere")

    def _flush(self, handle):
        try:
            handle.flush()
        except OSError as exc:
            raise self._named(exc) from exc

    def _append(self, count, own, blocks):
        for name, value in blocks.items():
            dtype, shape = self.fields[name]
            value = np.ascontiguousarray(value, dtype=dtype).reshape((count,) + shape)
            if self._files is None:
                self._blocks[name].append(value if own else value.copy())
            else:
                self._files[name].write(memoryview(value).cast("B"))
        if self._files is None:
            self._starts.append(self.rows)
        self.rows += count
        self._bytes += count * sum(self._row_bytes(n) for n in self.fields)
        if self._files is None and self._bytes > self.budget:
            self._to_disk()

    def _to_disk(self):
        self._files = {}
        for name in self.fields:
            handle = tempfile.TemporaryFile(prefix=f"vanpos-{name}-", dir=self.folder)
            for block in self._blocks[name]:
                handle.write(memoryview(block).cast("B"))
            self._flush(handle)
            self._files[name] = handle
            self._blocks[name] = []
        self._starts = []

    def close(self):
        """Drop the rows and close the temporary files now, not when the store is collected."""
        if self._files is not None:
            for handle in self._files.values():
                handle.close()
            self._files = None
        self._blocks = {name: [] for name in self.fields}
        self._starts = []
        self.rows = self._bytes = 0

    def read(self, name, start, stop):
        """Rows ``start:stop`` of field ``name``, read-only: a view of the block in memory that holds them, or
        a new array (rows across blocks, or from the file)."""
        start, stop = max(0, start), min(self.rows, stop)
        dtype, shape = self.fields[name]
        if stop <= start:
            return np.empty((0,) + shape, dtype)
        if self._files is None:
            first = int(np.searchsorted(self._starts, start, side="right")) - 1
            last = int(np.searchsorted(self._starts, stop, side="left"))  # blocks first:last hold the rows
            blocks, starts = self._blocks[name][first:last], self._starts[first:last]
            parts = [b[max(start - s0, 0):stop - s0] for b, s0 in zip(blocks, starts)]
            out = parts[0] if len(parts) == 1 else np.concatenate(parts)
            out.flags.writeable = False
            return out
        handle = self._files[name]
        self._flush(handle)
        size = self._row_bytes(name)
        out = np.empty((stop - start,) + shape, dtype)
        view = memoryview(out).cast("B")
        done = 0
        while done < len(view):  # positional reads: no file offset shared with a forked writer
            got = os.preadv(handle.fileno(), [view[done:]], start * size + done)
            if got <= 0:
                raise OSError(f"the record file of '{name}' ended early")
            done += got
        out.flags.writeable = False
        return out

    def take(self, name, rows, span=1 << 16):
        """Rows ``rows`` (sorted indices) of field ``name``, read a range of at most ``span`` rows at a time."""
        rows = np.asarray(rows, np.int64)
        dtype, shape = self.fields[name]
        if len(rows) == 0:
            return np.empty((0,) + shape, dtype)
        if rows[-1] - rows[0] < span:
            return self.read(name, int(rows[0]), int(rows[-1]) + 1)[rows - rows[0]]
        out = np.empty((len(rows),) + shape, dtype)
        done = 0
        while done < len(rows):
            first = int(rows[done])
            stop = int(np.searchsorted(rows, first + span))
            out[done:stop] = self.read(name, first, first + span)[rows[done:stop] - first]
            done = stop
        return out

    def array(self, name):
        """Every row of field ``name``, read-only: in memory (its blocks joined into one, once), or a map of
        its file (for small runs and tests)."""
        if self._files is None:
            if len(self._starts) > 1:  # every field's, one at a time: the blocks go as each is joined
                for field in self._blocks:
                    self._blocks[field] = [np.concatenate(self._blocks[field])]
                self._starts = [0]
            return self.read(name, 0, self.rows)
        dtype, shape = self.fields[name]
        self._flush(self._files[name])
        if self.rows == 0:
            return np.empty((0,) + shape, dtype)
        return np.memmap(self._files[name], dtype, "r", shape=(self.rows,) + shape)
