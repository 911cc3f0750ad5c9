"""IMU grades: the datasheet figures of a gyro and an accelerometer triad, and the named presets.

Shared by the simulator (which draws true errors from a grade, :mod:`vanpos.sim.imu_errors`) and the
filter's error model (:meth:`vanpos.filter.noise.NoiseModel.from_grade`); where each preset's numbers
come from is in ``docs/imu-grades.md``.
"""

from dataclasses import dataclass, replace

import numpy as np

from vanpos import units
from vanpos.errors import VanposInputError


@dataclass(frozen=True)
class SensorGrade:
    """Error figures of one sensor triad (gyros or accelerometers), SI units.

    Gyro: rad/s for biases, range and resolution, rad/sqrt(s) for noise. Accelerometer: m/s^2 and
    (m/s)/sqrt(s).
    """

    bias: float = 0.0
    bias_instability: float = 0.0
    bias_correlation_time: float = 3600.0
    noise_density: float = 0.0
    scale_factor: float = 0.0
    misalignment: float = 0.0
    resolution: float = 0.0
    range: float = np.inf


@dataclass(frozen=True)
class ImuGrade:
    """A named IMU grade: both triads, and where the numbers come from."""

    name: str
    gyro: SensorGrade
    accel: SensorGrade
    quantization_carry: bool = True
    source: str = ""

    def without_noise(self):
        """The same grade with white noise and bias instability removed (deterministic errors only)."""
        return replace(self, gyro=replace(self.gyro, noise_density=0.0, bias_instability=0.0),
                       accel=replace(self.accel, noise_density=0.0, bias_instability=0.0))


def _gyro(bias_deg_per_h=0.0, bias_instability_deg_per_h=0.0, correlation_time_s=3600.0,
          arw_deg_per_sqrt_h=0.0, scale_factor_ppm=0.0, misalignment_mrad=0.0,
          resolution_deg_per_s=0.0, range_deg_per_s=np.inf):
    return SensorGrade(bias_deg_per_h * units.DEG_PER_H, bias_instability_deg_per_h * units.DEG_PER_H,
                       correlation_time_s, arw_deg_per_sqrt_h * units.DEG_PER_SQRT_H,
                       scale_factor_ppm * units.PPM, misalignment_mrad * 1e-3,
                       resolution_deg_per_s * units.DEG_PER_S, range_deg_per_s * units.DEG_PER_S)


def _accel(bias_mg=0.0, bias_instability_ug=0.0, correlation_time_s=3600.0, vrw_mps_per_sqrt_h=0.0,
           scale_factor_ppm=0.0, misalignment_mrad=0.0, resolution_mg=0.0, range_g=np.inf):
    return SensorGrade(bias_mg * units.MG, bias_instability_ug * units.UG, correlation_time_s,
                       vrw_mps_per_sqrt_h * units.MPS_PER_SQRT_H, scale_factor_ppm * units.PPM,
                       misalignment_mrad * 1e-3, resolution_mg * units.MG, range_g * units.G0)


PRESETS = {
    "ideal": ImuGrade("ideal", SensorGrade(), SensorGrade(), source="no errors"),
    "vg600ca": ImuGrade(
        "vg600ca",
        _gyro(bias_deg_per_h=0.03 * 3600, bias_instability_deg_per_h=3.6, correlation_time_s=300.0,
              arw_deg_per_sqrt_h=0.85, scale_factor_ppm=3333.0, misalignment_mrad=1.0,
              resolution_deg_per_s=0.025, range_deg_per_s=200.0),
        _accel(bias_mg=8.5, bias_instability_ug=50.0, correlation_time_s=300.0, vrw_mps_per_sqrt_h=0.1,
               scale_factor_ppm=3333.0, misalignment_mrad=1.0, resolution_mg=0.25, range_g=10.0),
        quantization_carry=False,
        source=(
            "Crossbow VG-600CA as in the paper's table 1: gyro bias 0.03 deg/s and accelerometer bias "
            "8.5 mg (the table's +/- figures taken as 1 sigma of the turn-on bias), scale factor < 1 % "
            "(taken as 3 sigma: 0.333 %), resolution 0.025 deg/s and 0.25 mg (a rate output: rounded per "
            "sample), range 200 deg/s and 10 g. Not in the table, assumed: ARW 0.85 deg/sqrt(h) and VRW "
            "0.1 m/s/sqrt(h) (Crossbow's stated FOG-grade random walk), bias instability 3.6 deg/h and "
            "50 ug with 300 s correlation, misalignment 1 mrad."
        ),
    ),
    "vg600ca_paper": ImuGrade(
        "vg600ca_paper",
        _gyro(bias_deg_per_h=0.03 * 3600, bias_instability_deg_per_h=3.6, correlation_time_s=300.0,
              arw_deg_per_sqrt_h=0.85, scale_factor_ppm=3333.0, resolution_deg_per_s=0.025, range_deg_per_s=200.0),
        _accel(bias_mg=8.5, bias_instability_ug=50.0, correlation_time_s=300.0, vrw_mps_per_sqrt_h=0.1,
               scale_factor_ppm=3333.0, resolution_mg=0.25, range_g=10.0),
        quantization_carry=False,
        source=(
            "the paper's own sensor model (its eqs. 2-3) with the VG-600CA figures of its table 1: bias, "
            "scale factor and noise, and the output resolution; no axis misalignment (the paper models "
            "none). Otherwise as 'vg600ca'."
        ),
    ),
    "consumer_mems": ImuGrade(
        "consumer_mems",
        _gyro(bias_deg_per_h=0.5 * 3600, bias_instability_deg_per_h=10.0, correlation_time_s=100.0,
              arw_deg_per_sqrt_h=0.84, scale_factor_ppm=5000.0, misalignment_mrad=2.0,
              resolution_deg_per_s=0.004, range_deg_per_s=1000.0),
        _accel(bias_mg=30.0, bias_instability_ug=100.0, correlation_time_s=100.0, vrw_mps_per_sqrt_h=0.10,
               scale_factor_ppm=5000.0, misalignment_mrad=2.0, resolution_mg=0.061, range_g=8.0),
        source=(
            "a consumer MEMS unit of the Bosch BMI088 / ST LSM6DSO class: gyro noise 0.014 deg/s/sqrt(Hz) "
            "(= 0.84 deg/sqrt(h)), accelerometer 175 ug/sqrt(Hz) (= 0.10 m/s/sqrt(h)), turn-on bias "
            "0.5 deg/s and 30 mg, scale factor 0.5 %, 16-bit resolution at +/-1000 deg/s and 8 g "
            "(datasheet typical values; the instability figures are typical Allan minima)."
        ),
    ),
    "tactical": ImuGrade(
        "tactical",
        _gyro(bias_deg_per_h=1.0, bias_instability_deg_per_h=0.35, correlation_time_s=3600.0,
              arw_deg_per_sqrt_h=0.125, scale_factor_ppm=150.0, misalignment_mrad=0.1,
              range_deg_per_s=1000.0),
        _accel(bias_mg=1.0, bias_instability_ug=50.0, correlation_time_s=3600.0, vrw_mps_per_sqrt_h=0.03,
               scale_factor_ppm=300.0, misalignment_mrad=0.1, range_g=50.0),
        source=(
            "a ring-laser tactical unit of the Honeywell HG1700 class: gyro bias 1 deg/h, ARW 0.125 "
            "deg/sqrt(h), scale factor 150 ppm; accelerometer bias 1 mg, scale factor 300 ppm, VRW "
            "0.03 m/s/sqrt(h) (published datasheet figures, rounded)."
        ),
    ),
    "navigation": ImuGrade(
        "navigation",
        _gyro(bias_deg_per_h=0.003, bias_instability_deg_per_h=0.001, correlation_time_s=3600.0,
              arw_deg_per_sqrt_h=0.002, scale_factor_ppm=5.0, misalignment_mrad=0.005,
              range_deg_per_s=400.0),
        _accel(bias_mg=0.025, bias_instability_ug=5.0, correlation_time_s=3600.0, vrw_mps_per_sqrt_h=0.0012,
               scale_factor_ppm=100.0, misalignment_mrad=0.005, range_g=30.0),
        source=(
            "a navigation-grade unit of the Honeywell HG9900 class: gyro bias 0.003 deg/h, ARW 0.002 "
            "deg/sqrt(h), scale factor 5 ppm; accelerometer bias 25 ug, scale factor 100 ppm "
            "(published datasheet figures, rounded)."
        ),
    ),
}


def grade(name) -> ImuGrade:
    """The preset IMU grade called ``name`` (see :data:`PRESETS`)."""
    if name not in PRESETS:
        raise VanposInputError(f"unknown IMU grade '{name}'; expected one of: {', '.join(PRESETS)}",
                               field="imu grade")
    return PRESETS[name]
