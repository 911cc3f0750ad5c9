"""``vanpos init IMU GNSS``: inspect a drive's files and write a commented project file that runs as it is.

What is read from the data, and how (each guess is written beside its key in the file, and printed):

- **formats**: our IMU CSV and KF-GINS increments by their layout, else a CSV table with a header whose
  columns are recognised by name (``gx``/``gyro_x``/``wx``…, ``ax``/``acc_x``…, ``gps_week`` + ``tow``,
  Unix seconds, milliseconds); RTKLIB ``.pos`` by its header, NMEA by its ``$`` sentences, else a GNSS
  CSV table whose columns are recognised by name (:data:`GNSS_COLUMNS`: lat / lon / height, sigmas,
  satellites, HDOP, NED velocity or speed and course; an ``alt`` column and a fix-type column are said
  to be checked, not guessed).
- **units**: from the names' suffixes (``_dps``, ``_g``, ``_mps2``…) or, where they say nothing, from the
  magnitudes: the accelerometer's magnitude at rest is g (1 in g, 9.8 in m/s², 9.8/rate as increments),
  a car never turns at 10 rad/s (so a gyro reaching that counts deg/s).
- **time base**: the time column's name and size (seconds of week with a week column, Unix seconds or
  milliseconds), checked against the GNSS span; a counter since power-up (a device clock) is an error
  saying what to add, not a guess.
- **mounting**: the sensor axis that points down from the specific force at rest, and the forward axis
  from the correlation of the horizontal accelerometer axes with the GNSS speed's rate of change while
  driving; the resulting ``sensor_to_body_rph_deg`` levels the IMU as it stood parked (so it holds the
  road's slope there too): a first guess the ``mv`` state refines, to check.
- **noise**: the sample-to-sample scatter of the gyro and accelerometer while driving (the vibration a
  filter must allow for), median over the axes; bias and scale-factor priors from the grade whose noise
  is nearest (``docs/imu-grades.md``; of grades as near, within a factor 1.5, the one with the larger
  biases), the gyro bias prior at least three times the mean rate at rest.
- **GNSS**: fix classes present (``accept_quality``: fixed and float where there are any, else all),
  velocity present or not.

What it cannot know and the user must check: the lever arms (written as zero), the residual yaw of the
mount, the GNSS antenna names. A guess it cannot make (no column it recognises, no overlap in time, no
motion to tell the forward axis) is an error naming the file and what it looked for.
"""

import re
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError

G = 9.80665
GYRO_NAMES = r"(g|w|gyr|gyro|omega|rate|ang(ular)?[_ ]?rate|wb)[_ ]?"
ACCEL_NAMES = r"(a|acc|accel|f|fb|sf)[_ ]?"


def _header(path):
    """The file's first line that is neither blank nor a ``#`` comment (the file is not read further)."""
    from vanpos.io.table import require_file

    with open(require_file(path), "rb") as handle:
        for number, raw in enumerate(handle, 1):
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise VanposInputError("not a text (UTF-8) file", path, number) from None
            if line.strip() and not line.startswith("#"):
                return line
    return ""


def _split(line):
    if "," in line:
        return [c.strip() for c in line.split(",")], ","
    if ";" in line:
        return [c.strip() for c in line.split(";")], ";"
    if "\t" in line:
        return [c.strip() for c in line.split("\t")], "tab"
    return line.split(), "whitespace"


def _find(names, pattern):
    """The first header name matching ``pattern`` (case-insensitive, whole name up to a unit suffix)."""
    for name in names:
        if re.fullmatch(pattern + r"([_ \[(].*)?", name.strip().lower()):
            return name
    return None


def _table(path, names, delimiter):
    """The numeric table of a headed file as {name: (N,)}, read by the project's table reader (a bad cell is an
    error naming its line; rows with NaN are dropped)."""
    from vanpos.io.table import Repairs, drop_bad_rows, read_rows

    sep = {",": ",", ";": ";", "tab": "\t"}.get(delimiter)
    data, lines = read_rows(path, names, sep, header_lines=1, repairs=Repairs())
    data, _ = drop_bad_rows(path, data, lines, Repairs(), names)
    if len(data) < 10:
        raise VanposInputError(f"fewer than 10 numeric rows under the header ({len(data)})", path)
    return {n: data[:, i] for i, n in enumerate(names)}


def _time_base(path, names, table, what):
    """(time column, week column or None, time_unit, time_reference, GPS seconds (N,), notes)."""
    from vanpos.timescale import UNIX_TO_GPS_S, gps_seconds, utc_to_gps

    lower = {n.lower(): n for n in names}
    week = next((lower[k] for k in ("gps_week", "week", "gpsweek", "wn") if k in lower), None)
    tow = _find(names, r"(gps_)?(tow|sow|time_of_week|seconds_of_week|gps_tow)")
    if week is not None and tow is not None:
        t = gps_seconds(table[week], table[tow])
        return tow, week, "s", "gps_week_seconds", t, [f"time: {week!r} + {tow!r} (GPS week and seconds)"]
    for name in names:
        low = name.lower()
        if "unix" not in low and "epoch" not in low and not low.startswith(("utc", "t_utc", "gpst_unix")):
            continue
        v = table[name]
        unit = "ms" if np.nanmedian(v) > 1e11 else "s"
        secs = v / (1e3 if unit == "ms" else 1.0)
        gpst = "gpst" in low
        t = secs - UNIX_TO_GPS_S if gpst else utc_to_gps(secs - UNIX_TO_GPS_S)
        ref = "unix_gpst" if gpst else "unix_utc"
        said = "by its name" if gpst or "utc" in low else \
            "CHECK: its name says neither GPST nor UTC, UTC assumed (the two are 18 s apart)"
        return name, None, unit, ref, t, [f"time: {name!r}, Unix {unit} in {'GPST' if gpst else 'UTC'} ({said})"]
    cand = _find(names, r"(time|t|timestamp|stamp|gps_time|sec|seconds|ms|time_ms|t_ms)")
    if cand is not None:
        raise VanposInputError(
            f"the {what}'s time column {cand!r} is not GPS week seconds (no week column) nor Unix time by its "
            "name: a device clock or seconds of week without the week. Add a 'gps_week' column, or write "
            "the [imu] table by hand (docs/project-file.md: time_reference, gps_week, time_tag, device clocks)",
            path)
    raise VanposInputError(f"no time column recognised in the header {names}; expected gps_week + gps_tow_s, "
                           "unix seconds or ms", path)


def _unit_from_name(name, options):
    low = name.lower()
    for suffix, unit in options:
        if low.endswith(suffix):
            return unit
    return None


def _imu_table(path, first):
    from vanpos.io.table import is_number

    names, delimiter = _split(first)
    if all(is_number(n) for n in names):
        raise VanposInputError("the IMU file has no header row: vanpos init reads tables whose first row names "
                               "the columns (or vanpos / KF-GINS files); write the [imu] table by hand "
                               "(docs/project-file.md)", path)
    cols = {}
    for axis in "xyz":
        cols["g" + axis] = _find(names, GYRO_NAMES + axis)
        cols["a" + axis] = _find(names, ACCEL_NAMES + axis)
    missing = [k for k, v in cols.items() if v is None]
    if missing:
        raise VanposInputError(f"no column recognised for {', '.join(missing)} in the header {names}; expected "
                               "names like gx / gyro_x / wx and ax / acc_x (a unit suffix allowed)", path)
    table = _table(path, names, delimiter)
    time_col, week_col, time_unit, time_ref, t, notes = _time_base(path, names, table, "IMU")
    dt = np.median(np.diff(t))
    if not 1e-4 < dt < 0.1:
        raise VanposInputError(f"the IMU rows are {dt:.3g} s apart by column {time_col!r} ({time_unit}): not an "
                               "IMU rate of 10 Hz to 10 kHz; check the time column", path)
    gyro = np.column_stack([table[cols[k]] for k in ("gx", "gy", "gz")])
    accel = np.column_stack([table[cols[k]] for k in ("ax", "ay", "az")])
    g_unit = _unit_from_name(cols["gx"], [("dps", "deg/s"), ("deg_s", "deg/s"), ("degs", "deg/s"), ("rad_s", "rad/s"),
                                          ("rads", "rad/s"), ("rps", "rad/s")])
    a_unit = _unit_from_name(cols["ax"], [("_g", "g"), ("mps2", "m/s^2"), ("ms2", "m/s^2"), ("m_s2", "m/s^2")])
    norm = np.median(np.linalg.norm(accel, axis=1))
    if a_unit is None:
        if 0.7 < norm < 1.3:
            a_unit = "g"
        elif 7.0 < norm < 12.5:
            a_unit = "m/s^2"
        elif 0.7 < norm / (G * dt) < 1.3:
            a_unit = "m/s"
        else:
            raise VanposInputError(f"the accelerometer's median magnitude is {norm:.4g}: not g (1), m/s^2 (9.8) nor "
                                   f"m/s increments ({G * dt:.3g}); check the columns {cols['ax']!r}..", path)
        notes.append(f"accelerometer unit {a_unit} (median magnitude {norm:.3f})")
    if g_unit is None:
        peak = np.percentile(np.abs(gyro), 99.9)
        increments = a_unit == "m/s"
        g_unit = ("deg" if peak > 0.2 else "rad") if increments else ("deg/s" if peak > 2.0 else "rad/s")
        notes.append(f"gyro unit {g_unit} (99.9th percentile {peak:.3g}: a car turns at most ~1 rad/s)")
    to_si = np.pi / 180.0 if g_unit.startswith("deg") else 1.0
    rate = gyro * to_si / (dt if g_unit in ("deg", "rad") else 1.0)
    force = accel * {"g": G, "m/s^2": 1.0, "m/s": 1.0 / dt}[a_unit]
    keys = (["week"] if week_col else []) + ["time", "gx", "gy", "gz", "ax", "ay", "az"]
    cols.update(week=week_col, time=time_col)
    columns = ", ".join(f'{k} = "{cols[k]}"' for k in keys)
    lines = ['format = "table"', f'delimiter = "{delimiter}"', f"columns = {{ {columns} }}",
             f'time_unit = "{time_unit}"', f'time_reference = "{time_ref}"',
             f'gyro_unit = "{g_unit}"', f'accel_unit = "{a_unit}"']
    return lines, notes, t, rate, force


def _imu(path):
    """(lines for [imu], notes, time (N,), rate (N, 3) [rad/s], specific force (N, 3) [m/s^2]) in sensor axes."""
    first = _header(path)
    fields, _ = _split(first)
    if [f.lower() for f in fields[:2]] == ["gps_week", "gps_tow_s"] and any("dtheta" in f for f in fields):
        from vanpos.io.imu_csv import read_imu_csv

        imu = read_imu_csv(path)
        return ['format = "vanpos"'], ["our IMU CSV (body-frame increments): no unit or axis guess needed"], \
            imu.time, imu.omega_ib_b, imu.f_b
    return _imu_table(path, first)


def _gnss(path):
    """(lines for [[gnss]], notes, GnssSolution) of a GNSS file."""
    first = _header(path)
    if first.startswith("%") or path.suffix.lower() == ".pos":
        from vanpos.io.rtklib_pos import read_pos

        sol = read_pos(path)
        fmt = "rtklib"
    elif first.startswith("$"):
        from vanpos.io.nmea import read_nmea

        sol = read_nmea(path).solution
        fmt = "nmea"
    else:
        sol, table_lines, notes = _gnss_table(path, first)
        fmt = "table"
    q = sorted(set(int(x) for x in sol.quality))
    accept = [x for x in q if x in (1, 2)] or q
    notes = (notes if fmt == "table" else []) + [
        f"{fmt}: {len(sol)} epochs, fix classes {q} ({', '.join(f'{k}: {int(np.sum(sol.quality == k))}' for k in q)})"]
    out = [f'format = "{fmt}"', *(table_lines if fmt == "table" else []), f"accept_quality = {accept}",
           f"velocity = {'true' if sol.v_n is not None else 'false'}"]
    if sol.v_n is None:
        notes.append("no velocity in the solution: position only (the stops and the course from the positions)")
    else:
        agree = _velocity_agreement(sol)
        if agree is not None and agree > 3.0:
            out[-1] = "velocity = false                 # its velocity disagrees with its own positions (below)"
            notes.append(f"the solution's velocity disagrees with the differences of its positions (90th percentile "
                         f"{agree:.1f} sigma while driving): positions only; the velocity still finds the stops")
    return out, notes, sol


GNSS_COLUMNS = (
    ("lat", r"(lat|latitude)(_deg)?"), ("lon", r"(lon|lng|long|longitude)(_deg)?"),
    ("height", r"(h|height|h_ell|hae|ellipsoidal_height|alt|altitude|h_msl|hmsl|msl)(_m)?"),
    ("sd_n", r"(sd|std|sigma)_?n(orth)?(_m)?"), ("sd_e", r"(sd|std|sigma)_?e(ast)?(_m)?"),
    ("sd_u", r"(sd|std|sigma)_?(u|up|v|vert)(_m)?"), ("sd_h", r"(sd|std|sigma)_?(h|hor|horiz|horizontal)(_m)?"),
    ("n_sat", r"(ns|n_?sats?|nsv|num_?sv|num_?sats?|sats|satellites)"), ("hdop", r"hdop"),
    ("vn", r"(v_?n|vel_?n|v_?north)(_mps|_m_s)?"), ("ve", r"(v_?e|vel_?e|v_?east)(_mps|_m_s)?"),
    ("vd", r"(v_?d|vel_?d|v_?down)(_mps|_m_s)?"), ("vu", r"(v_?u|vel_?u|v_?up)(_mps|_m_s)?"),
    ("speed", r"(speed|spd|ground_?speed|sog|gspeed)"), ("course", r"(course|cog|track|course_over_ground)(_deg)?"))
"""The columns of a GNSS table ``vanpos init`` recognises, by name (case-insensitive, a unit suffix allowed)."""


def _gnss_table(path, first):
    """(GnssSolution, lines for [[gnss]] after ``format``, notes) of a headed CSV of GNSS fixes."""
    from vanpos.io.gnss_table import GnssTableFormat, read_gnss_table
    from vanpos.io.table import Repairs, is_number

    names, delimiter = _split(first)
    if all(is_number(n) for n in names):
        raise VanposInputError("not an RTKLIB .pos nor an NMEA log, and a table without a header row: write the "
                               "[[gnss]] table by hand (docs/project-file.md, format = \"table\")", path)
    found = {}
    for key, pattern in GNSS_COLUMNS:
        name = _find([n for n in names if n not in found.values()], pattern)
        if name is not None:
            found[key] = name
    missing = [k for k in ("lat", "lon", "height") if k not in found]
    if missing:
        raise VanposInputError(f"not an RTKLIB .pos nor an NMEA log, and no {', '.join(missing)} column recognised "
                               f"in the header {names} (expected names like lat / latitude, lon / lng, height / alt): "
                               "write the [[gnss]] table by hand (docs/project-file.md, format = \"table\")", path)
    for a, b in (("speed", "course"), ("vn", "ve")):
        if (a in found) != (b in found):
            found.pop(a, None), found.pop(b, None)
    if "vn" in found:
        found.pop("speed", None), found.pop("course", None)
    table = _table(path, names, delimiter)
    time_col, week_col, time_unit, time_ref, t, notes = _time_base(path, names, table, "GNSS")
    columns = {"time": time_col, **({"week": week_col} if week_col else {}), **found}
    notes.append("GNSS table columns: " + ", ".join(f"{k} = {v!r}" for k, v in columns.items()))
    speed_unit = "m/s"
    if "speed" in found:
        low = found["speed"].lower()
        speed_unit = "km/h" if low.endswith(("kmh", "kph", "km_h")) else "knots" if low.endswith(("kn", "knots", "kt")) \
            else "m/s"
        notes.append(f"speed unit {speed_unit} (by the name {found['speed']!r}"
                     + ("; CHECK: no unit in the name, m/s assumed)" if speed_unit == "m/s" and not
                        low.endswith(("mps", "m_s", "ms")) else ")"))
    if "course" in found and np.nanmax(np.abs(table[found["course"]])) <= 2.0 * np.pi + 1e-6 and \
            np.nanmax(table[found["course"]]) - np.nanmin(table[found["course"]]) > 0.5:
        notes.append(f"CHECK: every value of the course column {found['course']!r} lies within ±2π although it turns: "
                     "degrees are assumed (the reader's unit); if it is in radians, convert it")
    if found["height"].lower().startswith(("alt", "h_msl", "hmsl", "msl")):
        notes.append(f"CHECK: the height column {found['height']!r} is taken as the ellipsoidal height; if it is "
                     "above mean sea level (as a receiver's 'altitude' often is) every height is off by the geoid "
                     "separation (tens of metres): convert it, or give the ellipsoidal height column")
    quality = next((n for n in names if n.lower() in ("q", "quality", "fix", "fix_type", "fixtype", "fix_quality",
                                                      "status", "mode")), None)
    if quality is not None:
        notes.append(f"CHECK: the column {quality!r} is not read as the fix class: RTKLIB's Q, NMEA GGA's quality "
                     "and a u-blox fix type number their classes differently; every row is taken as a single "
                     "fix (quality 5) — map it with columns.quality if it is RTKLIB's Q")
    if not any(k in found for k in ("sd_n", "sd_h")):
        notes.append("no sigma columns: the reader assumes the single-fix figure times the HDOP, and the filter's "
                     "innovations scale it where it is too small")
    fmt = GnssTableFormat({k: v for k, v in columns.items()}, header=True,
                          delimiter={"whitespace": None, "tab": "\t"}.get(delimiter, delimiter),
                          time_unit=time_unit, time_reference=time_ref, speed_unit=speed_unit, quality=5,
                          field_prefix="columns")
    sol = read_gnss_table(path, fmt, Repairs())
    cols = ", ".join(f'{k} = "{v}"' for k, v in columns.items())
    lines = [f'delimiter = "{delimiter}"', f"columns = {{ {cols} }}", f'time_unit = "{time_unit}"',
             f'time_reference = "{time_ref}"', *([f'speed_unit = "{speed_unit}"'] if "speed" in found else []),
             "quality = 5                      # the fix class of every row (no quality column read)"]
    return sol, lines, notes


def _velocity_agreement(sol):
    """90th percentile, while driving, of the horizontal difference between a solution's velocity and the
    central differences of its positions, in sigmas of both; None where too few epochs. With honest sigmas
    the difference's norm over ``sqrt(2 var)`` (var: the per-axis variance of both) has a 90th percentile of
    1.52 (a 2-D Rayleigh); the caller's threshold of 3 is twice that."""
    from dataclasses import replace

    from vanpos.ins.alignment import gnss_velocity

    v_pos, cov_pos = gnss_velocity(replace(sol, v_n=None, cov_v_ned=None))
    moving = np.hypot(sol.v_n[:, 0], sol.v_n[:, 1]) > 3.0
    if np.sum(moving) < 20:
        return None
    d = (sol.v_n - v_pos)[moving, :2]
    var = (sol.cov_v_ned[moving, 0, 0] + sol.cov_v_ned[moving, 1, 1] + cov_pos[moving, 0, 0] + cov_pos[moving, 1, 1]) / 2
    return float(np.percentile(np.hypot(d[:, 0], d[:, 1]) / np.sqrt(2 * var), 90))


def _speed(sol):
    """GNSS horizontal speed (E,) [m/s] from its velocity or its positions."""
    if sol.v_n is not None:
        return np.hypot(sol.v_n[:, 0], sol.v_n[:, 1])
    from vanpos.ins.alignment import gnss_velocity

    return np.hypot(*gnss_velocity(sol)[0][:, :2].T)


def _mount(path, t, rate, force, sol):
    """(sensor_to_body [roll, pitch, yaw] deg, notes, parked start [s] or 0) from the data."""
    from vanpos.rotation import rph_from_mat

    speed = _speed(sol)
    moving = sol.time[speed > 0.5]
    start_moving = moving[0] if len(moving) else sol.time[-1]
    rest = (t >= max(t[0], sol.time[0])) & (t < start_moving - 1.0)
    parked = float(np.sum(np.diff(t)[rest[1:]])) if np.any(rest) else 0.0
    if parked < 5.0:  # no parked start: wherever the GNSS says the car stands
        inside = (t >= sol.time[0]) & (t <= sol.time[-1])
        rest = inside & (np.interp(t, sol.time, speed) < 0.2)
        if np.sum(np.diff(t)[rest[1:]]) < 5.0:
            raise VanposInputError("no 5 s where the car stands still (GNSS speed < 0.2 m/s) to tell the IMU's "
                                   "down axis; write sensor_to_body_rph_deg by hand", path)
    f_rest = force[rest].mean(axis=0)
    down = -f_rest / np.linalg.norm(f_rest)  # at rest the specific force points up
    # forward: the horizontal axis whose acceleration follows the GNSS speed's rate of change
    driving = speed > 3.0
    if np.sum(driving) < 20:
        raise VanposInputError("the GNSS shows under 20 epochs faster than 3 m/s: no driving to tell the IMU's "
                               "forward axis; write sensor_to_body_rph_deg by hand", path)
    a_long = np.gradient(speed, sol.time)
    window = max(1, int(round(0.5 / np.median(np.diff(t)))))  # the IMU averaged over about a second
    kernel = np.ones(2 * window + 1) / (2 * window + 1)
    horizontal = force - np.outer(force @ down, down)
    smooth = np.column_stack([np.convolve(horizontal[:, i], kernel, mode="same") for i in range(3)])
    at_fix = np.column_stack([np.interp(sol.time, t, smooth[:, i]) for i in range(3)])
    inside = driving & (sol.time > t[0] + 2.0) & (sol.time < t[-1] - 2.0)
    candidates = []
    for axis in np.eye(3):
        a = axis - (axis @ down) * down
        if np.linalg.norm(a) < 0.5:
            continue  # the axis that points down
        a /= np.linalg.norm(a)
        corr = np.corrcoef(at_fix[inside] @ a, a_long[inside])[0, 1]
        candidates.append((abs(corr), np.sign(corr) * a, corr))
    strength, forward, corr = max(candidates, key=lambda c: c[0])
    if strength < 0.5:
        raise VanposInputError(f"no accelerometer axis follows the GNSS speed changes (best correlation {corr:.2f}): "
                               "cannot tell the forward axis; write sensor_to_body_rph_deg by hand", path)
    right = np.cross(down, forward)
    C_bs = np.array([forward, right, down])  # rows: body axes in sensor coordinates
    rph = np.degrees(rph_from_mat(C_bs))
    rph = (rph + 180.0) % 360.0 - 180.0
    sensor = "xyz"[int(np.argmax(np.abs(C_bs[0])))]
    sign = "+" if C_bs[0, "xyz".index(sensor)] > 0 else "-"
    notes = [f"mounting: down = sensor {down.round(3).tolist()} (specific force at rest), forward = {sign}sensor "
             f"{sensor} (correlation {corr:+.2f} with the GNSS speed's rate of change)"]
    return rph, notes, parked, rest


def _noise(t, rate, force, sol, rest):
    """The [imu.noise] lines from the scatter while driving and the nearest grade's priors."""
    from vanpos.grades import PRESETS
    from vanpos.units import DEG_PER_H, DEG_PER_SQRT_H, MG, MPS_PER_SQRT_H, PPM, UG

    dt = float(np.median(np.diff(t)))
    driving = np.interp(t, sol.time, _speed(sol)) > 3.0
    if np.sum(driving) < 100:
        driving = np.ones(len(t), bool)
    dg = np.diff(rate[driving], axis=0)
    da = np.diff(force[driving], axis=0)
    arw = float(np.median(np.std(dg, axis=0)) / np.sqrt(2.0) * np.sqrt(dt))  # rad/sqrt(s)
    vrw = float(np.median(np.std(da, axis=0)) / np.sqrt(2.0) * np.sqrt(dt))  # m/s/sqrt(s)
    arw_h = arw / DEG_PER_SQRT_H
    # the grade of the nearest noise; of grades as near (within a factor 1.5), the one with the larger biases
    graded = [g for g in PRESETS.values() if g.gyro.noise_density > 0]
    distance = {g.name: abs(np.log(g.gyro.noise_density / DEG_PER_SQRT_H) - np.log(arw_h)) for g in graded}
    best = min(distance.values())
    nearest = max((g for g in graded if distance[g.name] <= best + np.log(1.5)), key=lambda g: g.accel.bias)
    bias_rest = float(np.linalg.norm(rate[rest].mean(axis=0))) if np.any(rest) else 0.0
    gyro_bias = max(nearest.gyro.bias / DEG_PER_H, 3.0 * bias_rest / DEG_PER_H)
    lines = [f"arw_deg_per_sqrt_h = {arw_h:.3g}                # scatter while driving: {np.degrees(arw):.3g} deg/sqrt(s)",
             f"vrw_mps_per_sqrt_h = {vrw / MPS_PER_SQRT_H:.3g}                # scatter while driving: {vrw:.3g} m/s/sqrt(s)",
             f"gyro_bias_deg_per_h = {gyro_bias:.4g}          # {nearest.name}'s, or 3 x the mean rate at rest "
             f"({bias_rest / DEG_PER_H:.0f} deg/h)",
             f"accel_bias_mg = {nearest.accel.bias / MG:.3g}                  # {nearest.name}'s",
             f"gyro_bias_instability_deg_per_h = {nearest.gyro.bias_instability / DEG_PER_H:.3g}",
             f"accel_bias_instability_ug = {nearest.accel.bias_instability / UG:.3g}",
             f"bias_correlation_time_s = {nearest.gyro.bias_correlation_time:.4g}",
             f"gyro_scale_factor_ppm = {nearest.gyro.scale_factor / PPM:.4g}",
             f"accel_scale_factor_ppm = {nearest.accel.scale_factor / PPM:.4g}"]
    note = (f"noise: ARW {arw_h:.3g} deg/sqrt(h), VRW {vrw / MPS_PER_SQRT_H:.3g} m/s/sqrt(h) from the driving scatter; priors of "
            f"the nearest grade, {nearest.name}")
    return lines, note


def _relative(path: Path, base: Path):
    import os

    try:
        return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()
    except ValueError:
        return path.resolve().as_posix()


def write_init(imu_path, gnss_paths, out, odometer=None, force=False, progress=print):
    """Inspect the files and write the project file ``out``; returns the notes (also printed by the CLI)."""
    from vanpos.io.atomic import atomic_open
    from vanpos.io.table import require_file

    out = Path(out)
    if out.exists() and not force:
        raise VanposInputError("exists already (give --force to replace it)", out, field="--out")
    imu_path = require_file(imu_path)
    gnss_paths = [require_file(p) for p in gnss_paths]
    if not gnss_paths:
        raise VanposInputError("give at least one GNSS file", field="GNSS")
    progress(f"inspecting {imu_path.name}")
    imu_lines, notes, t, rate, force_b = _imu(imu_path)
    gnss = []
    for p in gnss_paths:
        progress(f"inspecting {p.name}")
        lines, gnotes, sol = _gnss(p)
        gnss.append((p, lines, sol))
        notes += gnotes
    sol = gnss[0][2]
    lo, hi = max(t[0], sol.time[0]), min(t[-1], sol.time[-1])
    if hi - lo < 10.0:
        from vanpos.evaluation import seconds_of_week

        raise VanposInputError(
            f"the IMU (week seconds {seconds_of_week(t[0]):.1f}..{seconds_of_week(t[-1]):.1f}) and the GNSS "
            f"({seconds_of_week(sol.time[0]):.1f}..{seconds_of_week(sol.time[-1]):.1f}) share under 10 s: a wrong "
            "time base (UTC vs GPST, a device clock) or files of different drives", imu_path)
    check = ["the lever arms (written as zero): IMU centre to each antenna, body axes forward-right-down, metres"]
    check += [note for note in notes if "CHECK:" in note]  # what a guess said it could not tell
    mount_lines = []
    if imu_lines[0] != 'format = "vanpos"':
        rph, mnotes, parked, rest = _mount(imu_path, t, rate, force_b, sol)
        notes += mnotes
        mount_lines = [f"sensor_to_body_rph_deg = [{rph[0]:.2f}, {rph[1]:.2f}, {rph[2]:.2f}]   # GUESSED: levelled at "
                       "rest (road slope included), forward from the accelerometer; the residual yaw is the mv state's"]
        check.append("sensor_to_body_rph_deg: the guessed mount (levelled as the car stood; yaw from the "
                     "accelerations)")
        body_rate, body_force = rate, force_b
        from vanpos.rotation import mat_from_rph

        C = mat_from_rph(np.radians(rph))
        body_rate, body_force = rate @ C.T, force_b @ C.T
    else:
        body_rate, body_force = rate, force_b
        speed = np.interp(t, sol.time, _speed(sol))
        rest = speed < 0.2
    noise_lines, noise_note = _noise(t, body_rate, body_force, sol, rest)
    notes.append(noise_note)
    base = out.parent
    stem = out.stem
    text = [f"# vanpos project file written by 'vanpos init' from {imu_path.name} and "
            f"{', '.join(p.name for p in gnss_paths)}.",
            "# Every guess is said beside its key; CHECK marks what the data cannot tell. Run:",
            f"#   vanpos process {out.name}", "# Keys and defaults: docs/project-file.md.", "",
            "[project]", f'name = "{stem}"', "", "[imu]", f'file = "{_relative(imu_path, base)}"', *imu_lines,
            *mount_lines,
            "estimate_time_offset = true     # the IMU stamps' delay against GNSS time, estimated (0.1 s prior)",
            "estimate_time_drift = true      # and its drift (a logger clock off by up to 1000 ppm)", "",
            "[imu.noise]", *noise_lines, ""]
    for k, (p, lines, _) in enumerate(gnss):
        text += ["[[gnss]]", f'name = "{"rover" if k == 0 else f"antenna{k + 1}"}"', f'file = "{_relative(p, base)}"',
                 *lines, "lever_arm_m = [0.0, 0.0, 0.0]    # CHECK: IMU centre to this antenna's phase centre, body axes", ""]
    if odometer is not None:
        odo = require_file(odometer)
        text += ["[odometer]", f'file = "{_relative(odo, base)}"',
                 "lever_arm_m = [0.0, 0.0, 0.0]    # CHECK: IMU centre to the wheel's contact point", ""]
        check.append("the odometer's lever arm")
    text += ["[aiding]", 'zero_velocity = "auto"           # stops from the GNSS speed and the body rate',
             "nonholonomic = true              # a car's wheels do not slip sideways", "",
             "[filter]", 'layout = "full21"', "smoother = true", "",
             "[output]", f'dir = "{stem}-out"', ""]
    with atomic_open(out) as handle:
        handle.write("\n".join(text).rstrip("\n") + "\n")
    from vanpos.project import load_project

    load_project(out)  # what it wrote is a valid project file
    return notes, check
