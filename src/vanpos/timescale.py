"""GPS time at the file boundary: week + seconds of week, calendar GPST, and seconds since the GPS epoch.

Inside the package time is GPS seconds since 1980-01-06 00:00:00 GPST (float64). GPST has no leap
seconds, so calendar GPST converts by plain date arithmetic; UTC is GPST minus the leap-second count
of its date (:data:`LEAP_SECONDS`, every step since 1980: :func:`utc_to_gps`, :func:`gps_to_utc`).
"""

import numpy as np

SECONDS_PER_WEEK = 604800.0
LEAP_SECONDS = (("1981-07-01", 1), ("1982-07-01", 2), ("1983-07-01", 3), ("1985-07-01", 4), ("1988-01-01", 5),
                ("1990-01-01", 6), ("1991-01-01", 7), ("1992-07-01", 8), ("1993-07-01", 9), ("1994-07-01", 10),
                ("1996-01-01", 11), ("1997-07-01", 12), ("1999-01-01", 13), ("2006-01-01", 14), ("2009-01-01", 15),
                ("2012-07-01", 16), ("2015-07-01", 17), ("2017-01-01", 18))
"""GPST - UTC [s] from 00:00:00 UTC of each date on (IERS Bulletin C; none announced after 2017-01-01 as
of this writing: extend the table when one is). Before 1981-07-01 it is 0."""
GPS_EPOCH_DAY = np.datetime64("1980-01-06", "D")
"""The GPS epoch's day (its 00:00:00 GPST), the origin of the package's time scale."""
_LEAP_STEPS_UTC = np.array([(np.datetime64(d, "D") - GPS_EPOCH_DAY).astype(float) * 86400.0
                            for d, _ in LEAP_SECONDS])
_LEAP_COUNTS = np.array([0] + [n for _, n in LEAP_SECONDS], dtype=float)


def utc_to_gps(utc):
    """UTC counted as calendar seconds since 1980-01-06 00:00:00 (as plain date arithmetic gives it)
    -> GPS seconds since the epoch: plus the leap seconds of its date. Scalar or array."""
    utc = np.asarray(utc, dtype=float)
    out = utc + _LEAP_COUNTS[np.searchsorted(_LEAP_STEPS_UTC, utc, side="right")]
    return float(out) if out.ndim == 0 else out


def gps_to_utc(gps):
    """GPS seconds since the epoch -> UTC as calendar seconds since 1980-01-06 (:func:`utc_to_gps` inverted)."""
    gps = np.asarray(gps, dtype=float)
    steps_gps = _LEAP_STEPS_UTC + _LEAP_COUNTS[1:]
    out = gps - _LEAP_COUNTS[np.searchsorted(steps_gps, gps, side="right")]
    return float(out) if out.ndim == 0 else out
UNIX_TO_GPS_S = 315964800.0
"""The GPS epoch (1980-01-06 00:00:00) on the Unix time line [s]: Unix seconds counted in GPST minus
this are GPS seconds."""


def gps_seconds(week, tow):
    """GPS week and seconds of week -> GPS seconds since the epoch."""
    return np.asarray(week, dtype=float) * SECONDS_PER_WEEK + np.asarray(tow, dtype=float)


def week_tow(gps_time):
    """GPS seconds since the epoch -> (week (int), seconds of week)."""
    t = np.asarray(gps_time, dtype=float)
    week = np.floor(t / SECONDS_PER_WEEK).astype(int)
    return week, t - week * SECONDS_PER_WEEK


def gps_seconds_from_calendar(date, clock):
    """Calendar GPST -> GPS seconds since the epoch, vectorised.

    Parameters
    ----------
    date : (N,) strings ``yyyy/mm/dd`` (or ``yyyy-mm-dd``).
    clock : (N,) strings ``hh:mm:ss[.sss]``.

    Raises ValueError on a malformed date or clock.
    """
    day_of = {}  # a file's dates are a few: each parsed once
    days = np.empty(len(date))
    for i, text in enumerate(date):
        day = day_of.get(text)
        if day is None:
            date64 = np.datetime64(str(text).replace("/", "-"), "D")
            if np.isnat(date64):  # numpy reads an empty or "NaT" date as no date, not as an error
                raise ValueError(f"not a date: {text!r}")
            day = day_of[text] = float((date64 - GPS_EPOCH_DAY).astype(float))
        days[i] = day
    parts = [str(text).split(":") for text in clock]
    if any(len(p) != 3 for p in parts):
        raise ValueError("expected hh:mm:ss")
    hms = np.array(parts, dtype=float).reshape(-1, 3)
    return days * 86400.0 + hms[:, 0] * 3600.0 + hms[:, 1] * 60.0 + hms[:, 2]


def calendar_strings(gps_time, decimals=3):
    """GPS seconds since the epoch -> RTKLIB-style ``yyyy/mm/dd hh:mm:ss.sss`` GPST strings."""
    t = np.atleast_1d(np.asarray(gps_time, dtype=float))
    ticks = np.round(t * 10**decimals).astype(np.int64)
    unit = {0: "s", 3: "ms", 6: "us"}[decimals]
    stamps = GPS_EPOCH_DAY.astype(f"datetime64[{unit}]") + ticks.astype(f"timedelta64[{unit}]")
    text = np.datetime_as_string(stamps, unit=unit)
    return np.char.replace(np.char.replace(text, "-", "/"), "T", " ").tolist()
