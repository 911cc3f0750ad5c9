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
from scipy.spatial.transform import Rotation

from vanpos.containers import Trajectory
from vanpos.earth import principal_radii
from vanpos.filter.forward import ForwardResult, build_trajectory, epoch_interpolation, \
    physical_covariance_parts
from vanpos.filter.layout import FIRST_ESTIMATE, N_PHYSICAL


def smooth_epochs(result: ForwardResult):
    """Smoothed error (E, n) relative to the corrected forward state at each epoch, and covariance (E, n, n)."""
    active = list(result.layout.active)
    dx = result.dx[:, active]
    count = len(result.epoch_k)
    n = result.layout.n
    e = np.zeros((count, n))
    Ps = np.empty((count, n, n))
    Ps[-1] = result.P_plus[-1]
    for k in range(count - 2, -1, -1):
        P_pred = result.P_minus[k + 1]
        C = np.linalg.solve(P_pred, result.Phi[k + 1] @ result.P_plus[k]).T
        e[k] = C @ (e[k + 1] + dx[k + 1])
        P = result.P_plus[k] + C @ (Ps[k + 1] - P_pred) @ C.T
        Ps[k] = 0.5 * (P + P.T)
    return e, Ps


def smooth(result: ForwardResult) -> Trajectory:
    """The smoothed trajectory at the IMU rate, with sigmas and smoothed sensor errors (``extra``)."""
    e, Ps = smooth_epochs(result)
    lay = result.layout
    active = list(lay.active)
    count = len(result.epoch_k)
    err = np.zeros((count, N_PHYSICAL))
    err[:, active] = e
    before = np.zeros((count, N_PHYSICAL))  # relative to the state before each epoch's correction
    before[:, active] = e + result.dx[:, active]
    n_samples = len(result.states)
    e0, e1, exact, w = epoch_interpolation(result.epoch_k, n_samples)
    sample_err = np.where(exact[:, None], err[e1], (1 - w)[:, None] * err[e0] + w[:, None] * before[e1])
    var_s, att_s = physical_covariance_parts(Ps, lay)
    var = np.where(exact[:, None], var_s[e1], (1 - w)[:, None] * var_s[e0] + w[:, None] * var_s[e1])
    att = np.where(exact[:, None, None], att_s[e1],
                   (1 - w)[:, None, None] * att_s[e0] + w[:, None, None] * att_s[e1])
    fwd = result.trajectory
    states = result.states.copy()
    last = np.searchsorted(result.epoch_k, np.arange(n_samples), side="right") - 1
    sensor = result.sensor[last]  # the estimates in effect at each sample (a copy)
    _apply_corrections(states, sensor, sample_err)
    vertical = (fwd.sd_ned[:, 2], fwd.sd_v_n[:, 2]) if lay.vertical_reset else None
    return build_trajectory(fwd.time, states, var, att, sensor, lay, vertical)


def _apply_corrections(states, sensor, dx):
    """Vectorised :func:`vanpos.filter.kernel.apply_correction`: states (N, 10), estimates (N, 15),
    dx (N, N_PHYSICAL)."""
    rm, rn = principal_radii(states[:, 0], states[:, 2])
    states[:, 0] -= dx[:, 0] / rm
    states[:, 1] -= dx[:, 1] / (rn * np.cos(states[:, 0]))
    states[:, 2] += dx[:, 2]
    states[:, 3:6] -= dx[:, 3:6]
    q = Rotation.from_rotvec(dx[:, 6:9]) * Rotation.from_quat(states[:, 6:10], scalar_first=True)
    states[:, 6:10] = q.as_quat(scalar_first=True)
    sensor += dx[:, FIRST_ESTIMATE:]
