"""Exterior orientation of images from the trajectory: the paper's eq. 8, with sigmas.

For a sensor mounted with lever arm ``r_b`` (IMU to the projection centre, body axes) and boresight
``C_bc`` (camera axes to body axes), at exposure time t::

    r_c = r_imu(t) + C_nb(t) r_b              (position, through the n frame at the IMU)
    C_mc = C_m,enu C_enu,ned C_nb(t) C_bc     (attitude in the mapping grid)

The trajectory is read at t: position by cubic Hermite interpolation with the velocities at the
two samples around t, attitude by spherical linear interpolation of ``q_nb``, sigmas linearly.
Sigmas propagate to first order with the trajectory's position sigma and its attitude sigma acting on
the lever arm (the trajectory's cross-covariances are not kept, so they are taken as zero), plus the
mount's own sigmas where a calibration gave them (lever arm; boresight, isotropic).
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import Trajectory
from vanpos.errors import VanposInputError
from vanpos.geodesy import lla_difference_ned, lla_offset
from vanpos.georef.angles import C_ENU_NED, opk_from_matrix, ypr_from_matrix
from vanpos.georef.crs import MappingGrid
from vanpos.rotation import mat_from_quat, quat_from_rph, skew


AXES = {
    "forward": [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
    "backward": [[0, 0, -1], [-1, 0, 0], [0, 1, 0]],
    "right": [[-1, 0, 0], [0, 0, 1], [0, 1, 0]],
    "left": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
    "down": [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
}
"""Nominal C_bc (camera x right, y down, z along the optical axis -> body axes) of a camera looking
forward / backward / right / left (image upright) or down (image top forward)."""

@dataclass(frozen=True)
class Mount:
    """Where a sensor sits on the body: ``lever_arm_m`` IMU to its origin [m], ``C_bc`` its axes to body
    axes; with the sigmas of a calibration, ``sd_lever_arm_m`` (3,) [m] and ``sd_boresight`` [rad]."""

    lever_arm_m: tuple
    C_bc: np.ndarray
    sd_lever_arm_m: tuple = (0.0, 0.0, 0.0)
    sd_boresight: float = 0.0

    @classmethod
    def from_angles(cls, lever_arm_m, boresight_rph_deg=(0.0, 0.0, 0.0), base=None, sd_lever_arm_m=(0.0, 0.0, 0.0),
                    sd_boresight_deg=0.0):
        """``C_bc = R(boresight) base``: ``base`` the nominal camera-to-body axes (default: a camera
        looking forward, x right, y down -> body y, z), ``R`` = Rz(yaw) Ry(pitch) Rx(roll) in b."""
        from vanpos.rotation import mat_from_rph

        base = FORWARD_CAMERA if base is None else np.asarray(base, dtype=float)
        return cls(tuple(float(x) for x in lever_arm_m), mat_from_rph(np.radians(boresight_rph_deg)) @ base,
                   tuple(float(x) for x in sd_lever_arm_m), float(np.radians(sd_boresight_deg)))


FORWARD_CAMERA = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""C_bc of a camera looking along body x with its image upright: c x (right) = body y, c y (down) =
body z, c z (forward) = body x."""


@dataclass
class ExteriorOrientation:
    """Per image (N,): GPS time, projection centre lla and grid xyz, ``C_mc`` (N, 3, 3), omega-phi-kappa
    and yaw-pitch-roll [rad], position sigma in the grid (N, 3) [m], attitude sigma (N, 3) [rad]
    (about the grid's east, north, up axes), and the grid."""

    time: np.ndarray
    lla: np.ndarray
    xyz: np.ndarray
    C_mc: np.ndarray
    opk: np.ndarray
    ypr: np.ndarray
    sd_xyz: np.ndarray
    sd_att: np.ndarray
    grid: MappingGrid
    names: list


def _slerp(q0, q1, w):
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-9
    s = np.sin(theta)
    a = np.where(small, 1 - w, np.sin((1 - w) * theta) / np.where(small, 1.0, s))
    b = np.where(small, w, np.sin(w * theta) / np.where(small, 1.0, s))
    q = a[:, None] * q0 + b[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def pose_at(traj: Trajectory, time, names=None):
    """(lla (M, 3), C_nb (M, 3, 3), sd_ned (M, 3), sd_rph (M, 3)) of the IMU at GPS ``time`` (M,).

    An exposure outside the trajectory is an error naming the image (``names``) and the span."""
    time = np.asarray(time, dtype=float)
    outside = (time < traj.time[0]) | (time > traj.time[-1])
    if np.any(outside):
        k = int(np.flatnonzero(outside)[0])
        label = names[k] if names is not None else f"exposure {k + 1}"
        raise VanposInputError(f"time {time[k]:.3f} is outside the trajectory ({traj.time[0]:.3f} .. "
                               f"{traj.time[-1]:.3f}, GPS s)", field=str(label))
    i0 = np.clip(np.searchsorted(traj.time, time, side="right") - 1, 0, len(traj) - 2)
    i1 = i0 + 1
    h = traj.time[i1] - traj.time[i0]
    s = (time - traj.time[i0]) / h
    d = lla_difference_ned(traj.lla[i1], traj.lla[i0])
    # cubic Hermite from the sample before (offset 0) to the one after (offset d), with both velocities
    h10, h01, h11 = s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    offset = (h10 * h)[:, None] * traj.v_n[i0] + h01[:, None] * d + (h11 * h)[:, None] * traj.v_n[i1]
    lla = lla_offset(traj.lla[i0], offset)
    # quaternions once per trajectory sample used (many returns share a sample pair)
    used = np.unique(np.concatenate([i0, i1]))
    q_used = traj.extra["q_nb"][used] if "q_nb" in traj.extra else quat_from_rph(traj.rph[used])
    q = _slerp(q_used[np.searchsorted(used, i0)], q_used[np.searchsorted(used, i1)], s)
    C_nb = mat_from_quat(q)
    w = s[:, None]
    sd_ned = None if traj.sd_ned is None else traj.sd_ned[i0] * (1 - w) + traj.sd_ned[i1] * w
    sd_rph = None if traj.sd_rph is None else traj.sd_rph[i0] * (1 - w) + traj.sd_rph[i1] * w
    return lla, C_nb, sd_ned, sd_rph


def exterior_orientation(traj: Trajectory, time, mount: Mount, grid: MappingGrid | None = None, names=None):
    """Exterior orientation of exposures at GPS ``time`` (M,) of the sensor on ``mount``."""
    time = np.atleast_1d(np.asarray(time, dtype=float))
    names = [f"image_{k + 1:05d}" for k in range(len(time))] if names is None else list(names)
    lla_imu, C_nb, sd_ned, sd_rph = pose_at(traj, time, names)
    lever_n = C_nb @ np.asarray(mount.lever_arm_m, dtype=float)
    lla = lla_offset(lla_imu, lever_n)
    grid = MappingGrid.for_positions(lla) if grid is None else grid
    C_mn = grid.rotation(lla) @ C_ENU_NED
    C_mc = C_mn @ C_nb @ mount.C_bc
    n = len(time)
    sd_xyz = np.zeros((n, 3))
    sd_att = np.zeros((n, 3))
    if sd_ned is not None and sd_rph is not None:
        # phi in n ~ (roll, pitch, heading) errors for small tilts; dr = dr_imu - [C l x] phi... first order
        P_lever = np.diag(np.asarray(mount.sd_lever_arm_m, dtype=float) ** 2)
        for k in range(n):
            P_phi = np.diag(sd_rph[k] ** 2)
            L = skew(lever_n[k])
            P_n = np.diag(sd_ned[k] ** 2) + L @ P_phi @ L.T + C_nb[k] @ P_lever @ C_nb[k].T
            P_m = C_mn[k] @ P_n @ C_mn[k].T
            sd_xyz[k] = np.sqrt(np.diag(P_m))
            sd_att[k] = np.sqrt(np.diag(C_mn[k] @ P_phi @ C_mn[k].T) + mount.sd_boresight ** 2)
    return ExteriorOrientation(time, lla, grid.to_grid(lla), C_mc, opk_from_matrix(C_mc), ypr_from_matrix(C_mc),
                               sd_xyz, sd_att, grid, names)
