"""Gaps in the IMU record: found, bridged, and paid for in covariance.

A logger that drops samples leaves a stamp step longer than the sample interval. Mechanizing across it
with one long step (or with the one increment recorded after it) loses the motion of the gap without a
word. :func:`bridge_gaps` finds every step longer than ``factor`` sample intervals, fills the gap with
samples at the nominal rate whose rates and specific force run linearly from the sample before the gap
to the second after it (the one right after may hold a whole gap's integral or one interval's, depending
on the logger: it is replaced), and gives those samples a noise density for the motion nobody
recorded, which the filter adds to its process noise (:attr:`vanpos.containers.ImuData.bridge_psd`).

The density is the unknown deviation from that straight line: its sigma is taken from the data beside
the gap (over a gap's length on each side: the largest rate, the RMS deviation of the specific force
from its mean), never below :data:`MIN_ACCEL_SD` / :data:`MIN_RATE_SD`, and spread so that over the gap's length
``T`` the velocity and attitude sigmas grow by ``sigma_a T`` and ``sigma_w T`` (a constant unknown
deviation over the gap, not white noise). Where the GNSS course bridges the gap, the rates' deviation is
the course's, and the specific force's is at least the lateral force of the turn the straight line
missed (the GNSS speed times that turn over the gap).
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import ImuData
from vanpos.ins.alignment import COURSE_BASELINE_S, MIN_COURSE_SPEED, course_of, gnss_velocity
from vanpos.order_statistics import median, percentile
from vanpos.rotation import wrap_pi as wrap

GAP_FACTOR = 1.5
"""A stamp step longer than this many nominal intervals is a gap."""
MIN_ACCEL_SD = 0.2
"""[m/s^2] floor of the unknown specific-force deviation over a gap: a car's gentle manoeuvre."""
MIN_RATE_SD = np.radians(0.5)
"""[rad/s] floor of the unknown rate deviation over a gap."""
COURSE_BRIDGE_SD = np.radians(3.0)
"""[rad] sigma of a heading change taken from the GNSS course over a gap: the course's noise at a few
m/s plus the side slip of a car (the 2 degrees of a course heading, and some)."""


@dataclass
class ImuGap:
    """A gap in the IMU record: from the last sample before it to the first after it (GPS s)."""

    start: float
    end: float
    missing: int
    """Samples missing at the nominal rate."""
    sd_accel: float
    sd_rate: float
    course_bridged: bool = False
    """True when the filled rates follow the GNSS course change over the gap."""

    @property
    def duration_s(self):
        """Length of the gap [s]."""
        return self.end - self.start


def find_gaps(time, factor=GAP_FACTOR):
    """Indices ``k`` (sample after the gap) where ``time[k] - time[k-1]`` exceeds ``factor`` times the
    median interval, and that interval."""
    time = np.asarray(time, dtype=float)
    if len(time) < 3:
        return np.zeros(0, np.int64), np.nan
    step = np.diff(time)
    nominal = float(median(step))
    return np.flatnonzero(step > factor * nominal) + 1, nominal


def bridge_gaps(imu: ImuData, gnss=None, factor=GAP_FACTOR):
    """(ImuData with every gap filled, list of :class:`ImuGap`); the data unchanged (and the list empty)
    when there is no gap. With a ``gnss`` solution moving on both sides of a gap (its velocity, or its
    positions' differences), the filled rates turn the vehicle about its down axis through the GNSS
    course change over the gap (a car does not slip sideways), and the unknown rate is then only that of
    the course's noise and slip (:data:`COURSE_BRIDGE_SD` over the gap, and a position-only course's own
    noise)."""
    after, nominal = find_gaps(imu.time, factor)
    if not len(after):
        return imu, []
    rate, force = imu.omega_ib_b, imu.f_b
    courses = _courses(gnss)
    pieces_t, pieces_w, pieces_f, pieces_q = [], [], [], []
    gaps = []
    last = 0
    for k in after:
        t0, t1 = imu.time[k - 1], imu.time[k]
        count = max(int(round((t1 - t0) / nominal)), 1)
        span = t1 - t0
        t_new = t0 + span * np.arange(1, count + 1) / count  # the last one is the stamp after the gap
        nxt = min(k + 1, len(imu) - 1)  # the first clean sample after the gap
        w = (t_new - t0) / max(imu.time[nxt] - t0, span)
        w_fill = rate[k - 1] + w[:, None] * (rate[nxt] - rate[k - 1])
        f_fill = force[k - 1] + w[:, None] * (force[nxt] - force[k - 1])
        width = max(int(round(span / nominal)), 10)
        sd_a = max(_deviation(force, k, width), MIN_ACCEL_SD)
        sd_w = max(_largest(rate, k, width), MIN_RATE_SD)
        found = _course_change(gnss, courses, t0, t1)
        course = found is not None
        if course:
            turn, sd_turn, speed = found
            down = -np.mean(np.concatenate(_beside(force, k, width)), axis=0)
            down /= np.linalg.norm(down)
            dt_fill = np.diff(np.concatenate([[t0], t_new]))
            missing = wrap(turn - float(np.sum((w_fill @ down) * dt_fill)))
            w_fill = w_fill + (missing / span) * down
            sd_w = max(float(np.hypot(COURSE_BRIDGE_SD, sd_turn)) / span, MIN_RATE_SD)
            # the specific force's straight line misses the lateral force of the turn the rates' line
            # missed (a turn's rate rises and falls: the peak may be the part that is missing), speed x the
            # missing turn over the gap on average: an unknown deviation at least that large (a 15 s gap in
            # a 180 deg turn, with the receiver's velocity: 40-48 % of the headings after it inside 3 sigma)
            sd_a = max(sd_a, speed * abs(missing) / span)
        gaps.append(ImuGap(float(t0), float(t1), count - 1, sd_a, sd_w, course))
        pieces_t += [imu.time[last:k], t_new]
        pieces_w += [rate[last:k], w_fill]
        pieces_f += [force[last:k], f_fill]
        q = np.zeros((len(t_new), 2))
        q[:, 0], q[:, 1] = sd_a ** 2 * span, sd_w ** 2 * span  # sigma grows by sd * span over the gap
        base = np.zeros((k - last, 2)) if imu.bridge_psd is None else imu.bridge_psd[last:k]
        pieces_q += [base, q]
        last = k + 1
    pieces_t.append(imu.time[last:])
    pieces_w.append(rate[last:])
    pieces_f.append(force[last:])
    pieces_q.append(np.zeros((len(imu) - last, 2)) if imu.bridge_psd is None else imu.bridge_psd[last:])
    time = np.concatenate(pieces_t)
    dt = np.diff(time, prepend=np.nan)
    dt[0] = imu.dt[0]
    bridged = ImuData(time, np.concatenate(pieces_w) * dt[:, None], np.concatenate(pieces_f) * dt[:, None],
                      np.concatenate(pieces_q))
    return bridged, gaps


def _beside(x, k, width):
    """``x`` over ``width`` samples on each side of a gap before row ``k`` (the row right after it left out)."""
    return [p for p in (x[max(k - width, 0):k], x[k + 1:k + 1 + width]) if len(p) > 1]


def _largest(x, k, width):
    """The 99th percentile of ``|x|`` beside a gap, over the axes: a vehicle turning beside the gap may have
    turned through it at any rate it turns at (the peak of a turn may be the part that is missing)."""
    parts = _beside(x, k, width)
    return float(percentile(np.abs(np.concatenate(parts)), 99)) if parts else 0.0


def _deviation(x, k, width):
    """RMS deviation per axis of ``x`` from its mean beside a gap (specific force: gravity is known)."""
    parts = [p - p.mean(axis=0) for p in _beside(x, k, width)]
    if not parts:
        return 0.0
    return float(np.sqrt(np.mean(np.concatenate(parts) ** 2)))  # per axis


def _courses(gnss):
    """(course [rad], its sigma [rad] beyond :data:`COURSE_BRIDGE_SD`, speed [m/s]) at every fix of ``gnss``,
    or None without one: the receiver's velocity (sigma 0: the bridge's sigma holds its noise), or the
    differences of the positions over :data:`~vanpos.ins.alignment.COURSE_BASELINE_S` with their noise."""
    if gnss is None or (gnss.v_n is None and len(gnss) < 3):
        return None
    course, sd, speed = course_of(*gnss_velocity(gnss, baseline_s=COURSE_BASELINE_S))
    return course, np.zeros(len(gnss)) if gnss.v_n is not None else sd, speed


def _course_change(gnss, courses, t0, t1):
    """(course change [rad] from ``t0`` to ``t1`` along the GNSS fixes between (unwrapped), its sigma
    beyond :data:`COURSE_BRIDGE_SD`, the mean speed [m/s] of the fixes inside the gap, or of those either side
    of a gap too short to hold one) from the fixes' ``courses`` (:func:`_courses`), or None where the
    solution is slow, or has no fix within 1.5 s of either end or a hole of more than 1.5 s in between."""
    if courses is None:
        return None
    sel = np.flatnonzero((gnss.time >= t0 - 1.5) & (gnss.time <= t1 + 1.5))
    if len(sel) < 2:
        return None
    t = gnss.time[sel]
    if t[0] > t0 or t[-1] < t1 or np.any(np.diff(t) > 1.5):
        return None
    course, sd, speed = (x[sel] for x in courses)
    if np.any(speed < MIN_COURSE_SPEED):
        return None
    course = np.unwrap(course)
    inside = (t >= t0) & (t <= t1)
    return (float(np.interp(t1, t, course) - np.interp(t0, t, course)),
            float(np.hypot(np.interp(t0, t, sd), np.interp(t1, t, sd))),
            float(np.mean(speed[inside] if np.any(inside) else speed)))
