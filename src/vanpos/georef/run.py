"""``vanpos georef`` and ``vanpos calibrate``: the project file's cameras and scanners on the trajectory.

georef: for each camera, the exterior orientation of every exposure (eq. 8) and the exports chosen;
the image catalogue (GeoPackage) of all cameras; object points from image measurements (``points``:
``image,point,u_px,v_px``) by intersection with their covariance (``points.csv``); each scanner's
returns to LAS; ``georef.json`` lists the set (files, sizes, SHA-256), which replaces the folder's
previous one as a whole (:mod:`vanpos.io.outputset`). calibrate: boresight and lever arm of one camera from surveyed targets.
"""

import json
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.georef.crs import MappingGrid
from vanpos.georef.project import load_georef, read_exposures, read_measurements, read_points_lla, read_trajectory
from vanpos.io.atomic import atomic_open
from vanpos.io.columns import POINTS, names as column_names
from vanpos.io.csv_table import read_numeric_csv
from vanpos.timescale import SECONDS_PER_WEEK, gps_seconds


SCAN_COLUMNS = ("gps_week", "gps_tow_s", "x_m", "y_m", "z_m")


def run_georef(config, out=None, progress=print, only_points=False, catalogue=None, trajectory=None):
    """``vanpos georef CONFIG``: every exposure's exterior orientation and its exports, the image
    catalogue, object points and laser returns of the project file ``config``, into ``out``;
    ``only_points``: object points only (``vanpos intersect``). ``catalogue`` (default ``georef.catalogue``):
    the fleet catalogue (:mod:`vanpos.catalogue`) the images and the track are appended to;
    ``trajectory`` overrides ``georef.trajectory``. Returns the run's summary."""
    from vanpos.georef import export
    from vanpos.georef.exterior import exterior_orientation
    from vanpos.georef.intersect import intersect

    geo = load_georef(config)
    if trajectory is not None:
        geo.trajectory = Path(trajectory)
    if catalogue is not None:
        from vanpos.catalogue import check_target

        geo.catalogue = check_target(catalogue, "--catalogue")
    if only_points:
        if geo.points is None:
            raise VanposInputError("no image measurements to intersect (georef.points)", geo.path, field="georef.points")
        geo.exports, geo.scanners = (), []
    from vanpos.georef.project import georef_inputs
    from vanpos.io.outputset import OutputSet, input_checksums

    checksums = input_checksums(georef_inputs(geo))
    target = Path(out) if out is not None else geo.out
    with OutputSet(target, "georef.json", field="--out" if out is not None else "georef.out",
                   keep=("calibration_*.json",)) as outputs:
        summary, traj, eos = _georef(geo, outputs.staging, progress, export, exterior_orientation, intersect)
        if geo.catalogue is not None and not only_points:
            summary["catalogue"] = append_to_catalogue(geo, traj, eos, progress)
        entries = outputs.entries(summary["outputs"])
        summary["outputs"] = [e["file"] for e in entries]
        import vanpos

        manifest = {"summary": {k: v for k, v in summary.items() if k != "outputs"}, "outputs": entries,
                    "vanpos_version": vanpos.__version__, "inputs_sha256": checksums()}
        with atomic_open(outputs.path("georef.json")) as handle:
            json.dump(manifest, handle, indent=1)
        outputs.commit()
    return summary


def _georef(geo, out, progress, export, exterior_orientation, intersect):
    exposures = {cam.name: read_exposures(cam.exposures) for cam in geo.cameras}
    returns = {sc.name: read_numeric_csv(sc.points, SCAN_COLUMNS, ("intensity",)) for sc in geo.scanners}
    # the trajectory's GPS week (its files count seconds of week): that of the first exposure or return
    first = [t[0] for _, t in exposures.values()] + [gps_seconds(r["gps_week"][0], r["gps_tow_s"][0])
                                                     for r in returns.values()]
    traj = read_trajectory(geo, int(first[0] // SECONDS_PER_WEEK) if first else 0)
    grid = MappingGrid.for_positions(traj.lla, geo.crs_epsg)
    progress(f"georeferencing on {geo.trajectory.name} ({len(traj)} samples), grid EPSG:{grid.epsg} ({grid.name})")
    written, eos = [], {}
    for cam in geo.cameras:
        names, times = exposures[cam.name]
        eo = exterior_orientation(traj, times, cam.mount, grid, names)
        eos[cam.name] = (eo, cam)
        folder = out / cam.name
        writers = {"metashape": (export.write_metashape, "metashape.csv"), "pix4d": (export.write_pix4d, "pix4d.csv"),
                   "odm": (export.write_odm_geo, "geo.txt"), "csv": (export.write_exterior_csv, "exterior.csv")}
        for key in geo.exports:
            if key in writers:
                fn, name = writers[key]
                fn(folder / name, eo)
                written.append(f"{cam.name}/{name}")
        if "colmap" in geo.exports:
            export.write_colmap(folder / "colmap", eo, cam.model)
            written.append(f"{cam.name}/colmap/")
        progress(f"  {cam.name}: {len(names)} exposures")
    if "gpkg" in geo.exports and eos:
        from vanpos.georef.products import write_image_catalogue

        for name, (eo, cam) in eos.items():
            write_image_catalogue(out / f"images_{name}.gpkg", eo, name)
            written.append(f"images_{name}.gpkg")
    summary = {"grid_epsg": grid.epsg, "images": int(sum(len(e[0].time) for e in eos.values())), "outputs": written}
    rows, laser = [], {}
    if geo.points is not None:
        measured = read_measurements(geo.points)
        by_point = {}
        for image, (ids, uv) in measured.items():
            for pid, p in zip(ids, uv):
                by_point.setdefault(pid, []).append((image, p))
        index = {}
        for cam_name, (eo, cam) in eos.items():
            for k, n in enumerate(eo.names):
                index[n] = (cam_name, k)
        for pid, seen in by_point.items():
            unknown = [img for img, _ in seen if img not in index]
            if unknown:
                raise VanposInputError(f"image {unknown[0]!r} is not among the exposures", geo.points, field=pid)
            views = [eos[index[img][0]] for img, _ in seen]  # (eo, camera) per observation, any camera
            point = intersect([v[0] for v in views], [v[1].model for v in views], [index[img][1] for img, _ in seen],
                              [p for _, p in seen], geo.pixel_sd_px, name=pid)
            rows.append((pid, point))
        with atomic_open(out / "points.csv") as handle:
            handle.write(f"# EPSG:{grid.epsg}; z ellipsoidal; covariance from pixel noise and exterior-orientation sigma\n")
            handle.write(",".join(column_names(POINTS)) + "\n")
            for pid, p in rows:
                sd = np.sqrt(np.diag(p.cov))
                rms = float(np.sqrt(np.mean(p.residuals_px ** 2)))
                handle.write(f"{pid},{p.xyz[0]:.4f},{p.xyz[1]:.4f},{p.xyz[2]:.4f},{sd[0]:.4f},{sd[1]:.4f},{sd[2]:.4f},"
                             f"{p.cov[0, 1]:.6e},{p.cov[0, 2]:.6e},{p.cov[1, 2]:.6e},{len(p.images)},{rms:.3f}\n")
        written.append("points.csv")
        summary["points"] = len(rows)
    for sc in geo.scanners:
        from vanpos.georef.products import laser_points, write_las

        table = returns[sc.name]
        t = gps_seconds(table["gps_week"], table["gps_tow_s"])
        xyz, _ = laser_points(traj, t, np.column_stack([table["x_m"], table["y_m"], table["z_m"]]), sc.mount, grid)
        write_las(out / f"{sc.name}.las", xyz, t, table.get("intensity", np.zeros(len(t))), grid)
        laser[sc.name] = xyz
        written.append(f"{sc.name}.las")
        progress(f"  {sc.name}: {len(t)} returns")
    from vanpos.report.georef_report import write_georef_report

    written.append("report.html")
    summary["outputs"] = written
    write_georef_report(out / "report.html", summary, traj, grid, {k: v[0] for k, v in eos.items()}, rows, laser)
    return summary, traj, {k: v[0] for k, v in eos.items()}


def append_to_catalogue(geo, traj, eos, progress=print):
    """Replace the drive ``geo.drive``'s rows of the catalogue ``geo.catalogue`` with its track (from
    ``traj``) and the exposures ``eos`` (camera name -> ExteriorOrientation); returns what was written."""
    from vanpos.catalogue import DriveRecord, ImageSet, catalogue_label, open_catalogue

    verdict = ""
    log = Path(geo.trajectory).parent / "log.json"  # a vanpos run's folder: its verdict
    if log.is_file():
        try:
            trustworthy = json.loads(log.read_text()).get("trustworthy")
            verdict = {True: "trustworthy", False: "not trustworthy"}.get(trustworthy, "")
        except (OSError, ValueError):
            verdict = ""
    record = DriveRecord.from_trajectory(geo.drive, geo.path, traj, verdict)
    images = [ImageSet.from_exterior(name, eo) for name, eo in eos.items()]
    with open_catalogue(geo.catalogue) as cat:
        cat.replace_drive(record, images)
        epsg = cat.epsg
    count = sum(len(s.names) for s in images)
    progress(f"  catalogue {catalogue_label(geo.catalogue)}: drive {geo.drive!r} replaced, {count} images (EPSG:{epsg})")
    return {"drive": geo.drive, "images": count, "epsg": epsg, "target": catalogue_label(geo.catalogue)}


def run_calibrate(config, out=None, progress=print):
    """``vanpos calibrate``: estimate the mount of the project's calibration camera from its targets and
    image measurements; writes and returns the result (boresight, lever arm, sigmas, residuals)."""
    from vanpos.georef.calibrate import calibrate_mount

    geo = load_georef(config)
    if geo.calibration is None:
        raise VanposInputError("no [calibration] table (camera, targets, measurements)", geo.path, field="calibration")
    cal_in = geo.calibration
    cam = next(c for c in geo.cameras if c.name == cal_in["camera"])
    names, times = read_exposures(cam.exposures)
    traj = read_trajectory(geo, int(times[0] // SECONDS_PER_WEEK))
    grid = MappingGrid.for_positions(traj.lla, geo.crs_epsg)
    surveyed = read_points_lla(cal_in["targets"])
    targets = dict(zip(surveyed, grid.to_grid(np.array(list(surveyed.values())))))
    measured = read_measurements(cal_in["measurements"])
    time_of = dict(zip(names, times))
    observations = []
    for image, (ids, uv) in measured.items():
        if image not in time_of:
            raise VanposInputError(f"image {image!r} has no exposure time in {cam.exposures.name}",
                                   cal_in["measurements"], field=image)
        if len(ids) >= 6:
            observations.append((image, time_of[image], ids, uv))
    progress(f"calibrating {cam.name}: {len(observations)} images with 6 or more targets")
    cal = calibrate_mount(cam.model, traj, grid, observations, targets, geo.pixel_sd_px)
    from vanpos.rotation import rph_from_mat

    boresight = np.degrees(rph_from_mat(cal.mount.C_bc @ cam.axes.T))  # C_bc = R(boresight) axes
    boresight[2] = (boresight[2] + 180) % 360 - 180
    sd = np.sqrt(np.diag(cal.cov))
    result = {"camera": cam.name, "lever_arm_m": list(cal.mount.lever_arm_m), "sd_lever_arm_m": sd[3:].tolist(),
              "boresight_rph_deg": boresight.tolist(), "sd_boresight_deg": np.degrees(sd[:3]).tolist(),
              "sigma0": cal.sigma0, "rms_px_per_image": cal.rms_px_per_image, "images": len(observations)}
    out = Path(out) if out is not None else geo.out
    with atomic_open(out / f"calibration_{cam.name}.json") as handle:
        json.dump(result, handle, indent=1)
    return result

