"""The project's odometer CSV: ``gps_week, gps_tow_s, distance_m`` — distance travelled [m] over the
interval since the previous row (signed; negative when reversing)."""

from vanpos.containers import OdometerData
from vanpos.io.csv_table import check_increasing, read_numeric_csv, write_numeric_csv
from vanpos.timescale import gps_seconds, week_tow

COLUMNS = ("gps_week", "gps_tow_s", "distance_m")


def write_odometer_csv(path, odometer: OdometerData):
    """The project's odometer CSV (:data:`COLUMNS`)."""
    week, tow = week_tow(odometer.time)
    write_numeric_csv(path, dict(zip(COLUMNS, [week, tow, odometer.distance])), ["%d", "%.6f", "%.6f"])


def read_odometer_csv(path) -> OdometerData:
    """Read the project's odometer CSV (:data:`COLUMNS`); times must increase."""
    table = read_numeric_csv(path, COLUMNS)
    time = gps_seconds(table["gps_week"], table["gps_tow_s"])
    check_increasing(path, time, field="gps_tow_s")
    return OdometerData(time, table["distance_m"])
