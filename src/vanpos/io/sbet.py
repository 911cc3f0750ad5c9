"""Applanix SBET (smoothed best estimate of trajectory) and its error file ``smrmsg``.

SBET: headerless records of 17 little-endian float64 — GPS seconds of week, latitude, longitude
[rad], ellipsoidal height [m], velocity x, y, z [m/s] in the wander-azimuth frame, roll, pitch,
platform heading, wander angle [rad], body acceleration x, y, z [m/s^2], body angular rate x, y, z
[rad/s]. vanpos writes a wander angle of 0, so x, y, z are north, east, down and the platform
heading is the true heading; the accelerations are the specific force with gravity removed
(``C_bn (f_n + g_n)``) and the rates the compensated ``omega_ib_b``, body axes forward-right-down.
Reading a file with a nonzero wander angle ``a``, the true heading is the platform heading minus
``a`` and ``v_north = x cos a + y sin a``, ``v_east = -x sin a + y cos a``.

smrmsg: records of 10 float64 — GPS seconds of week, north / east / down position RMS [m],
north / east / down velocity RMS [m/s], roll / pitch / heading RMS [arc-minutes].
"""

from pathlib import Path

import numpy as np

from vanpos.containers import Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.atomic import BlockWriter
from vanpos.io.columns import SBET, SMRMSG, names
from vanpos.timescale import SECONDS_PER_WEEK
from vanpos.units import ARCMIN

SBET_FIELDS = names(SBET)
SMRMSG_FIELDS = names(SMRMSG)
_SBET = np.dtype([(name, "<f8") for name in SBET_FIELDS])
_SMRMSG = np.dtype([(name, "<f8") for name in SMRMSG_FIELDS])


def _record_block(handle, columns):
    """Write float64 records whose fields are ``columns`` (each (N,) or (N, k)), little-endian, to ``handle``."""
    n = len(columns[0])
    width = sum(1 if np.ndim(c) == 1 else np.shape(c)[1] for c in columns)
    block = 65536
    rec = np.empty((min(block, max(n, 1)), width), "<f8")
    for start in range(0, n, block):
        rows = min(block, n - start)
        col = 0
        for c in columns:
            part = np.asarray(c[start:start + rows], dtype=float)
            k = 1 if part.ndim == 1 else part.shape[1]
            rec[:rows, col:col + k] = part.reshape(rows, k)
            col += k
        handle.write(memoryview(rec[:rows]).cast("B"))


class SbetWriter(BlockWriter):
    """An SBET written block by block: :meth:`write` each block of the trajectory in time order."""

    def write(self, traj: Trajectory, accel_b=None, rate_b=None):
        """Append ``traj``'s samples (IMU point) with body ``accel_b`` / ``rate_b`` (N, 3) or zeros."""
        n = len(traj)
        zeros = np.zeros((n, 3)) if accel_b is None or rate_b is None else None
        _record_block(self.handle, [traj.time - self.week_of(traj.time) * SECONDS_PER_WEEK, traj.lla, traj.v_n, traj.rph[:, :2],
                                     np.mod(traj.rph[:, 2], 2 * np.pi), np.zeros(n),  # wander angle 0
                                     zeros if accel_b is None else accel_b, zeros if rate_b is None else rate_b])


class SmrmsgWriter(BlockWriter):
    """An smrmsg (the SBET's sigmas) written block by block."""

    def write(self, traj: Trajectory):
        """Append ``traj``'s sigmas."""
        if traj.sd_ned is None or traj.sd_v_n is None or traj.sd_rph is None:
            raise ValueError("the trajectory has no sigmas")
        _record_block(self.handle, [traj.time - self.week_of(traj.time) * SECONDS_PER_WEEK, traj.sd_ned, traj.sd_v_n, traj.sd_rph / ARCMIN])


def write_sbet(path, traj: Trajectory, accel_b=None, rate_b=None):
    """Write ``traj`` (IMU point) as an SBET; ``accel_b`` / ``rate_b`` (N, 3) or zeros; returns its GPS week."""
    with SbetWriter(path) as writer:
        writer.write(traj, accel_b, rate_b)
    return writer.week


def write_smrmsg(path, traj: Trajectory):
    """Write the trajectory's sigmas as an smrmsg file (the same records' times)."""
    with SmrmsgWriter(path) as writer:
        writer.write(traj)


def _records(path, dtype, what):
    path = Path(path)
    if not path.is_file():
        raise VanposInputError("no such file", path)
    size = path.stat().st_size
    if size == 0 or size % dtype.itemsize:
        raise VanposInputError(f"size {size} bytes is not a whole number of {dtype.itemsize}-byte {what} records "
                               "(truncated, or not this format)", path)
    rec = np.fromfile(path, dtype=dtype)
    bad = np.flatnonzero(np.diff(rec["time"]) <= 0)
    if bad.size:
        raise VanposInputError(f"record {bad[0] + 2}: time {rec['time'][bad[0] + 1]!r} does not increase; "
                               f"not an {what} file, or records out of order", path, field="time")
    return rec


def read_sbet(path, gps_week=0) -> Trajectory:
    """Read an SBET; ``extra`` holds ``accel_b`` and ``rate_b``; times on GPS time for ``gps_week``."""
    rec = _records(path, _SBET, "SBET")
    a = rec["wander"]
    ca, sa = np.cos(a), np.sin(a)
    v = np.column_stack([rec["vx"] * ca + rec["vy"] * sa, -rec["vx"] * sa + rec["vy"] * ca, rec["vz"]])
    heading = np.mod(rec["platform_heading"] - a, 2 * np.pi)
    traj = Trajectory(rec["time"] + gps_week * SECONDS_PER_WEEK,
                      np.column_stack([rec["lat"], rec["lon"], rec["height"]]), v,
                      np.column_stack([rec["roll"], rec["pitch"], heading]))
    traj.extra["accel_b"] = np.column_stack([rec["ax"], rec["ay"], rec["az"]])
    traj.extra["rate_b"] = np.column_stack([rec["wx"], rec["wy"], rec["wz"]])
    return traj


def read_smrmsg(path, gps_week=0):
    """Read an smrmsg: dict with ``time`` (N,) GPS time, ``sd_ned`` [m], ``sd_v_n`` [m/s], ``sd_rph`` [rad] (N, 3)."""
    rec = _records(path, _SMRMSG, "smrmsg")
    return {"time": rec["time"] + gps_week * SECONDS_PER_WEEK,
            "sd_ned": np.column_stack([rec["sd_north"], rec["sd_east"], rec["sd_down"]]),
            "sd_v_n": np.column_stack([rec["sd_vn"], rec["sd_ve"], rec["sd_vd"]]),
            "sd_rph": np.column_stack([rec["sd_roll"], rec["sd_pitch"], rec["sd_heading"]]) * ARCMIN}
