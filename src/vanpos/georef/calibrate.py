"""Mount calibration from a surveyed target field: space resection of each image, then the boresight
and lever arm by one least-squares adjustment of every target observation against the trajectory.

* **Resection** (one image): the direct linear transform on undistorted normalised coordinates (six or
  more targets not all in one plane) gives the start; Gauss-Newton on the reprojection error with
  Huber weights (k = 1.5 sigma) refines the pose, and observations beyond 4 sigma are dropped.
* **Mount adjustment** (all images): unknowns the boresight correction (a rotation vector on the
  start) and the lever arm, 6 in all; the start is the chordal mean of ``C_mb^T C_mc`` and the mean of
  ``C_mb^T (c - r_imu)`` over the resected images; each target observation ``uv`` is modelled
  through the trajectory's pose at the image time, ``C_mc = C_mb C_bc`` and ``c = r_imu + C_mb r_b``;
  the covariance is the inverse normal matrix scaled by the residuals' variance factor when it
  exceeds 1, plus the trajectory's sigma over the calibration taken as one systematic error
  (its attitude sigma on the boresight, its position sigma on the lever arm, each rotated into the
  parameter's axes).
"""

from dataclasses import dataclass

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.georef.angles import C_ENU_NED
from vanpos.georef.camera import CameraModel
from vanpos.georef.crs import MappingGrid
from vanpos.georef.exterior import Mount, pose_at
from vanpos.rotation import mat_from_rotvec, rotvec_from_mat


@dataclass
class Resection:
    """One image's exterior orientation from its targets: camera axes in the grid ``C_mc``, centre,
    their covariance, the image residuals and which targets were kept."""

    name: str
    C_mc: np.ndarray
    centre: np.ndarray
    cov: np.ndarray
    """(6, 6) of (rotation vector about grid axes [rad], centre [m])."""
    residuals_px: np.ndarray
    inliers: np.ndarray


def _project(camera, C_mc, centre, X):
    return camera.project(np.einsum("ji,nj->ni", C_mc, X - centre))


def _dlt(camera, X, uv):
    xy = camera.rays(uv)
    xy = xy[:, :2] / xy[:, 2:3]
    mean = X.mean(axis=0)
    scale = np.sqrt(np.mean(np.sum((X - mean) ** 2, axis=1)))
    Xn = (X - mean) / scale
    A = []
    for (x, y), P in zip(xy, Xn):
        Ph = np.append(P, 1.0)
        A.append(np.concatenate([Ph, np.zeros(4), -x * Ph]))
        A.append(np.concatenate([np.zeros(4), Ph, -y * Ph]))
    _, _, vt = np.linalg.svd(np.array(A))
    M = vt[-1].reshape(3, 4)
    U, S, Vt = np.linalg.svd(M[:, :3])
    # M is known up to a scale of either sign: the sign that puts the targets in front of the camera,
    # then the nearest rotation (a negative determinant means no camera fits: mirrored data)
    if np.mean(Xn @ M[2, :3] + M[2, 3]) < 0:
        M = -M
        U, S, Vt = np.linalg.svd(M[:, :3])
    R = U @ Vt
    t = M[:, 3] / np.mean(S)
    if np.linalg.det(R) < 0:
        raise VanposInputError("the targets' pixels fit no camera pose (mirrored coordinates, or a wrong target "
                               "list?)", field="resection")
    C_cm = R
    centre_n = -C_cm.T @ t
    return C_cm.T, centre_n * scale + mean


def _pose_jacobian(camera, C_mc, centre, X, eps=1e-7):
    base = _project(camera, C_mc, centre, X).ravel()
    J = np.empty((base.size, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        C = mat_from_rotvec(d[:3]) @ C_mc
        J[:, i] = (_project(camera, C, centre + d[3:], X).ravel() - base) / eps
    return base, J


def resect(camera: CameraModel, X, uv, name="image", sd_px=0.5, iterations=15):
    """Pose of one image from targets ``X`` (K, 3) in the grid seen at pixels ``uv`` (K, 2)."""
    X = np.asarray(X, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if len(X) < 6:
        raise VanposInputError(f"{len(X)} targets seen; a resection needs 6 or more", field=str(name))
    C_mc, centre = _dlt(camera, X, uv)
    w = np.ones(len(X))
    for _ in range(iterations):
        pred, J = _pose_jacobian(camera, C_mc, centre, X)
        r = uv.ravel() - pred
        a = np.abs(r).reshape(-1, 2).max(axis=1) / sd_px
        w = np.where(a <= 1.5, 1.0, 1.5 / a)  # Huber
        w[a > 4.0 * max(1.0, np.median(a))] = 0.0
        W = np.repeat(w, 2)
        N = J.T @ (J * W[:, None])
        dx = np.linalg.solve(N, J.T @ (W * r))
        C_mc = mat_from_rotvec(dx[:3]) @ C_mc
        centre = centre + dx[3:]
        if np.linalg.norm(dx) < 1e-10:
            break
    pred, J = _pose_jacobian(camera, C_mc, centre, X)
    residuals = (uv.ravel() - pred).reshape(-1, 2)
    inliers = w > 0
    if inliers.sum() < 6:
        raise VanposInputError("fewer than 6 consistent targets after dropping outliers", field=str(name))
    Jin = J[np.repeat(inliers, 2)]
    return Resection(str(name), C_mc, centre, np.linalg.inv(Jin.T @ Jin) * sd_px ** 2, residuals, inliers)


@dataclass
class MountCalibration:
    """A camera's mount (boresight and lever arm) estimated from resections, with its covariance."""

    mount: Mount
    cov: np.ndarray
    """(6, 6) of (boresight rotation vector in b [rad], lever arm [m])."""
    sigma0: float
    """a-posteriori sigma of unit weight (1 = the residuals as the pixel sigma says)."""
    rms_px_per_image: dict
    resections: list


def calibrate_mount(camera: CameraModel, traj, grid: MappingGrid, observations, targets, sd_px=0.5,
                    iterations=15):
    """Boresight and lever arm from ``observations``: list of (image name, GPS time, target ids (K,),
    uv (K, 2)); ``targets``: dict id -> grid xyz (3,)."""
    resections, poses = [], []
    for name, time, ids, uv in observations:
        missing = [i for i in ids if i not in targets]
        if missing:
            raise VanposInputError(f"target {missing[0]!r} is not in the surveyed list", field=str(name))
        X = np.array([targets[i] for i in ids], dtype=float)
        resections.append(resect(camera, X, uv, name, sd_px))
        lla, C_nb, _, _ = pose_at(traj, [time], [name])
        C_mb = grid.rotation(lla)[0] @ C_ENU_NED @ C_nb[0]
        poses.append((grid.to_grid(lla)[0], C_mb, X, np.asarray(uv, dtype=float), resections[-1].inliers))
    if len(resections) < 2:
        raise VanposInputError("a mount calibration needs two or more resected images", field="calibration")
    # start: chordal mean of the boresight, mean lever arm
    M = sum(C_mb.T @ res.C_mc for (_, C_mb, _, _, _), res in zip(poses, resections))
    U, _, Vt = np.linalg.svd(M)
    C_bc = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    lever = np.mean([C_mb.T @ (res.centre - r) for (r, C_mb, _, _, _), res in zip(poses, resections)], axis=0)

    def predict(C_bc, lever):
        out = []
        for r, C_mb, X, _, inl in poses:
            out.append(_project(camera, C_mb @ C_bc, r + C_mb @ lever, X[inl]).ravel())
        return np.concatenate(out)

    observed = np.concatenate([uv[inl].ravel() for _, _, _, uv, inl in poses])
    for _ in range(iterations):
        base = predict(C_bc, lever)
        J = np.empty((base.size, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-7
            J[:, i] = (predict(C_bc @ mat_from_rotvec(d[:3]), lever + d[3:]) - base) / 1e-7
        r = observed - base
        dx = np.linalg.lstsq(J, r, rcond=None)[0]
        C_bc = C_bc @ mat_from_rotvec(dx[:3])
        lever = lever + dx[3:]
        if np.linalg.norm(dx) < 1e-10:
            break
    r = observed - predict(C_bc, lever)
    dof = max(r.size - 6, 1)
    sigma0 = float(np.sqrt(np.sum(r ** 2) / dof) / sd_px)
    cov = np.linalg.inv(J.T @ J) * sd_px ** 2 * max(1.0, sigma0) ** 2
    # the trajectory's own error over the calibration is one systematic error, not averaged out by the
    # images: its position sigma moves the lever arm (in b), its attitude sigma the boresight (in c)
    if traj.sd_rph is not None and traj.sd_ned is not None:
        P_lever, P_bore = np.zeros((3, 3)), np.zeros((3, 3))
        for (name, time, _, _), (_, C_mb, _, _, _) in zip(observations, poses):
            lla, _, sd_ned, sd_rph = pose_at(traj, [time], [name])
            C_mn = grid.rotation(lla)[0] @ C_ENU_NED
            C_bm = C_mb.T
            C_cm = C_bc.T @ C_bm
            P_lever += C_bm @ C_mn @ np.diag(sd_ned[0] ** 2) @ C_mn.T @ C_bm.T
            P_bore += C_cm @ C_mn @ np.diag(sd_rph[0] ** 2) @ C_mn.T @ C_cm.T
        cov[:3, :3] += P_bore / len(poses)
        cov[3:, 3:] += P_lever / len(poses)
    rms, start = {}, 0
    for (name, _, _, _), (_, _, _, _, inl) in zip(observations, poses):
        n = 2 * int(inl.sum())
        rms[str(name)] = float(np.sqrt(np.mean(r[start:start + n] ** 2)))
        start += n
    return MountCalibration(Mount(tuple(float(x) for x in lever), C_bc), cov, sigma0, rms, resections)


def boresight_error(C_bc, C_bc_true):
    """Angle [rad] between two boresights."""
    return float(np.linalg.norm(rotvec_from_mat(C_bc @ C_bc_true.T)))
