"""Rauch-Tung-Striebel smoother over the forward pass's epochs (the paper's proposed backward filter).

The forward filter is closed-loop: after each epoch's update the error estimate is fed back and reset to
zero, so at every epoch the filtered error is 0 relative to the corrected state and the predicted error
is 0 relative to the state before the correction. The textbook recursion
``x_k|N = x_k + C_k (x_k+1|N - x_k+1|k)``, ``C_k = P_k Phi_k+1^T P_k+1|k^-1`` then reads, with
``e`` the smoothed error relative to the corrected state at each epoch and ``dx`` the correction applied
there: ``e_k = C_k (e_k+1 + dx_k+1)``.

Between epochs (at the IMU rate) the smoothed error and its covariance are interpolated linearly from the
epoch after the last update to the epoch before the next, both relative to the forward states, which
carry the full dynamics.
"""

import numpy as np
from numba import njit

from vanpos.containers import Trajectory
from vanpos.filter.forward import ForwardResult, build_trajectory, epoch_interpolation, estimate_series, \
    resample_states, time_offset_at
from vanpos.filter.kalman import unpack_symmetric
from vanpos.filter.kernel import block_offsets, smoothed_states
from vanpos.filter.layout import FIRST_ESTIMATE, N_PHYSICAL, SENSOR_BLOCKS, SIZES


def smooth_epochs(result: ForwardResult):
    """Smoothed error (E, n) relative to the corrected forward state at each epoch, and covariance (E, n, n)."""
    dx = np.ascontiguousarray(result.dx[:, list(result.layout.active)])
    n = dx.shape[1]
    Ps = np.empty((len(dx), n, n))
    e, _, _ = _backward(result.P_minus, result.P_plus, result.Phi_top, result.Phi_diag, dx, np.zeros(3, np.int64), Ps)
    return e, Ps


def smooth_epoch_parts(result: ForwardResult):
    """What the smoothed trajectory needs of :func:`smooth_epochs`, without its (E, n, n) covariances: the
    error (E, n), the covariance's diagonal (E, n) and its attitude block (E, 3, 3)."""
    dx = np.ascontiguousarray(result.dx[:, list(result.layout.active)])
    att = np.asarray(result.layout.block("att"), np.int64)
    return _backward(result.P_minus, result.P_plus, result.Phi_top, result.Phi_diag, dx, att,
                     np.empty((0, dx.shape[1], dx.shape[1])))


@njit(cache=True)
def _backward(P_minus, P_plus, Phi_top, Phi_diag, dx, att, Ps_out):
    """The RTS recursion over packed covariances (:func:`vanpos.filter.kalman.pack_symmetric`); returns the smoothed error (E, n), the diagonal of its covariance (E, n) and the
    covariance's rows and columns ``att`` (E, 3, 3); fills ``Ps_out`` (E, n, n) with every covariance where
    it is that large (else only the current one is kept)."""
    count, n = dx.shape
    m = Phi_top.shape[1]
    e = np.zeros((count, n))
    P_pred = np.empty((n, n))
    P_filt = np.empty((n, n))
    diag = np.empty((count, n))
    att_block = np.empty((count, 3, 3))
    full = Ps_out.shape[0] == count
    P_next = np.empty((n, n))
    unpack_symmetric(P_plus[count - 1], P_next)
    Phi = np.zeros((n, n))
    for k in range(count - 1, -1, -1):
        if k < count - 1:
            Phi[:m] = Phi_top[k + 1]
            for i in range(m, n):
                Phi[i, i] = Phi_diag[k + 1, i]
            unpack_symmetric(P_minus[k + 1], P_pred)
            unpack_symmetric(P_plus[k], P_filt)
            C = np.ascontiguousarray(np.linalg.solve(P_pred, Phi @ P_filt).T)
            e[k] = C @ (e[k + 1] + dx[k + 1])
            P = P_filt + C @ (P_next - P_pred) @ C.T
            P_next = 0.5 * (P + P.T)
        if full:
            Ps_out[k] = P_next
        for i in range(n):
            diag[k, i] = P_next[i, i]
        if att[0] != att[1]:
            for i in range(3):
                for j in range(3):
                    att_block[k, i, j] = P_next[att[i], att[j]]
    return e, diag, att_block


def smooth(result: ForwardResult) -> Trajectory:
    """The smoothed trajectory at the IMU rate, with sigmas; ``extra["sensor"]`` (N, 12) the smoothed
    sensor errors bg, ba, sg, sa at the IMU rate; every block's smoothed estimate and sigma per epoch in
    ``estimates``."""
    e, diag_s, att_s = smooth_epoch_parts(result)
    lay = result.layout
    active = list(lay.active)
    count = len(result.epoch_k)
    err = np.zeros((count, N_PHYSICAL))
    err[:, active] = e
    before = err + result.dx  # relative to the state before each epoch's correction
    fwd = result.trajectory
    n_samples = len(fwd)
    e0, e1, w = epoch_interpolation(result.epoch_k, n_samples)
    n_sensor = sum(SIZES[b] for b in SENSOR_BLOCKS)  # the sensor blocks come first among the estimates
    used = FIRST_ESTIMATE + n_sensor  # navigation and sensor errors; the other blocks are kept per epoch
    lla, v_n, q_nb = np.empty((n_samples, 3)), np.empty((n_samples, 3)), np.empty((n_samples, 4))
    sensor = np.empty((n_samples, n_sensor))
    states = result.states if result.states is not None else (fwd.lla, fwd.v_n, fwd.extra["q_nb"])
    smoothed_states(*states, result.estimates, e0, e1, w,
                    np.ascontiguousarray(err[:, :used]), np.ascontiguousarray(before[:, :used]), block_offsets(),
                    N_PHYSICAL, lla, v_n, q_nb, sensor)
    var_s = np.full((count, N_PHYSICAL), np.nan)
    var_s[:, active] = diag_s
    var_s = np.ascontiguousarray(var_s[:, :6])
    vertical = (fwd.sd_ned[:, 2], fwd.sd_v_n[:, 2]) if lay.vertical_reset else None
    time = result.imu.time[result.start:result.start + n_samples]
    if lay.has("dt"):
        # The IMU stamps run late by tau: the trajectory goes on GPS time. The smoothed state at stamp
        # t_k is that of GPS time t_k - tau(t_k) (smoothed offset and drift, constants), read there.
        smoothed = result.estimates + err[:, FIRST_ESTIMATE:]
        t_ref = time[0]
        t_epoch = time[result.epoch_k]
        tau_epoch = time_offset_at(smoothed, t_epoch, t_ref)
        tau = tau_epoch[e0] * (1 - w) + tau_epoch[e1] * w
        held = np.maximum.accumulate(time - tau)
        time = time - time_offset_at(np.mean(smoothed, axis=0), time, t_ref)
        lla, v_n, q_nb = resample_states(held, lla, v_n, q_nb, time)
    traj = build_trajectory(time, lla, v_n, q_nb, var_s, var_s, att_s, att_s, e0, e1, w, lay, vertical)
    traj.extra["sensor"] = sensor
    traj.estimates = estimate_series(result, diag_s, result.estimates + err[:, FIRST_ESTIMATE:], traj.time)
    return traj
