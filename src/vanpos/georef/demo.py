"""The georeferencing part of ``vanpos demo``: the built-in ``mapping-van`` scenario with a camera and
a laser scanner, every figure against the truth beside its predicted sigma.

Steps: simulate the van; integrate it (twin antennas, NHC, odometer) and smooth; simulate a right-
looking camera photographing a ring of surveyed targets while parked and road-side points while
driving, and a scanner's returns from the road-side ground; calibrate the camera's mount against the
*smoothed* trajectory; georeference every exposure (all exports and the image catalogue); intersect
the road-side points; place the laser returns and write them to LAS.
"""

import numpy as np

from vanpos.filter.integration import AidingOptions, IntegrationOptions, NonholonomicAid, OdometerAid, integrate
from vanpos.filter.options import FilterOptions
from vanpos.filter.stops import detect_stops
from vanpos.georef import export
from vanpos.georef.calibrate import boresight_error, calibrate_mount
from vanpos.georef.crs import MappingGrid
from vanpos.georef.exterior import Mount, exterior_orientation
from vanpos.georef.intersect import intersect
from vanpos.georef.exterior import AXES
from vanpos.sim import load_scenario, simulate
from vanpos.sim.cameras import ground_returns
from vanpos.simulated import dataset_inputs

NOMINAL_CAMERA_MOUNT = Mount.from_angles((0.8, 0.6, -1.9), (0.0, 0.0, 0.0), np.array(AXES["right"], float))
"""What a user would enter before calibrating: the drawing's lever arm, the nominal axes."""
SCANNER_MOUNT = Mount.from_angles((0.3, 0.0, -2.1), (0.0, 0.0, 0.0), np.eye(3))
PIXEL_SD = 0.5


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def run_georef_demo(out, seed=1, progress=print, catalogue=None):
    """Run the georeferencing demo into ``out``/georef; returns its summary. ``catalogue``: the fleet
    catalogue the images and the track go to (default ``out``/georef/catalogue.gpkg)."""
    rng = np.random.default_rng(seed + 1000)
    scenario = load_scenario("mapping-van")
    ds = simulate(scenario, np.random.default_rng(seed), seed=seed)
    truth = ds.truth
    inputs = dataset_inputs(ds, scenario)
    antennas = inputs.antennas
    stops = detect_stops(ds.gnss[antennas[0].name], ds.imu)
    aiding = AidingOptions(nonholonomic=NonholonomicAid(),
                           odometer=OdometerAid(ds.odometer, tuple(scenario.odometer.lever_arm_m)))
    result = integrate(ds.imu, antennas, stops, inputs.noise,
                       IntegrationOptions(FilterOptions("full21", inputs.gnss_error), aiding))
    smoothed = result.smoothed
    grid = MappingGrid.for_positions(truth.lla)
    t0 = truth.time[0]
    cam = ds.cameras["right"]  # the scenario's camera: its intrinsics, true mount, exposures, pixels
    camera, true_mount = cam.model, cam.mount
    names, times = cam.names, cam.times
    ring, roadside = ds.targets, ds.roadside
    obs_targets, obs_points = cam.target_observations, cam.point_observations
    eo_true = exterior_orientation(truth, times, true_mount, grid, names)
    progress("    calibrating the camera mount on the target ring (smoothed trajectory)")
    targets = dict(zip(ring, grid.to_grid(np.array(list(ring.values())))))
    cal = calibrate_mount(camera, smoothed, grid, [o for o in obs_targets if len(o[2]) >= 6], targets, PIXEL_SD)
    sd = np.sqrt(np.diag(cal.cov))
    mount = Mount(cal.mount.lever_arm_m, cal.mount.C_bc, tuple(sd[3:]), float(np.max(sd[:3])))
    calibration = {
        "images": len(cal.rms_px_per_image), "sigma0": cal.sigma0,
        "boresight_error_deg": float(np.degrees(boresight_error(mount.C_bc, true_mount.C_bc))),
        "boresight_sd_deg": np.degrees(sd[:3]).tolist(),
        "lever_error_m": (np.asarray(mount.lever_arm_m) - true_mount.lever_arm_m).tolist(),
        "lever_sd_m": sd[3:].tolist(),
        "nominal_boresight_error_deg": float(np.degrees(boresight_error(NOMINAL_CAMERA_MOUNT.C_bc,
                                                                       true_mount.C_bc)))}
    progress("    exterior orientation of every exposure, exports, image catalogue")
    eo = exterior_orientation(smoothed, times, mount, grid, names)
    folder = out / "georef"
    export.write_metashape(folder / "metashape.csv", eo)
    export.write_pix4d(folder / "pix4d.csv", eo)
    export.write_odm_geo(folder / "geo.txt", eo)
    export.write_exterior_csv(folder / "exterior.csv", eo)
    export.write_colmap(folder / "colmap", eo, camera)
    written = ["metashape.csv", "pix4d.csv", "geo.txt", "exterior.csv", "colmap/"]
    try:
        from vanpos.georef.products import write_image_catalogue

        write_image_catalogue(folder / "images.gpkg", eo, camera.name)
        written.append("images.gpkg")
    except Exception as exc:  # noqa: BLE001 - pyogrio missing: say so, keep the rest
        progress(f"    no image catalogue: {exc}")
    d_pos = eo.xyz - eo_true.xyz
    att_err = np.degrees([boresight_error(a, b) for a, b in zip(eo.C_mc, eo_true.C_mc)])
    exterior = {"position_error_rms_m": [_rms(d_pos[:, i]) for i in range(3)],
                "position_sd_rms_m": [_rms(eo.sd_xyz[:, i]) for i in range(3)],
                "attitude_error_rms_deg": _rms(att_err),
                "attitude_sd_rms_deg": _rms(np.degrees(np.linalg.norm(eo.sd_att, axis=1)))}
    progress("    the image catalogue: the drive's images and track, and a place-and-time query")
    target = catalogue if catalogue is not None else folder / "catalogue.gpkg"
    catalogue_summary = catalogue_check(target, "mapping-van", smoothed, eo, eo_true, camera.name)
    if catalogue is None:
        written.append("catalogue.gpkg")
    progress("    intersecting the road-side points")
    index = {n: k for k, n in enumerate(names)}
    views = {}
    for image, _, ids, uv in obs_points:
        for pid, p in zip(ids, uv):
            views.setdefault(pid, []).append((index[image], p))
    errors, nees, sds, intersected = [], [], [], []
    for pid, seen in views.items():
        if len(seen) < 2:
            continue
        point = intersect(eo, camera, [k for k, _ in seen], [p for _, p in seen], PIXEL_SD, name=pid)
        e = point.xyz - grid.to_grid(roadside[pid][None])[0]
        errors.append(e)
        nees.append(float(e @ np.linalg.solve(point.cov, e)))
        sds.append(np.sqrt(np.diag(point.cov)))
        intersected.append((pid, point))
    errors, sds = np.array(errors), np.array(sds)
    points = {"count": len(errors), "error_rms_m": [_rms(errors[:, i]) for i in range(3)],
              "error_rms_3d_m": _rms(np.linalg.norm(errors, axis=1)),
              "predicted_sd_rms_m": [_rms(sds[:, i]) for i in range(3)], "mean_nees": float(np.mean(nees))}
    progress("    laser returns to the grid, LAS")
    t_scan = np.sort(rng.uniform(t0 + 72.0, t0 + 250.0, 20000))
    ground, p_s = ground_returns(truth, SCANNER_MOUNT, t_scan, rng)  # 5 mm ranging noise
    from vanpos.georef.products import laser_points, write_las

    xyz, _ = laser_points(smoothed, t_scan, p_s, SCANNER_MOUNT, grid)
    laser_err = xyz - grid.to_grid(ground)
    laser = {"returns": len(t_scan), "error_rms_m": [_rms(laser_err[:, i]) for i in range(3)]}
    try:
        write_las(folder / "scanner.las", xyz, t_scan, rng.integers(0, 4000, len(t_scan)), grid)
        written.append("scanner.las")
    except Exception as exc:  # noqa: BLE001 - laspy missing
        progress(f"    no LAS: {exc}")
    from vanpos.report.georef_report import write_georef_report

    written.append("report.html")
    summary = {"scenario": "mapping-van", "grid_epsg": grid.epsg, "calibration": calibration, "exterior": exterior,
               "roadside_points": points, "laser": laser, "catalogue": catalogue_summary,
               "files": [f"georef/{w}" for w in written]}
    write_georef_report(folder / "report.html", {"outputs": written}, smoothed, grid, {camera.name: eo}, intersected,
                        {"scanner": xyz})
    return summary


QUERY_RADIUS_M = 25.0
"""Radius of the demo's catalogue query."""
QUERY_SPAN_S = 60.0
"""Half the time window of the demo's catalogue query."""


def catalogue_check(target, drive, traj, eo, eo_true, camera_name):
    """Replace ``drive`` in the catalogue ``target`` with its track (``traj``) and the images ``eo``, then
    ask it for the images within :data:`QUERY_RADIUS_M` of a point beside the road (near the middle
    exposure) in a window of ±:data:`QUERY_SPAN_S` — and count the same from the true projection
    centres ``eo_true``: the answer is right when the two sets are equal (no true centre lies closer to the
    circle than the exposures' position error)."""
    from vanpos.catalogue import DriveRecord, ImageSet, open_catalogue

    record = DriveRecord.from_trajectory(drive, "built-in scenario mapping-van", traj)
    with open_catalogue(target) as cat:
        cat.replace_drive(record, [ImageSet.from_exterior(camera_name, eo)], epsg=eo.grid.epsg)
        k = len(eo.time) // 2
        centre = eo_true.grid.to_lla(eo_true.xyz[k] + np.array([6.0, 4.0, 0.0]))[0]
        t0, t1 = eo.time[k] - QUERY_SPAN_S, eo.time[k] + QUERY_SPAN_S
        hits = cat.images_near(np.degrees(centre[0]), np.degrees(centre[1]), QUERY_RADIUS_M, t0, t1)
        point = eo_true.grid.to_grid(centre[None])[0]
        d_true = np.hypot(eo_true.xyz[:, 0] - point[0], eo_true.xyz[:, 1] - point[1])
        window = (eo_true.time >= t0) & (eo_true.time <= t1)
        expected = {n for n, d, w in zip(eo_true.names, d_true, window) if w and d <= QUERY_RADIUS_M}
        found = {h.name for h in hits if h.drive == drive}
        margin = float(np.min(np.abs(d_true[window] - QUERY_RADIUS_M))) if np.any(window) else float("nan")
        drives = len(cat.drives())
    return {"target": str(target).split("@")[-1], "drive": drive, "images": len(eo.time), "drives": drives,
            "query": {"lat_deg": float(np.degrees(centre[0])), "lon_deg": float(np.degrees(centre[1])),
                      "radius_m": QUERY_RADIUS_M, "gps_window_s": [float(t0), float(t1)]},
            "found": sorted(found), "expected_from_truth": sorted(expected), "as_truth": found == expected,
            "nearest_true_centre_to_the_circle_m": margin}


def format_georef(summary):
    """The georeferencing demo's summary as printable lines."""
    c, e, p, la, cat = (summary[k] for k in ("calibration", "exterior", "roadside_points", "laser", "catalogue"))
    return "\n".join([
        f"georeferencing ({summary['scenario']}, EPSG:{summary['grid_epsg']}): a right camera and a scanner",
        f"  mount calibration, {c['images']} images at the target ring, smoothed trajectory, 0.5 px:",
        f"    boresight error {c['boresight_error_deg']:.4f} deg (sigma {max(c['boresight_sd_deg']):.4f}); nominal "
        f"mount was {c['nominal_boresight_error_deg']:.2f} deg off",
        "    lever-arm error [cm] " + " ".join(f"{x * 100:6.2f}" for x in c["lever_error_m"])
        + "   sigma " + " ".join(f"{x * 100:5.2f}" for x in c["lever_sd_m"]),
        "  exposures: centre error RMS [m] " + " ".join(f"{x:.4f}" for x in e["position_error_rms_m"])
        + "   predicted " + " ".join(f"{x:.4f}" for x in e["position_sd_rms_m"]),
        f"             attitude error RMS {e['attitude_error_rms_deg']:.4f} deg   predicted {e['attitude_sd_rms_deg']:.4f}",
        f"  road-side points ({p['count']}, 10-30 m, 2+ images): error RMS [m] "
        + " ".join(f"{x:.4f}" for x in p["error_rms_m"]) + f"  3D {p['error_rms_3d_m']:.4f}; predicted "
        + " ".join(f"{x:.4f}" for x in p["predicted_sd_rms_m"]) + f"; mean NEES {p['mean_nees']:.2f} (3 if exact)",
        f"  laser returns ({la['returns']}): error RMS [m] " + " ".join(f"{x:.4f}" for x in la["error_rms_m"]),
        f"  catalogue: {cat['images']} images; within {cat['query']['radius_m']:.0f} m of a road-side point, "
        f"±{QUERY_SPAN_S:.0f} s: {len(cat['found'])} found, {len(cat['expected_from_truth'])} by the truth"
        f" ({'the same' if cat['as_truth'] else 'DIFFERENT'}; nearest true centre "
        f"{cat['nearest_true_centre_to_the_circle_m']:.2f} m from the circle)"])
