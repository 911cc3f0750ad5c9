"""Georeferenced products: laser points to LAS 1.4 (laspy), the image catalogue as a GeoPackage (GDAL
through pyogrio).

* **Laser points**: returns ``(time, x, y, z)`` in the scanner frame ``s`` with intensity, the scanner
  on its mount (lever ``r_b``, ``C_bs``): ``X_m = grid(r_imu(t) + C_nb(t) (r_b + C_bs p_s))`` — eq. 8
  for every return, the trajectory read at each return's own time. LAS 1.4, point format 6, 1 mm
  resolution, GPS time as adjusted standard GPS time (GPS seconds - 1e9, global-encoding bit 0 set),
  the CRS as a WKT VLR.
* **Image catalogue** (the paper's "Video GIS DB"): layer ``images`` (a 3D point per image: the
  projection centre) and layer ``image_views`` (a line from the centre along the optical axis,
  ``view_length_m`` long), both with name, GPS time, camera, omega-phi-kappa, yaw-pitch-roll and the
  sigmas, in the grid's CRS.
"""

import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.georef.crs import MappingGrid
from vanpos.georef.exterior import ExteriorOrientation, Mount, pose_at
from vanpos.io.atomic import atomic_open

ADJUSTED_GPS_OFFSET = 1e9
"""LAS adjusted standard GPS time = GPS seconds since the epoch minus 1e9."""


def laser_points(traj, time, points_s, mount: Mount, grid: MappingGrid | None = None):
    """Grid coordinates (N, 3) of scanner returns ``points_s`` (N, 3) at GPS ``time`` (N,)."""
    from vanpos.geodesy import lla_offset

    points_s = np.atleast_2d(np.asarray(points_s, dtype=float))
    lla, C_nb, _, _ = pose_at(traj, time)
    offset_b = np.asarray(mount.lever_arm_m, dtype=float) + points_s @ np.asarray(mount.C_bc).T
    lla_p = lla_offset(lla, np.einsum("nij,nj->ni", C_nb, offset_b))
    grid = MappingGrid.for_positions(lla_p) if grid is None else grid
    return grid.to_grid(lla_p), grid


def write_las(path, xyz, gps_time, intensity, grid: MappingGrid):
    """LAS 1.4 point format 6 with the grid's CRS; written to a temporary name, then renamed."""
    try:
        import laspy
    except ImportError:
        raise VanposInputError("LAS output needs laspy: pip install 'vanpos[georef]'") from None
    xyz = np.asarray(xyz, dtype=float)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets = np.floor(xyz.min(axis=0))
    header.scales = np.array([0.001, 0.001, 0.001])
    header.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    header.add_crs(grid.crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.gps_time = np.asarray(gps_time, dtype=float) - ADJUSTED_GPS_OFFSET
    las.intensity = np.clip(np.asarray(intensity), 0, 65535).astype(np.uint16)
    with atomic_open(path, "wb") as handle:
        las.write(handle)


def _wkb_point(p):
    return struct.pack("<BI3d", 1, 1001, *p)  # little-endian Point Z


def _wkb_line(a, b):
    return struct.pack("<BII6d", 1, 1002, 2, *a, *b)  # little-endian LineString Z, two vertices


def write_image_catalogue(path, eo: ExteriorOrientation, camera_name="camera", view_length_m=10.0):
    """GeoPackage with the layers ``images`` and ``image_views``; replaced as a whole."""
    try:
        from pyogrio.raw import write
    except ImportError:
        raise VanposInputError("the image catalogue needs pyogrio: pip install 'vanpos[georef]'") from None
    from vanpos.timescale import week_tow

    week, tow = week_tow(eo.time)
    opk, ypr = np.degrees(eo.opk), np.degrees(eo.ypr)
    sd_att = np.degrees(eo.sd_att)
    axis = eo.C_mc[:, :, 2]
    ends = eo.xyz + view_length_m * axis
    fields = ["name", "gps_week", "gps_tow_s", "camera", "omega_deg", "phi_deg", "kappa_deg", "yaw_deg",
              "pitch_deg", "roll_deg", "sd_x_m", "sd_y_m", "sd_z_m", "sd_east_axis_deg", "sd_north_axis_deg",
              "sd_up_axis_deg"]
    data = [np.array(eo.names, dtype=object), np.asarray(week, dtype=np.int32), tow, np.array([camera_name] * len(eo.names), dtype=object),
            *opk.T, *ypr.T, *eo.sd_xyz.T, *sd_att.T]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".gpkg", dir=path.parent)
    os.close(fd)
    os.unlink(tmp)  # GDAL creates it
    try:
        crs = f"EPSG:{eo.grid.epsg}"
        write(tmp, np.array([_wkb_point(p) for p in eo.xyz], dtype=object), data, fields, layer="images",
              driver="GPKG", geometry_type="Point Z", crs=crs)
        write(tmp, np.array([_wkb_line(a, b) for a, b in zip(eo.xyz, ends)], dtype=object), data, fields,
              layer="image_views", driver="GPKG", geometry_type="LineString Z", crs=crs, append=True)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

