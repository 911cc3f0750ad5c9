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
    from vanpos.io.table import drop_bad_rows, read_lines, read_rows

    path = Path(path)
    lines = read_lines(path)
    header_line = lines[0] if lines else ""
    header = [name.strip() for name in header_line.strip().split(",")]
    missing = [name for name in required if name not in header]
    if missing:
        raise VanposInputError(f"missing column '{missing[0]}' in the header row; expected columns: "
                               + ", ".join(required), path, 1, missing[0])
    data, lines = read_rows(path, header, ",", header_lines=1, lines=lines)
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
    from vanpos.io.fixed_text import fixed_decimals, write_fixed

    names = list(columns)
    values = [np.asarray(columns[name], dtype=float) for name in names]
    decimals = fixed_decimals(formats)
    with atomic_open(path, "wb") as handle:
        handle.write((",".join(names) + "\n").encode())
        if decimals is not None and write_fixed(handle, values, decimals):  # savetxt's text, compiled
            return
        handle.seek(0)
        handle.truncate()
        text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
        text.write(",".join(names) + "\n")
        table = np.column_stack(values)
        np.savetxt(text, table, fmt=formats, delimiter=",")
        text.detach()  # the handle stays open for atomic_open to close
