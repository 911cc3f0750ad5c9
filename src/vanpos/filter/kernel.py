"""The forward filter's compiled loop: strapdown mechanization + error-state EKF with closed-loop feedback.

The second of the two compiled loops (the first is :mod:`vanpos.ins.strapdown`, which this one calls
per IMU sample). Between covariance propagations the loop only mechanizes the compensated increments
and accumulates the integrals the error model needs (``sum C_nb dt``, ``sum C_nb diag(dv_b)``,
``sum C_nb diag(dtheta_b)``, ``sum C_nb dv_b``); at a measurement, or after ``max_interval`` seconds,
it builds ``A = F dt`` from them, ``Phi = expm(A)`` to third order, and propagates the covariance once.
Each measurement is processed at its own time stamp: the navigation state is interpolated between the
two IMU samples around it, and the correction is fed back at the later sample. Every propagation is an
*epoch* the smoother uses: the loop records P before and after the update, Phi and the applied
correction there.

Error-state conventions are those of :mod:`vanpos.filter.layout` (error = filter minus truth, phi
angle in n). The Jacobians are the phi-angle model of Shin (2005) in the form KF-GINS uses, checked
against finite differences of the mechanization in the tests.

Nothing here reads the state schema from another module's globals (numba freezes those into its
cache): the block offsets arrive as the array ``off`` indexed by this module's own block identities
(:data:`KERNEL_BLOCKS`, built by :func:`block_offsets` from the registry), the misalignment pairs as
``pairs``, the measurement-kind table as arrays (:func:`vanpos.filter.measurements.kind_arrays`). The
measurement kinds' codes are those of :data:`vanpos.filter.measurements.KIND_TABLE`; the dispatcher
:func:`measurement_model` calls one h-function per kind and raises on an unknown code. The innovation
is predicted minus measured, ``z = h(x_hat) - y``, and ``H = dz / d(error)``.
"""

import math

import numpy as np

from vanpos import earth
from vanpos.filter.kalman import chi2_gate, innovation_into, joseph_update_into, pack_symmetric, packed_index, \
    predict_into, transition_into, unpack_symmetric
from vanpos.filter.layout import BLOCKS, MISALIGNMENT_PAIRS
from vanpos.ins.strapdown import _dcm_scalars, dcm_from_quat, gravity, radii, step
from vanpos.numba_cache import njit

KERNEL_BLOCKS = ("pos", "vel", "att", "bg", "ba", "sg", "sa", "gnss", "mg", "ma", "dt", "odo", "lever", "dtr", "mv")
"""The blocks the compiled code addresses, in the order of its identities below; their offsets come in
as the argument ``off`` (:func:`block_offsets`)."""
POS, VEL, ATT, BG, BA, SG, SA, GNSS, MG, MA, DT, ODO, LEVER, DTR, MV = range(len(KERNEL_BLOCKS))

# The measurement-kind codes the dispatcher branches on and the status codes it writes: compile-time
# constants of this file (a branch needs one), equal to vanpos.filter.measurements' KIND_TABLE codes
# and statuses, which a test holds.
_POSITION, _VELOCITY, _ZERO_VELOCITY, _HEADING, _BASELINE, _BODY_VELOCITY, _ODOMETER, _HEIGHT, _ZERO_RATE, \
    _ODOMETER_UNSIGNED = range(10)
_USED, _REJECTED, _NOT_REACHED, _FORCED, _RESET, _REALIGN = 1, 0, -1, 2, 3, 4
WORK_ROWS = 8
"""Rows of the (WORK_ROWS, 3) scratch array the h-functions share."""
MAX_INFLATION = 1e4
"""Largest covariance inflation of one forced measurement."""
REALIGN_SPEED = 5.0
"""[m/s] slowest measured speed at which a forced velocity (or a forced position's course) re-aligns the
heading to its course."""
REALIGN_HEADING_SD = math.radians(5.0)
"""Heading sigma added at a re-alignment besides the turn it made (side slip, mounting)."""
REALIGN_SIGMAS = 3.0
"""A forced position re-aligns the heading to its fixes' course only where the two disagree by more than
this many sigmas of the heading, the course and :data:`REALIGN_HEADING_SD` together: a filter that lost its
heading, not one whose position drifted in an outage (that is forced in as it is)."""
JUMP_CONSISTENCY = 0.2
"""A run of rejected measurements is a jump of the measured quantity (re-initialise) when every
innovation of the run is within this fraction of the first one's size from it; growing innovations are a
filter that lost its way (inflate instead)."""
_RATE = earth.RATE


def block_offsets():
    """(len(KERNEL_BLOCKS),) start of each block the kernel addresses in the physical error vector."""
    return np.array([BLOCKS[name] for name in KERNEL_BLOCKS], np.int64)


def misalignment_pairs():
    """(6, 2) (sensor i, axis j) of the misalignment elements (:data:`vanpos.filter.layout.MISALIGNMENT_PAIRS`)."""
    return np.array(MISALIGNMENT_PAIRS, dtype=np.int64)


@njit(cache=True, inline="always")
def _add_skew(M, r, c, x, y, z, scale):
    """M[r:r+3, c:c+3] += scale * [v x]."""
    M[r, c + 1] -= scale * z
    M[r, c + 2] += scale * y
    M[r + 1, c] += scale * z
    M[r + 1, c + 2] -= scale * x
    M[r + 2, c] -= scale * y
    M[r + 2, c + 1] += scale * x


@njit(cache=True, inline="always")
def _skew(v, i, j):
    """Element (i, j) of [v x]."""
    if i == j:
        return 0.0
    if i == 0:
        return -v[2] if j == 1 else v[1]
    if i == 1:
        return v[2] if j == 0 else -v[0]
    return -v[1] if j == 0 else v[0]


@njit(cache=True, inline="always")
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _rotate(C, v, out):
    for i in range(3):
        out[i] = C[i, 0] * v[0] + C[i, 1] * v[1] + C[i, 2] * v[2]


@njit(cache=True, inline="always")
def _rotate_t(C, v, out):
    for i in range(3):
        out[i] = C[0, i] * v[0] + C[1, i] * v[1] + C[2, i] * v[2]


@njit(cache=True, inline="always")
def _omega_in_n(lat, h, v_n, out):
    """``omega_in_n = omega_ie_n + omega_en_n`` (3,) [rad/s] at latitude ``lat``, height ``h``."""
    rm, rn = radii(lat, h)
    sl, cl = math.sin(lat), math.cos(lat)
    out[0] = _RATE * cl + v_n[1] / rn
    out[1] = -v_n[0] / rm
    out[2] = -_RATE * sl - v_n[1] * sl / (cl * rn)


@njit(cache=True)
def error_rate_matrix(lat, h, vn, ve, vd, sum_C, sum_Gdv, sum_Gdth, sum_dvn, scale, dt, tau, off, pairs, A):
    """``A = F dt`` (N_PHYSICAL, N_PHYSICAL) of the physical error state over an interval of length ``dt``.

    The navigation-dependent terms use the state at the interval end; the attitude-dependent ones the
    accumulated integrals times ``scale`` (``sum_C = sum C_nb dt``, ``sum_Gdv[r, i, j] = sum C_nb[r, i]
    dv_b[j]``, ``sum_Gdth`` the same with ``dtheta_b``, ``sum_dvn = sum C_nb dv_b``). ``tau``
    (N_PHYSICAL,): correlation times (inf = none); ``off``: block offsets (:func:`block_offsets`).
    """
    A[:, :] = 0.0
    p, v, a = off[POS], off[VEL], off[ATT]
    bg, ba, sg, sa, mg, ma = off[BG], off[BA], off[SG], off[SA], off[MG], off[MA]
    rm, rn = radii(lat, h)
    sl, cl = math.sin(lat), math.cos(lat)
    tl = sl / cl
    w = _RATE
    g = gravity(lat, h)
    rm_min, rn_min = radii(lat, 0.0)
    # position
    A[p, p] = -vd / rm * dt
    A[p, p + 2] = vn / rm * dt
    A[p + 1, p] = ve * tl / rn * dt
    A[p + 1, p + 1] = -(vd + vn * tl) / rn * dt
    A[p + 1, p + 2] = ve / rn * dt
    A[p, v] = dt
    A[p + 1, v + 1] = dt
    A[p + 2, v + 2] = dt
    # velocity
    A[v, p] = (-2.0 * ve * w * cl / rm - ve * ve / (rm * rn * cl * cl)) * dt
    A[v, p + 2] = (vn * vd / (rm * rm) - ve * ve * tl / (rn * rn)) * dt
    A[v + 1, p] = (2.0 * w * (vn * cl - vd * sl) / rm + vn * ve / (rm * rn * cl * cl)) * dt
    A[v + 1, p + 2] = (ve * vd + vn * ve * tl) / (rn * rn) * dt
    A[v + 2, p] = 2.0 * w * ve * sl / rm * dt
    A[v + 2, p + 2] = (-ve * ve / (rn * rn) - vn * vn / (rm * rm) + 2.0 * g / (math.sqrt(rm_min * rn_min) + h)) * dt
    A[v, v] = vd / rm * dt
    A[v, v + 1] = -2.0 * (w * sl + ve * tl / rn) * dt
    A[v, v + 2] = vn / rm * dt
    A[v + 1, v] = (2.0 * w * sl + ve * tl / rn) * dt
    A[v + 1, v + 1] = (vd + vn * tl) / rn * dt
    A[v + 1, v + 2] = (2.0 * w * cl + ve / rn) * dt
    A[v + 2, v] = -2.0 * vn / rm * dt
    A[v + 2, v + 1] = -2.0 * (w * cl + ve / rn) * dt
    _add_skew(A, v, a, sum_dvn[0] * scale, sum_dvn[1] * scale, sum_dvn[2] * scale, 1.0)
    for r in range(3):
        for j in range(3):
            A[v + r, ba + j] = sum_C[r, j] * scale
            A[v + r, sa + j] = sum_Gdv[r, j, j] * scale
            A[a + r, bg + j] = -sum_C[r, j] * scale
            A[a + r, sg + j] = -sum_Gdth[r, j, j] * scale
        for q in range(pairs.shape[0]):
            i, j = pairs[q, 0], pairs[q, 1]
            A[v + r, ma + q] = sum_Gdv[r, i, j] * scale
            A[a + r, mg + q] = -sum_Gdth[r, i, j] * scale
    # attitude
    A[a, p] = -w * sl / rm * dt
    A[a, p + 2] = ve / (rn * rn) * dt
    A[a + 1, p + 2] = -vn / (rm * rm) * dt
    A[a + 2, p] = (-w * cl / rm - ve / (rm * rn * cl * cl)) * dt
    A[a + 2, p + 2] = -ve * tl / (rn * rn) * dt
    A[a, v + 1] = dt / rn
    A[a + 1, v] = -dt / rm
    A[a + 2, v + 1] = -tl / rn * dt
    win_n, win_e, win_d = w * cl + ve / rn, -vn / rm, -w * sl - ve * tl / rn
    _add_skew(A, a, a, win_n, win_e, win_d, -dt)
    for i in range(off[BG], A.shape[0]):
        if math.isfinite(tau[i]):
            A[i, i] = -dt / tau[i]


@njit(cache=True)
def _h_position(lla, C_nb, lever_arm_m, value, estimates, off, v_n, work, z, H):
    """NED position of the point at ``lever_arm_m`` (the antenna), less the estimated correlated GNSS
    error; ``H`` includes the attitude through the lever arm, the residual lever arm and the IMU time
    offset (``-v_n``). ``work`` (WORK_ROWS, 3) workspace."""
    ln = work[0]
    _rotate(C_nb, lever_arm_m, ln)
    ln0, ln1, ln2 = ln[0], ln[1], ln[2]
    lat, h = lla[0], lla[2]
    rm, rn = radii(lat, h)
    p, a = off[POS], off[ATT]
    z[0] = (lat + ln0 / rm - value[0]) * rm
    z[1] = (lla[1] + ln1 / (rn * math.cos(lat)) - value[1]) * rn * math.cos(lat)
    z[2] = -(h - ln2 - value[2])
    gn = off[GNSS] - off[BG]
    for i in range(3):
        z[i] += estimates[gn + i]
        H[i, p + i] = 1.0
        H[i, off[GNSS] + i] = -1.0
        H[i, off[DT]] = -v_n[i]
        for j in range(3):  # the residual lever arm: -C_nb
            H[i, off[LEVER] + j] = -C_nb[i, j]
    _add_skew(H, 0, a, ln0, ln1, ln2, 1.0)


@njit(cache=True)
def _h_height(lla, C_nb, lever_arm_m, value, off, v_n, work, z, H):
    """Ellipsoidal height of the point at ``lever_arm_m``, as the innovation of a down position (the same sign
    as a position's down row): ``z = -(h - (C_nb l)_d - value)``."""
    ln = work[0]
    _rotate(C_nb, lever_arm_m, ln)
    p, a = off[POS], off[ATT]
    z[0] = -(lla[2] - ln[2] - value[0])
    H[0, p + 2] = 1.0
    H[0, a] = -ln[1]  # row d of [ln x]
    H[0, a + 1] = ln[0]
    H[0, off[DT]] = -v_n[2]


@njit(cache=True)
def _h_velocity(lla, v_n, a_n, C_nb, lever_arm_m, omega_ib_b, value, off, pairs, work, z, H):
    """NED velocity of the point at ``lever_arm_m``: ``v_n + C_nb (omega_ib_b x l) - omega_in_n x (C_nb l)``;
    ``a_n`` (3,) the acceleration, for the time-offset column. ``work`` (WORK_ROWS, 3) workspace."""
    wl, wl_n, ln, win, cross = work[0], work[1], work[2], work[3], work[4]
    _cross(omega_ib_b, lever_arm_m, wl)
    _rotate(C_nb, wl, wl_n)
    _rotate(C_nb, lever_arm_m, ln)
    _omega_in_n(lla[0], lla[2], v_n, win)
    _cross(win, ln, cross)
    v, a, bg, sg, mg, lv = off[VEL], off[ATT], off[BG], off[SG], off[MG], off[LEVER]
    for i in range(3):
        z[i] = v_n[i] + wl_n[i] - cross[i] - value[i]
        H[i, v + i] = 1.0
        H[i, off[DT]] = -a_n[i]
    _add_skew(H, 0, a, wl_n[0], wl_n[1], wl_n[2], 1.0)
    for i in range(3):
        for j in range(3):
            # - [win x][ln x] phi
            wlx = 0.0
            for k in range(3):
                wlx += _skew(win, i, k) * _skew(ln, k, j)
            H[i, a + j] -= wlx
            # d(C (omega x l)) / d(delta omega) = -C [l x]
            cl = 0.0
            for k in range(3):
                cl += C_nb[i, k] * _skew(lever_arm_m, k, j)
            H[i, bg + j] = -cl
            H[i, sg + j] = -cl * omega_ib_b[j]
            # the residual lever arm: -(C_nb [omega x] - [win x] C_nb)
            d = 0.0
            for k in range(3):
                d += C_nb[i, k] * _skew(omega_ib_b, k, j) - _skew(win, i, k) * C_nb[k, j]
            H[i, lv + j] = -d
        for q in range(pairs.shape[0]):
            cl = 0.0
            for k in range(3):
                cl += C_nb[i, k] * _skew(lever_arm_m, k, pairs[q, 0])
            H[i, mg + q] = -cl * omega_ib_b[pairs[q, 1]]


@njit(cache=True)
def _h_zero_velocity(v_n, off, z, H):
    """Velocity of the IMU point, measured zero."""
    for i in range(3):
        z[i] = v_n[i]
        H[i, off[VEL] + i] = 1.0


@njit(cache=True)
def _h_zero_rate(lla, C_nb, value, estimates, off, pairs, work, z, H):
    """A parked vehicle does not turn: the mean measured rate ``value`` (3,) over the interval, corrected
    by the estimated gyro errors, is the Earth rate in b, ``u - C_bn omega_ie_n = 0``. Estimates' columns
    as in :func:`_h_body_velocity` (``d u / d bg = -I``, the column minus it); the scale factor's and the
    misalignment's columns take the true rate of a parked vehicle, the Earth rate (as the parked error
    model does: the measured rate there is noise and the bias, which would read as excitation); the
    filter's ``C_bn (I + [phi x])`` gives ``H_att = C_bn [omega_ie_n x]``."""
    u, w_n, w_b = work[0], work[1], work[2]
    _compensate(value, estimates, 0, off[SG] - off[BG], off[MG] - off[BG], 1.0, u)
    w_n[0], w_n[1], w_n[2] = _RATE * math.cos(lla[0]), 0.0, -_RATE * math.sin(lla[0])
    _rotate_t(C_nb, w_n, w_b)
    a, bg, sg, mg = off[ATT], off[BG], off[SG], off[MG]
    for i in range(3):
        z[i] = u[i] - w_b[i]
        H[i, bg + i] = 1.0
        H[i, sg + i] = w_b[i]
        for j in range(3):
            cw = 0.0
            for k in range(3):
                cw += C_nb[k, i] * _skew(w_n, k, j)
            H[i, a + j] = cw
    for p in range(pairs.shape[0]):
        H[pairs[p, 0], mg + p] = w_b[pairs[p, 1]]


@njit(cache=True)
def _h_heading(C_nb, value, off, z, H):
    """Heading of the body x axis ``atan2(C10, C00)``; its error is ``-(E^-1 phi)[2]`` with ``E`` the
    z-y-x Euler-rate matrix."""
    heading = math.atan2(C_nb[1, 0], C_nb[0, 0])
    pitch = -math.asin(max(-1.0, min(1.0, C_nb[2, 0])))
    d = heading - value[0]
    z[0] = math.atan2(math.sin(d), math.cos(d))
    tp = math.tan(pitch)
    a = off[ATT]
    H[0, a] = -tp * math.cos(heading)
    H[0, a + 1] = -tp * math.sin(heading)
    H[0, a + 2] = -1.0


@njit(cache=True)
def _h_baseline(C_nb, baseline_b, value, off, z, H):
    """Azimuth ``atan2(u_e, u_n)`` and elevation ``atan2(-u_d, |u_ne|)`` of ``u = C_nb l``; the filter's
    ``u`` is ``u + u x phi``, so each row is ``(d angle / du) [u x] phi``."""
    l0 = C_nb[0, 0] * baseline_b[0] + C_nb[0, 1] * baseline_b[1] + C_nb[0, 2] * baseline_b[2]
    l1 = C_nb[1, 0] * baseline_b[0] + C_nb[1, 1] * baseline_b[1] + C_nb[1, 2] * baseline_b[2]
    l2 = C_nb[2, 0] * baseline_b[0] + C_nb[2, 1] * baseline_b[1] + C_nb[2, 2] * baseline_b[2]
    horiz2 = l0 * l0 + l1 * l1
    horiz = math.sqrt(horiz2)
    norm2 = horiz2 + l2 * l2
    d = math.atan2(l1, l0) - value[0]
    z[0] = math.atan2(math.sin(d), math.cos(d))
    z[1] = math.atan2(-l2, horiz) - value[1]
    a = off[ATT]
    for row in range(2):
        if row == 0:
            g0, g1, g2 = -l1 / horiz2, l0 / horiz2, 0.0
        else:
            g0, g1, g2 = l2 * l0 / (horiz * norm2), l2 * l1 / (horiz * norm2), -horiz / norm2
        H[row, a] = g1 * l2 - g2 * l1
        H[row, a + 1] = g2 * l0 - g0 * l2
        H[row, a + 2] = g0 * l1 - g1 * l0


@njit(cache=True)
def _h_body_velocity(v_n, C_nb, lever_arm_m, omega_ib_b, value, estimates, off, pairs, work, z, H):
    """``v_v = C_vb (C_bn v_n + omega x l)`` of the point at ``lever_arm_m``, in the vehicle frame: the body
    frame turned by the estimated vehicle misalignment (``mv``: pitch, yaw, the rotation vector
    ``d = (0, pitch, yaw)`` with ``C_vb = exp(-[d x])``; the identity where the block is not carried).
    Filter: ``C_bn (I + [phi x]) (v_n + dv)`` gives ``H_att = -C_bn [v_n x]`` in b, turned into v by
    ``C_vb``; the filter's rate is omega + bg (+ scale, misalignment): ``d(omega x l) = -[l x] d(omega)``;
    ``d(C_vb p) = [(C_vb p) x] dd``. An estimate's column is minus the derivative by it (estimates are
    corrected by adding the state)."""
    wl, vb, q, row = work[0], work[1], work[2], work[3]
    _cross(omega_ib_b, lever_arm_m, wl)
    _rotate_t(C_nb, v_n, vb)
    v, a, bg, sg, mg, mv = off[VEL], off[ATT], off[BG], off[SG], off[MG], off[MV]
    for i in range(3):
        for j in range(3):
            H[i, v + j] = C_nb[j, i]
            cv = 0.0
            for k in range(3):
                cv += C_nb[k, i] * _skew(v_n, k, j)
            H[i, a + j] = -cv
            lb = _skew(lever_arm_m, i, j)
            H[i, bg + j] = -lb
            H[i, sg + j] = -lb * omega_ib_b[j]
        for p in range(pairs.shape[0]):
            H[i, mg + p] = -_skew(lever_arm_m, i, pairs[p, 0]) * omega_ib_b[pairs[p, 1]]
    # C_vb = exp(-[d x]), Rodrigues
    d0, d1, d2 = 0.0, -estimates[mv - bg], -estimates[mv + 1 - bg]
    angle = math.sqrt(d1 * d1 + d2 * d2)
    C = work[4:7]
    if angle > 0.0:
        sa, ca = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    else:
        sa, ca = 1.0, 0.5
    C[0, 0], C[0, 1], C[0, 2] = 1.0 - ca * (d1 * d1 + d2 * d2), -sa * d2 + ca * d0 * d1, sa * d1 + ca * d0 * d2
    C[1, 0], C[1, 1], C[1, 2] = sa * d2 + ca * d0 * d1, 1.0 - ca * (d0 * d0 + d2 * d2), -sa * d0 + ca * d1 * d2
    C[2, 0], C[2, 1], C[2, 2] = -sa * d1 + ca * d0 * d2, sa * d0 + ca * d1 * d2, 1.0 - ca * (d0 * d0 + d1 * d1)
    for i in range(3):
        q[i] = C[i, 0] * (vb[0] + wl[0]) + C[i, 1] * (vb[1] + wl[1]) + C[i, 2] * (vb[2] + wl[2])
        z[i] = q[i] - value[i]
    for c in range(H.shape[1]):  # the body-frame rows turned into the vehicle frame
        if H[0, c] == 0.0 and H[1, c] == 0.0 and H[2, c] == 0.0:
            continue
        for i in range(3):
            row[i] = C[i, 0] * H[0, c] + C[i, 1] * H[1, c] + C[i, 2] * H[2, c]
        for i in range(3):
            H[i, c] = row[i]
    # d z / d(pitch, yaw) = [q x] columns y and z; the state's column is minus that
    H[0, mv], H[0, mv + 1] = q[2], -q[1]
    H[1, mv], H[1, mv + 1] = 0.0, q[0]
    H[2, mv], H[2, mv + 1] = -q[0], 0.0


@njit(cache=True)
def measurement_model(kind, lla, v_n, a_n, C_nb, lever_arm_m, omega_ib_b, value, estimates, t_rel, off, pairs,
                      work, z, H):
    """Predicted-minus-measured ``z`` (r,) and its Jacobian ``H`` (r, N_PHYSICAL) w.r.t. the physical error.

    ``kind``: a code of :data:`vanpos.filter.measurements.KIND_TABLE` (r its rows); ``lla``, ``v_n``,
    ``C_nb``: the filter's navigation state at the measurement time, ``a_n`` its acceleration;
    ``lever_arm_m``: IMU to the measured point in b [m] (the baseline for a baseline); ``omega_ib_b``: body
    rate [rad/s]; ``value`` (r,): the measurement; ``estimates`` (N_ESTIMATES,): the filter's estimates
    (GNSS error, odometer scale, lever-arm residual); ``t_rel``: the measurement's time since the run's
    start [s] (for the time-offset drift column); ``work`` (WORK_ROWS, 3) workspace. Raises on an unknown kind.
    """
    for i in range(z.shape[0]):
        z[i] = 0.0
        for c in range(H.shape[1]):
            H[i, c] = 0.0
    if kind == _POSITION or kind == _VELOCITY:
        # the antenna's lever arm with its estimated residual
        lv = work[5]
        e = off[LEVER] - off[BG]
        for i in range(3):
            lv[i] = lever_arm_m[i] + estimates[e + i]
        if kind == _POSITION:
            _h_position(lla, C_nb, lv, value, estimates, off, v_n, work, z, H)
        else:
            _h_velocity(lla, v_n, a_n, C_nb, lv, omega_ib_b, value, off, pairs, work, z, H)
    elif kind == _HEIGHT:
        _h_height(lla, C_nb, lever_arm_m, value, off, v_n, work, z, H)
    elif kind == _ZERO_VELOCITY:
        _h_zero_velocity(v_n, off, z, H)
    elif kind == _ZERO_RATE:
        _h_zero_rate(lla, C_nb, value, estimates, off, pairs, work, z, H)
    elif kind == _HEADING:
        _h_heading(C_nb, value, off, z, H)
    elif kind == _BASELINE:
        _h_baseline(C_nb, lever_arm_m, value, off, z, H)
    elif kind == _BODY_VELOCITY or kind == _ODOMETER or kind == _ODOMETER_UNSIGNED:
        _h_body_velocity(v_n, C_nb, lever_arm_m, omega_ib_b, value, estimates, off, pairs, work, z, H)
        if kind != _BODY_VELOCITY:
            # The wheel's speed, the norm of its velocity (signed by the forward component, or without a
            # sign): the attitude and the vehicle misalignment do not enter it, so a slope's second-order
            # effect on the forward component is not taken as first-order information about them. Measured
            # (1 + k) v, corrected by the estimate: v (1 + k) / (1 + k_hat) = v (1 + dk).
            q = work[2]
            speed = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
            sign = 1.0 if q[0] >= 0.0 or kind == _ODOMETER_UNSIGNED else -1.0
            if speed > 0.0:
                for c in range(H.shape[1]):
                    H[0, c] = sign * (q[0] * H[0, c] + q[1] * H[1, c] + q[2] * H[2, c]) / speed
            corrected = value[0] / (1.0 + estimates[off[ODO] - off[BG]])
            z[0] = sign * speed - corrected
            H[0, off[ODO]] = -corrected
    else:
        raise ValueError("unknown measurement kind")
    # the time offset's drift: offset(t) = dt + dtr (t - t_ref)
    for i in range(z.shape[0]):
        H[i, off[DTR]] = H[i, off[DT]] * t_rel


@njit(cache=True)
def correct_navigation(state, dx, off):
    """Feed the physical error estimate ``dx`` (N_PHYSICAL,) back into the navigation state (10,).

    The truth is the filter's value minus the error: position and velocity are shifted, the attitude
    rotated by ``phi`` in n (``C_nb <- exp([phi x]) C_nb``).
    """
    p, v, a = off[POS], off[VEL], off[ATT]
    rm, rn = radii(state[0], state[2])
    state[0] -= dx[p] / rm
    state[1] -= dx[p + 1] / (rn * math.cos(state[0]))
    state[2] += dx[p + 2]
    for i in range(3):
        state[3 + i] -= dx[v + i]
    px, py, pz = dx[a], dx[a + 1], dx[a + 2]
    angle = math.sqrt(px * px + py * py + pz * pz)
    if angle > 0.0:
        s = math.sin(0.5 * angle) / angle
        aw, ax, ay, az = math.cos(0.5 * angle), s * px, s * py, s * pz
        qw, qx, qy, qz = state[6], state[7], state[8], state[9]
        nw = aw * qw - ax * qx - ay * qy - az * qz
        nx = aw * qx + ax * qw + ay * qz - az * qy
        ny = aw * qy - ax * qz + ay * qw + az * qx
        nz = aw * qz + ax * qy - ay * qx + az * qw
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        state[6], state[7], state[8], state[9] = nw / norm, nx / norm, ny / norm, nz / norm


@njit(cache=True)
def apply_correction(state, estimates, dx, off):
    """:func:`correct_navigation`, and the residual sensor (and other) errors of ``dx`` added to the
    ``estimates`` that compensate the raw increments (and the GNSS positions), in place."""
    correct_navigation(state, dx, off)
    first = off[BG]
    for i in range(estimates.shape[0]):
        estimates[i] += dx[first + i]


@njit(cache=True, inline="always")
def _compensate(raw, est, b, s, m, dt, out):
    """Invert the sensor model: ``out = (I + S + M)^-1 (raw - b dt)`` (Cramer's rule, 3 x 3), with the
    bias, scale factor and misalignment at ``est[b:b+3]``, ``est[s:s+3]``, ``est[m:m+6]``."""
    u0, u1, u2 = raw[0] - est[b] * dt, raw[1] - est[b + 1] * dt, raw[2] - est[b + 2] * dt
    a00, a01, a02 = 1.0 + est[s], est[m], est[m + 1]
    a10, a11, a12 = est[m + 2], 1.0 + est[s + 1], est[m + 3]
    a20, a21, a22 = est[m + 4], est[m + 5], 1.0 + est[s + 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    out[0] = (u0 * c00 + a01 * (a12 * u2 - u1 * a22) + a02 * (u1 * a21 - a11 * u2)) / det
    out[1] = (a00 * (u1 * a22 - a12 * u2) + u0 * c01 + a02 * (a10 * u2 - u1 * a20)) / det
    out[2] = (a00 * (a11 * u2 - u1 * a21) + a01 * (u1 * a20 - a10 * u2) + u0 * c02) / det


@njit(cache=True, inline="always")
def _offset(estimates, t, t_ref, off):
    """The estimated IMU time offset at time ``t``: dt + dtr (t - t_ref)."""
    return estimates[off[DT] - off[BG]] + estimates[off[DTR] - off[BG]] * (t - t_ref)


@njit(cache=True, inline="always")
def _course_turn(state, C, course_n, course_e):
    """[rad] the heading turn that puts the nose along the course (``course_n``, ``course_e`` [m/s]), or
    against it where the filter's own velocity points backwards in b: integrated from the body's
    accelerations, its sense of travel holds whatever the heading error (a vehicle reversing). ``C``
    scratch (3, 3)."""
    dcm_from_quat(state[6:10], C)
    course = math.atan2(course_e, course_n)
    if C[0, 0] * state[3] + C[1, 0] * state[4] + C[2, 0] * state[5] < 0.0:
        course += math.pi
    turn = course - math.atan2(C[1, 0], C[0, 0])
    return math.atan2(math.sin(turn), math.cos(turn))


@njit(cache=True)
def _turn_pair(M, a, b, c, s, columns):
    """Rows ``a``, ``b`` of ``M`` (and its columns, with ``columns``) as the north and east of a vector
    turned about down by the angle of cosine ``c`` and sine ``s``: [a; b] <- [[c, -s], [s, c]] [a; b]."""
    for k in range(M.shape[1]):
        x, y = M[a, k], M[b, k]
        M[a, k] = c * x - s * y
        M[b, k] = s * x + c * y
    if columns:
        for k in range(M.shape[0]):
            x, y = M[k, a], M[k, b]
            M[k, a] = c * x - s * y
            M[k, b] = s * x + c * y


@njit(cache=True)
def _turn_frame(P, Phi, P_minus_packed, work, rows, turn):
    """A re-alignment that turns the heading by ``turn`` [rad] changes what the navigation frame's
    attitude and velocity errors mean: an error of the body (a tilt from levelling, a velocity built
    from the body's specific force) is the same vector turned with the body. Their (north, east) rows of
    ``P`` and of the packed P_minus (through ``work`` (n, n)) turned, and those of ``Phi`` (the
    transition the smoother reads: the turn belongs to this epoch's step). ``rows`` (4,): the attitude's
    and the velocity's north and east rows, -1 where a layout lacks one."""
    c, s = math.cos(turn), math.sin(turn)
    unpack_symmetric(P_minus_packed, work)
    for p in range(2):
        a, b = rows[2 * p], rows[2 * p + 1]
        if a < 0 or b < 0:
            continue
        _turn_pair(P, a, b, c, s, True)
        _turn_pair(work, a, b, c, s, True)
        _turn_pair(Phi, a, b, c, s, False)
    pack_symmetric(work, P_minus_packed)


@njit(cache=True, inline="always")
def _store(state, out_lla, out_v, out_q, k):
    for i in range(3):
        out_lla[k, i] = state[i]
        out_v[k, i] = state[3 + i]
    for i in range(4):
        out_q[k, i] = state[6 + i]


@njit(cache=True, nogil=True)
def run_forward(imu, start, model, kinds, meas, nav_out, epoch_out, meas_out, carry, k_range):
    """The forward pass over the IMU samples ``k_range`` = (k0, k1), resumable: fills the output arrays and
    returns (epochs written, the next sample to process).

    ``carry``: the state carried from one call to the next (:func:`vanpos.filter.forward.new_carry`), changed
    in place; the first call (k0 = 0) initialises the statuses and records epoch 0. A call stops early,
    before a sample, when ``epoch_out`` is full: the caller stores what it got and calls again from the
    sample returned. Sample k is written at row k - k0 of ``nav_out``; epochs from row 0 of ``epoch_out``.

    ``imu`` = (time (N,), raw dtheta (N, 3), raw dv (N, 3), parked (N,) true where the vehicle is known to
    stand still, bridge_psd (N, 2): extra velocity [m^2/s^3] and attitude [rad^2/s] noise density over each
    sample's interval, non-zero on the samples that bridge a gap in the IMU data, or one row of zeros where none does); ``start`` = (state0 (10,), estimates0 (N_ESTIMATES,), P0 (n, n) of the ``active``
    states); ``model`` = (active (n,) physical indices, q_psd (N_PHYSICAL,), tau (N_PHYSICAL,), off
    (:func:`block_offsets`), pairs (:func:`misalignment_pairs`), vertical_reset, max_interval [s],
    max_rejections); ``kinds`` = (reset_state, reset_row, reset_sign) per kind code
    (:func:`vanpos.filter.measurements.kind_arrays`); ``meas`` = (time (M,) sorted, kind (M,), source (M,),
    lever_arm_m (M, 3), row_start (M + 1,), value (R,), use (R,), cov_start (M + 1,), cov (flattened
    blocks), gate (M,) chi-square thresholds, course (M, 3) a horizontal velocity and its variance per axis
    to re-align to, NaN where none); after ``max_rejections`` consecutive rejections of one source the next
    is FORCED (or RESET, for a kind that re-initialises a block after a jump; or REALIGN, for a kind that
    re-aligns the heading while moving after its innovations grew, or a measurement with a course that
    disagrees with the heading beyond :data:`REALIGN_SIGMAS`: it is then taken against the re-aligned state).

    Outputs: ``nav_out`` = (lla, v_n (N, 3), q_nb (N, 4)); ``epoch_out`` = per epoch (E,) the sample index,
    P before / after the update (packed upper triangles, :func:`vanpos.filter.kalman.pack_symmetric`), Phi from the previous epoch (its navigation rows (E, n_nav, n) and
    its diagonal (E, n): the other rows are diagonal), the physical correction (E, N_PHYSICAL), the
    estimates after the update, and what the run keeps of the two covariances (:func:`_epoch_parts`: their
    diagonals (E, n), position and velocity variances (E, 6), attitude blocks (E, 3, 3), after and before);
    ``meas_out`` = (innovation (R,), NIS (M,), status (M,): USED, REJECTED,
    FORCED, NOT_REACHED).
    """
    time, dtheta, dv, parked, bridge_psd = imu
    state0, sensor0, P0 = start
    active, q_psd, tau, off, pairs, vertical_reset, max_interval, max_rejections = model
    reset_state, reset_row, reset_sign, reinit_block, realigns = kinds
    m_time, m_kind, m_source, m_lever, m_row_start, m_value, m_use, m_cov_start, m_cov, m_gate, m_course = meas
    out_lla, out_v, out_q = nav_out
    ep_k, ep_Pm, ep_Pp, ep_Phi, ep_Phi_diag, ep_dx, ep_sensor, ep_diag_p, ep_diag_m, ep_var_p, ep_var_m, ep_att_p, \
        ep_att_m = epoch_out
    m_innov, m_nis, m_status = meas_out
    n_physical = q_psd.shape[0]
    first = off[BG]
    vel, att = off[VEL], off[ATT]
    gb, ab = off[BG] - first, off[BA] - first
    gs, as_ = off[SG] - first, off[SA] - first
    gm, am = off[MG] - first, off[MA] - first
    n_samples = time.shape[0]
    n = active.shape[0]
    n_nav = 0  # navigation states come first; the rest have only a diagonal in the error model
    for i in range(n):
        if active[i] < first:
            n_nav += 1
    n_meas = m_time.shape[0]
    n_sources = 1
    max_rows = 1
    for j in range(n_meas):
        n_sources = max(n_sources, m_source[j] + 1)
        max_rows = max(max_rows, m_row_start[j + 1] - m_row_start[j])
    state, prev, sensor, P, sum_C, sum_Gdv, sum_Gdth, sum_dvn, dth_p, dv_p, rejections, run_first, run_spread, \
        run_t0, fr_C, fr_Gdv, fr_Gdth, fr_dvn, scal_f, scal_i = carry
    k0, k1 = k_range
    C = np.empty((3, 3))
    A = np.zeros((n_physical, n_physical))
    Ar = np.zeros((n, n))
    Phi = np.zeros((n, n))
    Qc = np.zeros((n, n))
    W1, W2 = np.empty((n, n)), np.empty((n, n))
    W_pred, W_predT = np.empty((4, n, n)), np.empty((n_nav, n))  # the prediction's workspace
    dth_c = np.empty(3)
    dv_c = np.empty(3)
    # measurement workspace, sized once for the largest measurement
    z = np.empty(max_rows)
    H = np.zeros((max_rows, n_physical))
    Hr = np.zeros((max_rows, n))
    Rr = np.zeros((max_rows, max_rows))
    zr = np.zeros(max_rows)
    PHt = np.zeros((n, max_rows))
    S = np.zeros((max_rows, max_rows))
    L = np.zeros((max_rows, max_rows))
    KT = np.zeros((max_rows, n))
    KST = np.zeros((max_rows, n))
    PHtT = np.zeros((max_rows, n))
    y1 = np.zeros(max_rows)
    dx = np.zeros(n)
    work = np.zeros((WORK_ROWS, 3))
    dxp = np.zeros(n_physical)
    dx_total = np.zeros(n_physical)
    lla = np.empty(3)
    v_n = np.empty(3)
    a_n = np.empty(3)
    q = np.empty(4)
    omega = np.empty(3)
    interp = np.empty(10)
    eye = np.eye(n)
    capacity = ep_k.shape[0]
    e = 0
    t_ref = time[0]
    realigned = -1  # the measurement re-aligned to its course, taken again against the re-aligned state
    h_row = -1  # the heading's row in P
    turn_rows = np.full(4, -1, np.int64)  # the attitude's and the velocity's north and east rows in P
    att_rows = np.zeros(3, np.int64)  # the attitude's three rows in P
    for r in range(n):
        if att <= active[r] < att + 3:
            att_rows[active[r] - att] = r
        if active[r] == att + 2:
            h_row = r
        for i in range(2):
            if active[r] == att + i:
                turn_rows[i] = r
            elif active[r] == vel + i:
                turn_rows[2 + i] = r
    if k0 == 0:
        for j in range(n_meas):
            m_status[j] = _NOT_REACHED
            m_nis[j] = np.nan
        _store(state, out_lla, out_v, out_q, 0)
        ep_k[0] = 0
        pack_symmetric(P, ep_Pm[0])
        pack_symmetric(P, ep_Pp[0])
        _epoch_parts(ep_Pp, ep_Pm, 0, active, att_rows, ep_diag_p, ep_diag_m, ep_var_p, ep_var_m, ep_att_p, ep_att_m)
        ep_Phi[0] = eye[:n_nav]
        ep_Phi_diag[0, :] = 1.0
        ep_dx[0, :] = 0.0
        ep_sensor[0, :] = sensor
        e = 1
        j = 0
        while j < n_meas and m_time[j] + _offset(sensor, m_time[j], t_ref, off) <= time[0]:
            j += 1
        scal_i[0] = j
    j = scal_i[0]
    # First-estimate Jacobian while parked: the error model keeps the linearisation of the first
    # epoch of each parked stretch. Relinearising at the corrected states there would rotate the
    # unobservable tilt / accelerometer-bias direction and invent information the data do not hold.
    frozen = scal_i[1] != 0
    acc_dt, acc_bridge_v, acc_bridge_a, fr_lat, fr_h = scal_f[0], scal_f[1], scal_f[2], scal_f[3], scal_f[4]
    f_b = np.zeros(3)
    w_b = np.zeros(3)
    # rejections (per measurement source): consecutive; run_first: the first rejected innovation of the
    # current run; run_spread: how far the run's others were from it; run_t0: when it began
    k = max(k0, 1)
    while k < k1 and e < capacity:  # room for this sample's epoch, if it has one
        dt = time[k] - time[k - 1]
        _compensate(dtheta[k], sensor, gb, gs, gm, dt, dth_c)
        _compensate(dv[k], sensor, ab, as_, am, dt, dv_c)
        if k == 1:
            dth_p[:] = dth_c
            dv_p[:] = dv_c
        dcm_from_quat(state[6:10], C)
        for r in range(3):
            for c in range(3):
                sum_C[r, c] += C[r, c] * dt
                sum_dvn[r] += C[r, c] * dv_c[c]
                for axis in range(3):
                    sum_Gdv[r, c, axis] += C[r, c] * dv_c[axis]
                    sum_Gdth[r, c, axis] += C[r, c] * dth_c[axis]
        acc_dt += dt
        if bridge_psd.shape[0] > 1:  # a single row: no gap to bridge
            acc_bridge_v += bridge_psd[k, 0] * dt
            acc_bridge_a += bridge_psd[k, 1] * dt
        step(state, prev, dth_c, dv_c, dth_p, dv_p, dt)
        dth_p[:] = dth_c
        dv_p[:] = dv_c
        # a measurement at GNSS time t meets the IMU stamp t + tau (the stamps run late by tau)
        due = j < n_meas and m_time[j] + _offset(sensor, m_time[j], t_ref, off) <= time[k]
        if due or acc_dt >= max_interval - 1e-9 or k == n_samples - 1:
            if not parked[k]:
                frozen = False
            elif not (frozen and parked[k - 1]):
                # First epoch of a parked stretch: freeze the linearisation, with the true rate and
                # specific force of a parked vehicle (Earth rate, gravity). The measured ones would put
                # their noise into the model, and noise there reads as excitation that separates what
                # cannot be separated.
                frozen = True
                fr_lat, fr_h = state[0], state[2]
                dcm_from_quat(state[6:10], C)
                g = gravity(fr_lat, fr_h)
                w_n0, w_n2 = _RATE * math.cos(fr_lat), -_RATE * math.sin(fr_lat)
                for c in range(3):
                    f_b[c] = -C[2, c] * g
                    w_b[c] = C[0, c] * w_n0 + C[2, c] * w_n2
                fr_C[:, :] = C
                fr_dvn[0], fr_dvn[1], fr_dvn[2] = 0.0, 0.0, -g
                for r in range(3):
                    for c in range(3):
                        for axis in range(3):
                            fr_Gdv[r, c, axis] = C[r, c] * f_b[axis]
                            fr_Gdth[r, c, axis] = C[r, c] * w_b[axis]
            if frozen:
                error_rate_matrix(fr_lat, fr_h, 0.0, 0.0, 0.0, fr_C, fr_Gdv, fr_Gdth, fr_dvn, acc_dt, acc_dt, tau,
                                  off, pairs, A)
            else:
                error_rate_matrix(state[0], state[2], state[3], state[4], state[5], sum_C, sum_Gdv, sum_Gdth,
                                  sum_dvn, 1.0, acc_dt, tau, off, pairs, A)
            for r in range(n):
                for c in range(n):
                    Ar[r, c] = A[active[r], active[c]]
            transition_into(Ar, n_nav, Phi, W1, W2)
            # Continuous noise in n: velocity and attitude noise rotated by the mean C_nb. Its shape is what
            # predict_into's noise congruence relies on: the rows from n_nav on only their diagonal.
            Qc[:, :] = 0.0
            for r in range(n):
                pr = active[r]
                if pr >= first:
                    Qc[r, r] = q_psd[pr] * acc_dt
            for blk in (vel, att):
                for r in range(n):
                    pr = active[r] - blk
                    if pr < 0 or pr > 2:
                        continue
                    for c in range(n):
                        pc = active[c] - blk
                        if pc < 0 or pc > 2:
                            continue
                        total = 0.0
                        for a in range(3):
                            total += sum_C[pr, a] * sum_C[pc, a] * q_psd[blk + a]
                        Qc[r, c] = total / acc_dt
            if acc_bridge_v > 0.0 or acc_bridge_a > 0.0:  # the motion over a gap in the IMU data is unknown
                for r in range(n):
                    if vel <= active[r] < vel + 3:
                        Qc[r, r] += acc_bridge_v
                    elif att <= active[r] < att + 3:
                        Qc[r, r] += acc_bridge_a
            predict_into(P, Phi, Qc, n_nav, W_pred, W_predT)
            for i in range(first, n_physical):
                if math.isfinite(tau[i]):  # a Gauss-Markov estimate decays with its process
                    sensor[i - first] *= math.exp(-acc_dt / tau[i])
            pack_symmetric(P, ep_Pm[e])
            dx_total[:] = 0.0
            while j < n_meas and m_time[j] + _offset(sensor, m_time[j], t_ref, off) <= time[k]:
                alpha = (m_time[j] + _offset(sensor, m_time[j], t_ref, off) - time[k - 1]) / dt
                alpha = min(max(alpha, 0.0), 1.0)
                for i in range(10):
                    interp[i] = prev[i] + alpha * (state[i] - prev[i])
                norm = math.sqrt(interp[6] ** 2 + interp[7] ** 2 + interp[8] ** 2 + interp[9] ** 2)
                for i in range(3):
                    lla[i] = interp[i]
                    v_n[i] = interp[3 + i]
                    a_n[i] = (state[3 + i] - prev[3 + i]) / dt
                    omega[i] = dth_c[i] / dt
                for i in range(4):
                    q[i] = interp[6 + i] / norm
                dcm_from_quat(q, C)
                kind = m_kind[j]
                r0 = m_row_start[j]
                nr = m_row_start[j + 1] - r0
                c0 = m_cov_start[j]
                zj = z[:nr]
                Hj = H[:nr]
                measurement_model(kind, lla, v_n, a_n, C, m_lever[j], omega, m_value[r0:r0 + nr], sensor,
                                  m_time[j] - t_ref, off, pairs, work, zj, Hj)
                if vertical_reset and reset_state[kind] >= 0:
                    # The paper's vertical channel: height / down velocity set from the GNSS directly.
                    shift = reset_sign[kind] * zj[reset_row[kind]]
                    state[reset_state[kind]] += shift
                    prev[reset_state[kind]] += shift
                m = 0
                for r in range(nr):
                    if m_use[r0 + r]:
                        zr[m] = zj[r]
                        for c in range(n):
                            Hr[m, c] = Hj[r, active[c]]
                        b = 0
                        for s in range(nr):
                            if m_use[r0 + s]:
                                Rr[m, b] = m_cov[c0 + r * nr + s]
                                b += 1
                        m += 1
                for r in range(nr):
                    m_innov[r0 + r] = zj[r]
                src = m_source[j]
                if m == 0:
                    m_status[j] = _USED
                    j += 1
                    continue
                Hm, Rm, zm = Hr[:m], Rr[:m, :m], zr[:m]
                PHm, Sm, Lm = PHt[:, :m], S[:m, :m], L[:m, :m]
                nis = innovation_into(P, Hm, Rm, zm, PHm, Sm, Lm, y1[:m])
                m_nis[j] = nis
                passed = chi2_gate(nis, m_gate[j])
                forced = not passed and math.isfinite(nis) and rejections[src] >= max_rejections
                # A jump, not a lost filter: the run's innovations all one vector (within a fifth of it),
                # where a filter that has lost its way sees them grow.
                spread, size = 0.0, 0.0
                for r in range(min(nr, 3)):
                    spread += (zj[r] - run_first[src, r]) ** 2
                    size += run_first[src, r] ** 2
                spread = max(math.sqrt(spread), run_spread[src])
                reinit = forced and reinit_block[kind] >= 0 and spread <= JUMP_CONSISTENCY * math.sqrt(size)
                realign = forced and not reinit and realigns[kind] and \
                    math.hypot(m_value[r0], m_value[r0 + 1]) >= REALIGN_SPEED
                course_n, course_e, course_var, turn = 0.0, 0.0, -1.0, 0.0  # course_var < 0: a velocity's own
                if realign:
                    course_n, course_e = m_value[r0], m_value[r0 + 1]
                    turn = _course_turn(state, C, course_n, course_e)
                elif forced and not reinit and not realigns[kind] and j != realigned and h_row >= 0 \
                        and math.isfinite(m_course[j, 0]):
                    # a position's course: only where the heading is lost against it, not drifted
                    course_n, course_e, course_var = m_course[j, 0], m_course[j, 1], m_course[j, 2]
                    speed = math.hypot(course_n, course_e)
                    if speed >= REALIGN_SPEED:
                        turn = _course_turn(state, C, course_n, course_e)
                        doubt = P[h_row, h_row] + course_var / (speed * speed) + REALIGN_HEADING_SD ** 2
                        realign = turn * turn > REALIGN_SIGMAS * REALIGN_SIGMAS * doubt
                if realign:
                    # Lost: turn the heading to the course and take the measured velocity, growing their
                    # variances by the change (process noise: the smoother does not carry the old heading
                    # across), instead of forcing the measurement into the wrong attitude. The nose goes
                    # against the course where the filter's own velocity points backwards in b: integrated
                    # from the body's accelerations, its sense of travel holds whatever the heading error
                    # (a vehicle reversing). The errors in n turn with the heading (_turn_frame). A
                    # position's course sets the horizontal velocity, the vertical kept.
                    speed = math.hypot(course_n, course_e)
                    dxp[:] = 0.0
                    dxp[att + 2] = turn
                    for i in range(3):
                        if course_var < 0.0:
                            dxp[vel + i] = state[3 + i] - m_value[r0 + i]
                        elif i < 2:
                            dxp[vel + i] = state[3 + i] - (course_n if i == 0 else course_e)
                    _turn_frame(P, Phi, ep_Pm[e], W1, turn_rows, turn)
                    # the position drifted as far as the vehicle went while lost, at the wrong heading
                    lost = (m_time[j] - run_t0[src] + 1.0) * speed * abs(2.0 * math.sin(0.5 * turn))
                    for r in range(n):
                        pr = active[r]
                        grow = 0.0
                        if pr == att + 2:
                            grow = turn * turn + REALIGN_HEADING_SD * REALIGN_HEADING_SD
                            if course_var >= 0.0:
                                grow += course_var / (speed * speed)
                        elif vel <= pr < vel + 3:
                            if course_var < 0.0:
                                grow = dxp[pr] * dxp[pr] + m_cov[c0 + (pr - vel) * nr + (pr - vel)]
                            elif pr < vel + 2:
                                grow = dxp[pr] * dxp[pr] + course_var
                        elif off[POS] <= pr < off[POS] + 2:
                            grow = lost * lost
                        elif off[BG] <= pr < off[BG] + 3 or off[BA] <= pr < off[BA] + 3:
                            # biases learnt under the lost heading, the gyro's from the Earth rate it put in b,
                            # the accelerometer's from the specific force it put in n: their prior again
                            grow = P0[r, r]
                        P[r, r] += grow
                        ep_Pm[e, packed_index(r, r, n)] += grow
                    apply_correction(state, sensor, dxp, off)
                    correct_navigation(prev, dxp, off)
                    for i in range(n_physical):
                        dx_total[i] += dxp[i]
                    rejections[src] = 0
                    m_status[j] = _REALIGN
                    if course_var >= 0.0:  # the position itself, against the re-aligned state
                        realigned = j
                        continue
                    j += 1
                    continue
                if reinit:
                    # A persistent jump: re-initialise the block from this measurement. Its variance grows
                    # by the innovation's square (process noise, positive semi-definite, so the smoother
                    # reads it as a jump the dynamics allowed): the update then moves that block alone,
                    # the others only by their correlation over the widened variance, and the smoother does
                    # not carry the jump back in time.
                    b0 = reinit_block[kind]
                    for r in range(n):
                        i = active[r] - b0
                        if 0 <= i < 3 and i < nr:  # the block's rows are the measurement's, in order
                            grow = zj[i] * zj[i] + m_cov[c0 + i * nr + i]
                            P[r, r] += grow
                            ep_Pm[e, packed_index(r, r, n)] += grow
                    nis = innovation_into(P, Hm, Rm, zm, PHm, Sm, Lm, y1[:m])
                    forced = math.isfinite(nis)
                elif forced:
                    # Scale the navigation block of P by c so that the innovation fits: that adds the
                    # positive semi-definite (c - 1) P_nav as process noise, which the smoother sees in
                    # P_minus. Capped: a model error that no inflation cures would compound.
                    inflation = min(nis / m_gate[j], MAX_INFLATION)
                    for r in range(n_nav):
                        for c in range(n_nav):
                            P[r, c] *= inflation
                            if c >= r:
                                ep_Pm[e, packed_index(r, c, n)] *= inflation
                    nis = innovation_into(P, Hm, Rm, zm, PHm, Sm, Lm, y1[:m])
                    forced = math.isfinite(nis)
                if passed or forced:
                    rejections[src] = 0
                    joseph_update_into(P, PHm, Sm, Lm, zm, KT[:m], KST[:m], PHtT[:m], dx)
                    dxp[:] = 0.0
                    for c in range(n):
                        dxp[active[c]] = dx[c]
                    apply_correction(state, sensor, dxp, off)
                    correct_navigation(prev, dxp, off)
                    for i in range(n_physical):
                        dx_total[i] += dxp[i]
                    m_status[j] = (_RESET if reinit else _FORCED) if forced else _USED
                else:
                    if rejections[src] == 0:
                        run_spread[src] = 0.0
                        run_t0[src] = m_time[j]
                        for r in range(min(nr, 3)):
                            run_first[src, r] = zj[r]
                    else:
                        spread = 0.0
                        for r in range(min(nr, 3)):
                            spread += (zj[r] - run_first[src, r]) ** 2
                        run_spread[src] = max(run_spread[src], math.sqrt(spread))
                    rejections[src] += 1
                    m_status[j] = _REJECTED
                if j == realigned:
                    m_status[j] = _REALIGN
                j += 1
            ep_k[e] = k
            pack_symmetric(P, ep_Pp[e])
            _epoch_parts(ep_Pp, ep_Pm, e, active, att_rows, ep_diag_p, ep_diag_m, ep_var_p, ep_var_m, ep_att_p,
                         ep_att_m)
            ep_Phi[e] = Phi[:n_nav]
            for i in range(n):
                ep_Phi_diag[e, i] = Phi[i, i]
            ep_dx[e, :] = dx_total
            ep_sensor[e, :] = sensor
            e += 1
            sum_C[:, :] = 0.0
            sum_Gdv[:, :, :] = 0.0
            sum_Gdth[:, :, :] = 0.0
            sum_dvn[:] = 0.0
            acc_dt = 0.0
            acc_bridge_v, acc_bridge_a = 0.0, 0.0
        _store(state, out_lla, out_v, out_q, k - k0)
        k += 1
    scal_i[0] = j
    scal_i[1] = 1 if frozen else 0
    scal_f[0], scal_f[1], scal_f[2], scal_f[3], scal_f[4] = acc_dt, acc_bridge_v, acc_bridge_a, fr_lat, fr_h
    return e, k


@njit(cache=True, nogil=True, inline="always")
def _epoch_parts(P_plus, P_minus, e, active, att, diag_p, diag_m, var_p, var_m, att_p, att_m):
    """What the run keeps of epoch row ``e``'s packed covariances after (``P_plus``) and before (``P_minus``) its
    update (E, n (n + 1) / 2): the diagonals ``diag_*`` (E, n); the position and velocity variances ``var_*`` (E, 6)
    in the physical order, NaN where the layout has none (``active`` (n,): each state's physical index); the
    attitude blocks ``att_*`` (E, 3, 3) (``att``: the attitude's three state indices). The values are the
    covariances' own, copied; :func:`run_forward` takes them as it records each epoch, after the epoch's last
    change to its record, while the rows are in the cache."""
    n = diag_p.shape[1]
    for j in range(6):
        var_p[e, j] = np.nan
        var_m[e, j] = np.nan
    for i in range(n):
        k = packed_index(i, i, n)
        diag_p[e, i] = P_plus[e, k]
        diag_m[e, i] = P_minus[e, k]
        if active[i] < 6:
            var_p[e, active[i]] = P_plus[e, k]
            var_m[e, active[i]] = P_minus[e, k]
    for a in range(3):
        for b in range(3):
            k = packed_index(att[a], att[b], n)
            att_p[e, a, b] = P_plus[e, k]
            att_m[e, a, b] = P_minus[e, k]


@njit(cache=True, nogil=True)
def resample_states(held0, held1, time, lla0, lla1, v0, v1, q0, q1, out_lla, out_v, out_q):
    """:func:`vanpos.filter.forward.resample_pairs` into ``out_*``, the same numbers: states (N, 3), (N, 3), (N, 4)
    held at ``held0`` and ``held1`` (N,) read at ``time`` (N,), position and velocity linearly, the attitude by
    normalised linear quaternion interpolation of the sign-aligned pair (numpy's operations in numpy's order)."""
    for i in range(time.shape[0]):
        span = held1[i] - held0[i]
        w = (time[i] - held0[i]) / span if span > 0.0 else 0.0
        w = min(max(w, 0.0), 1.0)
        u = 1.0 - w
        for j in range(3):
            out_lla[i, j] = lla0[i, j] * u + lla1[i, j] * w
            out_v[i, j] = v0[i, j] * u + v1[i, j] * w
        dot = q0[i, 0] * q1[i, 0]
        for j in range(1, 4):
            dot += q0[i, j] * q1[i, j]
        norm2 = 0.0
        for j in range(4):
            b = -q1[i, j] if dot < 0.0 else q1[i, j]
            out_q[i, j] = q0[i, j] * u + b * w
            norm2 = out_q[i, j] * out_q[i, j] if j == 0 else norm2 + out_q[i, j] * out_q[i, j]
        norm = math.sqrt(norm2)
        for j in range(4):
            out_q[i, j] /= norm


@njit(cache=True, nogil=True)
def rph_of_quats(q_nb, gimbal_cos, out):
    """:func:`vanpos.rotation.rph_from_quat` of ``q_nb`` (N, 4) into ``out`` (N, 3): the quaternion normalised,
    its rotation matrix (the strapdown's, :func:`vanpos.ins.strapdown._dcm_scalars`), the same gimbal-lock rule
    (``gimbal_cos``: :data:`vanpos.rotation.GIMBAL_COS`), the heading wrapped to [0, 2 pi); numpy's operations in
    numpy's order.
    The same numbers where numpy's arctan2 is libm's, as numba's is (x86-64 without AVX-512); within an ulp of
    them where numpy has its own (SVML's)."""
    two_pi = 2.0 * np.pi
    for i in range(q_nb.shape[0]):
        norm2 = q_nb[i, 0] * q_nb[i, 0]
        for j in range(1, 4):
            norm2 += q_nb[i, j] * q_nb[i, j]
        norm = math.sqrt(norm2)
        m00, m01, _, m10, m11, _, m20, m21, m22 = _dcm_scalars(q_nb[i, 0] / norm, q_nb[i, 1] / norm,
                                                               q_nb[i, 2] / norm, q_nb[i, 3] / norm)
        cos_p = math.hypot(m00, m10)
        if cos_p < gimbal_cos:
            out[i, 0] = 0.0
            heading = math.atan2(-m01, m11)
        else:
            out[i, 0] = math.atan2(m21, m22)
            heading = math.atan2(m10, m00)
        out[i, 1] = math.atan2(-m20, cos_p)
        out[i, 2] = heading % two_pi


@njit(cache=True, nogil=True)
def sample_sigmas(var_after, var_before, att_after, att_before, e0, e1, w, rph, sd_pos, sd_vel, sd_rph):
    """Sigmas at every sample from epoch covariances, interpolated between epochs as
    :func:`vanpos.filter.forward.epoch_interpolation` says.

    ``var_*`` (E, 6) position and velocity variances, ``att_*`` (E, 3, 3) covariance of phi; ``rph``
    (N, 3) the attitude the roll / pitch / heading sigmas refer to. Fills ``sd_pos``, ``sd_vel``,
    ``sd_rph`` (N, 3).
    """
    for k in range(e0.shape[0]):
        a, b, wk = e0[k], e1[k], w[k]
        for i in range(3):
            sd_pos[k, i] = math.sqrt(max((1.0 - wk) * var_after[a, i] + wk * var_before[b, i], 0.0))
            sd_vel[k, i] = math.sqrt(max((1.0 - wk) * var_after[a, 3 + i] + wk * var_before[b, 3 + i], 0.0))
        ch, sh = math.cos(rph[k, 2]), math.sin(rph[k, 2])
        cp, tp = math.cos(rph[k, 1]), math.tan(rph[k, 1])
        # rows of d(roll, pitch, heading) / d phi for z-y-x angles
        r0 = (ch / cp, sh / cp, 0.0)
        r1 = (-sh, ch, 0.0)
        r2 = (tp * ch, tp * sh, 1.0)
        for out_i, row in ((0, r0), (1, r1), (2, r2)):
            total = 0.0
            for i in range(3):
                for j in range(3):
                    c = (1.0 - wk) * att_after[a, i, j] + wk * att_before[b, i, j]
                    total += row[i] * c * row[j]
            sd_rph[k, out_i] = math.sqrt(max(total, 0.0))


@njit(cache=True, nogil=True)
def smoothed_states(lla, v_n, q_nb, sensor_epochs, e0, e1, w, err_after, err_before, off, n_physical, out_lla,
                    out_v, out_q, out_sensor):
    """Apply the smoothed error, interpolated between epochs, to every forward state.

    ``lla``, ``v_n`` (N, 3), ``q_nb`` (N, 4) the forward states; ``sensor_epochs`` (E, N_ESTIMATES)
    the estimates after each epoch;
    ``err_after`` / ``err_before`` (E, m) the first ``m`` physical elements of the smoothed error relative
    to the state after / before each epoch's correction; ``off``: :func:`block_offsets`. Fills ``out_lla``,
    ``out_v`` (N, 3), ``out_q`` (N, 4) and ``out_sensor`` (N, k): the first ``k`` estimates.
    """
    full = np.zeros(n_physical)
    scratch = np.zeros(sensor_epochs.shape[1])
    state = np.zeros(10)
    m = err_after.shape[1]
    for k in range(lla.shape[0]):
        a, b, wk = e0[k], e1[k], w[k]
        for i in range(m):
            full[i] = (1.0 - wk) * err_after[a, i] + wk * err_before[b, i]
        for i in range(3):
            state[i] = lla[k, i]
            state[3 + i] = v_n[k, i]
        for i in range(4):
            state[6 + i] = q_nb[k, i]
        for i in range(scratch.shape[0]):
            scratch[i] = sensor_epochs[a, i]
        apply_correction(state, scratch, full, off)
        _store(state, out_lla, out_v, out_q, k)
        for i in range(out_sensor.shape[1]):
            out_sensor[k, i] = scratch[i]
