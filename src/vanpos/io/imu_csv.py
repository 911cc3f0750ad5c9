"""IMU tables: the project's own CSV, and other programs' tables read through a declared format.

The project's IMU CSV: increments in the body frame, one row per sample.

Columns (header row required, order free)::

    gps_week, gps_tow_s, dtheta_x_rad, dtheta_y_rad, dtheta_z_rad, dv_x_mps, dv_y_mps, dv_z_mps

``gps_week`` + ``gps_tow_s``: GPS time of the sample (end of its interval). ``dtheta_*``: angle
increment [rad] and ``dv_*``: velocity increment (integrated specific force) [m/s] over the interval
since the previous sample, body axes x forward, y right, z down.

Other tables (:func:`read_imu_table`, :class:`ImuTableFormat`): any column order, rates or
increments in declared units, the time column's unit and reference, and the sensor-to-body rotation.
Rates are taken as the mean over the interval that ends at their stamp.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vanpos.containers import ImuData
from vanpos.io.csv_table import check_increasing, read_numeric_csv, write_numeric_csv
from vanpos.io.table import TIME_REFERENCES, TIME_UNITS
from vanpos.order_statistics import median, percentile
from vanpos.timescale import gps_seconds, week_tow

COLUMNS = ("gps_week", "gps_tow_s", "dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad",
           "dv_x_mps", "dv_y_mps", "dv_z_mps")


def write_imu_csv(path, imu: ImuData):
    """The project's IMU CSV (:data:`COLUMNS`: GPS week, seconds of week, angle and velocity increments)."""
    week, tow = week_tow(imu.time)
    columns = dict(zip(COLUMNS, [week, tow, *imu.dtheta_b.T, *imu.dv_b.T]))
    write_numeric_csv(path, columns, ["%d", "%.6f"] + ["%.12e"] * 6)


def read_imu_csv(path) -> ImuData:
    """Read the project's IMU CSV (:data:`COLUMNS`); times must increase."""
    table = read_numeric_csv(path, COLUMNS)
    time = gps_seconds(table["gps_week"], table["gps_tow_s"])
    check_increasing(path, time, field="gps_tow_s")
    return ImuData(time, np.column_stack([table[c] for c in COLUMNS[2:5]]),
                   np.column_stack([table[c] for c in COLUMNS[5:8]]))


# --- other programs' IMU tables: a declared column map, units, time scale and mounting -------------

GYRO_UNITS = {"rad/s": (1.0, "rate"), "deg/s": (np.pi / 180.0, "rate"), "rad": (1.0, "increment"),
              "deg": (np.pi / 180.0, "increment")}
ACCEL_UNITS = {"m/s^2": (1.0, "rate"), "g": (None, "rate"), "m/s": (1.0, "increment")}
SENSOR_KEYS = ("gx", "gy", "gz", "ax", "ay", "az")
MAX_VEHICLE_RATE = 10.0
"""[rad/s] (573 deg/s): no road vehicle turns faster; a gyro beyond it has the wrong unit."""


@dataclass
class ImuTableFormat:
    """How to read an IMU table written by another program.

    ``columns``: keys ``time``, ``gx gy gz`` (gyro), ``ax ay az`` (accelerometer) mapped to a header
    name, or to a 0-based column index where the file has no header (``header = False``);
    ``week`` the GPS week column, or ``gps_week`` a fixed week, for ``time_reference =
    "gps_week_seconds"``; ``time_unit`` of the time column (s, ms, us, ns); ``time_origin`` [s]
    added to it (a counter since power-up: the time of its zero); ``time_reference``:
    seconds of GPS week, GPS seconds since 1980-01-06, Unix seconds counted in GPST, or Unix UTC;
    ``gyro_unit``: rad/s, deg/s (rates) or rad, deg (increments); ``accel_unit``: m/s^2, g (rates)
    or m/s (increments); ``g`` [m/s^2] for ``g``; ``sensor_to_body_rph_deg``: a list of (roll,
    pitch, yaw) rotations applied in order, ``v_b = R_n ... R_1 v_s`` with ``R = Rz(yaw) Ry(pitch)
    Rx(roll)``; ``delimiter``: "," or None (whitespace). ``time_tag``: an RTKLIB time-tag file
    (:mod:`vanpos.io.timetag`) whose start is the GPS time of the first row, the time column then
    counting from there (``time_reference`` is not used); ``time_tag_scale`` stretches the column to
    the tag's span (the logger's clock) instead of trusting the sensor's own counter.
    """

    columns: dict
    header: bool = True
    delimiter: str | None = ","
    week: str | int | None = None
    gps_week: int | None = None
    time_unit: str = "s"
    time_origin: float = 0.0
    time_reference: str = "gps_week_seconds"
    gyro_unit: str = "deg/s"
    accel_unit: str = "g"
    time_tag: str | None = None
    time_tag_scale: bool = False
    g: float = 9.80665
    sensor_to_body_rph_deg: tuple = ()

    def rotation(self):
        """C_bs (3, 3): sensor axes to body axes."""
        from vanpos.rotation import mat_from_rph

        C = np.eye(3)
        for rph in self.sensor_to_body_rph_deg:
            C = mat_from_rph(np.radians(rph)) @ C
        return C


def read_imu_table(path, fmt: ImuTableFormat, repairs=None, clock=None) -> ImuData:
    """Read an IMU table per ``fmt`` into body-frame increments on GPS time; repairs (a truncated last
    line, NaN rows, repeated stamps) go into ``repairs`` (:class:`vanpos.io.table.Repairs`); ``clock``: the
    :class:`vanpos.io.table.DeviceClock` for ``time_reference = "device"``."""
    from vanpos.errors import VanposInputError
    from vanpos.io.table import mapped_columns, order_in_time, table_times

    path = Path(path)
    keys = ["time", *SENSOR_KEYS] + (["week"] if fmt.week is not None else [])
    spec = dict(fmt.columns)
    if fmt.week is not None:
        spec["week"] = fmt.week
    missing = [k for k in keys if k not in spec]
    if missing:
        raise VanposInputError(f"no column given for '{missing[0]}'", field=f"imu.columns.{missing[0]}")
    if fmt.gyro_unit not in GYRO_UNITS:
        raise VanposInputError(f"unknown unit {fmt.gyro_unit!r}; expected one of {', '.join(GYRO_UNITS)}",
                               field="imu.gyro_unit")
    if fmt.accel_unit not in ACCEL_UNITS:
        raise VanposInputError(f"unknown unit {fmt.accel_unit!r}; expected one of {', '.join(ACCEL_UNITS)}",
                               field="imu.accel_unit")
    if fmt.time_unit not in TIME_UNITS:
        raise VanposInputError(f"unknown unit {fmt.time_unit!r}; expected one of {', '.join(TIME_UNITS)}",
                               field="imu.time_unit")
    if fmt.time_reference not in TIME_REFERENCES:
        raise VanposInputError(f"unknown time reference {fmt.time_reference!r}; expected one of "
                               + ", ".join(TIME_REFERENCES), field="imu.time_reference")
    if fmt.time_reference == "gps_week_seconds" and fmt.week is None and fmt.gps_week is None \
            and fmt.time_tag is None:
        raise VanposInputError("seconds of week need the week: a 'week' column or 'gps_week'", field="imu.gps_week")
    col, lines = mapped_columns(path, spec, keys, fmt.header, fmt.delimiter, repairs, "IMU rows", "imu.columns")
    t = col["time"] * TIME_UNITS[fmt.time_unit] + fmt.time_origin
    if fmt.time_tag is not None:
        from vanpos.io.timetag import read_time_tag

        tag = read_time_tag(fmt.time_tag)
        scale = tag.span_s / (t[-1] - t[0]) if fmt.time_tag_scale and t[-1] > t[0] and tag.span_s > 0 else 1.0
        t = tag.start + (t - t[0]) * scale
    else:
        t = table_times(col["time"], fmt.time_unit, fmt.time_origin, fmt.time_reference, col.get("week"),
                        fmt.gps_week, "imu", clock)
    keep = order_in_time(path, t, lines, repairs, spec["time"] if isinstance(spec["time"], str) else "time")
    t, lines = t[keep], lines[keep]
    gyro = np.column_stack([col[k][keep] for k in ("gx", "gy", "gz")])
    accel = np.column_stack([col[k][keep] for k in ("ax", "ay", "az")])
    if len(t) < 2:
        raise VanposInputError("fewer than two IMU rows", path)
    g_scale, g_kind = GYRO_UNITS[fmt.gyro_unit]
    a_scale, a_kind = ACCEL_UNITS[fmt.accel_unit]
    if a_scale is None:
        a_scale = fmt.g
    dt = np.diff(t, prepend=np.nan)
    dt[0] = dt[1]
    gyro = gyro * g_scale
    accel = accel * a_scale
    rate = gyro if g_kind == "rate" else gyro / dt[:, None]
    force = accel if a_kind == "rate" else accel / dt[:, None]
    _check_units(path, fmt, rate, force, spec)
    C_bs = fmt.rotation()
    dtheta = (gyro * dt[:, None] if g_kind == "rate" else gyro) @ C_bs.T
    dv = (accel * dt[:, None] if a_kind == "rate" else accel) @ C_bs.T
    return ImuData(t, dtheta, dv)


def _check_units(path, fmt, rate, force, spec):
    """A declared unit the numbers contradict is an error naming the column: a gyro beyond any
    vehicle's rate, an accelerometer whose magnitude is not near 1 g."""
    from vanpos.errors import VanposInputError

    peak = percentile(np.abs(rate), 99.9, axis=0)
    if np.any(peak > MAX_VEHICLE_RATE):
        axis = int(np.argmax(peak))
        hint = " (are they deg/s?)" if fmt.gyro_unit in ("rad/s", "rad") else ""
        raise VanposInputError(f"gyro reads up to {peak[axis]:.1f} rad/s after the declared unit "
                               f"{fmt.gyro_unit!r}, beyond any vehicle's {MAX_VEHICLE_RATE:.0f} rad/s{hint}",
                               path, field=f"imu.columns.{SENSOR_KEYS[axis]}")
    magnitude = float(median(np.linalg.norm(force, axis=1)))
    if not 0.5 * 9.8 < magnitude < 2.0 * 9.8:
        hint = {"m/s^2": " (are they in g? then accel_unit = \"g\")",
                "g": " (are they m/s^2? then accel_unit = \"m/s^2\")"}.get(fmt.accel_unit, "")
        raise VanposInputError(f"the accelerometer's median magnitude is {magnitude:.3g} m/s^2 after the declared "
                               f"unit {fmt.accel_unit!r}; expected about 9.8{hint}", path,
                               field=f"imu.columns.{spec.get('ax', 'ax')}")
