"""Numeric text tables from other programs: parse fast, repair what is safe to repair, and say so.

A sensor log is long and a user cannot fix it by hand, so the readers repair what has one obvious
fix and report each repair (file, line, what was done); everything else is an error naming the file,
line and field:

* a last line cut short (the logger stopped mid-write): dropped, reported;
* rows holding NaN or infinite values: dropped, reported;
* a time stamp repeating the previous one: the later row dropped, reported;
* a short or malformed line before the end, a cell that is not a number, a time stamp going
  backwards: errors.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.order_statistics import median


def require_file(path):
    """``path`` as a Path; a missing path or a folder is an error naming it."""
    path = Path(path)
    if path.is_dir():
        raise VanposInputError("is a folder, not a file", path)
    if not path.is_file():
        raise VanposInputError("no such file", path)
    return path


def read_lines(path):
    """The text lines of the file at ``path`` (UTF-8); a byte that is not text is an error naming its line."""
    path = require_file(path)
    return _text_lines(path, path.read_bytes())


def _text_lines(path, raw):
    """:func:`read_lines` of the bytes ``raw`` read from ``path``."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise VanposInputError(f"not a text (UTF-8) file: byte 0x{raw[exc.start]:02x} at line {line}", path,
                               line) from None
    return text.splitlines(keepends=True)


def is_number(text):
    """Whether ``text`` reads as a float."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_first_line(path):
    """The first text line of the file at ``path`` ("" for an empty file); not text is an error as in
    :func:`read_lines`."""
    path = require_file(path)
    with open(path, "rb") as handle:
        raw = handle.readline()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise VanposInputError(f"not a text (UTF-8) file: byte 0x{raw[exc.start]:02x} at line 1", path, 1) from None


@dataclass
class Repairs:
    """The repairs made while reading, for the run log: dicts of file, line, count and what was done."""

    items: list = field(default_factory=list)

    def add(self, path, line, count, what):
        """Record one repair made while reading ``path``."""
        self.items.append({"file": str(path), "line": int(line), "count": int(count), "repair": what})

    def messages(self):
        """One line per repair, for the progress output."""
        return [f"{r['file']}:{r['line']}: {r['repair']}" + (f" ({r['count']} rows)" if r["count"] > 1 else "")
                for r in self.items]


def read_rows(path, names, delimiter=None, header_lines=0, comment="#", repairs: Repairs | None = None,
              min_fields=None, lines=None, compiled=True):
    """Rows of a numeric table as (N, F) floats and their 1-based line numbers (N,).

    ``names``: the F column names (for messages); ``delimiter``: None for whitespace, "," for CSV;
    ``header_lines`` skipped at the top; lines starting with ``comment`` skipped; ``min_fields``:
    rows may have more fields than F (extra ones ignored) but at least this many (default F); ``lines``: the
    file's lines where the caller has read them already; ``compiled``: False where the caller's compiled reading
    of the same text gave up already (:func:`mapped_columns`), so it is not tried again.
    """
    path = require_file(path)
    n = len(names)
    need = n if min_fields is None else min_fields
    values, numbers = [], []
    if lines is None:  # a clean table read block by block: the file's text is never whole in memory
        fast = _stream_rows(path, n, delimiter, header_lines, comment)
        if fast is not None:
            return fast
    lines = read_lines(path) if lines is None else lines
    fast = _fast_rows(lines, n, delimiter, header_lines, comment, compiled)
    if fast is not None:
        return fast
    last_data = len(lines)
    while last_data > header_lines and (not lines[last_data - 1].strip()
                                        or lines[last_data - 1].lstrip().startswith(comment)):
        last_data -= 1
    for number in range(header_lines + 1, last_data + 1):
        text = lines[number - 1]
        stripped = text.strip()
        if not stripped or stripped.startswith(comment):
            continue
        cells = stripped.split(delimiter)
        if len(cells) < need:
            if number == last_data:
                if repairs is None:
                    raise VanposInputError(f"expected {need} fields, got {len(cells)} (truncated last line)",
                                           path, number)
                repairs.add(path, number, 1, f"last line truncated ({len(cells)} of {need} fields): dropped")
                continue
            raise VanposInputError(f"expected {need} fields, got {len(cells)} (truncated or malformed line)",
                                   path, number)
        row = []
        for i in range(n):
            cell = cells[i].strip() if i < len(cells) else "nan"
            try:
                row.append(float(cell))
            except ValueError:
                if number == last_data and repairs is not None:
                    row = None
                    repairs.add(path, number, 1, f"last line cut in field '{names[i]}' ({cell!r}): dropped")
                    break
                raise VanposInputError(f"expected a number, got {cell!r}", path, number, names[i]) from None
        if row is not None:
            values.append(row)
            numbers.append(number)
    if not values:
        raise VanposInputError("no data rows", path)
    return np.array(values, dtype=float), np.array(numbers)


STREAM_BLOCK = 1 << 23
"""[bytes] of a table parsed at a time by :func:`_stream_rows`."""


def _stream_rows(path, n, delimiter, header_lines, comment):
    """The clean-table case of :func:`read_rows` read in blocks of :data:`STREAM_BLOCK` bytes (cut at line
    ends) into one preallocated array; None where any block is not a clean table (a bad cell, a short
    row, a blank or comment line, a byte that is not text): the careful path then reads it and says where."""
    import io
    import warnings

    with open(path, "rb") as handle:
        for _ in range(header_lines):
            handle.readline()
        start = handle.tell()
        lines, tail = 0, b""
        for chunk in iter(lambda: handle.read(STREAM_BLOCK), b""):
            lines += chunk.count(b"\n")
            tail = chunk[-1:]
        lines += 1 if tail not in (b"", b"\n") else 0
        if lines == 0:
            return None
        out = np.empty((lines, n))
        handle.seek(start)
        done, rest = 0, b""
        while True:
            chunk = handle.read(STREAM_BLOCK)
            text = rest + chunk
            if chunk:
                cut = text.rfind(b"\n") + 1
                text, rest = text[:cut], text[cut:]
            if not text:
                if chunk:
                    continue
                break
            count = text.count(b"\n") + (0 if text.endswith(b"\n") else 1)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # a block of blank lines: the row count below says so
                    block = np.loadtxt(io.StringIO(text.decode("utf-8")), delimiter=delimiter, comments=comment,
                                       usecols=range(n), ndmin=2)
            except (ValueError, IndexError, UnicodeDecodeError):
                return None
            if block.shape[0] != count or done + count > lines:  # blank or comment lines: the careful path
                return None
            out[done:done + count] = block
            done += count
            if not chunk:
                break
    if done != lines:
        return None
    first = header_lines + 1
    return out, np.arange(first, first + lines)


def _fast_rows(lines, n, delimiter, header_lines, comment, compiled=True):
    """The common case, a clean table, parsed in compiled code where that is at hand cheaply
    (:func:`vanpos.io.number_text.clean_rows`), else by numpy; None where any line needs the careful path."""
    import io

    from vanpos.io.number_text import clean_rows

    clean = clean_rows(lines, n, delimiter, header_lines, comment) if compiled else None
    if clean is not None:
        return clean

    numbers = [k + 1 for k in range(header_lines, len(lines))
               if lines[k].strip() and not lines[k].lstrip().startswith(comment)]
    if not numbers:
        return None
    try:
        data = np.loadtxt(io.StringIO("".join(lines[header_lines:])), delimiter=delimiter, comments=comment,
                          usecols=range(n), ndmin=2)
    except (ValueError, IndexError):
        return None
    if data.shape[0] != len(numbers):
        return None
    return data, np.array(numbers)


def drop_bad_rows(path, data, lines, repairs: Repairs | None, names, what="rows"):
    """Drop rows with NaN / infinite values (reported; an error when ``repairs`` is None)."""
    bad = ~np.all(np.isfinite(data), axis=1)
    if not np.any(bad):
        return data, lines
    first = int(np.flatnonzero(bad)[0])
    col = int(np.flatnonzero(~np.isfinite(data[first]))[0])
    if repairs is None:
        raise VanposInputError(f"expected a finite number, got {data[first, col]}", path, lines[first], names[col])
    repairs.add(path, lines[first], int(bad.sum()), f"{what} with NaN or infinite values (first in "
                                                     f"'{names[col]}'): dropped")
    if bad.sum() == len(bad):
        raise VanposInputError("every row holds NaN or infinite values", path, lines[first], names[col])
    return data[~bad], lines[~bad]


def order_in_time(path, time, lines, repairs: Repairs | None, field_name="time"):
    """Indices that keep the rows of strictly increasing ``time``: repeated stamps dropped (reported),
    a stamp going backwards an error naming its line."""
    step = np.diff(time)
    back = np.flatnonzero(step < 0)
    if back.size:
        k = back[0] + 1
        raise VanposInputError(f"time stamp {time[k]:.6f} goes backwards from {time[k - 1]:.6f} on the line before; "
                               "expected increasing times", path, lines[k], field_name)
    dup = np.flatnonzero(step == 0) + 1
    keep = np.ones(len(time), bool)
    if dup.size:
        if repairs is None:
            raise VanposInputError(f"duplicate time stamp {time[dup[0]]:.6f}", path, lines[dup[0]], field_name)
        keep[dup] = False
        repairs.add(path, lines[dup[0]], dup.size, f"repeated time stamp {time[dup[0]]:.6f}: later row dropped")
    return np.flatnonzero(keep)


TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
"""The time column's unit -> seconds."""
TIME_REFERENCES = ("gps_week_seconds", "gps_seconds", "unix_gpst", "unix_utc", "device")
"""What a table's time column counts: seconds of the GPS week, GPS seconds since 1980-01-06, Unix seconds
counted in GPST, Unix UTC, or a device's own clock (mapped to GPS time by a :class:`DeviceClock` fitted on
a stream that carries both, e.g. a GNSS table's ``device_time`` column)."""


@dataclass
class TableFormat:
    """What every table reader is told: the column map (keys to header names, or 0-based numbers without a
    ``header``), the ``delimiter`` ("," or None for whitespace), and the time base (:func:`table_times`)."""

    columns: dict
    header: bool = True
    delimiter: str | None = ","
    gps_week: int | None = None
    time_unit: str = "s"
    time_origin: float = 0.0
    time_reference: str = "gps_week_seconds"


@dataclass
class DeviceClock:
    """GPS time of a device's clock: ``t_gps = t_gps0 + (1 + drift) (t_device - t_device0)``, fitted by least
    squares on ``pairs`` stamps that carry both, with the fit's residual RMS [s]."""

    t_device0: float
    t_gps0: float
    drift: float
    residual_rms_s: float
    pairs: int

    def to_gps(self, t_device):
        """GPS seconds since the epoch of device-clock stamps ``t_device`` [s]."""
        return self.t_gps0 + (1.0 + self.drift) * (np.asarray(t_device, dtype=float) - self.t_device0)

    def as_dict(self):
        """For the run log: the offset at the first pair, the drift [ppm], the residual RMS and the count."""
        return {"t_device0_s": self.t_device0, "t_gps0_s": self.t_gps0, "drift_ppm": self.drift * 1e6,
                "residual_rms_s": self.residual_rms_s, "pairs": self.pairs}


def fit_device_clock(t_device, t_gps, path=None):
    """The :class:`DeviceClock` of stamp pairs (device [s], GPS [s]); one pass drops pairs beyond five robust
    sigmas (a GNSS row stamped late by a busy logger). Fewer than two pairs, more than
    :data:`MAX_CLOCK_OUTLIERS` set aside or a residual beyond :data:`MAX_CLOCK_RESIDUAL_S` (a reset or jump), or
    a drift beyond :data:`MAX_CLOCK_DRIFT` (a unit mistake) is an error."""
    t_device, t_gps = np.asarray(t_device, dtype=float), np.asarray(t_gps, dtype=float)
    if len(t_device) < 2:
        raise VanposInputError("a device clock needs at least two rows with both stamps", path, field="device_time")
    d0, g0 = t_device[0], t_gps[0]
    x, y = t_device - d0, t_gps - g0
    keep = np.ones(len(x), bool)
    for _ in range(2):
        A = np.column_stack([np.ones(np.count_nonzero(keep)), x[keep]])
        (a, b), *_ = np.linalg.lstsq(A, y[keep], rcond=None)
        r = y - (a + b * x)
        mad = median(np.abs(r[keep] - median(r[keep]))) * 1.4826
        keep = np.abs(r) <= max(5.0 * mad, 1e-6)
    rms = float(np.sqrt(np.mean(r[keep] ** 2)))
    drift = float(b - 1.0)
    dropped = len(x) - int(np.count_nonzero(keep))
    if dropped > MAX_CLOCK_OUTLIERS * len(x) or rms > MAX_CLOCK_RESIDUAL_S:
        raise VanposInputError(f"the device clock does not follow GPS time linearly ({dropped} of {len(x)} rows off "
                               f"the line, residual {rms:.3g} s RMS): a reset or jump in the device_time column?",
                               path, field="device_time")
    if abs(drift) > MAX_CLOCK_DRIFT:
        raise VanposInputError(f"the device clock runs {drift * 1e6:.4g} ppm against GPS time, beyond any logger's "
                               f"crystal ({MAX_CLOCK_DRIFT * 1e6:.0f} ppm): a wrong device_time_unit?", path,
                               field="device_time_unit")
    return DeviceClock(float(d0), float(g0 + a), drift, rms, int(np.count_nonzero(keep)))


MAX_CLOCK_DRIFT = 1e-3
"""A device clock more than 1000 ppm off GPS time is not a clock but a unit mistake (crystals: tens of ppm)."""
MAX_CLOCK_OUTLIERS = 0.05
"""Largest share of rows the robust fit may set aside (rows stamped late); more is not one clock."""
MAX_CLOCK_RESIDUAL_S = 0.05
"""[s] a device clock whose linear fit leaves more than this is not one clock (a reset, a jump)."""


def mapped_columns(path, spec, keys, header, delimiter, repairs, what, field_prefix, optional=()):
    """Read the numeric table at ``path`` and pick its columns: ``spec`` maps each of ``keys`` (and of
    ``optional`` where given) to a header name, or to a 0-based index where the file has no ``header``.
    Returns ({key: (N,) floats}, line numbers (N,)); a missing column is an error naming the key."""
    present = [k for k in keys if k in spec] + [k for k in optional if k in spec]
    missing = [k for k in keys if k not in spec]
    if missing:
        raise VanposInputError(f"no column given for '{missing[0]}'", field=f"{field_prefix}.{missing[0]}")
    path = require_file(path)
    raw = path.read_bytes()
    cut = (raw.find(b"\n") + 1 or len(raw)) if header else 0
    head = raw[:cut].decode("ascii") if raw.isascii() else None
    # an ASCII file whose header is one line (as the text's lines split it): its rows parsed from the bytes; any
    # other decoded first (a byte that is not UTF-8 is the error then, before a column name is looked for)
    fast = head is not None and len(head.splitlines()) <= 1
    text = None if fast else _text_lines(path, raw)
    if header:
        first = head if fast else text[0] if text else ""
        names_in_file = [h.strip() for h in (first.split(delimiter) if delimiter else first.split())]
        index = {}
        for k in present:
            name = spec[k]
            if isinstance(name, int) and not isinstance(name, bool):
                index[k] = name
            elif name in names_in_file:
                index[k] = names_in_file.index(name)
            else:
                raise VanposInputError(f"no column '{name}' in the header row (it has: {', '.join(names_in_file)})",
                                       path, 1, f"{field_prefix}.{k}")
    else:
        index, names_in_file = {}, None
        for k in present:
            if not isinstance(spec[k], int) or isinstance(spec[k], bool) or spec[k] < 0:
                raise VanposInputError(f"a file without a header row needs 0-based column numbers, got {spec[k]!r}",
                                       field=f"{field_prefix}.{k}")
            index[k] = spec[k]
    width = max(index.values()) + 1
    names = [names_in_file[i] if names_in_file and i < len(names_in_file) else f"column {i + 1}"
             for i in range(width)]
    clean = None
    if fast:
        from vanpos.io.number_text import clean_bytes

        clean = clean_bytes(raw, cut, width, delimiter, 2 if header else 1, "#")
    if clean is None:  # not clean, or no compiled code at hand: the text's way, without that try again
        text = _text_lines(path, raw) if text is None else text
        clean = read_rows(path, names, delimiter, 1 if header else 0, repairs=repairs, lines=text, compiled=not fast)
    data, lines = drop_bad_rows(path, *clean, repairs, names, what)
    return {k: data[:, index[k]] for k in present}, lines


def table_times(values, unit, origin, reference, week=None, gps_week=None, field_prefix="time", clock=None):
    """GPS seconds since the epoch of a table's time column ``values`` in ``unit`` plus ``origin`` [s],
    counting per ``reference`` (:data:`TIME_REFERENCES`); seconds of week take the ``week`` column (N,)
    or the fixed ``gps_week``; a device clock takes ``clock`` (:class:`DeviceClock`)."""
    from vanpos.timescale import UNIX_TO_GPS_S, gps_seconds, utc_to_gps

    if unit not in TIME_UNITS:
        raise VanposInputError(f"unknown unit {unit!r}; expected one of {', '.join(TIME_UNITS)}",
                               field=f"{field_prefix}.time_unit")
    if reference not in TIME_REFERENCES:
        raise VanposInputError(f"unknown time reference {reference!r}; expected one of " + ", ".join(TIME_REFERENCES),
                               field=f"{field_prefix}.time_reference")
    t = values * TIME_UNITS[unit] + origin
    if reference == "device":
        if clock is None:
            raise VanposInputError("time_reference = \"device\" needs a GNSS table with a 'device_time' column to "
                                   "map the device's clock to GPS time", field=f"{field_prefix}.time_reference")
        return clock.to_gps(t)
    if reference == "gps_week_seconds":
        if week is None and gps_week is None:
            raise VanposInputError("seconds of week need the week: a 'week' column or 'gps_week'",
                                   field=f"{field_prefix}.gps_week")
        return gps_seconds(week if week is not None else float(gps_week), t)
    if reference in ("unix_gpst", "unix_utc"):
        t = t - UNIX_TO_GPS_S
        if reference == "unix_utc":
            t = utc_to_gps(t)
    return t
