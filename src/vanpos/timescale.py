"""GPS time at the file boundary: week + seconds of week, calendar GPST, and seconds since the GPS epoch.

Inside the package time is GPS seconds since 1980-01-06 00:00:00 GPST (float64). GPST has no leap
seconds, so calendar GPST converts by plain date arithmetic; UTC is GPST minus the leap-second count
(``GPS_UTC_LEAP_SECONDS`` for dates after 2017-01-01).
"""

import datetime as _dt

import numpy as np

SECONDS_PER_WEEK = 604800.0
GPS_EPOCH = _dt.datetime(1980, 1, 6)
GPS_UTC_LEAP_SECONDS = 18
"""GPST - UTC since 2017-01-01 (valid until the next leap second is announced)."""


def gps_seconds(week, tow):
    """GPS week and seconds of week -> GPS seconds since the epoch."""
    return np.asarray(week, dtype=float) * SECONDS_PER_WEEK + np.asarray(tow, dtype=float)


def week_tow(gps_time):
    """GPS seconds since the epoch -> (week (int), seconds of week)."""
    t = np.asarray(gps_time, dtype=float)
    week = np.floor(t / SECONDS_PER_WEEK).astype(int)
    return week, t - week * SECONDS_PER_WEEK


def gps_seconds_from_calendar(year, month, day, hour, minute, second):
    """Calendar GPST fields (arrays allowed, seconds fractional) -> GPS seconds since the epoch."""
    days = (
        np.array(
            [(_dt.date(y, m, d) - GPS_EPOCH.date()).days for y, m, d in zip(
                np.atleast_1d(year), np.atleast_1d(month), np.atleast_1d(day))],
            dtype=float,
        )
    )
    t = days * 86400.0 + np.asarray(hour) * 3600.0 + np.asarray(minute) * 60.0 + np.asarray(second, float)
    return t if np.ndim(year) else float(t[0])


def calendar_strings(gps_time, decimals=3):
    """GPS seconds since the epoch -> RTKLIB-style ``yyyy/mm/dd hh:mm:ss.sss`` GPST strings."""
    t = np.atleast_1d(np.asarray(gps_time, dtype=float))
    scale = 10**decimals
    ticks = np.round(t * scale).astype(np.int64)
    whole, frac = np.divmod(ticks, scale)
    out = []
    for w, fr in zip(whole, frac):
        stamp = GPS_EPOCH + _dt.timedelta(seconds=int(w))
        out.append(stamp.strftime("%Y/%m/%d %H:%M:%S") + (f".{fr:0{decimals}d}" if decimals else ""))
    return out
