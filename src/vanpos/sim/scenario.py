"""Scenario files: a trajectory as segments, sensor grades and GNSS outages, in TOML.

A scenario file looks like ``scenarios/4s-van.toml`` (the built-in scenario of the paper). Every
key is checked: an unknown key, a wrong type, a missing field or an impossible value is a
:class:`~vanpos.errors.VanposInputError` naming the file, the line, the key and what was expected.
Keys with units carry them in the name (``duration_s``, ``angle_deg``).

Segments (``[[segment]]``, ``type`` one of):

=============  ======================================================================================
static         ``duration_s``; the vehicle must be at rest.
accelerate     ``speed_mps`` (target; negative: reversing) and ``duration_s`` or ``acceleration_mps2`` (mean).
               A vehicle changes between forward and reverse only through a ``stop``.
stop           ``duration_s`` or ``deceleration_mps2`` (mean): speed to zero.
cruise         ``duration_s`` at the current speed.
turn           ``angle_deg`` (positive to the right, clockwise from above) and one of ``duration_s``,
               ``rate_deg_s`` (mean yaw rate) or ``radius_m`` (mean radius at the current speed).
climb          ``height_m`` (signed) and ``duration_s`` at the current speed: the pitch rises and falls
               back by a sin^2 bump sized to gain that height.
=============  ======================================================================================

Speeds are along the body x axis: a negative speed (``[start] speed_mps`` or a target) is a vehicle
reversing, its nose against its course. Rates inside a segment follow a smooth window whose peak is twice the mean (see :mod:`.motion`).
"""

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from vanpos.errors import VanposInputError
from vanpos.grades import PRESETS
from vanpos.io.toml_table import parse_toml, read_toml
from vanpos.sim.motion import HEADING, PITCH, SPEED, Motion, MotionSegments
from vanpos.timescale import gps_seconds

BUILTIN = ("4s-van", "mapping-van", "short-van")

_SEGMENT_KEYS = {
    "static": ({"duration_s"}, set()),
    "accelerate": ({"speed_mps"}, {"duration_s", "acceleration_mps2"}),
    "stop": (set(), {"duration_s", "deceleration_mps2"}),
    "cruise": ({"duration_s"}, set()),
    "turn": ({"angle_deg"}, {"duration_s", "rate_deg_s", "radius_m"}),
    "climb": ({"height_m", "duration_s"}, set()),
}


_SIGNED_KEYS = {"angle_deg", "height_m", "speed_mps"}


@dataclass
class Segment:
    """One ``[[segment]]`` of a scenario: its type, parameters and line in the file."""

    kind: str
    params: dict
    line: int | None = None


@dataclass
class AntennaSpec:
    """A simulated GNSS antenna: its name and lever arm."""

    name: str
    lever_arm_m: np.ndarray
    """(3,) [m] in body axes (x forward, y right, z down)."""


@dataclass
class GnssSpec:
    """The scenario's ``[gnss]``: rate, white and correlated position error, velocity and baseline
    sigmas, the quality flag and satellite count written, the antennas."""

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
    """The scenario's ``[imu]``: rate, error grade (:mod:`vanpos.grades`) and how the IMU is mounted in
    the vehicle: ``mount_rph_deg`` rotates the vehicle's axes (x forward along the track, y right, z down)
    into the IMU's (C_vb); lever arms are given in the IMU's axes, and the truth is the IMU's attitude."""

    rate_hz: float = 50.0
    grade: str = "vg600ca"
    mount_rph_deg: tuple = (0.0, 0.0, 0.0)


@dataclass
class OdometerSpec:
    """The scenario's ``[odometer]``: rate, scale-factor error, resolution and wheel-point lever arm."""

    rate_hz: float = 10.0
    scale_factor_error_ppm: float = 0.0
    resolution_m: float = 0.0
    lever_arm_m: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class CameraSpec:
    """A simulated camera: intrinsics (OpenCV's), nominal axes, lever arm and boresight (the truth), and
    what it photographs: ``targets`` surveyed targets round the van while parked at the start (one
    exposure every 1.5 s of the first static segment), ``roadside`` points beside the path while
    driving (one exposure every ``exposure_interval_s``), pixels with ``pixel_sd_px`` noise."""

    name: str
    intrinsics: dict
    axes: str
    lever_arm_m: np.ndarray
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
    speed0: float = 0.0
    """[m/s] speed along the body x axis at the start (0: parked; a drive may start moving, negative:
    reversing)."""

    @property
    def gps_time0(self):
        """GPS seconds since the epoch at the scenario start."""
        return float(gps_seconds(self.gps_week, self.gps_tow_s))

    def motion(self):
        """The continuous-time truth :class:`Motion` of this scenario."""
        return Motion(build_segments(self), self.lla0)


def load_scenario(source) -> Scenario:
    """Read a scenario: a built-in name (``"4s-van"``) or the path of a TOML file."""
    if str(source) in BUILTIN:
        text = resources.files("vanpos.sim").joinpath(f"scenarios/{source}.toml").read_text()
        return parse_scenario(text, path=f"<built-in {source}>")
    path = Path(source)
    if not path.exists():
        raise VanposInputError(f"no such scenario file (built-in scenarios: {', '.join(BUILTIN)})", path)
    return _scenario(read_toml(path, "scenario file"))


def parse_scenario(text, path="<string>") -> Scenario:
    """Parse and check scenario TOML ``text``; ``path`` names it in errors."""
    return _scenario(parse_toml(text, path))


def _scenario(top) -> Scenario:
    path = top.path
    name = top.get("name", str, default="scenario")
    start = top.table("start", required=True)
    gps_week = start.get("gps_week", int, required=True, minimum=0)
    gps_tow_s = start.get("gps_tow_s", float, required=True, minimum=0.0)
    lat = start.get("lat_deg", float, required=True)
    lon = start.get("lon_deg", float, required=True)
    h = start.get("h_m", float, default=0.0)
    heading = start.get("heading_deg", float, default=0.0)
    speed0 = start.get("speed_mps", float, default=0.0)
    if not -90.0 < lat < 90.0:
        raise start.error("lat_deg", f"expected a latitude strictly between -90 and 90, got {lat}")
    start.done()

    imu_table = top.table("imu")
    imu = ImuSpec(imu_table.get("rate_hz", float, default=50.0, minimum=0.0, exclusive=True),
                  imu_table.get("grade", str, default="vg600ca"),
                  imu_table.vector("mount_rph_deg", 3, [0.0, 0.0, 0.0]))
    if imu.grade not in PRESETS:
        raise imu_table.error("grade", f"unknown IMU grade '{imu.grade}'; expected one of: {', '.join(PRESETS)}")
    imu_table.done()

    gnss = _parse_gnss(top.table("gnss"))
    odometer = _parse_odometer(top.table("odometer")) if top.has("odometer") else None
    segments = [_parse_segment(table) for table in top.tables("segment", required=True)]
    if not segments:
        raise top.error("segment", "expected at least one [[segment]]")
    cameras = [_parse_camera(table) for table in top.tables("camera")]
    outages = []
    for table in top.tables("outage"):
        s = table.get("start_s", float, required=True, minimum=0.0)
        e = table.get("end_s", float, required=True, minimum=0.0, exclusive=True)
        if e <= s:
            raise table.error("end_s", f"expected end_s > start_s ({s}), got {e}")
        table.done()
        outages.append((s, e))
    top.done()

    scenario = Scenario(name, gps_week, gps_tow_s, np.array([np.radians(lat), np.radians(lon), h]),
                        np.radians(heading), segments, imu, gnss, odometer, outages, source=path, cameras=cameras,
                        speed0=speed0)
    if any(imu.mount_rph_deg) and cameras:
        raise imu_table.error("mount_rph_deg", "a mounting rotation of the IMU is not simulated with cameras")
    build_segments(scenario)  # checks the segment sequence (speeds, radii) and reports the line
    return scenario


def _parse_gnss(table):
    spec = GnssSpec(
        rate_hz=table.get("rate_hz", float, default=1.0, minimum=0.0, exclusive=True),
        time_offset_s=table.get("time_offset_s", float, default=0.0, minimum=0.0),
        sd_white_ned_m=table.vector("sd_white_ned_m", 3, [0.3, 0.3, 0.5], nonnegative=True),
        sd_correlated_ned_m=table.vector("sd_correlated_ned_m", 3, [0.0, 0.0, 0.0], nonnegative=True),
        correlation_time_s=table.get("correlation_time_s", float, default=60.0, minimum=0.0, exclusive=True),
        sd_velocity_ned_mps=table.vector("sd_velocity_ned_mps", 3, [0.05, 0.05, 0.08], nonnegative=True),
        sd_baseline_m=table.get("sd_baseline_m", float, default=0.01, minimum=0.0),
        quality=table.get("quality", int, default=4, minimum=1),
        n_sat=table.get("n_sat", int, default=8, minimum=0),
    )
    for ant_table in table.tables("antenna"):
        spec.antennas.append(AntennaSpec(ant_table.get("name", str, required=True),
                                         _array(ant_table.vector("lever_arm_m", 3, required=True))))
        ant_table.done()
    if not spec.antennas:
        spec.antennas.append(AntennaSpec("primary", np.zeros(3)))
    if len({a.name for a in spec.antennas}) != len(spec.antennas):
        raise table.error("antenna", "antenna names must differ")
    table.done()
    return spec


def _parse_camera(table):
    from vanpos.georef.exterior import AXES

    intrinsics = {key: table.get(key, float, required=True, minimum=0.0, exclusive=True)
                  for key in ("fx_px", "fy_px", "cx_px", "cy_px")}
    intrinsics["width_px"] = table.get("width_px", int, required=True, minimum=1)
    intrinsics["height_px"] = table.get("height_px", int, required=True, minimum=1)
    for key in ("k1", "k2", "p1", "p2", "k3"):
        intrinsics[key] = table.get(key, float, default=0.0)
    axes = table.get("axes", str, default="forward")
    if axes not in AXES:
        raise table.error("axes", f"expected one of {', '.join(AXES)}, got {axes!r}")
    spec = CameraSpec(table.get("name", str, required=True), intrinsics, axes,
                      _array(table.vector("lever_arm_m", 3, required=True)),
                      _array(table.vector("boresight_rph_deg", 3, [0.0, 0.0, 0.0])),
                      table.get("exposure_interval_s", float, default=0.5, minimum=0.0, exclusive=True),
                      table.get("pixel_sd_px", float, default=0.5, minimum=0.0),
                      table.get("targets", int, default=40, minimum=0),
                      table.get("roadside", int, default=300, minimum=0),
                      table.get("max_range_m", float, default=30.0, minimum=0.0, exclusive=True))
    table.done()
    return spec


def _parse_odometer(table):
    spec = OdometerSpec(
        rate_hz=table.get("rate_hz", float, default=10.0, minimum=0.0, exclusive=True),
        scale_factor_error_ppm=table.get("scale_factor_error_ppm", float, default=0.0),
        resolution_m=table.get("resolution_m", float, default=0.0, minimum=0.0),
        lever_arm_m=_array(table.vector("lever_arm_m", 3, [0.0, 0.0, 0.0])),
    )
    table.done()
    return spec


def _parse_segment(table):
    kind = table.get("type", str, required=True)
    if kind not in _SEGMENT_KEYS:
        raise table.error("type", f"unknown segment type '{kind}'; expected one of: {', '.join(_SEGMENT_KEYS)}")
    required, one_of = _SEGMENT_KEYS[kind]
    params = {}
    for key in sorted(required | one_of):
        # angles, heights and target speeds are signed (a speed may be zero), durations and rates are positive
        value = table.get(key, float, required=key in required,
                          minimum=None if key in _SIGNED_KEYS else 0.0, exclusive=key != "speed_mps")
        if value is not None:
            params[key] = value
    given = [k for k in one_of if k in params]
    if one_of and len(given) != 1:
        raise table.error(sorted(one_of)[0] if not given else given[1],
                          f"a '{kind}' segment needs exactly one of: {', '.join(sorted(one_of))}")
    table.done()
    return Segment(kind, params, table.line())


def _array(values):
    return np.asarray(values, dtype=float)


def build_segments(scenario) -> MotionSegments:
    """Turn the segment list into channel profiles, checking speeds and turn radii as it goes."""
    n = len(scenario.segments)
    start, duration = np.zeros(n), np.zeros(n)
    value0, step, bump = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    current = np.array([scenario.speed0, scenario.heading0, 0.0, 0.0])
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
            if target * speed < 0.0:
                raise fail(f"from {speed} to {target} m/s changes between forward and reverse: add a 'stop' first",
                           "speed_mps")
            T = p["duration_s"] if "duration_s" in p else abs(target - speed) / rate
            step[i, SPEED] = target - speed
        elif seg.kind == "cruise":
            T = p["duration_s"]
        elif seg.kind == "turn":
            if speed == 0.0:
                raise fail("a turn needs the vehicle moving; speed is 0 m/s")
            angle = np.radians(p["angle_deg"])
            if "duration_s" in p:
                T = p["duration_s"]
            elif "rate_deg_s" in p:
                T = abs(p["angle_deg"]) / p["rate_deg_s"]
            else:
                T = abs(angle) * p["radius_m"] / abs(speed)
            step[i, HEADING] = angle
        elif seg.kind == "climb":
            if speed == 0.0:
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
