"""Simulated image measurements: a target field, road-side points, and their pixels in each exposure.

The pixels come from the *true* trajectory and the *true* mount through eq. 8 and the camera model,
with Gaussian pixel noise; a point counts as seen where it projects inside the image (a margin kept)
and lies within ``max_range_m``.
"""

import numpy as np

from vanpos.geodesy import lla_offset
from vanpos.georef.camera import CameraModel
from vanpos.georef.exterior import Mount, exterior_orientation


def points_beside_path(traj, rng, n, distance_m=(6.0, 25.0), height_m=(0.0, 4.0), prefix="P", sample=None,
                       ground_below_imu_m=1.8):
    """``n`` points either side of the path (``distance_m`` off it, ``height_m`` above the road),
    near samples ``sample`` (default: anywhere): dict name -> lla (3,)."""
    k = rng.integers(0, len(traj), n) if sample is None else np.asarray(sample)
    side = rng.choice([-1.0, 1.0], len(k))
    dist = rng.uniform(*distance_m, len(k))
    heading = traj.rph[k, 2]
    north = -side * dist * np.sin(heading) + rng.uniform(-3, 3, len(k))
    east = side * dist * np.cos(heading) + rng.uniform(-3, 3, len(k))
    up = rng.uniform(*height_m, len(k)) - ground_below_imu_m
    lla = lla_offset(traj.lla[k], np.column_stack([north, east, -up]))
    return {f"{prefix}{i:04d}": p for i, p in enumerate(lla)}


def target_ring(lla_centre, rng, n=40, radius_m=(6.0, 20.0), height_m=(-1.5, 3.0), prefix="T"):
    """``n`` surveyed targets around a parked van (walls and posts all round it): dict name -> lla."""
    angle = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(*radius_m, n)
    offset = np.column_stack([r * np.cos(angle), r * np.sin(angle), -rng.uniform(*height_m, n)])
    lla = lla_offset(np.tile(lla_centre, (n, 1)), offset)
    return {f"{prefix}{i:03d}": p for i, p in enumerate(lla)}


def ground_returns(truth, mount: Mount, times, rng, along_m=(-5.0, 5.0), across_m=(3.0, 15.0),
                   ground_below_imu_m=1.8, noise_m=0.005):
    """A scanner's returns from the road surface to the right of the van at GPS ``times`` (N,): the
    ground points' lla (N, 3) and the returns in the scanner frame (N, 3), with ranging noise."""
    from vanpos.geodesy import lla_difference_ned
    from vanpos.georef.exterior import pose_at

    n = len(times)
    lla_imu, C_nb, _, _ = pose_at(truth, times)
    offset_b = np.column_stack([rng.uniform(*along_m, n), rng.uniform(*across_m, n), np.full(n, ground_below_imu_m)])
    ground = lla_offset(lla_imu, np.einsum("nij,nj->ni", C_nb, offset_b))
    d_b = np.einsum("nji,nj->ni", C_nb, lla_difference_ned(ground, lla_imu))
    p_s = (d_b - np.asarray(mount.lever_arm_m)) @ np.asarray(mount.C_bc)  # C_bs^T (d_b - r_b)
    return ground, p_s + rng.normal(0.0, noise_m, p_s.shape)


def observe(truth, camera: CameraModel, mount: Mount, times, points, rng, sd_px=0.5, grid=None, margin_px=5.0,
            max_range_m=40.0, names=None):
    """Pixels of ``points`` (dict name -> lla) in exposures at ``times`` on the true trajectory.

    Returns (exterior orientation of the exposures (truth), observations: list of (image, time,
    point names (K,), uv (K, 2)) for every image that sees at least one point); (None, []) when there
    are no exposures or no points."""
    if len(times) == 0 or not points:
        return None, []
    eo = exterior_orientation(truth, times, mount, grid, names)
    ids = list(points)
    X = eo.grid.to_grid(np.array([points[i] for i in ids]))
    observations = []
    for k in range(len(eo.time)):
        p_c = (X - eo.xyz[k]) @ eo.C_mc[k]
        uv = camera.project(p_c)
        seen = camera.inside(uv, margin_px) & (np.linalg.norm(p_c, axis=1) < max_range_m)
        if np.any(seen):
            observations.append((eo.names[k], float(eo.time[k]), [ids[i] for i in np.flatnonzero(seen)],
                                 uv[seen] + rng.normal(0.0, sd_px, (int(seen.sum()), 2))))
    return eo, observations
