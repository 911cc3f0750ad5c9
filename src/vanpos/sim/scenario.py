"""Scenario files: a trajectory as segments, sensor grades and GNSS outages, in TOML.

A scenario file looks like ``scenarios/4s-van.toml`` (the built-in scenario of the paper). Every
key is checked: an unknown key, a wrong type, a missing field or an impossible value is a
:class:`~vanpos.errors.VanposInputError` naming the file, the line, the key and what was expected.
Keys with units carry them in the name (``duration_s``, ``angle_deg``).

Segments (``[[segment]]``, ``type`` one of):

=============  ======================================================================================
static         ``duration_s``; the vehicle must be at rest.
accelerate     ``speed_mps`` (target) and ``duration_s`` or ``acceleration_mps2`` (mean).
stop           ``duration_s`` or ``deceleration_mps2`` (mean): speed to zero.
cruise         ``duration_s`` at the current speed.
turn           ``angle_deg`` (positive to the right, clockwise from above) and one of ``duration_s``,
               ``rate_deg_s`` (mean yaw rate) or ``radius_m`` (mean radius at the current speed).
climb          ``height_m`` (signed) and ``duration_s`` at the current speed: the pitch rises and falls
               back by a sin^2 bump sized to gain that height.
=============  ======================================================================================

Rates inside a segment follow a smooth window whose peak is twice the mean (see :mod:`.motion`).
"""

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from vanpos.errors import VanposInputError
from vanpos.grades import PRESETS
from vanpos.sim.motion import HEADING, PITCH, SPEED, Motion, MotionSegments
from vanpos.timescale import gps_seconds

BUILTIN = ("4s-van", "mapping-van")

_SEGMENT_KEYS = {
    "static": ({"duration_s"}, set()),
    "accelerate": ({"speed_mps"}, {"duration_s", "acceleration_mps2"}),
    "stop": (set(), {"duration_s", "deceleration_mps2"}),
    "cruise": ({"duration_s"}, set()),
    "turn": ({"angle_deg"}, {"duration_s", "rate_deg_s", "radius_m"}),
    "climb": ({"height_m", "duration_s"}, set()),
}


_SIGNED_KEYS = {"angle_deg", "height_m"}


@dataclass
class Segment:
    kind: str
    params: dict
    line: int | None = None


@dataclass
class AntennaSpec:
    name: str
    lever_imu_to_antenna_b: np.ndarray
    """(3,) [m] in body axes (x forward, y right, z down)."""


@dataclass
class GnssSpec:
    rate_hz: float = 1.0
    time_offset_s: float = 0.0
    sd_white_ned_m: tuple = (0.3, 0.3, 0.5)
    sd_correlated_ned_m: tuple = (0.0, 0.0, 0.0)
    correlation_time_s: float = 60.0
    sd_velocity_ned_mps: tuple = (0.05, 0.05, 0.08)
    sd_baseline_m: float = 0.01
    quality: int = 4
    n_sat: int = 8
    antennas: list = field(default_factory=list)


@dataclass
class ImuSpec:
    rate_hz: float = 50.0
    grade: str = "vg600ca"


@dataclass
class OdometerSpec:
    rate_hz: float = 10.0
    scale_factor_error_ppm: float = 0.0
    resolution_m: float = 0.0
    lever_imu_to_odometer_b: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class CameraSpec:
    """A simulated camera: intrinsics (OpenCV's), nominal axes, lever arm and boresight (the truth), and
    what it photographs: ``targets`` surveyed targets round the van while parked at the start (one
    exposure every 1.5 s of the first static segment), ``roadside`` points beside the path while
    driving (one exposure every ``exposure_interval_s``), pixels with ``pixel_sd_px`` noise."""

    name: str
    intrinsics: dict
    axes: str
    lever_arm_b_m: np.ndarray
    boresight_rph_deg: np.ndarray
    exposure_interval_s: float = 0.5
    pixel_sd_px: float = 0.5
    targets: int = 40
    roadside: int = 300
    max_range_m: float = 30.0


@dataclass
class Scenario:
    """A parsed scenario. Times of segments and outages are seconds from the scenario start."""

    name: str
    gps_week: int
    gps_tow_s: float
    lla0: np.ndarray
    heading0: float
    segments: list
    imu: ImuSpec
    gnss: GnssSpec
    odometer: OdometerSpec | None
    outages: list
    source: str = "<built-in>"
    cameras: list = field(default_factory=list)

    @property
    def gps_time0(self):
        """GPS seconds since the epoch at the scenario start."""
        return float(gps_seconds(self.gps_week, self.gps_tow_s))

    def motion(self):
        """The continuous-time truth :class:`Motion` of this scenario."""
        return Motion(build_segments(self), self.lla0)


class _Table:
    """One TOML table under validation; remembers which keys were read."""

    def __init__(self, path, text, data, label, occurrence=0):
        self.path, self.text, self.data, self.label, self.occurrence = path, text, data, label, occurrence
        self.seen = set()
        if not isinstance(data, dict):
            raise VanposInputError(f"expected a table [{label}]", path, _find_line(text, label, occurrence), label)

    def line(self, key=None):
        return _find_line(self.text, self.label, self.occurrence, key)

    def error(self, key, message):
        name = key if self.label is None else f"{self.label}.{key}"
        return VanposInputError(message, self.path, self.line(key), name)

    def get(self, key, kind, default=None, required=False, positive=False, nonnegative=False, length=None):
        self.seen.add(key)
        if key not in self.data:
            if required:
                name = key if self.label is None else f"{self.label}.{key}"
                raise VanposInputError(f"missing required key '{key}' ({_KIND_NAMES[kind]})", self.path,
                                       self.line(), name)
            return default
        value = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind == "vector":
            ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 for v in value) and (length is None or len(value) == length)
            if not ok:
                raise self.error(key, f"expected a list of {length} numbers, got {value!r}")
            return np.asarray(value, dtype=float)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            raise self.error(key, f"expected {_KIND_NAMES[kind]}, got {value!r}")
        if kind is float and not np.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        if positive and not value > 0:
            raise self.error(key, f"expected a positive number, got {value!r}")
        if nonnegative and not value >= 0:
            raise self.error(key, f"expected a number >= 0, got {value!r}")
        return value

    def finish(self):
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise self.error(unknown[0], f"unknown key '{unknown[0]}'; expected one of: "
                             + ", ".join(sorted(self.seen)))


_KIND_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false",
               "vector": "a list of numbers", list: "a list", dict: "a table"}


def _find_line(text, label, occurrence=0, key=None):
    """1-based line of ``key`` inside the ``occurrence``-th table ``label`` (None: top level)."""
    lines = text.splitlines()
    count, inside = -1, label is None
    for number, raw in enumerate(lines, start=1):
        stripped = raw.strip()
        if stripped.startswith("["):
            name = stripped.strip("[]").strip()
            if name == label:
                count += 1
                inside = count == occurrence
                if inside and key is None:
                    return number
            else:
                inside = False
            continue
        if inside and key is not None and stripped.split("=")[0].strip() == key:
            return number
    return None


def load_scenario(source) -> Scenario:
    """Read a scenario: a built-in name (``"4s-van"``) or the path of a TOML file."""
    if str(source) in BUILTIN:
        text = resources.files("vanpos.sim").joinpath(f"scenarios/{source}.toml").read_text()
        return parse_scenario(text, path=f"<built-in {source}>")
    path = Path(source)
    if not path.is_file():
        raise VanposInputError(f"no such scenario file (built-in scenarios: {', '.join(BUILTIN)})", path)
    return parse_scenario(path.read_text(), path=str(path))


def parse_scenario(text, path="<string>") -> Scenario:
    """Parse and check scenario TOML ``text``; ``path`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VanposInputError(f"not valid TOML: {exc}", path) from None
    top = _Table(path, text, data, None)
    name = top.get("name", str, default="scenario")
    start = _Table(path, text, top.get("start", dict, required=True), "start")
    gps_week = start.get("gps_week", int, required=True, nonnegative=True)
    gps_tow_s = start.get("gps_tow_s", float, required=True, nonnegative=True)
    lat = start.get("lat_deg", float, required=True)
    lon = start.get("lon_deg", float, required=True)
    h = start.get("h_m", float, default=0.0)
    heading = start.get("heading_deg", float, default=0.0)
    if not -90.0 < lat < 90.0:
        raise start.error("lat_deg", f"expected a latitude strictly between -90 and 90, got {lat}")
    start.finish()

    imu_table = _Table(path, text, top.get("imu", dict, default={}), "imu")
    imu = ImuSpec(imu_table.get("rate_hz", float, default=50.0, positive=True),
                  imu_table.get("grade", str, default="vg600ca"))
    if imu.grade not in PRESETS:
        raise imu_table.error("grade", f"unknown IMU grade '{imu.grade}'; expected one of: {', '.join(PRESETS)}")
    imu_table.finish()

    gnss = _parse_gnss(path, text, top.get("gnss", dict, default={}))
    odo_data = top.get("odometer", dict, default=None)
    odometer = None if odo_data is None else _parse_odometer(path, text, odo_data)

    segment_list = top.get("segment", list, required=True)
    segments = []
    for i, seg_data in enumerate(segment_list):
        segments.append(_parse_segment(_Table(path, text, seg_data, "segment", i)))
    if not segments:
        raise VanposInputError("expected at least one [[segment]]", path, None, "segment")

    cameras = [_parse_camera(_Table(path, text, c, "camera", i)) for i, c in enumerate(top.get("camera", list,
                                                                                                  default=[]))]
    outages = []
    for i, out_data in enumerate(top.get("outage", list, default=[])):
        table = _Table(path, text, out_data, "outage", i)
        s = table.get("start_s", float, required=True, nonnegative=True)
        e = table.get("end_s", float, required=True, positive=True)
        if e <= s:
            raise table.error("end_s", f"expected end_s > start_s ({s}), got {e}")
        table.finish()
        outages.append((s, e))
    top.finish()

    scenario = Scenario(name, gps_week, gps_tow_s, np.array([np.radians(lat), np.radians(lon), h]),
                        np.radians(heading), segments, imu, gnss, odometer, outages, source=path, cameras=cameras)
    build_segments(scenario)  # checks the segment sequence (speeds, radii) and reports the line
    return scenario


def _parse_gnss(path, text, data):
    table = _Table(path, text, data, "gnss")
    spec = GnssSpec(
        rate_hz=table.get("rate_hz", float, default=1.0, positive=True),
        time_offset_s=table.get("time_offset_s", float, default=0.0, nonnegative=True),
        sd_white_ned_m=tuple(table.get("sd_white_ned_m", "vector", default=np.array([0.3, 0.3, 0.5]), length=3)),
        sd_correlated_ned_m=tuple(table.get("sd_correlated_ned_m", "vector", default=np.zeros(3), length=3)),
        correlation_time_s=table.get("correlation_time_s", float, default=60.0, positive=True),
        sd_velocity_ned_mps=tuple(table.get("sd_velocity_ned_mps", "vector",
                                            default=np.array([0.05, 0.05, 0.08]), length=3)),
        sd_baseline_m=table.get("sd_baseline_m", float, default=0.01, nonnegative=True),
        quality=table.get("quality", int, default=4, positive=True),
        n_sat=table.get("n_sat", int, default=8, nonnegative=True),
    )
    for key in ("sd_white_ned_m", "sd_correlated_ned_m", "sd_velocity_ned_mps"):
        if min(getattr(spec, key)) < 0:
            raise table.error(key, "expected standard deviations >= 0")
    antennas = table.get("antenna", list, default=[{"name": "primary", "lever_arm_b_m": [0.0, 0.0, 0.0]}])
    for i, ant in enumerate(antennas):
        ant_table = _Table(path, text, ant, "gnss.antenna", i)
        spec.antennas.append(AntennaSpec(ant_table.get("name", str, required=True),
                                         ant_table.get("lever_arm_b_m", "vector", required=True, length=3)))
        ant_table.finish()
    if len({a.name for a in spec.antennas}) != len(spec.antennas):
        raise table.error("antenna", "antenna names must differ")
    table.finish()
    return spec


def _parse_camera(table):
    from vanpos.georef.exterior import AXES

    intrinsics = {key: table.get(key, float, required=True, positive=True) for key in ("fx_px", "fy_px", "cx_px",
                                                                                      "cy_px")}
    intrinsics["width_px"] = table.get("width_px", int, required=True, positive=True)
    intrinsics["height_px"] = table.get("height_px", int, required=True, positive=True)
    for key in ("k1", "k2", "p1", "p2", "k3"):
        intrinsics[key] = table.get(key, float, default=0.0)
    axes = table.get("axes", str, default="forward")
    if axes not in AXES:
        raise table.error("axes", f"expected one of {', '.join(AXES)}, got {axes!r}")
    spec = CameraSpec(table.get("name", str, required=True), intrinsics, axes,
                      table.get("lever_arm_b_m", "vector", required=True, length=3),
                      table.get("boresight_rph_deg", "vector", default=np.zeros(3), length=3),
                      table.get("exposure_interval_s", float, default=0.5, positive=True),
                      table.get("pixel_sd_px", float, default=0.5, nonnegative=True),
                      table.get("targets", int, default=40, nonnegative=True),
                      table.get("roadside", int, default=300, nonnegative=True),
                      table.get("max_range_m", float, default=30.0, positive=True))
    table.finish()
    return spec


def _parse_odometer(path, text, data):
    table = _Table(path, text, data, "odometer")
    spec = OdometerSpec(
        rate_hz=table.get("rate_hz", float, default=10.0, positive=True),
        scale_factor_error_ppm=table.get("scale_factor_error_ppm", float, default=0.0),
        resolution_m=table.get("resolution_m", float, default=0.0, nonnegative=True),
        lever_imu_to_odometer_b=table.get("lever_arm_b_m", "vector", default=np.zeros(3), length=3),
    )
    table.finish()
    return spec


def _parse_segment(table):
    kind = table.get("type", str, required=True)
    if kind not in _SEGMENT_KEYS:
        raise table.error("type", f"unknown segment type '{kind}'; expected one of: {', '.join(_SEGMENT_KEYS)}")
    required, one_of = _SEGMENT_KEYS[kind]
    params = {}
    for key in sorted(required | one_of):
        # angles and heights are signed, a target speed may be zero, durations and rates are positive
        value = table.get(key, float, required=key in required,
                          positive=key not in _SIGNED_KEYS | {"speed_mps"}, nonnegative=key == "speed_mps")
        if value is not None:
            params[key] = value
    given = [k for k in one_of if k in params]
    if one_of and len(given) != 1:
        raise table.error(sorted(one_of)[0] if not given else given[1],
                          f"a '{kind}' segment needs exactly one of: {', '.join(sorted(one_of))}")
    table.finish()
    return Segment(kind, params, table.line())


def build_segments(scenario) -> MotionSegments:
    """Turn the segment list into channel profiles, checking speeds and turn radii as it goes."""
    n = len(scenario.segments)
    start, duration = np.zeros(n), np.zeros(n)
    value0, step, bump = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    current = np.array([0.0, scenario.heading0, 0.0, 0.0])
    t = 0.0
    for i, seg in enumerate(scenario.segments):
        p, speed = seg.params, current[SPEED]

        def fail(message, key=None):
            return VanposInputError(message, scenario.source, seg.line, f"segment[{i}]" + (f".{key}" if key else ""))

        if seg.kind == "static":
            if speed != 0.0:
                raise fail(f"a static segment needs the vehicle at rest; speed is {speed} m/s (add a 'stop')")
            T = p["duration_s"]
        elif seg.kind in ("accelerate", "stop"):
            target = p.get("speed_mps", 0.0)
            rate = p.get("acceleration_mps2", p.get("deceleration_mps2"))
            if target == speed:
                raise fail(f"speed is already {speed} m/s", "speed_mps")
            T = p["duration_s"] if "duration_s" in p else abs(target - speed) / rate
            step[i, SPEED] = target - speed
        elif seg.kind == "cruise":
            T = p["duration_s"]
        elif seg.kind == "turn":
            if speed <= 0.0:
                raise fail("a turn needs the vehicle moving; speed is 0 m/s")
            angle = np.radians(p["angle_deg"])
            if "duration_s" in p:
                T = p["duration_s"]
            elif "rate_deg_s" in p:
                T = abs(p["angle_deg"]) / p["rate_deg_s"]
            else:
                T = abs(angle) * p["radius_m"] / speed
            step[i, HEADING] = angle
        elif seg.kind == "climb":
            if speed <= 0.0:
                raise fail("a climb needs the vehicle moving; speed is 0 m/s")
            T = p["duration_s"]
            bump[i, PITCH] = _climb_amplitude(p["height_m"], speed, T, current[PITCH], fail)
        start[i], duration[i], value0[i] = t, T, current
        current = current + step[i]
        t += T
    return MotionSegments(start, duration, value0, step, bump)


def _climb_amplitude(height, speed, duration, pitch0, fail):
    """Pitch bump amplitude [rad] that gains ``height`` at constant ``speed`` over ``duration``."""
    x, w = np.polynomial.legendre.leggauss(32)
    tau = 0.5 * (x + 1.0)

    def gained(amplitude):
        return speed * duration * 0.5 * np.sum(w * np.sin(pitch0 + amplitude * np.sin(np.pi * tau) ** 2)) - height

    limit = np.radians(60.0)
    if gained(-limit) * gained(limit) > 0:
        raise fail(f"cannot gain {height} m in {duration} s at {speed} m/s with a pitch under 60 deg", "height_m")
    return brentq(gained, -limit, limit, xtol=1e-15)
