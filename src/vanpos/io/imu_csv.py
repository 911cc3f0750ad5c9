"""The project's IMU CSV: increments in the body frame, one row per sample.

Columns (header row required, order free)::

    gps_week, gps_tow_s, dtheta_x_rad, dtheta_y_rad, dtheta_z_rad, dv_x_mps, dv_y_mps, dv_z_mps

``gps_week`` + ``gps_tow_s``: GPS time of the sample (end of its interval). ``dtheta_*``: angle
increment [rad] and ``dv_*``: velocity increment (integrated specific force) [m/s] over the interval
since the previous sample, body axes x forward, y right, z down.
"""

import numpy as np

from vanpos.containers import ImuData
from vanpos.io.csv_table import check_increasing, read_numeric_csv, write_numeric_csv
from vanpos.timescale import gps_seconds, week_tow

COLUMNS = ("gps_week", "gps_tow_s", "dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad",
           "dv_x_mps", "dv_y_mps", "dv_z_mps")


def write_imu_csv(path, imu: ImuData):
    week, tow = week_tow(imu.time)
    columns = dict(zip(COLUMNS, [week, tow, *imu.dtheta_b.T, *imu.dv_b.T]))
    write_numeric_csv(path, columns, ["%d", "%.6f"] + ["%.12e"] * 6)


def read_imu_csv(path) -> ImuData:
    table = read_numeric_csv(path, COLUMNS)
    time = gps_seconds(table["gps_week"], table["gps_tow_s"])
    check_increasing(path, time, field="gps_tow_s")
    return ImuData(time, np.column_stack([table[c] for c in COLUMNS[2:5]]),
                   np.column_stack([table[c] for c in COLUMNS[5:8]]))
