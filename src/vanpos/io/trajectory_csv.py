"""The project's trajectory CSV, the plain output that tests and users read (truth files too).

Header row, then columns::

    time, lat_deg, lon_deg, h_m, vn_mps, ve_mps, vd_mps, roll_deg, pitch_deg, heading_deg,
    sd_north_m, sd_east_m, sd_down_m, sd_vn_mps, sd_ve_mps, sd_vd_mps,
    sd_roll_deg, sd_pitch_deg, sd_heading_deg

``time`` is GPS seconds of week; the week is passed to the reader (a trajectory is written within
one week: a run crossing a week boundary keeps counting seconds past 604800). Position and attitude
are of the IMU reference point; heading in [0, 360). Sigma columns are 0 in truth files and where no
sigma is known.
"""

import numpy as np

from vanpos.containers import Trajectory
from vanpos.io.atomic import BlockWriter
from vanpos.io.columns import TRAJECTORY, names
from vanpos.io.csv_table import NumericRows, check_increasing, read_numeric_csv
from vanpos.timescale import SECONDS_PER_WEEK

COLUMNS = names(TRAJECTORY)


FORMATS = ["%.6f", "%.11f", "%.11f", "%.5f"] + ["%.6f"] * 3 + ["%.8f"] * 3 + ["%.6f"] * 6 + ["%.8f"] * 3


def write_trajectory_csv(path, traj: Trajectory):
    """Write ``traj`` atomically; returns the GPS week its ``time`` column counts from."""
    with TrajectoryCsvWriter(path) as writer:
        writer.write(traj)
    return writer.week


def trajectory_columns(traj: Trajectory, week):
    """The values of :data:`COLUMNS` for ``traj``, ``time`` counted from GPS week ``week``: degrees, heading in
    [0, 360), sigmas 0 where the trajectory has none."""
    zeros = np.zeros((len(traj), 3))
    sd_ned = traj.sd_ned if traj.sd_ned is not None else zeros
    sd_v = traj.sd_v_n if traj.sd_v_n is not None else zeros
    sd_rph = np.degrees(traj.sd_rph) if traj.sd_rph is not None else zeros
    rph = np.degrees(traj.rph)
    rph[:, 2] = np.mod(rph[:, 2], 360.0)
    return [traj.time - week * SECONDS_PER_WEEK, np.degrees(traj.lla[:, 0]), np.degrees(traj.lla[:, 1]),
            traj.lla[:, 2], *traj.v_n.T, *rph.T, *sd_ned.T, *sd_v.T, *sd_rph.T]


class TrajectoryCsvWriter(BlockWriter):
    """The trajectory CSV written block by block: :meth:`write` each block in time order; ``week``: the GPS
    week the ``time`` column counts from (the first sample's)."""

    def opened(self):
        """The header row."""
        self._rows = NumericRows(self.handle, COLUMNS, FORMATS)

    def write(self, traj: Trajectory):
        """Append the samples of ``traj``."""
        self._rows.write(trajectory_columns(traj, self.week_of(traj.time)))


def read_trajectory_csv(path, gps_week=0) -> Trajectory:
    """Read a trajectory CSV; ``gps_week`` turns its seconds of week into GPS time."""
    table = read_numeric_csv(path, COLUMNS[:10], COLUMNS[10:])
    time = table["time"] + gps_week * SECONDS_PER_WEEK
    check_increasing(path, time)

    def block(names, scale=1.0):
        return np.column_stack([table[n] for n in names]) * scale if all(n in table for n in names) else None

    return Trajectory(
        time,
        np.column_stack([np.radians(table["lat_deg"]), np.radians(table["lon_deg"]), table["h_m"]]),
        block(COLUMNS[4:7]), np.radians(block(COLUMNS[7:10])),
        block(COLUMNS[10:13]), block(COLUMNS[13:16]), block(COLUMNS[16:19], np.pi / 180.0),
    )


class TrajectoryParquetWriter(BlockWriter):
    """The trajectory CSV's columns in a Parquet file (pyarrow; ``pip install 'vanpos[parquet]'``), a row group per
    block, float64 at full precision (no decimal rounding) plus ``gps_week`` (int32): for loading into pandas /
    polars / GIS without parsing text. ``time`` counts seconds from the week in ``gps_week``, as in the CSV."""

    def __enter__(self):
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            from vanpos.errors import VanposInputError

            raise VanposInputError("Parquet output needs pyarrow: pip install 'vanpos[parquet]'", field="output.parquet")
        self._writer = None
        return super().__enter__()

    def finish(self):
        """The Parquet footer."""
        if self._writer is not None:
            self._writer.close()

    def write(self, traj: Trajectory):
        """Append the samples of ``traj`` as one row group."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        week = self.week_of(traj.time)
        values = trajectory_columns(traj, week)
        table = pa.table({"gps_week": pa.array(np.full(len(traj), week, np.int32)),
                          **{name: pa.array(np.ascontiguousarray(v)) for name, v in zip(COLUMNS, values)}})
        if self._writer is None:
            self._writer = pq.ParquetWriter(self.handle, table.schema)
        self._writer.write_table(table)
