"""KF-GINS (i2Nav, Wuhan University) text formats, so its users can bring their files as they are.

Whitespace-separated numbers, no header; time is GPS seconds of week (the week is given by the user):

* IMU: ``time dtheta_x dtheta_y dtheta_z dv_x dv_y dv_z`` — increments [rad], [m/s] over the
  interval ending at ``time``, body axes forward-right-down (columns beyond the seventh ignored);
* GNSS: ``time lat_deg lon_deg h_m sd_n_m sd_e_m sd_d_m`` (a position solution; extra columns ignored);
* navigation result: ``week time lat_deg lon_deg h_m vn ve vd roll_deg pitch_deg yaw_deg``.
"""

import numpy as np

from vanpos.containers import GnssSolution, ImuData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.atomic import BlockWriter, atomic_open
from vanpos.io.columns import KFGINS_NAV, names
from vanpos.io.table import drop_bad_rows, order_in_time, read_rows
from vanpos.timescale import SECONDS_PER_WEEK, gps_seconds, week_tow

IMU_NAMES = ("time", "dtheta_x", "dtheta_y", "dtheta_z", "dv_x", "dv_y", "dv_z")
GNSS_NAMES = ("time", "lat_deg", "lon_deg", "h_m", "sd_n_m", "sd_e_m", "sd_d_m")
NAV_NAMES = names(KFGINS_NAV)


def _table(path, names, repairs):
    data, lines = read_rows(path, names, None, 0, repairs=repairs)
    data, lines = drop_bad_rows(path, data, lines, repairs, names)
    return data, lines


def read_kfgins_imu(path, gps_week, repairs=None) -> ImuData:
    """A KF-GINS IMU text file (seconds of week ``gps_week``, angle [rad] and velocity [m/s] increments)."""
    data, lines = _table(path, IMU_NAMES, repairs)
    t = gps_seconds(gps_week, data[:, 0])
    keep = order_in_time(path, t, lines, repairs)
    return ImuData(t[keep], data[keep, 1:4], data[keep, 4:7])


def read_kfgins_gnss(path, gps_week, repairs=None) -> GnssSolution:
    """A KF-GINS GNSS file (seconds of week, lat/lon [deg], height [m], N/E/D sigmas [m])."""
    data, lines = _table(path, GNSS_NAMES, repairs)
    t = gps_seconds(gps_week, data[:, 0])
    keep = order_in_time(path, t, lines, repairs)
    data, lines = data[keep], np.asarray(lines)[keep]
    not_positive = data[:, 4:7] <= 0
    if np.any(not_positive):
        row, col = (int(x) for x in np.argwhere(not_positive)[0])
        raise VanposInputError(f"expected a sigma above 0, got {data[row, 4 + col]:g}", path, int(lines[row]),
                               GNSS_NAMES[4 + col])
    cov = np.zeros((len(data), 3, 3))
    for i in range(3):
        cov[:, i, i] = data[:, 4 + i] ** 2
    lla = np.column_stack([np.radians(data[:, 1]), np.radians(data[:, 2]), data[:, 3]])
    return GnssSolution(t[keep], lla, cov)


def read_kfgins_nav(path, repairs=None) -> Trajectory:
    """A KF-GINS navigation result (week, seconds, lat/lon/h, NED velocity, roll/pitch/yaw [deg])."""
    data, lines = _table(path, NAV_NAMES, repairs)
    t = gps_seconds(data[:, 0], data[:, 1])
    keep = order_in_time(path, t, lines, repairs)
    d = data[keep]
    return Trajectory(t[keep], np.column_stack([np.radians(d[:, 2]), np.radians(d[:, 3]), d[:, 4]]), d[:, 5:8],
                      np.radians(d[:, 8:11]))


def write_kfgins_nav(path, traj: Trajectory):
    """The trajectory as a KF-GINS navigation result (for tools built around it)."""
    with NavWriter(path) as writer:
        writer.write(traj)


class NavWriter(BlockWriter):
    """A KF-GINS navigation file written block by block (atomically, when the block ends well)."""

    def write(self, traj: Trajectory):
        """Append ``traj``'s samples: ``%d %.6f %.10f %.10f %.4f`` + 3 x ``%.5f`` + 3 x ``%.6f``."""
        from vanpos.io.fixed_text import write_fixed

        week, tow = week_tow(traj.time)
        rph = np.degrees(traj.rph)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        table = np.column_stack([week, tow, np.degrees(traj.lla[:, :2]), traj.lla[:, 2], traj.v_n, rph])
        if not write_fixed(self.handle, table, np.array([0, 6, 10, 10, 4, 5, 5, 5, 6, 6, 6]), delimiter=" "):
            raise ValueError("a navigation value of 1e15 or more: not a trajectory")


def write_kfgins_gnss(path, gnss: GnssSolution, rows=None):
    """The GNSS solution's epochs ``rows`` (indices or a mask; None: all) as a KF-GINS GNSS file (seconds of the
    first epoch's week, lat/lon [deg], height [m], the N/E/D sigmas [m] of the position covariance's diagonal)."""
    rows = slice(None) if rows is None else rows
    t, lla = gnss.time[rows], gnss.lla[rows]
    sd = np.sqrt(np.diagonal(gnss.cov_ned[rows], axis1=1, axis2=2))
    tow = t - np.floor(gnss.time[0] / SECONDS_PER_WEEK) * SECONDS_PER_WEEK
    with atomic_open(path) as handle:
        np.savetxt(handle, np.column_stack([tow, np.degrees(lla[:, :2]), lla[:, 2], sd]),
                   fmt=["%.3f", "%.9f", "%.9f", "%.4f", "%.4f", "%.4f", "%.4f"])


def write_kfgins_imu(path, imu: ImuData):
    """The IMU as a KF-GINS increment file (seconds of week)."""
    tow = imu.time - np.floor(imu.time[0] / SECONDS_PER_WEEK) * SECONDS_PER_WEEK
    table = np.column_stack([tow, imu.dtheta_b, imu.dv_b])
    with atomic_open(path) as handle:
        np.savetxt(handle, table, fmt=["%.6f"] + ["%.12e"] * 6)
