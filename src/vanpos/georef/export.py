"""Exterior orientations for photogrammetry software: Metashape, Pix4D, OpenDroneMap, COLMAP, plain CSV.

Positions are the projection centres in the mapping grid (x easting, y northing [m], z ellipsoidal
height [m]); angles in degrees, in the conventions of :mod:`vanpos.georef.angles`:

* ``metashape.csv`` — Metashape's reference import: label, x, y, z, yaw, pitch, roll and their
  accuracies (position sigmas; yaw accuracy = the attitude sigma about up, pitch and roll = the
  larger of the two horizontal ones), a ``#`` comment line naming the CRS;
* ``pix4d.csv`` — Pix4D's image geolocation with orientation: imagename, X, Y, Z, Omega, Phi, Kappa,
  Accuracy_Horz, Accuracy_Vert;
* ``geo.txt`` — OpenDroneMap: the CRS (``EPSG:code``) on the first line, then
  ``image_name x y z yaw pitch roll horz_accuracy vert_accuracy``;
* COLMAP text model ``cameras.txt`` + ``images.txt`` (+ an empty ``points3D.txt``): the ``OPENCV``
  model, or ``FULL_OPENCV`` where k3 is set; the principal point moved by +0.5 px (COLMAP's pixel
  origin is the corner of the top-left pixel, OpenCV's its centre); each image's world-to-camera
  rotation (``q``, scalar first) and translation ``t = -R C`` with the world the mapping grid;
* ``exterior.csv`` — everything: name, GPS seconds of week, lat, lon, height, x, y, z, both angle
  sets, the sigmas.
"""

import numpy as np

from vanpos.georef.exterior import ExteriorOrientation
from vanpos.io.atomic import atomic_open
from vanpos.io.columns import EXTERIOR, names
from vanpos.rotation import quat_from_mat
from vanpos.timescale import SECONDS_PER_WEEK, week_tow


def _horizontal(sd):
    return np.hypot(sd[:, 0], sd[:, 1]) / np.sqrt(2.0)


def write_metashape(path, eo: ExteriorOrientation):
    """Agisoft Metashape reference CSV (label, x, y, z, yaw, pitch, roll and their accuracies)."""
    ypr = np.degrees(eo.ypr)
    sd_att = np.degrees(eo.sd_att)
    with atomic_open(path) as handle:
        handle.write(f"# vanpos exterior orientation; CRS EPSG:{eo.grid.epsg} ({eo.grid.name}); ellipsoidal heights; "
                     "yaw/pitch/roll: Metashape's reference convention (0, 0, 0 = looking down, image top north)\n")
        handle.write("label,x,y,z,yaw,pitch,roll,x_accuracy,y_accuracy,z_accuracy,yaw_accuracy,pitch_accuracy,"
                     "roll_accuracy\n")
        for k, name in enumerate(eo.names):
            tilt = max(sd_att[k, 0], sd_att[k, 1])
            handle.write(f"{name},{eo.xyz[k, 0]:.4f},{eo.xyz[k, 1]:.4f},{eo.xyz[k, 2]:.4f},{ypr[k, 0]:.6f},"
                         f"{ypr[k, 1]:.6f},{ypr[k, 2]:.6f},{eo.sd_xyz[k, 0]:.4f},{eo.sd_xyz[k, 1]:.4f},"
                         f"{eo.sd_xyz[k, 2]:.4f},{sd_att[k, 2]:.6f},{tilt:.6f},{tilt:.6f}\n")


def write_pix4d(path, eo: ExteriorOrientation):
    """Pix4D image-position file with omega, phi, kappa and horizontal / vertical accuracies."""
    opk = np.degrees(eo.opk)
    horz = _horizontal(eo.sd_xyz)
    with atomic_open(path) as handle:
        handle.write("imagename,X,Y,Z,Omega,Phi,Kappa,Accuracy_Horz,Accuracy_Vert\n")
        for k, name in enumerate(eo.names):
            handle.write(f"{name},{eo.xyz[k, 0]:.4f},{eo.xyz[k, 1]:.4f},{eo.xyz[k, 2]:.4f},{opk[k, 0]:.6f},"
                         f"{opk[k, 1]:.6f},{opk[k, 2]:.6f},{horz[k]:.4f},{eo.sd_xyz[k, 2]:.4f}\n")


def write_odm_geo(path, eo: ExteriorOrientation):
    """OpenDroneMap ``geo.txt``: EPSG code, then name x y z yaw pitch roll and accuracies per image."""
    ypr = np.degrees(eo.ypr)
    horz = _horizontal(eo.sd_xyz)
    with atomic_open(path) as handle:
        handle.write(f"EPSG:{eo.grid.epsg}\n")
        for k, name in enumerate(eo.names):
            handle.write(f"{name} {eo.xyz[k, 0]:.4f} {eo.xyz[k, 1]:.4f} {eo.xyz[k, 2]:.4f} {ypr[k, 0]:.6f} "
                         f"{ypr[k, 1]:.6f} {ypr[k, 2]:.6f} {horz[k]:.4f} {eo.sd_xyz[k, 2]:.4f}\n")


def write_colmap(folder, eo: ExteriorOrientation, camera):
    """``cameras.txt``, ``images.txt`` and an empty ``points3D.txt`` in ``folder``; one camera."""
    from pathlib import Path

    folder = Path(folder)
    c = camera
    if c.k3:
        model, params = "FULL_OPENCV", [c.fx, c.fy, c.cx + 0.5, c.cy + 0.5, c.k1, c.k2, c.p1, c.p2, c.k3, 0, 0, 0]
    else:
        model, params = "OPENCV", [c.fx, c.fy, c.cx + 0.5, c.cy + 0.5, c.k1, c.k2, c.p1, c.p2]
    with atomic_open(folder / "cameras.txt") as handle:
        handle.write("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n")
        handle.write(f"# Number of cameras: 1\n1 {model} {c.width} {c.height} "
                     + " ".join(f"{p:.12g}" for p in params) + "\n")
    R_cw = np.swapaxes(eo.C_mc, 1, 2)
    t = -np.einsum("nij,nj->ni", R_cw, eo.xyz)
    q = quat_from_mat(R_cw)
    with atomic_open(folder / "images.txt") as handle:
        handle.write("# Image list with two lines of data per image:\n"
                     "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
                     f"# Number of images: {len(eo.names)}; world = EPSG:{eo.grid.epsg} grid, ellipsoidal heights\n")
        for k, name in enumerate(eo.names):
            handle.write(f"{k + 1} " + " ".join(f"{x:.17g}" for x in q[k]) + " "
                         + " ".join(f"{x:.9f}" for x in t[k]) + f" 1 {name}\n\n")
    with atomic_open(folder / "points3D.txt") as handle:
        handle.write("# 3D point list (empty: poses only)\n")


def write_exterior_csv(path, eo: ExteriorOrientation):
    """vanpos's own exterior-orientation CSV: time, lla, grid xyz, omega-phi-kappa, yaw-pitch-roll, sigmas."""
    week0 = int(week_tow(eo.time[0])[0]) if len(eo.time) else 0
    tow = eo.time - week0 * SECONDS_PER_WEEK  # seconds of the first exposure's week (past 604800 after a rollover)
    opk, ypr = np.degrees(eo.opk), np.degrees(eo.ypr)
    sd_att = np.degrees(eo.sd_att)
    with atomic_open(path) as handle:
        weeks = f"GPS week {week0}" if len(eo.time) else "no exposures"
        handle.write(f"# CRS EPSG:{eo.grid.epsg} ({eo.grid.name}); z and h_m ellipsoidal; gps_tow_s in {weeks}\n")
        handle.write(",".join(names(EXTERIOR)) + "\n")
        for k, name in enumerate(eo.names):
            lat, lon = np.degrees(eo.lla[k, :2])
            values = [tow[k], lat, lon, eo.lla[k, 2], *eo.xyz[k], *opk[k], *ypr[k], *eo.sd_xyz[k], *sd_att[k]]
            fmt = ["%.6f", "%.10f", "%.10f", "%.4f", "%.4f", "%.4f", "%.4f"] + ["%.6f"] * 6 + ["%.4f"] * 3 + ["%.6f"] * 3
            handle.write(name + "," + ",".join(f % v for f, v in zip(fmt, values)) + "\n")
