"""Simulated odometer (DMI): distance increments at a wheel, with scale-factor error and quantisation."""

import numpy as np

from vanpos.containers import OdometerData
from vanpos.sim.motion import integrate_intervals


def simulate_odometer(motion, spec, gps_time0=0.0, substeps_per_second=20):
    """Distance increments at ``spec.rate_hz`` over the whole scenario.

    The wheel's forward speed is the body-x component of the velocity of the point
    ``spec.lever_arm_m``; it is integrated over each interval by composite
    Gauss-Legendre quadrature, scaled by ``1 + scale_factor_error``, and counted in whole ticks of
    ``resolution_m`` with the remainder carried (an encoder's count).
    """
    dt = 1.0 / spec.rate_hz
    n = int(np.floor(motion.duration * spec.rate_hz + 1e-9)) + 1
    t = np.arange(n) * dt
    sub = max(1, int(np.ceil(dt * substeps_per_second)))
    fine = np.linspace(0.0, t[-1], (n - 1) * sub + 1)

    def forward_speed(times):
        _, v_n, C_nb = motion.point(times, spec.lever_arm_m)
        return np.einsum("ni,ni->n", C_nb[:, :, 0], v_n)  # body-x component of the wheel's velocity

    pieces = integrate_intervals(fine[:-1], fine[1:], forward_speed)
    distance = np.concatenate([[0.0], pieces.reshape(n - 1, sub).sum(axis=1)])
    distance *= 1.0 + spec.scale_factor_error_ppm * 1e-6
    if spec.resolution_m > 0:
        ticks = np.round(np.cumsum(distance) / spec.resolution_m)
        distance = np.diff(ticks, prepend=0.0) * spec.resolution_m
    return OdometerData(gps_time0 + t, distance)
