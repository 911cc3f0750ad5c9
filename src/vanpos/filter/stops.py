"""Stop detection: the windows in which the vehicle stands still, for zero-velocity updates.

From the GNSS velocity (or, for a position-only solution, the central differences of its positions): an
epoch is "stopped" when its speed (horizontal and, where the solution knows it, vertical) is below
``max(speed_mps, 3 sigma)`` of the velocity's sigma, and never above :data:`MAX_STOP_SPEED` (positions too
noisy to tell a stop from a crawl find none); runs of stopped epochs that last at
least ``min_duration_s`` become windows, trimmed by ``margin_s`` at both ends so that no zero-velocity
update falls on the first or last metre of motion. Where the IMU is given, a window is also cut where
the body rate exceeds ``max_rate_dps`` (a van turning on the spot is not parked).
"""

import numpy as np

from vanpos.containers import GnssSolution, ImuData
from vanpos.ins.alignment import gnss_velocity

MAX_STOP_SPEED = 0.5
"""[m/s] no epoch faster than this is taken as stopped, however loose the velocity's sigma."""


def detect_stops(gnss: GnssSolution, imu: ImuData | None = None, speed_mps=0.05, min_duration_s=3.0,
                 margin_s=1.0, max_rate_dps=3.0):
    """Parked windows [(start, end), ...] in GPS seconds."""
    v_n, cov = gnss_velocity(gnss)
    cov = cov if cov is not None else np.zeros((len(gnss), 3, 3))
    # a vertical velocity the solution does not know (NMEA: sigma 100 m/s) is left out
    vertical = np.sqrt(cov[:, 2, 2]) < 1.0
    speed = np.sqrt(v_n[:, 0] ** 2 + v_n[:, 1] ** 2 + np.where(vertical, v_n[:, 2] ** 2, 0.0))
    sd = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1] + np.where(vertical, cov[:, 2, 2], 0.0))
    stopped = speed < np.minimum(np.maximum(speed_mps, 3.0 * sd), MAX_STOP_SPEED)
    if imu is not None:
        rate = np.degrees(np.linalg.norm(imu.omega_ib_b, axis=1))
        # the median body rate over the second before each epoch (vibration spikes pass)
        idx = np.searchsorted(imu.time, gnss.time)
        window = max(1, int(round(imu.rate_hz)))
        for i, k in enumerate(idx):
            if stopped[i]:
                lo, hi = max(0, k - window), min(len(rate), k + 1)
                stopped[i] = hi > lo and np.median(rate[lo:hi]) < max_rate_dps
    windows = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], stopped.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        start, end = gnss.time[a] + margin_s, gnss.time[b - 1] - margin_s
        if end - start >= min_duration_s:
            windows.append((float(start), float(end)))
    return windows
