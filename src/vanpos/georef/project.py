"""The georeferencing part of the project file: cameras and scanners with their mounts, and the files
of exposure times, targets and image measurements. Read by ``vanpos georef`` and ``vanpos calibrate``;
the keys are in ``docs/georef.md``.
"""

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.georef.camera import CameraModel
from vanpos.georef.exterior import AXES, Mount
from vanpos.io.toml_table import TomlTable, read_toml
from vanpos.timescale import gps_seconds

EXPORTS = ("metashape", "pix4d", "odm", "colmap", "csv", "gpkg")


@dataclass
class CameraInput:
    """A camera of the project file: its model, mount and exposure-time file."""

    name: str
    model: CameraModel
    mount: Mount
    exposures: Path
    axes: np.ndarray
    """The nominal C_bc the boresight angles are applied on: C_bc = R(boresight) axes."""


@dataclass
class ScannerInput:
    """A laser scanner of the project file: its mount and points file."""

    name: str
    mount: Mount
    points: Path


@dataclass
class GeorefProject:
    """The georeferencing part of a project file, checked, with absolute paths."""

    path: Path
    trajectory: Path
    crs_epsg: int | None
    out: Path
    exports: tuple
    pixel_sd_px: float
    points: Path | None
    cameras: list
    scanners: list
    calibration: dict | None = field(default=None)
    trajectory_sigmas: Path | None = None
    """An SBET's smrmsg file (default: ``<stem>_smrmsg.out`` or ``smrmsg_<stem>.out`` beside it)."""
    catalogue: str | None = None
    """The fleet catalogue the images and the track are appended to: a .gpkg path or a postgresql:// URL."""
    drive: str = ""
    """The drive's id in the catalogue: the project's name."""


def _mount(sec: TomlTable, axes_default="forward", base_choices=AXES):
    """(Mount, nominal axes) from lever_arm_m, axes and boresight_rph_deg."""
    axes = sec.get("axes", str, axes_default, choices=tuple(base_choices))
    lever = sec.vector("lever_arm_m", 3, required=True)
    boresight = sec.vector("boresight_rph_deg", 3, (0.0, 0.0, 0.0))
    sd_lever = sec.vector("sd_lever_arm_m", 3, (0.0, 0.0, 0.0), nonnegative=True)
    sd_boresight = sec.get("sd_boresight_deg", float, 0.0, minimum=0.0)
    base = np.array(base_choices[axes], dtype=float)
    return Mount.from_angles(lever, boresight, base, sd_lever, sd_boresight), base


def load_georef(path) -> GeorefProject:
    """Read and check the georeferencing tables of the project file at ``path``; every mistake is a
    :class:`~vanpos.errors.VanposInputError` naming the file, the line and the key."""
    from vanpos.project import load_project

    path = Path(path)
    root = read_toml(path, "project file")
    # a file that also describes the drive is checked whole (its [output] gives the default trajectory);
    # one for georeferencing only (a trajectory from elsewhere, e.g. an SBET) needs no [imu]
    project = load_project(path) if root.has("imu") else None
    g = root.table("georef", required=True)
    trajectory = g.file("trajectory", required=project is None)
    if trajectory is None:
        trajectory = project.output.dir / "smoothed.csv"
    crs = g.get("crs_epsg", int, None, minimum=1)
    out = g.get("out", str, "georef")
    smrmsg = g.file("trajectory_sigmas", required=False)
    exports = tuple(g.get("exports", list, list(EXPORTS)))
    bad = [e for e in exports if e not in EXPORTS]
    if bad:
        raise g.error("exports", f"unknown export {bad[0]!r}; expected some of {', '.join(EXPORTS)}")
    geo = GeorefProject(path, trajectory, crs, Path(out) if Path(out).is_absolute() else path.parent / out,
                        exports, g.get("pixel_sd_px", float, 0.5, minimum=0.0, exclusive=True),
                        g.file("points", required=False), [], [])
    geo.trajectory_sigmas = smrmsg
    catalogue = g.get("catalogue", str, None)
    if catalogue is not None:
        from vanpos.catalogue import check_target

        try:
            check_target(catalogue)
        except VanposInputError as exc:
            raise g.error("catalogue", exc.reason) from None
        if "://" not in catalogue and not Path(catalogue).is_absolute():
            catalogue = str(path.parent / catalogue)
    geo.catalogue = catalogue
    geo.drive = project.name if project is not None else root.table("project").get("name", str, path.stem)
    g.done()
    for i, sec in enumerate(root.tables("camera")):
        name = sec.get("name", str, f"camera{i + 1}")
        values = {k: sec.get(k, float, required=True, minimum=0.0, exclusive=True)
                  for k in ("fx_px", "fy_px", "cx_px", "cy_px")}
        values.update({k: sec.get(k, int, required=True, minimum=1) for k in ("width_px", "height_px")})
        values.update({k: sec.get(k, float, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")})
        model = CameraModel.from_intrinsics(values, name)
        mount, base = _mount(sec)
        geo.cameras.append(CameraInput(name, model, mount, sec.file("exposures"), base))
        sec.done()
    for i, sec in enumerate(root.tables("scanner")):
        identity = {"body": np.eye(3).tolist()}
        geo.scanners.append(ScannerInput(sec.get("name", str, f"scanner{i + 1}"), _mount(sec, "body", identity)[0],
                                         sec.file("points")))
        sec.done()
    if root.has("calibration"):
        sec = root.table("calibration")
        names = [c.name for c in geo.cameras]
        geo.calibration = {"camera": sec.get("camera", str, names[0] if names else None, choices=tuple(names)),
                           "targets": sec.file("targets"), "measurements": sec.file("measurements")}
        sec.done()
    if project is None:  # a georef-only file: nothing else may be in it (load_project checked the rest)
        root.mark_used("project")
        root.done()
    if not geo.cameras and not geo.scanners:
        raise VanposInputError("no [[camera]] or [[scanner]] to georeference", path, field="camera")
    return geo


def georef_inputs(geo: GeorefProject):
    """Every file a georef run of ``geo`` reads: the project file, the trajectory (and its sigmas), the
    exposure times, the image measurements, the scanners' points, the calibration files."""
    files = [geo.path, geo.trajectory, geo.trajectory_sigmas, geo.points, *(c.exposures for c in geo.cameras),
             *(s.points for s in geo.scanners)]
    if geo.trajectory is not None and Path(geo.trajectory).suffix.lower() in (".sbet", ".out"):
        stem = Path(geo.trajectory)
        files += [stem.with_name(f"{stem.stem}_smrmsg.out"), stem.with_name(f"smrmsg_{stem.stem}.out")]
    return [f for f in files if f is not None and Path(f).is_file()]


def read_trajectory(geo: GeorefProject, gps_week):
    """The trajectory to georeference on: our trajectory CSV, an Applanix SBET (sigmas from its smrmsg
    where one is found) or a KF-GINS navigation file — by the file's extension (.csv, .sbet / .out,
    .nav / .txt)."""
    from vanpos.containers import Trajectory

    path = geo.trajectory
    suffix = path.suffix.lower()
    if suffix == ".csv":
        from vanpos.io.trajectory_csv import read_trajectory_csv

        return read_trajectory_csv(path, gps_week)
    if suffix in (".sbet", ".out"):
        from vanpos.io.sbet import read_sbet, read_smrmsg

        traj = read_sbet(path, gps_week)
        sigmas = geo.trajectory_sigmas
        if sigmas is None:
            for candidate in (path.with_name(f"{path.stem}_smrmsg.out"), path.with_name(f"smrmsg_{path.stem}.out")):
                if candidate.is_file():
                    sigmas = candidate
                    break
        if sigmas is not None:
            sd = read_smrmsg(sigmas, gps_week)
            if len(sd["time"]) != len(traj) or not np.allclose(sd["time"], traj.time):  # on the SBET's times
                sd = {k: v if k == "time" else np.column_stack([np.interp(traj.time, sd["time"], v[:, i])
                                                                for i in range(3)]) for k, v in sd.items()}
            traj = Trajectory(traj.time, traj.lla, traj.v_n, traj.rph, sd["sd_ned"], sd["sd_v_n"], sd["sd_rph"])
        return traj
    if suffix in (".nav", ".txt"):
        from vanpos.io.kfgins import read_kfgins_nav

        return read_kfgins_nav(path)
    raise VanposInputError(f"unknown trajectory format {suffix!r}: expected .csv (vanpos), .sbet / .out "
                           "(Applanix) or .nav / .txt (KF-GINS)", path, field="georef.trajectory")


def read_text_table(path, required, numeric=()):
    """Rows of a CSV with a header (strings), as dict column -> list; ``numeric`` columns as floats.
    Errors name file, line and column."""
    from vanpos.io.table import read_lines

    path = Path(path)
    rows = [row for row in csv.reader(read_lines(path)) if row and not row[0].lstrip().startswith("#")]
    if not rows:
        raise VanposInputError("empty file", path)
    header = [h.strip() for h in rows[0]]
    for name in required:
        if name not in header:
            raise VanposInputError(f"missing column '{name}' in the header row; expected {', '.join(required)}",
                                   path, 1, name)
    out = {name: [] for name in required}
    for number, row in enumerate(rows[1:], start=2):
        if len(row) < len(header):
            raise VanposInputError(f"expected {len(header)} fields, got {len(row)}", path, number)
        for name in required:
            cell = row[header.index(name)].strip()
            if name in numeric:
                try:
                    value = float(cell)
                except ValueError:
                    raise VanposInputError(f"expected a number, got {cell!r}", path, number, name) from None
                if not np.isfinite(value):
                    raise VanposInputError(f"expected a finite number, got {cell!r}", path, number, name)
                out[name].append(value)
            else:
                out[name].append(cell)
    return out


def read_exposures(path):
    """(names, GPS times) from ``image,gps_week,gps_tow_s``; a file without one exposure is an error."""
    t = read_text_table(path, ("image", "gps_week", "gps_tow_s"), ("gps_week", "gps_tow_s"))
    if not t["image"]:
        raise VanposInputError("no exposure rows (a header alone?): expected image,gps_week,gps_tow_s lines", path,
                               field="image")
    return t["image"], gps_seconds(np.array(t["gps_week"]), np.array(t["gps_tow_s"]))


def read_points_lla(path):
    """dict id -> lla (3,) from ``id,lat_deg,lon_deg,h_m`` (WGS-84, ellipsoidal height)."""
    t = read_text_table(path, ("id", "lat_deg", "lon_deg", "h_m"), ("lat_deg", "lon_deg", "h_m"))
    return {i: np.array([np.radians(a), np.radians(b), h]) for i, a, b, h in zip(t["id"], t["lat_deg"],
                                                                                   t["lon_deg"], t["h_m"])}


def read_measurements(path):
    """dict image -> (point ids, uv (K, 2)) from ``image,point,u_px,v_px``."""
    t = read_text_table(path, ("image", "point", "u_px", "v_px"), ("u_px", "v_px"))
    out = {}
    for image, point, u, v in zip(t["image"], t["point"], t["u_px"], t["v_px"]):
        ids, uv = out.setdefault(image, ([], []))
        ids.append(point)
        uv.append((u, v))
    return {k: (ids, np.array(uv)) for k, (ids, uv) in out.items()}
