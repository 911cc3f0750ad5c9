"""The whole integration of one drive: alignment while parked, the forward filter, the smoother.

``integrate`` is what ``vanpos demo`` (and later ``vanpos process``) call: the first static window
aligns (levelling, heading from two antennas, a given value or the course, fine alignment on zero
velocity), then the filter runs over all the data from the start with GNSS position and velocity
of the primary antenna, zero velocity in every static window and the twin-antenna heading in the
first, and the smoother runs back over it.
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import GnssSolution, ImuData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.filter.alignment import AlignmentResult, fine_align, initial_conditions
from vanpos.filter.forward import DEFAULT_GATE_PROBABILITY, DEFAULT_MAX_INTERVAL_S, ForwardResult, \
    Measurements, run_forward
from vanpos.filter.noise import GnssErrorModel, NoiseModel
from vanpos.filter.smoother import smooth
from vanpos.ins.alignment import baseline_azimuths, baseline_headings, coarse_level, course_heading, mean_heading


@dataclass
class Antenna:
    """A GNSS antenna: its solution and the lever arm from the IMU to it in b [m]."""

    name: str
    gnss: GnssSolution
    lever_imu_to_antenna_b: np.ndarray


@dataclass
class IntegrationResult:
    alignment: AlignmentResult
    forward: ForwardResult
    smoothed: Trajectory | None


def alignment_heading(imu: ImuData, antennas, window, heading=None, sd_heading=None):
    """Heading for the alignment: given, else from two antennas over ``window``, else from the course.

    Returns (heading, sd, baseline measurements (time, azimuth, sd, baseline_b) or None, source). The
    filter gets the antennas as baseline azimuths (exact for any mounting); the starting heading
    converts their mean with the levelled roll and pitch.
    """
    if heading is not None:
        return float(heading), float(sd_heading if sd_heading is not None else np.radians(1.0)), None, "given"
    if len(antennas) >= 2:
        start = int(np.searchsorted(imu.time, window[0]))
        stop = int(np.searchsorted(imu.time, window[1], side="right"))
        roll, pitch, _ = coarse_level(imu, start, stop)
        primary, secondary = antennas[0], antennas[1]
        t, h = baseline_headings(primary.gnss, secondary.gnss, primary.lever_imu_to_antenna_b,
                                 secondary.lever_imu_to_antenna_b, roll, pitch)
        sel = (t >= window[0]) & (t <= window[1])
        if np.count_nonzero(sel) < 2:
            raise VanposInputError("fewer than two twin-antenna epochs in the static window", field="gnss")
        mean, sd_mean = mean_heading(h[sel])
        sd_epoch = max(sd_mean * np.sqrt(np.count_nonzero(sel)), 1e-4)
        t_az, azimuth = baseline_azimuths(primary.gnss, secondary.gnss)
        sel = (t_az >= window[0]) & (t_az <= window[1])
        baseline_b = np.asarray(primary.lever_imu_to_antenna_b) - np.asarray(secondary.lever_imu_to_antenna_b)
        return mean, sd_mean, (t_az[sel], azimuth[sel], sd_epoch, baseline_b), \
            f"twin antennas {primary.name}-{secondary.name} (eq. 1)"
    _, course, sd = course_heading(antennas[0].gnss)
    return course, sd, None, "GNSS course"


def integrate(imu: ImuData, antennas, static_windows, noise: NoiseModel, state_layout="full21",
              gnss_error: GnssErrorModel | None = None, misalignment=None, heading=None, sd_heading=None,
              run_smoother=True, gate_probability=DEFAULT_GATE_PROBABILITY,
              max_interval_s=DEFAULT_MAX_INTERVAL_S, zero_velocity_sd_mps=0.01) -> IntegrationResult:
    """Align in ``static_windows[0]``, filter forward over everything, smooth.

    ``antennas``: list of :class:`Antenna`, the first is the primary (its GNSS aids the filter);
    ``static_windows``: (start, end) GPS-second pairs in which the vehicle is parked, the first at
    the start of the data. ``misalignment``: estimate the sensor axes' misalignment (default: when
    the noise model gives it a sigma).
    """
    if misalignment is None:
        misalignment = noise.has_misalignment
    if not antennas:
        raise VanposInputError("no GNSS antenna given", field="gnss")
    if not static_windows:
        raise VanposInputError("no static window for the alignment", field="static window")
    window = static_windows[0]
    primary = antennas[0]
    heading, sd, heading_meas, source = alignment_heading(imu, antennas, window, heading, sd_heading)
    alignment = fine_align(imu, primary.gnss, primary.lever_imu_to_antenna_b, window, noise, heading, sd,
                           heading_meas, source, state_layout, gnss_error, misalignment, zero_velocity_sd_mps)
    start = int(np.searchsorted(imu.time, window[0]))
    stop = int(np.searchsorted(imu.time, window[1], side="right"))
    init = initial_conditions(imu, start, stop, primary.gnss, primary.lever_imu_to_antenna_b, heading, sd, noise)
    meas = Measurements.empty()
    meas.add_gnss(primary.name, primary.gnss, primary.lever_imu_to_antenna_b)
    meas.add_zero_velocity(imu.time, static_windows, sd_mps=zero_velocity_sd_mps)
    if heading_meas is not None:
        meas.add_baseline("twin-antenna baseline", *heading_meas)
    forward = run_forward(imu, init, meas, noise, state_layout, gnss_error, misalignment, start=start,
                          gate_probability=gate_probability, max_interval_s=max_interval_s)
    return IntegrationResult(alignment, forward, smooth(forward) if run_smoother else None)
