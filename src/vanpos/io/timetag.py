"""RTKLIB demo5 time-tag files (``<log>.tag``): when a logged stream started, on GPS time.

Layout (little-endian): a 60-byte ASCII header beginning ``TIMETAG RTKLIB demo5``, uint32 ``tick_f``
(the logger's tick at the start), uint32 ``time`` (seconds since 1970-01-01, GPST), float64
``fraction`` [s], then records of (uint32 tick [ms since the log start], uint32 byte offset into the
logged stream), one per chunk the logger wrote.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.timescale import UNIX_TO_GPS_S

HEADER = b"TIMETAG RTKLIB demo5"


@dataclass
class TimeTag:
    """The log's start (GPS seconds since the GPS epoch) and the logger's ticks [s from the start]
    with the byte offsets they were written at."""

    start: float
    ticks_s: np.ndarray
    offsets: np.ndarray

    @property
    def span_s(self):
        """Seconds between the first and the last tick."""
        return float(self.ticks_s[-1] - self.ticks_s[0]) if len(self.ticks_s) > 1 else 0.0


def read_time_tag(path) -> TimeTag:
    """Read an RTKLIB demo5 time-tag file (``.tag``): the log's start in GPS time and its ticks."""
    path = Path(path)
    if not path.is_file():
        raise VanposInputError("no such file", path)
    raw = path.read_bytes()
    if len(raw) < 76 or not raw.startswith(HEADER):
        raise VanposInputError("not an RTKLIB demo5 time-tag file (no 'TIMETAG RTKLIB demo5' header)", path)
    if (len(raw) - 76) % 8:
        raise VanposInputError(f"size {len(raw)} bytes: the records after the 76-byte header are not whole "
                               "8-byte (tick, offset) pairs (truncated?)", path)
    seconds = int(np.frombuffer(raw, "<u4", 1, 64)[0])
    fraction = float(np.frombuffer(raw, "<f8", 1, 68)[0])
    if not 0.0 <= fraction < 1.0:
        raise VanposInputError(f"start-time fraction {fraction} is not in [0, 1)", path, field="fraction")
    records = np.frombuffer(raw, "<u4", offset=76).reshape(-1, 2)
    return TimeTag(seconds - UNIX_TO_GPS_S + fraction, records[:, 0] / 1000.0, records[:, 1].astype(np.int64))
