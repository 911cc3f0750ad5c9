"""True IMU sensor errors: datasheet grades, one drawn realisation, and its application to ideal data.

This is the *truth* of the simulator, a separate object from any filter's error model, so a test can
hand the filter a wrong model on purpose.

Measurement model, per axis and per sampling interval of length dt (k = gyro or accelerometer)::

    y = sat( quant( (I + S + M) x + b(t) dt + n ) )

* ``x``: the ideal increment; ``S = diag(s)``: scale-factor error; ``M``: axis misalignment
  (small-angle, zero diagonal, not skew: non-orthogonal axes);
* ``b(t) = b0 + b_gm(t)``: turn-on bias (constant, drawn once) plus bias instability as a first-order
  Gauss-Markov process with standard deviation ``sigma`` and correlation time ``tau``;
* ``n``: white rate noise of root-PSD ``N`` (angle / velocity random walk): ``std = N sqrt(dt)``;
* ``sat``: the measured rate is clipped to the range; ``quant``: the output is quantised to the
  resolution. With ``quantization_carry`` the remainder carries over to the next sample (an integrating
  output, error bounded); without it each rate sample is rounded on its own (a rate output).
"""

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from vanpos.containers import ImuData
from vanpos.grades import ImuGrade, SensorGrade


@dataclass
class SensorRealisation:
    """The drawn constant errors of one triad, and afterwards the bias history it produced."""

    bias: np.ndarray
    scale_factor: np.ndarray
    misalignment: np.ndarray
    bias_history: np.ndarray | None = None
    """(N, 3) total bias b0 + b_gm(t) per sample [rad/s or m/s^2], filled by :meth:`ImuErrors.apply`."""

    @property
    def matrix(self):
        """I + S + M (3, 3)."""
        return np.eye(3) + np.diag(self.scale_factor) + self.misalignment


@dataclass
class ImuErrors:
    """One realisation of an IMU grade's errors (the simulator's truth)."""

    grade: ImuGrade
    gyro: SensorRealisation
    accel: SensorRealisation

    @classmethod
    def draw(cls, imu_grade: ImuGrade, rng: np.random.Generator):
        """Draw the turn-on errors of ``imu_grade`` with ``rng``."""

        def draw_triad(s: SensorGrade):
            mis = rng.normal(0.0, s.misalignment, (3, 3)) if s.misalignment > 0 else np.zeros((3, 3))
            np.fill_diagonal(mis, 0.0)
            return SensorRealisation(rng.normal(0.0, 1.0, 3) * s.bias, rng.normal(0.0, 1.0, 3) * s.scale_factor, mis)

        return cls(imu_grade, draw_triad(imu_grade.gyro), draw_triad(imu_grade.accel))

    def apply(self, imu: ImuData, rng: np.random.Generator) -> ImuData:
        """Corrupt ideal increments; fills each triad's ``bias_history``. ``rng`` draws the noise."""
        dt = imu.dt
        dtheta = _corrupt(imu.dtheta_b, dt, self.grade.gyro, self.gyro, rng, self.grade.quantization_carry)
        dv = _corrupt(imu.dv_b, dt, self.grade.accel, self.accel, rng, self.grade.quantization_carry)
        return ImuData(imu.time, dtheta, dv)


def _corrupt(x, dt, spec: SensorGrade, real: SensorRealisation, rng, carry):
    n = x.shape[0]
    bias = np.broadcast_to(real.bias, (n, 3)).copy()
    if spec.bias_instability > 0:
        step = float(np.median(dt))
        phi = np.exp(-step / spec.bias_correlation_time)
        drive = rng.normal(0.0, spec.bias_instability * np.sqrt(1.0 - phi * phi), (n, 3))
        drive[0] = rng.normal(0.0, spec.bias_instability, 3)  # start in the stationary distribution
        bias += lfilter([1.0], [1.0, -phi], drive, axis=0)
    real.bias_history = bias
    y = x @ real.matrix.T + bias * dt[:, None]
    if spec.noise_density > 0:
        y += rng.normal(0.0, 1.0, (n, 3)) * (spec.noise_density * np.sqrt(dt))[:, None]
    if np.isfinite(spec.range):
        limit = (spec.range * dt)[:, None]
        y = np.clip(y, -limit, limit)
    if spec.resolution > 0:
        if carry:
            quantum = spec.resolution * float(np.median(dt))
            y = np.diff(np.round(np.cumsum(y, axis=0) / quantum), axis=0, prepend=0.0) * quantum
        else:
            quantum = (spec.resolution * dt)[:, None]
            y = np.round(y / quantum) * quantum
    return y
