"""NMEA 0183 logs: GGA (position), RMC / VTG (speed and course), HDT (true heading).

Any talker (``$GP``, ``$GN``, ``$GL``...). Times are UTC in the sentences; the date comes from RMC,
or from the ``date`` given where the log has none; GPS time = UTC + leap seconds. Heights: GGA's
altitude above the geoid plus its geoid separation = ellipsoidal. NMEA carries no covariance: the
position sigma is ``HDOP x`` a per-fix-type figure (:data:`SD_BY_QUALITY`, horizontal; vertical twice
that). The fix type maps to RTKLIB's Q (GGA 4 RTK fixed -> 1, 5 float -> 2, 2 DGPS -> 4, 1 single
-> 5); invalid fixes (0) and dead reckoning (6) are skipped. Speed and course give the horizontal
velocity (vertical left unknown: sigma 100 m/s). A sentence with a wrong checksum or a malformed
field is dropped and reported (logs from serial lines hold such lines); a log without one usable
GGA is an error.
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import GnssSolution
from vanpos.errors import VanposInputError
from vanpos.io.table import Repairs, require_file
from vanpos.timescale import gps_seconds_from_calendar, utc_to_gps

GGA_TO_Q = {4: 1, 5: 2, 2: 4, 1: 5, 3: 5, 9: 3}
SD_BY_QUALITY = {1: 0.02, 2: 0.3, 3: 1.0, 4: 0.7, 5: 2.5}
"""Horizontal position sigma per unit HDOP [m] by RTKLIB Q."""
KNOT = 1852.0 / 3600.0
UNKNOWN_SD = 100.0


@dataclass
class NmeaLog:
    """What a log held: the position solution (with velocity where RMC / VTG gave it) and the HDT
    headings (GPS time (M,), true heading [rad] (M,))."""

    solution: GnssSolution
    heading_time: np.ndarray
    heading: np.ndarray


def _checksum_ok(sentence):
    if "*" not in sentence:
        return True
    body, _, given = sentence[1:].partition("*")
    value = 0
    for ch in body:
        value ^= ord(ch)
    try:
        return int(given[:2], 16) == value
    except ValueError:
        return False


def _angle(text, hemisphere, degree_digits):
    value = float(text[:degree_digits]) + float(text[degree_digits:]) / 60.0
    if hemisphere in ("S", "W"):
        return -value
    if hemisphere not in ("N", "E"):
        raise ValueError(hemisphere)
    return value


def _seconds_of_day(text):
    return int(text[0:2]) * 3600 + int(text[2:4]) * 60 + float(text[4:])


def read_nmea(path, date=None, repairs: Repairs | None = None) -> NmeaLog:
    """Read an NMEA log; ``date`` ("yyyy-mm-dd", UTC) where the log has no RMC."""
    path = require_file(path)
    repairs = Repairs() if repairs is None else repairs
    day = None if date is None else _day_number(date, path)
    last_sod = None
    fixes, motion, headings = [], {}, []
    current = None  # GPS time of the latest timed sentence
    bad = []
    with path.open(errors="replace") as handle:
        for number, raw in enumerate(handle, start=1):
            line = raw.strip()
            start = line.find("$")
            if start < 0:
                continue
            line = line[start:]
            if not _checksum_ok(line):
                bad.append((number, "checksum"))
                continue
            fields = line.split("*")[0].split(",")
            kind = fields[0][3:]
            try:
                if kind == "RMC" and len(fields) >= 10:
                    if fields[9]:
                        dd, mm, yy = fields[9][0:2], fields[9][2:4], fields[9][4:6]
                        day = _day_number(f"20{yy}-{mm}-{dd}", path)
                    if day is None or not fields[1]:
                        continue
                    sod = _seconds_of_day(fields[1])
                    current = utc_to_gps(day * 86400.0 + sod)
                    last_sod = sod
                    if fields[2] == "A" and fields[7] and fields[8]:
                        motion[round(current, 3)] = (float(fields[7]) * KNOT, np.radians(float(fields[8])))
                elif kind == "GGA" and len(fields) >= 12:
                    if not fields[1] or not fields[6]:
                        continue
                    sod = _seconds_of_day(fields[1])
                    if day is None:
                        raise VanposInputError("GGA without a date: the log has no RMC sentence before it; give "
                                               "the date (gnss date = \"yyyy-mm-dd\")", path, number, "date")
                    if last_sod is not None and sod < last_sod - 43200.0:
                        day += 1  # midnight passed without an RMC to say so
                    last_sod = sod
                    current = utc_to_gps(day * 86400.0 + sod)
                    q = int(fields[6])
                    if q not in GGA_TO_Q:
                        continue
                    lat = _angle(fields[2], fields[3], 2)
                    lon = _angle(fields[4], fields[5], 3)
                    h = float(fields[9]) + (float(fields[11]) if fields[11] else 0.0)
                    hdop = float(fields[8]) if fields[8] else 1.0
                    fixes.append((current, lat, lon, h, GGA_TO_Q[q], int(fields[7] or 0), hdop))
                elif kind == "VTG" and len(fields) >= 8 and current is not None:
                    if fields[1] and fields[7]:
                        motion[round(current, 3)] = (float(fields[7]) / 3.6, np.radians(float(fields[1])))
                elif kind == "HDT" and len(fields) >= 2 and current is not None and fields[1]:
                    headings.append((current, np.radians(float(fields[1]))))
            except VanposInputError:
                raise
            except (ValueError, IndexError):
                bad.append((number, f"malformed {kind}"))
    if bad:
        repairs.add(path, bad[0][0], len(bad), f"NMEA sentences dropped ({bad[0][1]} first)")
    if not fixes:
        raise VanposInputError("no valid GGA fix in the log", path, field="GGA")
    fixes = np.array(fixes)
    _, first = np.unique(fixes[:, 0], return_index=True)
    if len(first) < len(fixes):
        repairs.add(path, 0, len(fixes) - len(first), "GGA fixes repeating an epoch: later ones dropped")
    fixes = fixes[np.sort(first)]
    order = np.argsort(fixes[:, 0], kind="stable")
    if np.any(order != np.arange(len(order))):
        raise VanposInputError("GGA times go backwards", path, field="GGA")
    t = fixes[:, 0]
    q = fixes[:, 4].astype(int)
    sd_h = np.array([SD_BY_QUALITY[x] for x in q]) * fixes[:, 6]
    cov = np.zeros((len(t), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = sd_h ** 2
    cov[:, 2, 2] = (2.0 * sd_h) ** 2
    v_n = cov_v = None
    if motion:
        mt = np.array(sorted(motion))
        speed = np.array([motion[k][0] for k in mt])
        course = np.array([motion[k][1] for k in mt])
        idx = np.searchsorted(mt, np.round(t, 3))
        has = (idx < len(mt)) & (mt[np.minimum(idx, len(mt) - 1)] == np.round(t, 3))
        if np.any(has):
            v_n = np.zeros((len(t), 3))
            cov_v = np.zeros((len(t), 3, 3))
            k = np.minimum(idx, len(mt) - 1)
            v_n[:, 0] = np.where(has, speed[k] * np.cos(course[k]), 0.0)
            v_n[:, 1] = np.where(has, speed[k] * np.sin(course[k]), 0.0)
            sd_v = np.where(has, 0.1, UNKNOWN_SD)
            cov_v[:, 0, 0] = cov_v[:, 1, 1] = sd_v ** 2
            cov_v[:, 2, 2] = UNKNOWN_SD ** 2
    lla = np.column_stack([np.radians(fixes[:, 1]), np.radians(fixes[:, 2]), fixes[:, 3]])
    solution = GnssSolution(t, lla, cov, v_n, cov_v, q, fixes[:, 5].astype(int), sigma_source="assumed")
    heading = np.array(headings).reshape(-1, 2)
    return NmeaLog(solution, heading[:, 0], heading[:, 1])


def _day_number(date, path):
    """Days from the GPS epoch to ``date`` (yyyy-mm-dd)."""
    try:
        return float(gps_seconds_from_calendar(np.array([date]), np.array(["00:00:00"]))[0] / 86400.0)
    except ValueError:
        raise VanposInputError(f"expected a date yyyy-mm-dd, got {date!r}", path, field="date") from None
