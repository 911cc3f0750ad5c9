"""Odometry as other programs log it: a table of distance increments, of speed, or of four wheel speeds
(a car's CAN bus), on any time base; turned into the distance increments the filter takes.

Columns (``OdometerTableFormat.columns``): ``time``, and ``distance`` [m since the previous row], or
``speed`` (in ``speed_unit``), or the wheel speeds ``fl``, ``fr``, ``rl``, ``rr`` (in ``speed_unit``), of which
``wheels`` says which to average: ``rear`` (default: the rear wheels do not steer, their mean is the speed of
the middle of the rear axle — put the odometer's lever arm there), ``front`` or ``all``. A speed is integrated
between rows by the trapezoid rule.
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import OdometerData
from vanpos.errors import VanposInputError
from vanpos.io.gnss_table import SPEED_UNITS
from vanpos.io.table import TableFormat, mapped_columns, order_in_time, require_file, table_times

WHEELS = {"rear": ("rl", "rr"), "front": ("fl", "fr"), "all": ("fl", "fr", "rl", "rr")}


@dataclass
class OdometerTableFormat(TableFormat):
    """How to read an odometer table; see the module docstring."""

    speed_unit: str = "m/s"
    wheels: str = "rear"
    field_prefix: str = "odometer.columns"


def read_odometer_table(path, fmt: OdometerTableFormat, repairs=None, clock=None) -> OdometerData:
    """Read an odometer table per ``fmt`` into distance increments on GPS time (``clock``: the
    :class:`vanpos.io.table.DeviceClock` for ``time_reference = "device"``)."""
    path = require_file(path)
    spec = dict(fmt.columns)
    if "distance" in spec:
        measured = ["distance"]
    elif "speed" in spec:
        measured = ["speed"]
    else:
        if fmt.wheels not in WHEELS:
            raise VanposInputError(f"expected wheels one of {', '.join(WHEELS)}, got {fmt.wheels!r}",
                                   field="odometer.wheels")
        measured = list(WHEELS[fmt.wheels])
        if not all(k in spec for k in measured):
            missing = next(k for k in measured if k not in spec)
            raise VanposInputError(f"expected a 'distance', a 'speed' or the wheel-speed columns "
                                   f"{', '.join(measured)} ({fmt.wheels} wheels)", field=f"{fmt.field_prefix}.{missing}")
    if fmt.speed_unit not in SPEED_UNITS:
        raise VanposInputError(f"unknown speed unit {fmt.speed_unit!r}; expected one of {', '.join(SPEED_UNITS)}",
                               field="odometer.speed_unit")
    col, lines = mapped_columns(path, spec, ["time", *measured], fmt.header, fmt.delimiter, repairs,
                                "odometer rows", fmt.field_prefix, ("week",))
    t = table_times(col["time"], fmt.time_unit, fmt.time_origin, fmt.time_reference, col.get("week"), fmt.gps_week,
                    "odometer", clock)
    keep = order_in_time(path, t, lines, repairs, spec["time"] if isinstance(spec["time"], str) else "time")
    t = t[keep]
    if len(t) < 2:
        raise VanposInputError("fewer than two odometer rows", path)
    if measured == ["distance"]:
        distance = col["distance"][keep]
    else:
        speed = np.mean([col[k][keep] for k in measured], axis=0) * SPEED_UNITS[fmt.speed_unit]
        distance = np.concatenate([[0.0], 0.5 * (speed[1:] + speed[:-1]) * np.diff(t)])
    return OdometerData(t, distance)
