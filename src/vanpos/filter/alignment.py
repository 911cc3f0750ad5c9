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
from vanpos.ins.alignment import coarse_level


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
    forward: ForwardResult

    def as_dict(self):
        """Degrees and datasheet units, for reports (the paper's table 3 and the sensor errors)."""
        deg = np.degrees
        out = {
            "time_gps_s": self.time, "duration_s": self.duration_s, "heading_source": self.heading_source,
            "coarse_deg": dict(zip(("roll", "pitch", "heading"), deg(self.coarse_rph).tolist())),
            "fine_deg": dict(zip(("roll", "pitch", "heading"), deg(self.rph).tolist())),
            "sd_deg": dict(zip(("roll", "pitch", "heading"), deg(self.sd_rph).tolist())),
        }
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
               zero_velocity_sd_mps=0.01) -> AlignmentResult:
    """Fine alignment over the static ``window`` (start, end) [GPS s].

    Measurements: zero velocity at 10 Hz, the GNSS position, and the twin-antenna ``baseline``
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
    meas.add_gnss("alignment", gnss, lever_arm_m, velocity=False,
                  correlated=options.gnss_error)
    meas.add_zero_velocity(imu.time[start:stop], [window], sd_mps=zero_velocity_sd_mps)
    if baseline is not None:
        baseline.add_to(meas, "alignment baseline", window)
    fwd = run_forward(imu, init, meas, noise, options, start=start, stop=stop)
    traj = fwd.trajectory
    sensor = np.concatenate([traj.estimates[b].last[0] for b in SENSOR_BLOCKS])
    sd_sensor = np.concatenate([traj.estimates[b].last[1] for b in SENSOR_BLOCKS])
    return AlignmentResult(float(traj.time[-1]), traj.lla[-1], traj.rph[-1], traj.sd_rph[-1], sensor, sd_sensor,
                           init.rph, heading_source, float(traj.time[-1] - traj.time[0]), fwd)
