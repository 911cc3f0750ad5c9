"""Stop detection: the windows in which the vehicle stands still, for zero-velocity updates.

From the GNSS velocity (or, for a position-only solution, the central differences of its positions, or
where those are too noisy a straight-line fit over a few seconds, :data:`FIT_SPANS_S`): an
epoch is "stopped" when its speed (horizontal and, where the solution knows it, vertical) is below
``max(speed_mps, 3 sigma)`` of the velocity's sigma, and never above :data:`MAX_STOP_SPEED` (positions too
noisy to tell a stop from a crawl find none); runs of stopped epochs that last at
least ``min_duration_s`` become windows, trimmed by ``margin_s`` at both ends so that no zero-velocity
update falls on the first or last metre of motion. Where the IMU is given, a window is also cut where
the body rate exceeds ``max_rate_dps`` (a van turning on the spot is not parked).
"""

import numpy as np

from vanpos import geodesy
from vanpos.containers import GnssSolution, ImuData
from vanpos.ins.alignment import gnss_velocity
from vanpos.order_statistics import median

MAX_STOP_SPEED = 0.5
"""[m/s] no epoch faster than this is taken as stopped, however loose the velocity's sigma."""


def detect_stops(gnss: GnssSolution, imu: ImuData | None = None, speed_mps=0.05, min_duration_s=3.0,
                 margin_s=1.0, max_rate_dps=3.0):
    """Parked windows [(start, end), ...] in GPS seconds."""
    v_n, cov = gnss_velocity(gnss)
    cov = cov if cov is not None else np.zeros((len(gnss), 3, 3))
    trim = 0.0
    if gnss.v_n is None:  # position-only: neighbours' differences, or a fit over a longer span where too noisy
        fitted = _fitted_velocity(gnss, v_n, cov)
        if fitted is not None:
            v_n, cov, span = fitted
            trim = 0.5 * span  # a fit reaches half its span into the motion either side
    # a vertical velocity the solution does not know (NMEA: sigma 100 m/s) is left out
    vertical = np.sqrt(cov[:, 2, 2]) < 1.0
    speed = np.sqrt(v_n[:, 0] ** 2 + v_n[:, 1] ** 2 + np.where(vertical, v_n[:, 2] ** 2, 0.0))
    sd = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1] + np.where(vertical, cov[:, 2, 2], 0.0))
    stopped = speed < np.minimum(np.maximum(speed_mps, 3.0 * sd), MAX_STOP_SPEED)
    if imu is not None:
        check = np.flatnonzero(stopped)
        stopped[check] = quiet_epochs(imu, gnss.time[check], max_rate_dps)
    windows = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], stopped.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        start, end = gnss.time[a] + margin_s + trim, gnss.time[b - 1] - margin_s - trim
        if end - start >= min_duration_s:
            windows.append((float(start), float(end)))
    return windows


def quiet_epochs(imu: ImuData, time, max_rate_dps):
    """(N,) bool: whether the median body rate over the second before each of ``time`` (N,) [GPS s] (the IMU
    samples from a second before the first sample after it to that sample; vibration spikes pass) is under
    ``max_rate_dps`` [deg/s]. Windows the record's ends cut are shorter."""
    rate = np.degrees(np.linalg.norm(imu.omega_ib_b, axis=1))
    window = max(1, int(round(imu.rate_hz)))
    k = np.searchsorted(imu.time, time)
    lo, hi = np.maximum(0, k - window), np.minimum(len(rate), k + 1)
    quiet = np.zeros(len(k), bool)
    whole = hi - lo == window + 1  # the medians of the whole windows at once, the cut ones one by one
    if np.any(whole):
        quiet[whole] = median(np.lib.stride_tricks.sliding_window_view(rate, window + 1)[lo[whole]], axis=1) \
            < max_rate_dps
    for i in np.flatnonzero(~whole):
        quiet[i] = hi[i] > lo[i] and median(rate[lo[i]:hi[i]]) < max_rate_dps
    return quiet


FIT_SPANS_S = (2.0, 5.0, 10.0, 20.0)
"""[s] spans of the straight-line fit to position-only fixes that :func:`detect_stops` tries, shortest
first, where the neighbouring epochs' differences are too noisy to tell a stop (3 sigma over
:data:`MAX_STOP_SPEED`): the first whose speed sigma (median over the file) is under a third of it. 2 m
fixes at 10 Hz: 0.7, 0.18, 0.07, 0.02 m/s of white noise over them."""


def _fitted_velocity(gnss: GnssSolution, v_n, cov):
    """(v_n, cov, span) from straight-line fits of the positions over the shortest of :data:`FIT_SPANS_S`
    that can tell a stop, or None where the neighbours' differences ``v_n``, ``cov`` already can (or no
    span can). The fit is in ECEF relative to the first fix (each epoch's window sums from cumulative
    sums), turned into each epoch's NED; its sigma treats the positions' errors as independent."""
    if median(np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])) * 3.0 < MAX_STOP_SPEED:
        return None
    t = np.asarray(gnss.time, dtype=float) - gnss.time[0]
    x = geodesy.lla2ecef(gnss.lla) - geodesy.lla2ecef(gnss.lla[0])
    var = np.diagonal(gnss.cov_ned, axis1=1, axis2=2)
    C_en = geodesy.mat_en(gnss.lla[:, 0], gnss.lla[:, 1])

    def cum(a):
        return np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])

    s_1, s_t, s_tt, s_x, s_tx = cum(np.ones(len(t))), cum(t), cum(t * t), cum(x), cum(t[:, None] * x)
    for span in FIT_SPANS_S:
        lo = np.searchsorted(t, t - 0.5 * span)
        hi = np.searchsorted(t, t + 0.5 * span, side="right")
        n = s_1[hi] - s_1[lo]
        st, stt = s_t[hi] - s_t[lo], s_tt[hi] - s_tt[lo]
        spread = stt - st * st / np.maximum(n, 1.0)  # sum of (t - mean t)^2 over the window
        ok = (n >= 3) & (spread > 0.0)
        slope = np.full((len(t), 3), np.nan)
        slope[ok] = ((s_tx[hi] - s_tx[lo])[ok] - (st[ok] / n[ok])[:, None] * (s_x[hi] - s_x[lo])[ok]) / spread[ok, None]
        v = np.einsum("kji,kj->ki", C_en, slope)  # ECEF -> each epoch's NED
        fit_cov = np.zeros((len(t), 3, 3))
        for i in range(3):
            fit_cov[:, i, i] = np.where(ok, var[:, i] / np.where(ok, spread, 1.0), np.inf)
        sd = np.sqrt(fit_cov[:, 0, 0] + fit_cov[:, 1, 1])
        if np.any(ok) and median(sd[ok]) * 3.0 < MAX_STOP_SPEED:
            return np.where(ok[:, None], v, np.inf), fit_cov, span
    return None
