"""The project file: one TOML file says what to read, how the van is built and what to do.

``load_project(path)`` reads and checks it into a :class:`Project`; every mistake is a
:class:`~vanpos.errors.VanposInputError` naming the file, the line and the key (``imu.gyro_unit``): unknown
keys, wrong types and impossible values alike. Relative paths resolve against the file's folder.
The keys, their units and defaults are in ``docs/project-file.md`` and the commented
``examples/drive_0708.toml``.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.io.toml_table import TomlTable, read_toml

@dataclass
class ImuInput:
    """The project file's ``[imu]``: file, format (and its column map), time offset and noise."""

    file: Path
    format: str
    table: object | None  # ImuTableFormat for format = "table"
    gps_week: int | None
    time_offset_s: float
    estimate_time_offset: bool
    time_offset_sd_s: float
    estimate_time_drift: bool
    time_drift_sd_ppm: float
    noise: object  # NoiseModel, or a preset grade's name (see noise_model)

    def noise_model(self, rate_hz):
        """The filter's NoiseModel at the IMU's rate."""
        from vanpos.filter.noise import NoiseModel
        from vanpos.grades import grade

        return NoiseModel.from_grade(grade(self.noise), rate_hz) if isinstance(self.noise, str) else self.noise


@dataclass
class GnssInput:
    """One ``[[gnss]]`` antenna: its file, format, lever arm and what to use of it."""

    name: str
    file: Path
    format: str
    lever_arm_m: tuple
    velocity: bool
    date: str | None
    gps_week: int | None
    accept_quality: tuple
    sd_scale: float
    heading: bool
    heading_sd_deg: float
    heading_offset_deg: float
    table: object | None = None  # GnssTableFormat for format = "table"


@dataclass
class OdometerInput:
    """The project file's ``[odometer]``: file, wheel-point lever arm and sigmas."""

    file: Path
    lever_arm_m: tuple
    sd_mps: float
    scale_sd: float
    min_interval_s: float
    table: object | None = None  # OdometerTableFormat for format = "table"
    signed: bool | None = None


@dataclass
class Aiding:
    """The project file's ``[aiding]``: zero velocity, non-holonomic constraint, twin antenna, heading."""

    zero_velocity: str
    zero_velocity_windows: list
    zero_velocity_sd_mps: float
    zero_rate: bool
    nonholonomic: bool
    nonholonomic_lever_arm_m: tuple
    nonholonomic_sd_mps: tuple
    vehicle_misalignment_sd_deg: float
    twin_antenna: str
    heading_deg: float | None
    heading_sd_deg: float | None


@dataclass
class FilterSettings:
    """The project file's ``[filter]``: state layout, extra states, gate and smoother."""

    layout: str
    misalignment: bool
    gnss_error_sd_m: tuple | None
    gnss_error_tau_s: float
    gnss_error: str  # "auto" (the default model where gnss_error_sd_m is not given) or "off"
    adapt_gnss: bool
    lever_arm_sd_m: float
    gate_probability: float
    max_interval_s: float
    max_rejections: int
    smoother: bool


@dataclass
class Outputs:
    """The project file's ``[output]``: the folder and which files to write."""

    dir: Path
    forward_csv: bool = True
    smoothed_csv: bool = True
    sbet: bool = True
    kml: bool = True
    geojson: bool = True
    kfgins_nav: bool = False
    report: bool = True
    png: bool = False
    """PNG copies of the report's plots (matplotlib) beside ``report.html``."""
    track_interval_s: float = 1.0
    rate_hz: float | None = None
    """Rate of the trajectory files (CSV, SBET, smrmsg, KF-GINS nav); None: the IMU's."""
    parquet: bool = False
    """The final trajectory as Parquet too (pyarrow)."""


@dataclass
class Project:
    """A checked project file: every input, setting and output, in SI units with absolute paths."""

    path: Path
    name: str
    imu: ImuInput
    gnss: list
    odometer: OdometerInput | None
    aiding: Aiding
    filter: FilterSettings
    output: Outputs
    outages: list = field(default_factory=list)
    outage_file: Path | None = None


NOISE_KEYS = ("arw_deg_per_sqrt_h", "vrw_mps_per_sqrt_h", "gyro_bias_deg_per_h", "accel_bias_mg",
              "gyro_bias_instability_deg_per_h", "accel_bias_instability_ug", "bias_correlation_time_s",
              "gyro_scale_factor_ppm", "accel_scale_factor_ppm", "gyro_misalignment_mrad",
              "accel_misalignment_mrad", "gyro_bias_walk_deg_per_h_per_sqrt_h", "accel_bias_walk_ug_per_sqrt_h")
NOISE_REQUIRED = NOISE_KEYS[:4]


def _noise(sec: TomlTable):
    """A NoiseModel, or the name of a preset grade (its rounding noise depends on the IMU rate, known
    once the IMU is read: :func:`noise_model`)."""
    from vanpos.filter.noise import NoiseModel
    from vanpos.grades import PRESETS

    if sec.has("preset"):
        name = sec.get("preset", str, choices=tuple(PRESETS))
        sec.done()
        return name
    values = {}
    for key in NOISE_KEYS:
        if key in ("arw_deg_per_sqrt_h", "vrw_mps_per_sqrt_h") and isinstance(sec.data.get(key), list):
            values[key] = sec.vector(key, 3, nonnegative=True)  # per body axis
            continue
        value = sec.get(key, float, None, required=key in NOISE_REQUIRED, minimum=0.0,
                        exclusive=key == "bias_correlation_time_s")
        if value is not None:
            values[key] = value
    sec.done()
    return NoiseModel.from_datasheet(**values)


MAX_LEVER_ARM_M = 50.0
"""Longest lever arm on a vehicle [m]: anything longer is a unit mistake (mm for m) or a typo."""


def _lever(sec: TomlTable, name, default=None, required=False):
    value = sec.vector(name, 3, default, required)
    if value is not None and float(np.linalg.norm(value)) > MAX_LEVER_ARM_M:
        raise sec.error(name, f"a lever arm of {float(np.linalg.norm(value)):.4g} m is longer than any vehicle "
                              f"({MAX_LEVER_ARM_M:.0f} m): millimetres for metres?")
    return value


def _imu(sec: TomlTable):
    from vanpos.io.imu_csv import ACCEL_UNITS, GYRO_UNITS, TIME_REFERENCES, TIME_UNITS, ImuTableFormat

    fmt = sec.get("format", str, "table", choices=("table", "vanpos", "kfgins"))
    file = sec.file("file")
    gps_week = sec.get("gps_week", int, None, minimum=0)
    table = None
    if fmt == "table":
        cols = sec.table("columns", required=True)
        columns = {}
        for key in ("time", "week", "gx", "gy", "gz", "ax", "ay", "az"):
            if cols.has(key):
                value = cols.data[key]
                cols.used.add(key)
                if not isinstance(value, (str, int)) or isinstance(value, bool):
                    raise cols.error(key, f"expected a column name or a 0-based number, got {value!r}")
                columns[key] = value
            elif key != "week":
                raise cols.error(key, "missing required key")
        cols.done()
        delimiter = sec.get("delimiter", str, ",", choices=(",", ";", "whitespace"))
        rotations = sec.get("sensor_to_body_rph_deg", list, [])
        if rotations and all(isinstance(x, (int, float)) for x in rotations):
            rotations = [rotations]
        for r in rotations:
            if not (isinstance(r, list) and len(r) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                                and math.isfinite(x) for x in r)):
                raise sec.error("sensor_to_body_rph_deg", f"expected [roll, pitch, yaw] triples of finite degrees, "
                                f"got {r!r}")
        table = ImuTableFormat(
            columns={k: v for k, v in columns.items() if k != "week"},
            header=sec.get("header", bool, True),
            delimiter=None if delimiter == "whitespace" else delimiter,
            week=columns.get("week"), gps_week=gps_week,
            time_unit=sec.get("time_unit", str, "s", choices=tuple(TIME_UNITS)),
            time_origin=sec.get("time_origin_s", float, 0.0),
            time_reference=sec.get("time_reference", str, "gps_week_seconds", choices=TIME_REFERENCES),
            gyro_unit=sec.get("gyro_unit", str, "deg/s", choices=tuple(GYRO_UNITS)),
            accel_unit=sec.get("accel_unit", str, "g", choices=tuple(ACCEL_UNITS)),
            g=sec.get("g_mps2", float, 9.80665, minimum=9.7),
            time_tag=sec.file("time_tag", required=False),
            time_tag_scale=sec.get("time_tag_scale", bool, False),
            sensor_to_body_rph_deg=tuple(tuple(float(x) for x in r) for r in rotations))
        if table.time_reference == "gps_week_seconds" and table.week is None and gps_week is None \
                and table.time_tag is None:
            raise sec.error("gps_week", "seconds of week need the week: a 'columns.week' column or 'gps_week'")
    elif fmt == "kfgins" and gps_week is None:
        raise sec.error("gps_week", "KF-GINS files count seconds of week: give the GPS week")
    offset = sec.get("time_offset_s", float, 0.0)
    if abs(offset) > 10.0:
        raise sec.error("time_offset_s", f"expected an offset of at most 10 s, got {offset}")
    estimate = sec.get("estimate_time_offset", bool, True)
    offset_sd = sec.get("time_offset_sd_s", float, 0.1, minimum=0.0, exclusive=True)
    drift = sec.get("estimate_time_drift", bool, False)
    drift_sd = sec.get("time_drift_sd_ppm", float, 1000.0, minimum=0.0, exclusive=True)
    if drift and not estimate:
        raise sec.error("estimate_time_drift", "a drift of the time offset needs estimate_time_offset = true")
    noise = _noise(sec.table("noise", required=True))
    sec.done()
    return ImuInput(file, fmt, table, gps_week, offset, estimate, offset_sd, drift, drift_sd, noise)


def _table_columns(sec: TomlTable, keys):
    """The ``columns`` table of a ``format = "table"`` reader: each of ``keys`` given maps to a header name or a
    0-based column number; ``time`` is required."""
    cols = sec.table("columns", required=True)
    columns = {}
    for key in keys:
        if cols.has(key):
            value = cols.data[key]
            cols.mark_used(key)
            if not isinstance(value, (str, int)) or isinstance(value, bool):
                raise cols.error(key, f"expected a column name or a 0-based number, got {value!r}")
            columns[key] = value
    cols.done()
    if "time" not in columns:
        raise cols.error("time", "missing required key")
    return cols, columns


def _table_time(sec: TomlTable, columns, gps_week):
    """The keys every table reader shares: header, delimiter, GPS week and the time base, as keywords of the
    reader's format; seconds of week without a week are an error naming ``gps_week``."""
    from vanpos.io.table import TIME_REFERENCES, TIME_UNITS

    delimiter = sec.get("delimiter", str, ",", choices=(",", ";", "tab", "whitespace"))
    out = dict(header=sec.get("header", bool, True),
               delimiter={"whitespace": None, "tab": "\t"}.get(delimiter, delimiter), gps_week=gps_week,
               time_unit=sec.get("time_unit", str, "s", choices=tuple(TIME_UNITS)),
               time_origin=sec.get("time_origin_s", float, 0.0),
               time_reference=sec.get("time_reference", str, "gps_week_seconds", choices=TIME_REFERENCES))
    if out["time_reference"] == "gps_week_seconds" and "week" not in columns and gps_week is None:
        raise sec.error("gps_week", "seconds of week need the week: a 'columns.week' column or 'gps_week'")
    return out


def _gnss_table(sec: TomlTable, gps_week):
    """The GnssTableFormat of a ``format = "table"`` antenna."""
    from vanpos.io.gnss_table import OPTIONAL, SPEED_UNITS, GnssTableFormat
    from vanpos.io.table import TIME_UNITS

    cols, columns = _table_columns(sec, ("time", "lat", "lon", "height", "x", "y", "z", *OPTIONAL))
    if not (all(k in columns for k in ("lat", "lon", "height")) or all(k in columns for k in ("x", "y", "z"))):
        raise cols.error("lat", "expected lat, lon, height (degrees, metres) or x, y, z (ECEF metres)")
    return GnssTableFormat(
        columns, **_table_time(sec, columns, gps_week),
        speed_unit=sec.get("speed_unit", str, "m/s", choices=tuple(SPEED_UNITS)),
        quality=sec.get("quality", int, 5, minimum=1), field_prefix=cols.name,
        device_time_unit=sec.get("device_time_unit", str, "s", choices=tuple(TIME_UNITS)))


def _odometer_table(sec: TomlTable):
    """The OdometerTableFormat of a ``format = "table"`` odometer."""
    from vanpos.io.gnss_table import SPEED_UNITS
    from vanpos.io.odometer_table import WHEELS, OdometerTableFormat

    cols, columns = _table_columns(sec, ("time", "week", "distance", "speed", "fl", "fr", "rl", "rr"))
    return OdometerTableFormat(
        columns, **_table_time(sec, columns, sec.get("gps_week", int, None, minimum=0)),
        speed_unit=sec.get("speed_unit", str, "m/s", choices=tuple(SPEED_UNITS)),
        wheels=sec.get("wheels", str, "rear", choices=tuple(WHEELS)), field_prefix=cols.name)


def _gnss(sec: TomlTable, index):
    fmt = sec.get("format", str, "rtklib", choices=("rtklib", "nmea", "kfgins", "table"))
    gnss = GnssInput(
        name=sec.get("name", str, f"gnss{index + 1}"),
        file=sec.file("file"),
        format=fmt,
        lever_arm_m=_lever(sec, "lever_arm_m", required=True),
        velocity=sec.get("velocity", bool, True),
        date=sec.get("date", str, None),
        gps_week=sec.get("gps_week", int, None, minimum=0),
        accept_quality=tuple(sec.get("accept_quality", list, [1, 2, 3, 4, 5, 6])),
        sd_scale=sec.get("sd_scale", float, 1.0, minimum=0.0, exclusive=True),
        heading=sec.get("heading", bool, False),
        heading_sd_deg=sec.get("heading_sd_deg", float, 0.5, minimum=0.0, exclusive=True),
        heading_offset_deg=sec.get("heading_offset_deg", float, 0.0))
    if not all(isinstance(q, int) and 1 <= q <= 6 for q in gnss.accept_quality) or not gnss.accept_quality:
        raise sec.error("accept_quality", f"expected RTKLIB Q flags 1..6, got {list(gnss.accept_quality)!r}")
    if fmt == "kfgins" and gnss.gps_week is None:
        raise sec.error("gps_week", "KF-GINS files count seconds of week: give the GPS week")
    if fmt == "table":
        gnss.table = _gnss_table(sec, gnss.gps_week)
    sec.done()
    return gnss


def load_project(path) -> Project:
    """Read and check the project file at ``path`` into a :class:`Project` (SI units, absolute paths);
    every mistake is a :class:`~vanpos.errors.VanposInputError` naming the file, the line and the key."""
    path = Path(path)
    root = read_toml(path, "project file")
    project = root.table("project")
    name = project.get("name", str, path.stem)
    project.done()
    imu = _imu(root.table("imu", required=True))
    gnss = [_gnss(table, i) for i, table in enumerate(root.tables("gnss", required=True))]
    names = [g.name for g in gnss]
    if len(set(names)) != len(names):
        raise VanposInputError(f"antenna names must differ, got {names}", path, root.line("gnss"), "gnss.name")
    odometer = None
    if root.has("odometer"):
        s = root.table("odometer")
        odo_format = s.get("format", str, "vanpos", choices=("vanpos", "table"))
        odometer = OdometerInput(s.file("file"), _lever(s, "lever_arm_m", (0.0, 0.0, 0.0)),
                                 s.get("sd_mps", float, 0.05, minimum=0.0, exclusive=True),
                                 s.get("scale_sd", float, 0.01, minimum=0.0, exclusive=True),
                                 s.get("min_interval_s", float, 0.1, minimum=0.0),
                                 signed=s.get("signed", bool, None))
        if odo_format == "table":
            odometer.table = _odometer_table(s)
        s.done()
    s = root.table("aiding")
    heading_deg = s.get("heading_deg", float, None)
    aiding = Aiding(
        zero_velocity=s.get("zero_velocity", str, "auto", choices=("auto", "windows", "off")),
        zero_velocity_windows=s.windows("zero_velocity_windows"),
        zero_velocity_sd_mps=s.get("zero_velocity_sd_mps", float, 0.01, minimum=0.0, exclusive=True),
        zero_rate=s.get("zero_rate", bool, True),
        nonholonomic=s.get("nonholonomic", bool, True),
        nonholonomic_lever_arm_m=_lever(s, "nonholonomic_lever_arm_m", (0.0, 0.0, 0.0)),
        nonholonomic_sd_mps=s.vector("nonholonomic_sd_mps", 2, (0.1, 0.1), nonnegative=True),
        vehicle_misalignment_sd_deg=s.get("vehicle_misalignment_sd_deg", float, 5.0, minimum=0.0),
        twin_antenna=s.get("twin_antenna", str, "alignment", choices=("alignment", "always")),
        heading_deg=heading_deg,
        heading_sd_deg=s.get("heading_sd_deg", float, None, minimum=0.0, exclusive=True))
    if aiding.zero_velocity == "windows" and not aiding.zero_velocity_windows:
        raise s.error("zero_velocity_windows", "zero_velocity = \"windows\" needs the windows")
    if aiding.nonholonomic and min(aiding.nonholonomic_sd_mps) <= 0:
        raise s.error("nonholonomic_sd_mps", "expected positive sigmas")
    s.done()
    s = root.table("filter")
    gnss_error = s.vector("gnss_error_sd_m", 3, None, nonnegative=True)
    filt = FilterSettings(
        layout=s.get("layout", str, "full21", choices=("full21", "paper19")),
        misalignment=s.get("misalignment", bool, False),
        gnss_error_sd_m=gnss_error,
        gnss_error_tau_s=s.get("gnss_error_tau_s", float, 300.0, minimum=0.0, exclusive=True),
        gnss_error=s.get("gnss_error", str, "auto", choices=("auto", "off")),
        adapt_gnss=s.get("adapt_gnss_sigmas", bool, True),
        lever_arm_sd_m=s.get("lever_arm_sd_m", float, 0.0, minimum=0.0),
        gate_probability=s.get("gate_probability", float, 0.9999, minimum=0.5),
        max_interval_s=s.get("max_interval_s", float, 1.0, minimum=0.0, exclusive=True),
        max_rejections=s.get("max_rejections", int, 5, minimum=1),
        smoother=s.get("smoother", bool, True))
    if not filt.gate_probability < 1.0:
        raise s.error("gate_probability", f"expected a probability below 1, got {filt.gate_probability}")
    s.done()
    s = root.table("output")
    out_dir = s.get("dir", str, f"{path.stem}-out")
    output = Outputs(
        dir=Path(out_dir) if Path(out_dir).is_absolute() else path.parent / out_dir,
        forward_csv=s.get("forward_csv", bool, True), smoothed_csv=s.get("smoothed_csv", bool, True),
        sbet=s.get("sbet", bool, True), kml=s.get("kml", bool, True), geojson=s.get("geojson", bool, True),
        kfgins_nav=s.get("kfgins_nav", bool, False), report=s.get("report", bool, True),
        png=s.get("png", bool, False),
        track_interval_s=s.get("track_interval_s", float, 1.0, minimum=0.0),
        rate_hz=s.get("rate_hz", float, None, minimum=0.0, exclusive=True), parquet=s.get("parquet", bool, False))
    s.done()
    s = root.table("evaluation")
    outages = sorted(s.windows("outages"))
    for a, b in zip(outages, outages[1:]):
        if b[0] < a[1]:
            raise s.error("outages", f"outage windows {a[0]}:{a[1]} and {b[0]}:{b[1]} overlap (scored twice)")
    outage_file = s.file("outage_file", required=False)
    s.done()
    root.mark_used("georef", "camera", "scanner", "calibration")  # vanpos.georef.project reads these
    root.done()
    return Project(path, name, imu, gnss, odometer, aiding, filt, output, outages, outage_file)
