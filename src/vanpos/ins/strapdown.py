"""Strapdown mechanization in the local-level NED frame on WGS-84 — one of the two compiled loops.

The algorithm is the two-sample form in Savage, "Strapdown Analytics" (2000) and Shin, "Estimation
techniques for low-cost inertial navigation" (2005, ch. 2), the form KF-GINS uses too:

* attitude: rotation vector of the body with the two-sample coning correction
  ``phi = dtheta_k + dtheta_{k-1} x dtheta_k / 12``, and the n-frame rotation
  ``zeta = (omega_ie_n + omega_en_n) dt`` at the interval midpoint;
  ``q_nb(k) = q(-zeta) * q_nb(k-1) * q(phi)`` (Hamilton, scalar first);
* velocity: specific-force increment with the rotation ``dtheta x dv / 2 + dtheta x (dtheta x dv) / 6`` and sculling
  ``(dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12`` corrections, resolved with
  ``(I - [zeta x] / 2) C_nb(k-1)``; gravity and Coriolis at the extrapolated midpoint;
* position: latitude, longitude and height by the trapezoidal velocity through the paper's D matrix,
  radii at the midpoint.

The state is a flat array ``[lat, lon, h, vn, ve, vd, qw, qx, qy, qz]`` (radians, metres, m/s) so that
the filter's compiled loop can call :func:`step` too. No allocation happens per sample.
"""

import math

import numpy as np

from vanpos import earth, rotation
from vanpos.containers import ImuData, Trajectory
from vanpos.numba_cache import njit

STATE_SIZE = 10
LAT, LON, HEIGHT, VN, VE, VD, QW, QX, QY, QZ = range(10)

_A = earth.A
_E2 = earth.E2
_RATE = earth.RATE
_G_EQ = earth.GAMMA_EQUATOR
_K = earth.SOMIGLIANA_K
_F = earth.F
_M = earth.M_RATIO


@njit(cache=True, inline="always")
def radii(lat, h):
    """(M + h, N + h) at latitude ``lat`` [rad] and height ``h`` [m]."""
    s = math.sin(lat)
    w2 = 1.0 - _E2 * s * s
    rn = _A / math.sqrt(w2)
    return rn * (1.0 - _E2) / w2 + h, rn + h


@njit(cache=True, inline="always")
def gravity(lat, h):
    """Normal gravity [m/s^2]; the same formula as :func:`vanpos.earth.gravity`."""
    s2 = math.sin(lat) ** 2
    g0 = _G_EQ * (1.0 + _K * s2) / math.sqrt(1.0 - _E2 * s2)
    return g0 * (1.0 - 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) * h + 3.0 / (_A * _A) * h * h)


@njit(cache=True, inline="always")
def _quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True, inline="always")
def _quat_from_rotvec(x, y, z):
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-16:
        # Series to fourth order: exact in double precision for these angles.
        half = 0.5 - angle2 / 48.0
        return 1.0 - angle2 / 8.0, half * x, half * y, half * z
    angle = math.sqrt(angle2)
    half = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), half * x, half * y, half * z


@njit(cache=True, inline="always")
def _dcm_scalars(qw, qx, qy, qz):
    """C_nb from a unit quaternion (Hamilton, scalar first), row by row."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


@njit(cache=True, inline="always")
def dcm_from_quat(q, C):
    """Fill ``C`` (3, 3) with C_nb of the unit quaternion ``q`` (4,) (compiled code's own copy of
    :func:`vanpos.rotation.mat_from_quat`)."""
    C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2], C[2, 0], C[2, 1], C[2, 2] = _dcm_scalars(
        q[0], q[1], q[2], q[3])


@njit(cache=True)
def step(state, prev_state, dth, dvb, dth_prev, dvb_prev, dt):
    """Advance ``state`` (10,) by one IMU interval, in place; ``prev_state`` receives the old state.

    Parameters
    ----------
    state : (10,) state at t_{k-1}; overwritten with the state at t_k.
    prev_state : (10,) state at t_{k-2} (equal to ``state`` at the first step); overwritten with the
        state at t_{k-1}. Used to extrapolate the midpoint for gravity, Coriolis and n-frame rate.
    dth, dvb : (3,) increments over (t_{k-1}, t_k] [rad], [m/s].
    dth_prev, dvb_prev : (3,) increments of the previous interval (pass the current ones at the
        first step: the corrections then vanish).
    dt : interval [s].
    """
    lat, lon, h = state[0], state[1], state[2]
    vn, ve, vd = state[3], state[4], state[5]
    qw, qx, qy, qz = state[6], state[7], state[8], state[9]

    # Midpoint by linear extrapolation from the two latest states.
    lat_x = 1.5 * lat - 0.5 * prev_state[0]
    h_x = 1.5 * h - 0.5 * prev_state[2]
    vn_x = 1.5 * vn - 0.5 * prev_state[3]
    ve_x = 1.5 * ve - 0.5 * prev_state[4]
    vd_x = 1.5 * vd - 0.5 * prev_state[5]

    rm, rn = radii(lat_x, h_x)
    sl, cl = math.sin(lat_x), math.cos(lat_x)
    wie_n, wie_d = _RATE * cl, -_RATE * sl
    wen_n, wen_e, wen_d = ve_x / rn, -vn_x / rm, -ve_x * sl / (cl * rn)
    g = gravity(lat_x, h_x)

    # Body-frame specific-force increment with rotation and sculling corrections.
    tx, ty, tz = dth[0], dth[1], dth[2]
    ux, uy, uz = dvb[0], dvb[1], dvb[2]
    px, py, pz = dth_prev[0], dth_prev[1], dth_prev[2]
    wx, wy, wz = dvb_prev[0], dvb_prev[1], dvb_prev[2]
    # Rotation compensation to second order, dtheta x dv / 2 + dtheta x (dtheta x dv) / 6: the second
    # term is a relative error of (omega dt)^2 / 6 in dv, 4e-6 at 50 Hz in a 9 deg/s turn.
    cx, cy, cz = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux
    fx = ux + 0.5 * cx + (ty * cz - tz * cy) / 6.0 + ((py * uz - pz * uy) + (wy * tz - wz * ty)) / 12.0
    fy = uy + 0.5 * cy + (tz * cx - tx * cz) / 6.0 + ((pz * ux - px * uz) + (wz * tx - wx * tz)) / 12.0
    fz = uz + 0.5 * cz + (tx * cy - ty * cx) / 6.0 + ((px * uy - py * ux) + (wx * ty - wy * tx)) / 12.0

    c00, c01, c02, c10, c11, c12, c20, c21, c22 = _dcm_scalars(qw, qx, qy, qz)
    an = c00 * fx + c01 * fy + c02 * fz
    ae = c10 * fx + c11 * fy + c12 * fz
    ad = c20 * fx + c21 * fy + c22 * fz

    zn, ze, zd = (wie_n + wen_n) * dt, wen_e * dt, (wie_d + wen_d) * dt
    dvn = an - 0.5 * (ze * ad - zd * ae)
    dve = ae - 0.5 * (zd * an - zn * ad)
    dvd = ad - 0.5 * (zn * ae - ze * an)

    # Coriolis (2 omega_ie + omega_en) x v and gravity at the midpoint.
    on, oe, od = 2.0 * wie_n + wen_n, wen_e, 2.0 * wie_d + wen_d
    vn_new = vn + dvn - (oe * vd_x - od * ve_x) * dt
    ve_new = ve + dve - (od * vn_x - on * vd_x) * dt
    vd_new = vd + dvd - (on * ve_x - oe * vn_x) * dt + g * dt

    # Position by the trapezoidal velocity; radii at the new midpoint.
    vn_m, ve_m, vd_m = 0.5 * (vn + vn_new), 0.5 * (ve + ve_new), 0.5 * (vd + vd_new)
    h_new = h - vd_m * dt
    h_m = 0.5 * (h + h_new)
    rm, rn = radii(lat, h_m)
    lat_new = lat + vn_m / rm * dt
    lat_m = 0.5 * (lat + lat_new)
    rm, rn = radii(lat_m, h_m)
    lat_new = lat + vn_m / rm * dt
    lat_m = 0.5 * (lat + lat_new)
    sl, cl = math.sin(lat_m), math.cos(lat_m)
    lon_new = lon + ve_m / (rn * cl) * dt

    # Attitude: n-frame rotation over the interval at the true midpoint, body rotation with coning.
    zn = (_RATE * cl + ve_m / rn) * dt
    ze = -vn_m / rm * dt
    zd = (-_RATE * sl - ve_m * sl / (cl * rn)) * dt
    bw, bx, by, bz = _quat_from_rotvec(
        tx + (py * tz - pz * ty) / 12.0, ty + (pz * tx - px * tz) / 12.0, tz + (px * ty - py * tx) / 12.0
    )
    nw, nx, ny, nz = _quat_from_rotvec(-zn, -ze, -zd)
    aw, ax, ay, az = _quat_mul(qw, qx, qy, qz, bw, bx, by, bz)
    aw, ax, ay, az = _quat_mul(nw, nx, ny, nz, aw, ax, ay, az)
    norm = math.sqrt(aw * aw + ax * ax + ay * ay + az * az)

    for i in range(STATE_SIZE):
        prev_state[i] = state[i]
    state[0], state[1], state[2] = lat_new, lon_new, h_new
    state[3], state[4], state[5] = vn_new, ve_new, vd_new
    state[6], state[7], state[8], state[9] = aw / norm, ax / norm, ay / norm, az / norm


@njit(cache=True)
def _integrate(time, dtheta, dv, state0, out):
    state = state0.copy()
    prev = state0.copy()
    out[0, :] = state
    for k in range(1, time.shape[0]):
        j = k - 1 if k > 1 else k
        step(state, prev, dtheta[k], dv[k], dtheta[j], dv[j], time[k] - time[k - 1])
        out[k, :] = state


def initial_state(lla, v_n, rph):
    """Flat state (10,) from lla [rad, rad, m], v_n [m/s] and rph [rad]."""
    state = np.empty(STATE_SIZE)
    state[0:3] = lla
    state[3:6] = v_n
    state[6:10] = rotation.quat_from_rph(rph)
    return state


def integrate_states(time, dtheta_b, dv_b, state0):
    """Run the compiled loop: (N, 10) states at each time, row 0 = ``state0``.

    ``dtheta_b[k]``, ``dv_b[k]`` are the increments over ``(time[k-1], time[k]]``.
    """
    time = np.ascontiguousarray(time, dtype=float)
    out = np.empty((time.shape[0], STATE_SIZE))
    _integrate(
        time, np.ascontiguousarray(dtheta_b, dtype=float), np.ascontiguousarray(dv_b, dtype=float),
        np.ascontiguousarray(state0, dtype=float), out,
    )
    return out


def mechanize(imu: ImuData, lla0, v_n0, rph0, start=0, stop=None) -> Trajectory:
    """Pure-INS navigation from a known initial state.

    Parameters
    ----------
    imu : increments; the initial state is at ``imu.time[start]``.
    lla0 : (3,) initial latitude, longitude [rad], ellipsoidal height [m].
    v_n0 : (3,) initial velocity NED [m/s].
    rph0 : (3,) initial roll, pitch, heading [rad].
    start, stop : the rows of ``imu`` to use (``stop`` exclusive, default the end).

    Returns
    -------
    Trajectory at ``imu.time[start:stop]`` without sigmas; ``extra["q_nb"]`` holds (N, 4) quaternions.
    """
    stop = len(imu) if stop is None else stop
    if stop - start < 1:
        raise ValueError("mechanize needs at least one IMU sample")
    states = integrate_states(
        imu.time[start:stop], imu.dtheta_b[start:stop], imu.dv_b[start:stop],
        initial_state(lla0, v_n0, rph0),
    )
    q_nb = states[:, 6:10]
    traj = Trajectory(imu.time[start:stop], states[:, 0:3], states[:, 3:6], rotation.rph_from_quat(q_nb))
    traj.extra["q_nb"] = q_nb
    return traj
