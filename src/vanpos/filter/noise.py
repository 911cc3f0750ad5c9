"""The filter's sensor-error model, in SI units, built from datasheet figures or an IMU grade.

This is the *model* (what the filter assumes), apart from the simulator's truth
(:mod:`vanpos.sim.imu_errors`). Per triad:

* white rate noise of root-PSD ``arw`` [rad/sqrt(s)] / ``vrw`` [(m/s)/sqrt(s)], plus the quantisation
  noise of a rate output (``resolution^2 / 12`` per sample);
* bias: initial sigma = turn-on bias and instability together; it then drifts as a random walk whose
  PSD ``2 sigma^2 / tau`` is that of the Gauss-Markov instability at short times (the paper models the
  biases as random walks); a finite ``bias_tau`` instead makes the *whole* bias Gauss-Markov;
* scale factor: a random constant with initial sigma ``scale_factor``, optionally a slow random walk;
* axis misalignment (non-orthogonality): six random constants per triad with sigma ``misalignment``,
  estimated when the layout carries the ``mg`` / ``ma`` blocks.
"""

from dataclasses import dataclass

import numpy as np

from vanpos import units
from vanpos.errors import VanposInputError
from vanpos.filter.layout import BLOCKS, N_PHYSICAL, block_slice
from vanpos.order_statistics import distinct, median


@dataclass(frozen=True)
class TriadModel:
    """One triad's error model (SI)."""

    noise_density: float
    """White-noise root-PSD; a scalar, or (3,) per body axis (x, y, z)."""
    bias_sd: float
    bias_walk: float
    """Root-PSD of the bias random walk [unit/s/sqrt(s)]."""
    scale_factor_sd: float
    scale_factor_walk: float = 0.0
    bias_tau: float = np.inf
    misalignment_sd: float = 0.0


@dataclass(frozen=True)
class NoiseModel:
    """The IMU error model of the filter: ``gyro`` and ``accel`` triads."""

    gyro: TriadModel
    accel: TriadModel

    @classmethod
    def from_grade(cls, grade, rate_hz):
        """From a :class:`vanpos.sim.imu_errors.ImuGrade` (datasheet figures) at IMU rate ``rate_hz``."""

        def triad(s):
            quant_psd = s.resolution ** 2 / 12.0 / rate_hz if not grade.quantization_carry else 0.0
            walk = np.sqrt(2.0 * s.bias_instability ** 2 / s.bias_correlation_time)
            return TriadModel(np.sqrt(s.noise_density ** 2 + quant_psd), np.hypot(s.bias, s.bias_instability),
                              walk, s.scale_factor, misalignment_sd=s.misalignment)

        return cls(triad(grade.gyro), triad(grade.accel))

    @classmethod
    def from_datasheet(cls, *, arw_deg_per_sqrt_h, vrw_mps_per_sqrt_h, gyro_bias_deg_per_h, accel_bias_mg,
                       gyro_bias_instability_deg_per_h=0.0, accel_bias_instability_ug=0.0,
                       bias_correlation_time_s=3600.0, gyro_scale_factor_ppm=0.0, accel_scale_factor_ppm=0.0,
                       gyro_misalignment_mrad=0.0, accel_misalignment_mrad=0.0,
                       gyro_bias_walk_deg_per_h_per_sqrt_h=None, accel_bias_walk_ug_per_sqrt_h=None):
        """From datasheet units (the unit is in each keyword's name). The bias drift is the random walk
        of the instability over its correlation time, or the ``*_bias_walk_*`` figure where given.
        ``arw`` / ``vrw`` may be three figures, one per body axis (a mount that vibrates about one
        axis more than the others)."""
        for key, value in dict(locals()).items():  # a copy: a debugger or profiler adds to locals() meanwhile
            if key != "cls" and value is not None and not np.all(np.isfinite(value) & (np.asarray(value) >= 0)):
                raise VanposInputError(f"expected a non-negative number, got {value}", field=key)
        arw_deg_per_sqrt_h = np.asarray(arw_deg_per_sqrt_h, dtype=float)  # scalar or per body axis
        vrw_mps_per_sqrt_h = np.asarray(vrw_mps_per_sqrt_h, dtype=float)
        if not bias_correlation_time_s > 0:
            raise VanposInputError("expected a positive correlation time", field="bias_correlation_time_s")
        tau = bias_correlation_time_s
        gbi = gyro_bias_instability_deg_per_h * units.DEG_PER_H
        abi = accel_bias_instability_ug * units.UG
        gwalk = np.sqrt(2 * gbi ** 2 / tau) if gyro_bias_walk_deg_per_h_per_sqrt_h is None else \
            gyro_bias_walk_deg_per_h_per_sqrt_h * units.DEG_PER_H / 60.0
        awalk = np.sqrt(2 * abi ** 2 / tau) if accel_bias_walk_ug_per_sqrt_h is None else \
            accel_bias_walk_ug_per_sqrt_h * units.UG / 60.0
        gyro = TriadModel(arw_deg_per_sqrt_h * units.DEG_PER_SQRT_H,
                          np.hypot(gyro_bias_deg_per_h * units.DEG_PER_H, gbi), gwalk,
                          gyro_scale_factor_ppm * units.PPM, misalignment_sd=gyro_misalignment_mrad * 1e-3)
        accel = TriadModel(vrw_mps_per_sqrt_h * units.MPS_PER_SQRT_H, np.hypot(accel_bias_mg * units.MG, abi),
                           awalk, accel_scale_factor_ppm * units.PPM,
                           misalignment_sd=accel_misalignment_mrad * 1e-3)
        return cls(gyro, accel)

    def continuous_psd(self):
        """(N_PHYSICAL,) PSD driving each physical error state (velocity and attitude in body axes)."""
        q = np.zeros(N_PHYSICAL)
        q[BLOCKS["vel"]:BLOCKS["vel"] + 3] = self.accel.noise_density ** 2
        q[BLOCKS["att"]:BLOCKS["att"] + 3] = self.gyro.noise_density ** 2
        q[BLOCKS["bg"]:BLOCKS["bg"] + 3] = self.gyro.bias_walk ** 2
        q[BLOCKS["ba"]:BLOCKS["ba"] + 3] = self.accel.bias_walk ** 2
        q[BLOCKS["sg"]:BLOCKS["sg"] + 3] = self.gyro.scale_factor_walk ** 2
        q[BLOCKS["sa"]:BLOCKS["sa"] + 3] = self.accel.scale_factor_walk ** 2
        return q

    def correlation_times(self):
        """(N_PHYSICAL,) correlation time of each physical state (inf: random walk or constant)."""
        tau = np.full(N_PHYSICAL, np.inf)
        tau[BLOCKS["bg"]:BLOCKS["bg"] + 3] = self.gyro.bias_tau
        tau[BLOCKS["ba"]:BLOCKS["ba"] + 3] = self.accel.bias_tau
        return tau

    def block_sd(self):
        """Initial sigma of each sensor-error block by name: ``bg``, ``ba``, ``sg``, ``sa`` (3,), ``mg``,
        ``ma`` (6,)."""
        return {"bg": np.full(3, self.gyro.bias_sd), "ba": np.full(3, self.accel.bias_sd),
                "sg": np.full(3, self.gyro.scale_factor_sd), "sa": np.full(3, self.accel.scale_factor_sd),
                "mg": np.full(6, self.gyro.misalignment_sd), "ma": np.full(6, self.accel.misalignment_sd)}

    @property
    def has_misalignment(self):
        """True when the model gives a non-zero axis misalignment (gyro or accelerometer)."""
        return self.gyro.misalignment_sd > 0 or self.accel.misalignment_sd > 0


def best_quality(gnss):
    """The fix class (quality flag) of ``gnss`` with the smallest median stated sigma among the classes
    with 10 epochs or more (any class where none has)."""
    sd = np.sqrt(np.maximum(np.diagonal(gnss.cov_ned, axis1=1, axis2=2), 0.0)).sum(axis=1)
    quality = np.zeros(len(sd), int) if gnss.quality is None else np.asarray(gnss.quality)
    classes = distinct(quality)
    big = [q for q in classes if np.count_nonzero(quality == q) >= 10] or list(classes)
    return int(min(big, key=lambda q: median(sd[quality == q])))


CORRELATED_SCALE = 1.5
"""The correlated GNSS error's sigma, in stated sigmas, where the solution says nothing of it. A receiver's
(or RTKLIB's) stated sigma is the formal precision of a solution that takes its errors as white; multipath
and the atmosphere correlate them over tens of seconds, and formal sigmas of carrier-phase solutions are
known to be optimistic by 1.5 to 3 times for that reason (El-Rabbany 1994; Tiberius & Kenselaar 2003):
the low end of that range. Not chosen on any drive's score."""
ASSUMED_CORRELATED_SHARE = float(np.sqrt(0.5))
"""Share of an assumed sigma (a file without covariance) taken as correlated: an even split of the variance
between the correlated and the white part, the receiver saying nothing either way; the innovations then
scale the white part up where it is too small."""
CORRELATION_TIME_S = 30.0
"""[s] correlation time of the default correlated GNSS error: multipath at road speeds and residual
atmosphere decorrelate over 10 to 100 s; the geometric middle."""


@dataclass(frozen=True)
class GnssErrorModel:
    """Time-correlated GNSS position error: first-order Gauss-Markov per NED axis.

    ``sd_ned`` (3,) [m] is the correlated part's sigma, ``tau`` [s] its correlation time. The
    solution's reported covariance is taken as the total: the ``gnss`` state carries this part, and
    the position's measurement noise is the rest (:func:`vanpos.filter.measurements.white_part`).
    """

    sd_ned: tuple
    tau: float
    stated_scale: float = 1.0
    """How much the solution's stated sigmas understate its total error: the total is ``stated_scale``
    times the stated sigma, the ``gnss`` state carries ``sd_ned`` of it and R the rest (1: the stated
    covariance is the total)."""

    def __post_init__(self):
        if not (np.isfinite(self.stated_scale) and self.stated_scale >= 1.0):
            raise VanposInputError(f"expected a stated-sigma scale >= 1, got {self.stated_scale}", field="gnss")
        sd = np.asarray(self.sd_ned, dtype=float)
        if sd.shape != (3,) or not np.all(np.isfinite(sd)) or np.any(sd < 0):
            raise VanposInputError(f"expected three non-negative sigmas, got {self.sd_ned}", field="gnss sd_ned")
        if not self.tau > 0:
            raise VanposInputError(f"expected a positive correlation time, got {self.tau}", field="gnss tau")

    @classmethod
    def from_solution(cls, gnss, tau=None):
        """The default model of a solution that says nothing of its correlation, per NED axis from the
        median sigma of its best fix class (the quality with the smallest median sigma among those with
        10 epochs or more) and the correlation time ``tau`` (:data:`CORRELATION_TIME_S`). Sigmas the
        receiver stated (formal precisions): the total error is :data:`CORRELATED_SCALE` times the stated
        sigma at every epoch (``stated_scale``) and the state carries that much of the best class's; sigmas
        a reader assumed for a file without them (fix type and HDOP): those are the total, and the state
        carries :data:`ASSUMED_CORRELATED_SHARE` of the best class's."""
        tau = CORRELATION_TIME_S if tau is None else tau
        sd = np.sqrt(np.maximum(np.diagonal(gnss.cov_ned, axis1=1, axis2=2), 0.0))
        quality = np.zeros(len(sd), int) if gnss.quality is None else np.asarray(gnss.quality)
        best = median(sd[quality == best_quality(gnss)], axis=0)
        if getattr(gnss, "sigma_source", "stated") == "assumed":
            return cls(tuple(float(x) for x in ASSUMED_CORRELATED_SHARE * best), float(tau), 1.0)
        return cls(tuple(float(x) for x in CORRELATED_SCALE * best), float(tau), float(CORRELATED_SCALE))

    def scaled(self, factor):
        """This model with the sigmas times ``factor``."""
        return GnssErrorModel(tuple(float(x) * factor for x in self.sd_ned), self.tau, self.stated_scale)

    def apply(self, q, tau):
        """Fill the ``gnss`` block of the PSD and correlation-time vectors (N_PHYSICAL,) in place."""
        sd = np.asarray(self.sd_ned, dtype=float)
        block = block_slice("gnss")
        q[block] = 2.0 * sd ** 2 / self.tau
        tau[block] = self.tau
