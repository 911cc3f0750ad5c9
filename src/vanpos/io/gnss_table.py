"""GNSS solutions as tables other programs write: CSV / TSV of positions, with what else they hold.

:class:`GnssTableFormat` says which column is what. Positions as latitude / longitude [deg] and height
[m] (``lat``, ``lon``, ``height``; ellipsoidal) or ECEF [m] (``x``, ``y``, ``z``). Optional: sigmas
(``sd_n``, ``sd_e``, ``sd_u`` [m], or one horizontal ``sd_h`` and a vertical ``sd_u``), a fix class
(``quality``, RTKLIB's Q: 1 fix, 2 float, 4 DGPS, 5 single) and satellites (``n_sat``), an ``hdop``,
velocity as ``vn``, ``ve`` (``vd`` or ``vu``) [m/s] or as ``speed`` (in ``speed_unit``) and ``course``
[deg from north], with its sigmas ``sd_vn``, ``sd_ve``, ``sd_vu`` [m/s] where the file has them; a ``week`` column for seconds of week; a ``device_time`` column (the logger's clock on the
same rows, in ``device_time_unit``), from which the device clock is fitted (:func:`vanpos.io.table.fit_device_clock`)
for the IMU and odometer tables stamped with it. Times as :data:`vanpos.io.table.TIME_REFERENCES`
in any :data:`~vanpos.io.table.TIME_UNITS` plus an origin.

Without sigma columns the reader assumes them the way the NMEA reader does (the fix class's figure
times the HDOP, vertical twice the horizontal: :data:`vanpos.io.nmea.SD_BY_QUALITY`) and says so
(``sigma_source = "assumed"``), which the filter's default GNSS error model takes into account. A
velocity without sigmas gets :data:`ASSUMED_VELOCITY_SD`.
"""

from dataclasses import dataclass

import numpy as np

from vanpos import geodesy
from vanpos.containers import GnssSolution
from vanpos.errors import VanposInputError
from vanpos.io.table import (TIME_UNITS, TableFormat, fit_device_clock, mapped_columns, order_in_time, require_file,
                             table_times)

SPEED_UNITS = {"m/s": 1.0, "km/h": 1.0 / 3.6, "knots": 1852.0 / 3600.0}
ASSUMED_VELOCITY_SD = (0.1, 0.1, 0.2)
"""[m/s] N, E, D sigmas of a velocity the file gives without them (a receiver's Doppler velocity)."""
UNKNOWN_SD = 100.0
"""[m/s] sigma of a velocity component the file does not give (speed and course: the vertical)."""
OPTIONAL = ("week", "sd_n", "sd_e", "sd_h", "sd_u", "quality", "n_sat", "hdop", "vn", "ve", "vd", "vu", "speed",
            "course", "sd_vn", "sd_ve", "sd_vu", "device_time")


@dataclass
class GnssTableFormat(TableFormat):
    """How to read a GNSS table; see the module docstring for the column keys."""

    speed_unit: str = "m/s"
    quality: int = 5
    """The fix class of every row where the file has no quality column."""
    field_prefix: str = "gnss.columns"
    """How errors name the columns (the project file's key of this table)."""
    device_time_unit: str = "s"
    """Unit of the ``device_time`` column (the logger's own clock, stamped on the same rows)."""


def read_gnss_table(path, fmt: GnssTableFormat, repairs=None) -> GnssSolution:
    """Read a GNSS table per ``fmt`` into a GnssSolution on GPS time; repairs (a truncated last line, NaN rows,
    repeated stamps) go into ``repairs``."""
    path = require_file(path)
    field_prefix = fmt.field_prefix
    spec = dict(fmt.columns)
    ecef = "x" in spec
    keys = ["time"] + (["x", "y", "z"] if ecef else ["lat", "lon", "height"])
    for k in spec:
        if k not in keys and k not in OPTIONAL and k not in ("lat", "lon", "height", "x", "y", "z"):
            raise VanposInputError(f"unknown column key '{k}'; expected time, lat/lon/height or x/y/z, and any of "
                                   + ", ".join(OPTIONAL), field=f"{field_prefix}.{k}")
    if fmt.speed_unit not in SPEED_UNITS:
        raise VanposInputError(f"unknown speed unit {fmt.speed_unit!r}; expected one of {', '.join(SPEED_UNITS)}",
                               field="gnss.speed_unit")
    if fmt.time_reference == "device":
        raise VanposInputError("a GNSS table's time column must be GPS or UTC time (a device clock is fitted "
                               "against it from a 'device_time' column)", field="gnss.time_reference")
    if ("speed" in spec) != ("course" in spec):
        raise VanposInputError("speed and course come together",
                               field=f"{field_prefix}.{'course' if 'speed' in spec else 'speed'}")
    if ("vn" in spec) != ("ve" in spec):
        raise VanposInputError("vn and ve come together", field=f"{field_prefix}.{'ve' if 'vn' in spec else 'vn'}")
    col, lines = mapped_columns(path, spec, keys, fmt.header, fmt.delimiter, repairs, "GNSS rows", field_prefix,
                                OPTIONAL)
    t = table_times(col["time"], fmt.time_unit, fmt.time_origin, fmt.time_reference, col.get("week"), fmt.gps_week,
                    "gnss")
    keep = order_in_time(path, t, lines, repairs, spec["time"] if isinstance(spec["time"], str) else "time")
    t, lines = t[keep], lines[keep]
    col = {k: v[keep] for k, v in col.items()}
    if len(t) < 2:
        raise VanposInputError("fewer than two GNSS rows", path)
    if ecef:
        lla = geodesy.ecef2lla(np.column_stack([col["x"], col["y"], col["z"]]))
    else:
        lat, lon = col["lat"], col["lon"]
        bad = np.flatnonzero((np.abs(lat) > 90.0) | (np.abs(lon) > 360.0))
        if bad.size:
            hint = " (ECEF numbers in lat/lon columns?)" if abs(lat[bad[0]]) > 1e4 else ""
            raise VanposInputError(f"expected a latitude within +-90 deg and a longitude within +-360 deg, got "
                                   f"{lat[bad[0]]:.9g}, {lon[bad[0]]:.9g}{hint}", path, int(lines[bad[0]]),
                                   f"{field_prefix}.lat")
        lla = np.column_stack([np.radians(lat), np.radians(lon), col["height"]])
    n = len(t)
    quality = col["quality"].astype(int) if "quality" in col else np.full(n, int(fmt.quality))
    n_sat = col["n_sat"].astype(int) if "n_sat" in col else np.zeros(n, int)
    cov = np.zeros((n, 3, 3))
    if "sd_n" in col or "sd_h" in col:
        sd_n = col["sd_n"] if "sd_n" in col else col["sd_h"]
        sd_e = col["sd_e"] if "sd_e" in col else col["sd_h"]
        sd_u = col["sd_u"] if "sd_u" in col else 2.0 * np.maximum(sd_n, sd_e)
        names = ("sd_n" if "sd_n" in col else "sd_h", "sd_e" if "sd_e" in col else "sd_h",
                 "sd_u" if "sd_u" in col else ("sd_n" if "sd_n" in col else "sd_h"))
        for i, sd in enumerate((sd_n, sd_e, sd_u)):
            if np.any(~(sd > 0)):
                k = int(np.argmax(~(sd > 0)))
                raise VanposInputError(f"expected a sigma > 0, got {sd[k]!r}", path, int(lines[k]),
                                       f"{field_prefix}.{names[i]}")
            cov[:, i, i] = sd ** 2
        source = "stated"
    else:
        from vanpos.io.nmea import SD_BY_QUALITY

        unknown = sorted(set(quality.tolist()) - set(SD_BY_QUALITY))
        if unknown:
            raise VanposInputError(f"quality flag {unknown[0]} has no assumed sigma (RTKLIB Q 1-5)", path,
                                   field=f"{field_prefix}.quality")
        hdop = col["hdop"] if "hdop" in col else np.ones(n)
        sd_h = np.array([SD_BY_QUALITY[q] for q in quality]) * np.maximum(hdop, 0.5)
        cov[:, 0, 0] = cov[:, 1, 1] = sd_h ** 2
        cov[:, 2, 2] = (2.0 * sd_h) ** 2
        source = "assumed"
    v_n = cov_v = None
    if "vn" in col or "speed" in col:
        if "vn" in col:
            down = col["vd"] if "vd" in col else (-col["vu"] if "vu" in col else np.zeros(n))
            v_n = np.column_stack([col["vn"], col["ve"], down])
            sd_v = np.array([ASSUMED_VELOCITY_SD[0], ASSUMED_VELOCITY_SD[1],
                             ASSUMED_VELOCITY_SD[2] if ("vd" in col or "vu" in col) else UNKNOWN_SD])
        else:
            speed = col["speed"] * SPEED_UNITS[fmt.speed_unit]
            course = np.radians(col["course"])
            v_n = np.column_stack([speed * np.cos(course), speed * np.sin(course), np.zeros(n)])
            sd_v = np.array([ASSUMED_VELOCITY_SD[0], ASSUMED_VELOCITY_SD[1], UNKNOWN_SD])
        cov_v = np.broadcast_to(np.diag(sd_v ** 2), (n, 3, 3)).copy()
        for i, key in enumerate(("sd_vn", "sd_ve", "sd_vu")):  # stated velocity sigmas replace the assumed
            if key in col:
                sd = col[key]
                if np.any(~(sd > 0)):
                    k = int(np.argmax(~(sd > 0)))
                    raise VanposInputError(f"expected a sigma > 0, got {sd[k]!r}", path, int(lines[k]),
                                           f"{field_prefix}.{key}")
                cov_v[:, i, i] = sd ** 2
    elif any(k in col for k in ("sd_vn", "sd_ve", "sd_vu")):
        raise VanposInputError("velocity sigmas without a velocity (vn, ve or speed, course)",
                               field=f"{field_prefix}.sd_vn")
    clock = None
    if "device_time" in col:
        if fmt.device_time_unit not in TIME_UNITS:
            raise VanposInputError(f"unknown unit {fmt.device_time_unit!r}; expected one of {', '.join(TIME_UNITS)}",
                                   field="gnss.device_time_unit")
        clock = fit_device_clock(col["device_time"] * TIME_UNITS[fmt.device_time_unit], t, path)
    return GnssSolution(t, lla, cov, v_n, cov_v, quality, n_sat, sigma_source=source, device_clock=clock)
