"""Coarse alignment while parked: levelling from the mean specific force, heading from two antennas.

The fine alignment (a Kalman filter on zero velocity) is :func:`vanpos.filter.alignment.fine_align`;
it starts from what these give.
"""

import numpy as np

from vanpos import geodesy, rotation
from vanpos.containers import GnssSolution, ImuData
from vanpos.errors import VanposInputError


MIN_COURSE_SPEED = 3.0
"""[m/s] slowest GNSS speed at which the course is taken as the heading's (a parked start's, an IMU gap's
turn): below it a car's course turns with its steering faster than the fixes follow."""
COURSE_BASELINE_S = 2.0
"""[s] the position differences a course is taken over where the fixes have no velocity (an IMU gap's
turn, the gyro-unit check): 2 m fixes give 1.4 m/s of noise over it, a few degrees at speed; the
neighbouring epochs' difference at 10 Hz is 14 m/s."""


def heading_change(imu: ImuData, start, stop, t0, t1):
    """[rad] the heading change the gyro integrates from ``t0`` to ``t1`` [s] after the vehicle was parked
    over IMU rows ``start:stop``: the rates less their parked mean (the gyro bias and the Earth rate,
    which hardly change in a minute), turned into a heading rate with the parked roll and pitch,
    ``(w_y sin(roll) + w_z cos(roll)) / cos(pitch)``. The course a vehicle takes after pulling out, less
    this, is its heading while it was parked."""
    return float(heading_changes(imu, start, stop, t0, np.array([t1]))[0])


def heading_changes(imu: ImuData, start, stop, t0, times):
    """:func:`heading_change` from ``t0`` to each of ``times`` [s] (not before ``t0``) at once: the
    increments of the IMU rows stamped after ``t0`` up to and including each time."""
    roll, pitch, _ = coarse_level(imu, start, stop)
    parked_rate = imu.dtheta_b[start + 1:stop].sum(axis=0) / np.sum(imu.dt[start + 1:stop])
    first = int(np.searchsorted(imu.time, t0, side="right"))
    last = max(first, int(np.searchsorted(imu.time, np.max(times), side="right")))
    turn = imu.dtheta_b[first:last] - parked_rate * imu.dt[first:last, None]
    psi = np.concatenate(([0.0], np.cumsum((turn[:, 1] * np.sin(roll) + turn[:, 2] * np.cos(roll)) / np.cos(pitch))))
    return psi[np.searchsorted(imu.time[first:last], times, side="right")]


def coarse_level(imu: ImuData, start, stop):
    """Roll and pitch [rad] from the mean specific force over IMU rows ``start:stop`` (parked).

    At rest ``f_b = C_bn [0, 0, -g]``, so ``roll = atan2(-f_y, -f_z)`` and
    ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``. An accelerometer bias ``b`` tilts the result by
    ``b / g``: levelling cannot tell the two apart, which the sigmas of the fine alignment say.
    Returns (roll, pitch, sd_noise) with ``sd_noise`` the sigma from the white noise alone [rad].
    """
    if stop - start < 2:
        raise VanposInputError("levelling needs at least two IMU samples in the static window", field="static window")
    dv = imu.dv_b[start + 1:stop]
    dt = np.sum(imu.dt[start + 1:stop])
    f = dv.sum(axis=0) / dt
    roll = np.arctan2(-f[1], -f[2])
    pitch = np.arctan2(f[0], np.hypot(f[1], f[2]))
    g = np.linalg.norm(f)
    rates = dv / imu.dt[start + 1:stop, None]
    sd_noise = float(np.std(rates[:, :2], axis=0).max() / np.sqrt(len(rates)) / g)
    return float(roll), float(pitch), sd_noise


def baseline_angles(primary: GnssSolution, secondary: GnssSolution):
    """Azimuth ``atan2(dE, dN)`` and elevation ``atan2(-dD, |dNE|)`` [rad] of the baseline secondary ->
    primary at each common epoch. Returns (time (K,), azimuth (K,), elevation (K,))."""
    common, ia, ib = np.intersect1d(primary.time, secondary.time, return_indices=True)
    if len(common) == 0:
        raise VanposInputError("the two antennas have no common epochs", field="gnss")
    d_n = geodesy.lla_difference_ned(primary.lla[ia], secondary.lla[ib])
    return common, np.arctan2(d_n[:, 1], d_n[:, 0]), np.arctan2(-d_n[:, 2], np.hypot(d_n[:, 0], d_n[:, 1]))


def baseline_headings(primary: GnssSolution, secondary: GnssSolution, lever_primary_b, lever_secondary_b,
                      roll, pitch):
    """Heading [rad] of the body x axis at each common epoch from two antennas (the paper's eq. 1).

    Eq. 1, ``heading = atan2(dE, dN)`` of the baseline secondary -> primary, holds when the antennas
    lie on the body x axis of a level vehicle; here the baseline ``l_p - l_s`` (body frame) is first
    levelled with ``roll`` and ``pitch`` so that any mounting works. Returns (time (K,), heading (K,)).
    """
    common, azimuth, _ = baseline_angles(primary, secondary)
    base_b = np.asarray(lever_primary_b, dtype=float) - np.asarray(lever_secondary_b, dtype=float)
    level = rotation.mat_from_rph(np.array([roll, pitch, 0.0])) @ base_b
    if np.hypot(level[0], level[1]) < 0.1:
        raise VanposInputError("the antenna baseline is shorter than 0.1 m horizontally", field="lever arms")
    return common, rotation.wrap_pi(azimuth - np.arctan2(level[1], level[0]))


def mean_heading(heading):
    """Circular mean [rad] and the sigma of that mean [rad] (scatter / sqrt(K)) of headings (K,)."""
    c, s = np.mean(np.cos(heading)), np.mean(np.sin(heading))
    mean = np.arctan2(s, c)
    scatter = rotation.wrap_pi(heading - mean)
    return float(mean), float(np.std(scatter) / np.sqrt(max(len(heading) - 1, 1)))


def course_of(v_n, cov_v):
    """(course [rad from north, clockwise], its sigma [rad], horizontal speed [m/s]) of NED velocities
    ``v_n`` (..., 3) with covariances ``cov_v`` (..., 3, 3): the sigma is the horizontal velocity's (the
    mean of the north and east variances) over the speed."""
    speed = np.hypot(v_n[..., 0], v_n[..., 1])
    sd = np.sqrt(0.5 * (cov_v[..., 0, 0] + cov_v[..., 1, 1])) / np.maximum(speed, 1e-9)
    return np.arctan2(v_n[..., 1], v_n[..., 0]), sd, speed


def gnss_velocity(gnss: GnssSolution, baseline_s=None, spans=False):
    """(N, 3) NED velocity of the solution: its own, or differences of the positions where it has none
    (position-only GNSS), with their (N, 3, 3) covariance (the positions' sigmas as if independent).
    The differences are central over the neighbouring epochs, or with ``baseline_s`` over the first and
    last epochs within ``baseline_s`` / 2 either side: at 10 Hz the neighbours' difference of 2 m fixes is
    14 m/s of noise, a second either side's 1.4 m/s. With ``spans``, also the (N,) times [GPS s] each
    difference runs from and to (a GNSS gap widens them); the epoch's own time twice for its own velocity."""
    t = gnss.time
    if gnss.v_n is not None:
        return (gnss.v_n, gnss.cov_v_ned, t, t) if spans else (gnss.v_n, gnss.cov_v_ned)
    if len(gnss) < 3:
        raise VanposInputError("fewer than three GNSS epochs: no velocity for a moving start", field="gnss")
    k = np.arange(len(t))
    var = np.diagonal(gnss.cov_ned, axis1=1, axis2=2)
    if baseline_s is None:  # the ends take their neighbour's central difference
        lo = np.clip(k - 1, 0, len(t) - 3)
        hi = lo + 2
        var_sum = 2.0 * var
    else:
        lo = np.minimum(np.searchsorted(t, t - 0.5 * baseline_s), k)
        hi = np.maximum(np.searchsorted(t, t + 0.5 * baseline_s, side="right") - 1, k)
        short = hi == lo  # a lone epoch: its neighbours
        lo[short], hi[short] = np.maximum(k[short] - 1, 0), np.minimum(k[short] + 1, len(t) - 1)
        var_sum = var[lo] + var[hi]
    span = (t[hi] - t[lo])[:, None]
    v = geodesy.lla_difference_ned(gnss.lla[hi], gnss.lla[lo]) / span
    cov = np.zeros((len(gnss), 3, 3))
    for i in range(3):
        cov[:, i, i] = var_sum[:, i] / span[:, 0] ** 2
    return (v, cov, t[lo], t[hi]) if spans else (v, cov)
