"""Fine alignment while parked: the filter on zero velocity, started from coarse levelling and heading.

Zero velocity makes the tilt *plus* the horizontal accelerometer bias observable (they are one
quantity while parked), the vertical accelerometer bias, and the horizontal gyro biases through
the Earth-rate coupling; with twin-antenna heading measurements the vertical gyro bias too. The
reported sigmas say what is and is not separated: roll and pitch cannot be known better than
``sigma(accelerometer bias) / g`` until the vehicle turns, however long it stands.
"""

from dataclasses import dataclass

import numpy as np

from vanpos import earth, rotation
from vanpos.containers import GnssSolution, ImuData
from vanpos.errors import VanposInputError
from vanpos.filter.forward import ForwardResult, InitialConditions, run_forward
from vanpos.filter.measurements import Measurements
from vanpos.filter.noise import NoiseModel
from vanpos.filter.layout import BLOCK, SENSOR_BLOCKS, estimate_slice
from vanpos.filter.options import FilterOptions
from vanpos.geodesy import lla_offset
from vanpos.ins.alignment import coarse_level, course_of, gnss_velocity


@dataclass
class AlignmentResult:
    """Attitude and sensor errors at the end of the static window, with sigmas (SI, radians).

    ``coarse_rph``: the levelling + heading the filter started from; ``heading_source``: how the
    heading was found; ``forward``: the filter run over the window.
    """

    time: float
    lla: np.ndarray
    rph: np.ndarray
    sd_rph: np.ndarray
    sensor: np.ndarray
    sd_sensor: np.ndarray
    coarse_rph: np.ndarray
    heading_source: str
    duration_s: float
    forward: ForwardResult | None
    """The filter run over the window (None for a moving start)."""
    hypotheses: list | None = None
    """A moving start's heading hypotheses as :func:`vanpos.filter.integration.heading_bank` weighed them:
    dicts of ``label``, ``heading_deg``, ``score`` (the probe's summed NIS), ``chosen`` (None: one start)."""
    ambiguous: bool = False
    """No hypothesis explained the probe span decisively better than the others (the chosen one is the
    likelier a priori: driving forward)."""

    @property
    def moving(self):
        """A moving start (:func:`kinematic_start`): no parked window filtered."""
        return self.forward is None

    def as_dict(self):
        """Degrees and datasheet units, for reports (the paper's table 3 and the sensor errors)."""
        deg = np.degrees
        out = {
            "tow_s": float(self.time % 604800.0), "duration_s": self.duration_s, "heading_source": self.heading_source,
            "coarse_deg": dict(zip(("roll", "pitch", "heading"), deg(self.coarse_rph).tolist())),
            "fine_deg": dict(zip(("roll", "pitch", "heading"), deg(self.rph).tolist())),
            "sd_deg": dict(zip(("roll", "pitch", "heading"), deg(self.sd_rph).tolist())),
        }
        if self.hypotheses is not None:
            out["hypotheses"] = self.hypotheses
            out["ambiguous"] = self.ambiguous
        for name in ("bg", "ba"):  # gyro_bias_deg_per_h, accel_bias_mg and their sigmas
            block, sl = BLOCK[name], estimate_slice(name)
            out[block.datasheet_key] = block.to_datasheet(self.sensor[sl]).tolist()
            out["sd_" + block.datasheet_key] = block.to_datasheet(self.sd_sensor[sl]).tolist()
        return out


def initial_conditions(imu: ImuData, start, stop, gnss: GnssSolution, lever_arm_m, heading,
                       sd_heading, noise: NoiseModel) -> InitialConditions:
    """Coarse initial state at ``imu.time[start]`` for a vehicle parked over rows ``start:stop``.

    Roll and pitch by levelling (sigma: the accelerometer bias over g, and the noise), ``heading``
    given (twin antennas, a known value, or the course); position from the GNSS epoch nearest the
    start, moved from the antenna to the IMU.
    """
    roll, pitch, sd_noise = coarse_level(imu, start, stop)
    f_b = imu.dv_b[start + 1:stop].sum(axis=0) / np.sum(imu.dt[start + 1:stop])
    rph = np.array([roll, pitch, heading])
    i = int(np.argmin(np.abs(gnss.time - imu.time[start])))
    if abs(gnss.time[i] - imu.time[start]) > 5.0:
        raise VanposInputError(f"no GNSS epoch within 5 s of the alignment start (GPS {imu.time[start]:.1f} s)",
                               field="gnss")
    C_nb = rotation.mat_from_rph(rph)
    lla = lla_offset(gnss.lla[i], -(C_nb @ np.asarray(lever_arm_m, dtype=float)))
    sd_pos = np.sqrt(np.diag(gnss.cov_ned[i])) + 0.05
    # Levelling nulls the sensed horizontal specific force, f_n x phi + C_nb b_a = 0 with
    # f_n = (0, 0, -g): phi_n = (C_nb b_a)_e / g, phi_e = -(C_nb b_a)_n / g.
    g = earth.gravity(gnss.lla[i][0], gnss.lla[i][2])
    T = np.vstack([C_nb[1], -C_nb[0]]) / g
    return InitialConditions(lla, np.zeros(3), rph, sd_pos, np.full(3, 0.05),
                             np.array([sd_noise, sd_noise, sd_heading]), level_from_accel=T, parked_f_b=f_b)


def fine_align(imu: ImuData, gnss: GnssSolution, lever_arm_m, window, noise: NoiseModel, heading,
               sd_heading, baseline=None, heading_source="given", options: FilterOptions = FilterOptions(),
               zero_velocity_sd_mps=0.01, zero_rate=True) -> AlignmentResult:
    """Fine alignment over the static ``window`` (start, end) [GPS s].

    Measurements: zero velocity at 10 Hz (and zero angular rate with ``zero_rate``), the GNSS position,
    and the twin-antenna ``baseline``
    (a :class:`vanpos.filter.integration.TwinAntennaBaseline`) where given. ``options``: the run's
    filter options, less the blocks a parked vehicle cannot observe (:meth:`FilterOptions.parked`).
    """
    options = options.parked()
    start = int(np.searchsorted(imu.time, window[0]))
    stop = int(np.searchsorted(imu.time, window[1], side="right"))
    if stop - start < 2:
        raise VanposInputError(f"the static window {window[0]:.1f}..{window[1]:.1f} holds no IMU data",
                               field="static window")
    init = initial_conditions(imu, start, stop, gnss, lever_arm_m, heading, sd_heading, noise)
    meas = Measurements.empty()
    meas.add_gnss("alignment", gnss, lever_arm_m, velocity=False, correlated=options.gnss_error,
                  course=False)  # parked: nothing to re-align to
    meas.add_zero_velocity(imu.time[start:stop], [window], sd_mps=zero_velocity_sd_mps)
    if zero_rate:
        meas.add_zero_rate(imu, [window], noise.gyro.noise_density)
    if baseline is not None:
        baseline.add_to(meas, "alignment baseline", window)
    fwd = run_forward(imu, init, meas, noise, options, start=start, stop=stop)
    traj = fwd.trajectory
    sensor = np.concatenate([traj.estimates[b].last[0] for b in SENSOR_BLOCKS])
    sd_sensor = np.concatenate([traj.estimates[b].last[1] for b in SENSOR_BLOCKS])
    return AlignmentResult(float(traj.time[-1]), traj.lla[-1], traj.rph[-1], traj.sd_rph[-1], sensor, sd_sensor,
                           init.rph, heading_source, float(traj.time[-1] - traj.time[0]), fwd)


KINEMATIC_MIN_SPEED = 5.0
"""[m/s] slowest GNSS speed at which a moving start takes the course as the heading."""
KINEMATIC_WINDOW_S = 1.0
"""[s] half-width of the window over which the GNSS acceleration and the IMU's specific force are averaged
for the moving levelling."""
KINEMATIC_HEADING_SD = np.radians(5.0)
"""Heading sigma of a course start: the course's noise, a car's side slip (2 degrees) and an IMU mounted a
few degrees off the car's axis, together."""
KINEMATIC_TILT_FLOOR = np.radians(1.0)
"""Smallest roll / pitch sigma of a moving levelling: the vehicle's attitude changes inside the window."""
ROAD_SLOPE = 0.1
"""Steepest road (10 %): where the GNSS gives no vertical velocity, a moving start takes 0 with the
speed times this as its sigma."""
def kinematic_start(imu: ImuData, gnss: GnssSolution, lever_arm_m, noise: NoiseModel, heading=None,
                    sd_heading=None, heading_source=None, reversing=False):
    """Initial conditions for a vehicle already moving: (InitialConditions, IMU row it holds at,
    :class:`AlignmentResult`).

    At the first GNSS epoch faster than :data:`KINEMATIC_MIN_SPEED` (with data for a window either
    side): the heading is the course (a car does not slip much), or ``heading`` where given; the
    roll and pitch level the IMU's mean specific force against the GNSS acceleration minus gravity
    over the window (``C_nb f_b = a_n - g_n``), not against gravity alone, which would tilt the
    attitude by the acceleration; the velocity and position are the GNSS's moved to the IMU. With
    ``reversing`` the course start is the hypothesis of a vehicle reversing: its nose against the
    course (the course plus 180 degrees, levelled for that heading). Which hypothesis holds is
    decided from the data by :func:`vanpos.filter.integration.heading_bank`. The sigmas are wide
    enough for the linear filter that takes over (:data:`KINEMATIC_HEADING_SD`,
    :data:`KINEMATIC_TILT_FLOOR`).
    """
    from scipy.optimize import least_squares

    w = KINEMATIC_WINDOW_S
    v_n, cov_v = gnss_velocity(gnss, baseline_s=2.0 * w)
    course, sd_course, speed = course_of(v_n, cov_v)
    usable = (speed >= KINEMATIC_MIN_SPEED) & (gnss.time - w >= imu.time[0]) & (gnss.time + w <= imu.time[-1])
    candidates = np.flatnonzero(usable)
    i0 = None
    for i in candidates:
        near = np.abs(gnss.time - gnss.time[i]) <= w
        if np.count_nonzero(near) >= 3 and np.all(speed[near] >= 0.5 * KINEMATIC_MIN_SPEED):
            i0 = int(i)
            break
    if i0 is None:
        raise VanposInputError(f"no parked period to align in and the vehicle is never faster than "
                               f"{KINEMATIC_MIN_SPEED} m/s with GNSS around it: no moving start either", field="gnss")
    t0 = gnss.time[i0]
    near = np.abs(gnss.time - t0) <= w
    a_n = np.array([np.polyfit(gnss.time[near] - t0, v_n[near, i], 1)[0] for i in range(3)])
    rows = (imu.time > t0 - w) & (imu.time <= t0 + w)
    f_b = imu.dv_b[rows].sum(axis=0) / np.sum(imu.dt[rows])
    g = earth.gravity(gnss.lla[i0, 0], gnss.lla[i0, 2])
    f_n = a_n - np.array([0.0, 0.0, g])
    source = heading_source or "given"
    if heading is None:
        heading = float(course[i0])
        source = "GNSS course while moving"
        if reversing:
            heading = float(rotation.wrap_pi(heading + np.pi))
            source = "GNSS course while reversing (+180 deg)"
        sd_heading = max(KINEMATIC_HEADING_SD, float(sd_course[i0]))
    elif sd_heading is None:
        sd_heading = np.radians(1.0)
    C_hn = rotation.mat_from_rph(np.array([0.0, 0.0, heading])).T
    f_h = C_hn @ f_n

    def residual(x):
        return rotation.mat_from_rph(np.array([x[0], x[1], 0.0])) @ f_b - f_h

    guess = np.array([np.arctan2(-f_b[1], -f_b[2]), np.arctan2(f_b[0], np.hypot(f_b[1], f_b[2]))])
    roll, pitch = least_squares(residual, guess).x
    rph = np.array([rotation.wrap_pi(roll), pitch, heading])
    # tilt sigma: the GNSS horizontal acceleration's (velocity sigma over the window; a vertical error
    # changes the specific force's size, not its direction), the accelerometer bias, the floor
    sd_v = float(np.sqrt(np.max(np.diagonal(cov_v[near], axis1=1, axis2=2)[:, :2])))
    sd_a = sd_v * np.sqrt(12.0 / np.count_nonzero(near)) / (2.0 * w)
    sd_tilt = float(max(np.hypot(sd_a, noise.accel.bias_sd) / g, KINEMATIC_TILT_FLOOR))
    C_nb = rotation.mat_from_rph(rph)
    start = int(np.searchsorted(imu.time, t0))
    dt = imu.time[start] - t0
    lla = lla_offset(gnss.lla[i0], v_n[i0] * dt - C_nb @ np.asarray(lever_arm_m, dtype=float))
    sd_pos = np.sqrt(np.diag(gnss.cov_ned[i0])) + 0.1
    v0 = v_n[i0].copy()
    sd_vel = np.sqrt(np.diag(cov_v[i0])) + 0.2
    road = ROAD_SLOPE * speed[i0]
    if sd_vel[2] > road:  # no usable vertical velocity (NMEA, course and speed only): a road's slope bounds it
        v0[2], sd_vel[2] = 0.0, road
    init = InitialConditions(lla, v0, rph, sd_pos, sd_vel, np.array([sd_tilt, sd_tilt, sd_heading]))
    sd_rph = np.array([sd_tilt, sd_tilt, sd_heading])
    sensor = np.zeros(12)
    sd_sensor = np.concatenate([noise.block_sd()[b] for b in ("bg", "ba", "sg", "sa")])
    result = AlignmentResult(float(imu.time[start]), lla, rph, sd_rph, sensor, sd_sensor, rph.copy(), source, 0.0,
                             None)
    return init, start, result
