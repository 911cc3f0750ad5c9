"""Numeric CSV tables with a header row: fast parse, and on failure an error naming line and field."""

import io
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.io.atomic import atomic_open


def read_numeric_csv(path, required, optional=()):
    """Read a comma-separated numeric table whose first row names the columns.

    Parameters
    ----------
    path : the file.
    required : column names that must be present.
    optional : column names read when present.

    Returns
    -------
    dict name -> (N,) float array for every required and present optional column, and the 1-based
    line number of the first data row under the key ``"_first_line"``. Parsed by
    :func:`vanpos.io.table.read_rows` without repairs: a bad cell, a short row or a NaN is an error
    naming its line and column.
    """
    from vanpos.io.table import drop_bad_rows, read_first_line, read_rows

    path = Path(path)
    header_line = read_first_line(path)
    header = [name.strip() for name in header_line.strip().split(",")]
    missing = [name for name in required if name not in header]
    if missing:
        raise VanposInputError(f"missing column '{missing[0]}' in the header row; expected columns: "
                               + ", ".join(required), path, 1, missing[0])
    with open(path, "rb") as handle:  # the first data row against the header: a column added or missing
        handle.readline()
        first_row = handle.readline().decode("utf-8", "replace").strip()
    if first_row and not first_row.startswith("#") and len(first_row.split(",")) != len(header):
        raise VanposInputError(f"the row has {len(first_row.split(','))} fields, the header names {len(header)}: a "
                               "column the header does not name (or the other way round)", path, 2)
    data, lines = read_rows(path, header, ",", header_lines=1)
    data, lines = drop_bad_rows(path, data, lines, None, header)
    out = {name: data[:, header.index(name)] for name in list(required) + list(optional) if name in header}
    out["_first_line"] = int(lines[0])
    return out


def check_increasing(path, time, first_line=2, field="time"):
    """Raise naming the first line whose time stamp is not after the previous one."""
    from vanpos.io.table import order_in_time

    order_in_time(path, time, first_line + np.arange(len(time)), None, field)


def write_numeric_csv(path, columns, formats):
    """Write ``columns`` (dict name -> (N,) array) with per-column printf ``formats``, atomically."""
    with atomic_open(path, "wb") as handle:
        NumericRows(handle, list(columns), formats).write(list(columns.values()))


class NumericRows:
    """Rows of a numeric CSV written block by block to the binary ``handle``: the header of ``names`` first,
    then each :meth:`write` with the printf ``formats`` (``%.Nf`` formatted in compiled code,
    :mod:`vanpos.io.fixed_text`, else as numpy's savetxt)."""

    def __init__(self, handle, names, formats):
        from vanpos.io.fixed_text import fixed_decimals

        self.handle, self.formats = handle, list(formats)
        self.decimals = fixed_decimals(self.formats)
        handle.write((",".join(names) + "\n").encode())

    def write(self, columns):
        """Append the rows of ``columns`` (a list of (N,) arrays, one per column)."""
        from vanpos.io.fixed_text import write_fixed

        values = [np.asarray(c, dtype=float) for c in columns]
        if self.decimals is not None:
            start = self.handle.tell()
            if write_fixed(self.handle, values, self.decimals):
                return
            self.handle.seek(start)  # a value beyond the compiled formatter's range: this block as savetxt
            self.handle.truncate()
        text = io.StringIO()
        np.savetxt(text, np.column_stack(values), fmt=self.formats, delimiter=",")
        self.handle.write(text.getvalue().encode())
