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
from vanpos.io.csv_table import NumericRows, check_increasing, read_numeric_csv
from vanpos.timescale import SECONDS_PER_WEEK, week_tow

COLUMNS = ("time", "lat_deg", "lon_deg", "h_m", "vn_mps", "ve_mps", "vd_mps",
           "roll_deg", "pitch_deg", "heading_deg",
           "sd_north_m", "sd_east_m", "sd_down_m", "sd_vn_mps", "sd_ve_mps", "sd_vd_mps",
           "sd_roll_deg", "sd_pitch_deg", "sd_heading_deg")


FORMATS = ["%.6f", "%.11f", "%.11f", "%.5f"] + ["%.6f"] * 3 + ["%.8f"] * 3 + ["%.6f"] * 6 + ["%.8f"] * 3


def write_trajectory_csv(path, traj: Trajectory):
    """Write ``traj`` atomically; returns the GPS week its ``time`` column counts from."""
    with TrajectoryCsvWriter(path) as writer:
        writer.write(traj)
    return writer.week


class TrajectoryCsvWriter:
    """The trajectory CSV written block by block (a long run's trajectory is never whole in memory): use
    as a context manager, :meth:`write` each block in time order; the file appears, atomically, when the
    block ends without an error. ``week``: the GPS week the ``time`` column counts from (the first sample's)."""

    def __init__(self, path):
        self.path = path
        self.week = None

    def __enter__(self):
        from vanpos.io.atomic import atomic_open

        self._context = atomic_open(self.path, "wb")
        self._rows = NumericRows(self._context.__enter__(), COLUMNS, FORMATS)
        return self

    def __exit__(self, *exc):
        return self._context.__exit__(*exc)

    def write(self, traj: Trajectory):
        """Append the samples of ``traj``."""
        if self.week is None:
            self.week = int(week_tow(traj.time[0])[0]) if len(traj) else 0
        zeros = np.zeros((len(traj), 3))
        sd_ned = traj.sd_ned if traj.sd_ned is not None else zeros
        sd_v = traj.sd_v_n if traj.sd_v_n is not None else zeros
        sd_rph = np.degrees(traj.sd_rph) if traj.sd_rph is not None else zeros
        rph = np.degrees(traj.rph)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        self._rows.write([traj.time - self.week * SECONDS_PER_WEEK, np.degrees(traj.lla[:, 0]),
                          np.degrees(traj.lla[:, 1]), traj.lla[:, 2], *traj.v_n.T, *rph.T, *sd_ned.T, *sd_v.T,
                          *sd_rph.T])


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


class TrajectoryParquetWriter:
    """The trajectory CSV's columns in a Parquet file (pyarrow; ``pip install 'vanpos[parquet]'``), a row group per
    block, float64 at full precision (no decimal rounding) plus ``gps_week`` (int32): for loading into pandas /
    polars / GIS without parsing text. ``time`` counts seconds from the week in ``gps_week``, as in the CSV.
    Written atomically when the block ends well."""

    def __init__(self, path):
        self.path = path
        self.week = None

    def __enter__(self):
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            from vanpos.errors import VanposInputError

            raise VanposInputError("Parquet output needs pyarrow: pip install 'vanpos[parquet]'", field="output.parquet")
        from vanpos.io.atomic import atomic_open

        self._context = atomic_open(self.path, "wb")
        self._handle = self._context.__enter__()
        self._writer = None
        return self

    def __exit__(self, *exc):
        if self._writer is not None:
            self._writer.close()
        return self._context.__exit__(*exc)

    def write(self, traj: Trajectory):
        """Append the samples of ``traj`` as one row group."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self.week is None:
            self.week = int(week_tow(traj.time[0])[0]) if len(traj) else 0
        n = len(traj)
        zeros = np.zeros((n, 3))
        sd_ned = traj.sd_ned if traj.sd_ned is not None else zeros
        sd_v = traj.sd_v_n if traj.sd_v_n is not None else zeros
        sd_rph = np.degrees(traj.sd_rph) if traj.sd_rph is not None else zeros
        rph = np.degrees(traj.rph)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        values = [traj.time - self.week * SECONDS_PER_WEEK, np.degrees(traj.lla[:, 0]), np.degrees(traj.lla[:, 1]),
                  traj.lla[:, 2], *traj.v_n.T, *rph.T, *sd_ned.T, *sd_v.T, *sd_rph.T]
        table = pa.table({"gps_week": pa.array(np.full(n, self.week, np.int32)),
                          **{name: pa.array(np.ascontiguousarray(v)) for name, v in zip(COLUMNS, values)}})
        if self._writer is None:
            self._writer = pq.ParquetWriter(self._handle, table.schema)
        self._writer.write_table(table)
