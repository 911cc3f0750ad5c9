"""Simulated GNSS antennas: position and velocity of each antenna at a rate, with noise and outages.

Errors per NED axis: white noise plus a first-order Gauss-Markov (time-correlated) part, common to
all antennas of the vehicle (same satellites, same atmosphere); each antenna after the first adds a
small independent *baseline* noise, as a carrier-phase moving-baseline solution has, so that the
heading of the paper's eq. 1 can be formed from two antennas
(:func:`vanpos.ins.alignment.baseline_angles`). The reported covariance is the sum of
the white and correlated variances (diagonal). Epochs inside an outage are withheld.
"""

import numpy as np
from scipy.signal import lfilter

from vanpos import geodesy
from vanpos.containers import GnssSolution


def epoch_times(duration, rate_hz, offset_s=0.0):
    """Epochs [s from start] at ``offset_s + j / rate_hz`` inside [0, duration]."""
    n = int(np.floor((duration - offset_s) * rate_hz + 1e-9)) + 1
    return offset_s + np.arange(n) / rate_hz


def _gauss_markov(rng, n, sigma, tau, dt):
    sigma = np.asarray(sigma, dtype=float)
    if n == 0 or not np.any(sigma > 0):
        return np.zeros((n, 3))
    phi = np.exp(-dt / tau)
    drive = rng.normal(0.0, 1.0, (n, 3)) * sigma * np.sqrt(1.0 - phi * phi)
    drive[0] = rng.normal(0.0, 1.0, 3) * sigma
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def simulate_gnss(motion, spec, outages, rng, gps_time0=0.0):
    """Simulate every antenna of ``spec`` (a :class:`~vanpos.sim.scenario.GnssSpec`).

    Returns
    -------
    dict name -> GnssSolution, in the order of ``spec.antennas``.
    """
    t = epoch_times(motion.duration, spec.rate_hz, spec.time_offset_s)
    keep = np.ones(t.shape, bool)
    for start, end in outages:
        keep &= ~((t >= start) & (t < end))
    t = t[keep]
    n = t.shape[0]
    white = np.asarray(spec.sd_white_ned_m, dtype=float)
    correlated = np.asarray(spec.sd_correlated_ned_m, dtype=float)
    common = rng.normal(0.0, 1.0, (n, 3)) * white + _gauss_markov(
        rng, n, correlated, spec.correlation_time_s, 1.0 / spec.rate_hz)
    sd_v = np.asarray(spec.sd_velocity_ned_mps, dtype=float)
    cov = np.broadcast_to(np.diag(white**2 + correlated**2), (n, 3, 3)).copy()
    cov_v = np.broadcast_to(np.diag(sd_v**2), (n, 3, 3)).copy()
    out = {}
    for i, antenna in enumerate(spec.antennas):
        lla, v_n, _ = motion.point(t, antenna.lever_arm_m)
        error = common if i == 0 else common + rng.normal(0.0, spec.sd_baseline_m, (n, 3))
        out[antenna.name] = GnssSolution(
            gps_time0 + t, geodesy.lla_offset(lla, error), cov,
            v_n + rng.normal(0.0, 1.0, (n, 3)) * sd_v, cov_v,
            np.full(n, spec.quality), np.full(n, spec.n_sat),
        )
    return out
