"""A whole simulated data set: truth, ideal and corrupted IMU, GNSS antennas, odometer; files in, files out.

``write_dataset`` lays out the files a user's real data would come in::

    DIR/imu.csv              IMU increments (vanpos.io.imu_csv)
    DIR/gnss_<antenna>.pos   one RTKLIB .pos per antenna, with sigmas and velocity
    DIR/odometer.csv         distance increments (vanpos.io.odometer_csv)
    DIR/truth.csv            true trajectory at the IMU rate (vanpos.io.trajectory_csv)
    DIR/dataset.json         what the files are: rates, lever arms, IMU grade, seed, true sensor errors
"""

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vanpos.containers import ImuData, OdometerData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.atomic import atomic_open
from vanpos.io.imu_csv import read_imu_csv, write_imu_csv
from vanpos.io.odometer_csv import read_odometer_csv, write_odometer_csv
from vanpos.io.rtklib_pos import read_pos, write_pos
from vanpos.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv
from vanpos.sim.gnss import simulate_gnss
from vanpos.grades import ImuGrade, grade
from vanpos.sim.imu_errors import ImuErrors
from vanpos.sim.odometer import simulate_odometer
from vanpos.sim.scenario import Scenario, build_segments
from vanpos.rotation import mat_from_rph, rph_from_mat
from vanpos.timescale import week_tow


@dataclass
class SimulatedDataset:
    """A simulated drive: the scenario, its truth, the IMU (ideal and with its errors), GNSS per
    antenna, odometer and cameras."""

    scenario: Scenario
    truth: Trajectory
    imu_ideal: ImuData
    imu: ImuData
    imu_errors: ImuErrors
    gnss: dict
    odometer: OdometerData | None
    seed: int | None = None
    cameras: dict = field(default_factory=dict)
    """name -> :class:`SimulatedCamera`."""
    targets: dict = field(default_factory=dict)
    """Surveyed targets round the parked van: id -> lla (3,)."""
    roadside: dict = field(default_factory=dict)
    """Points beside the path: id -> lla (3,) (their truth)."""


@dataclass
class SimulatedCamera:
    """A simulated camera's model, true mount, exposures (names, GPS times) and pixel measurements of
    the targets and of the road-side points: lists of (image, time, ids (K,), uv (K, 2))."""

    model: object
    mount: object
    names: list
    times: np.ndarray
    target_observations: list
    point_observations: list


def simulate_cameras(scenario, truth, rng):
    """The scenario's cameras on the true trajectory: (cameras, targets, road-side points)."""
    from vanpos.georef.camera import CameraModel
    from vanpos.georef.exterior import Mount
    from vanpos.georef.exterior import AXES
    from vanpos.sim.cameras import observe, points_beside_path, target_ring

    segments = build_segments(scenario)
    first_static = next((i for i, seg in enumerate(scenario.segments) if seg.kind == "static"), None)
    t0 = truth.time[0]
    cameras, targets, roadside = {}, {}, {}
    for spec in scenario.cameras:
        model = CameraModel.from_intrinsics(spec.intrinsics, spec.name)
        mount = Mount.from_angles(spec.lever_arm_m, spec.boresight_rph_deg, np.array(AXES[spec.axes], float))
        parked = np.zeros(0)
        if first_static is not None and spec.targets:
            a = segments.start[first_static]
            parked = t0 + np.arange(a + 1.0, a + segments.duration[first_static] - 1.0, 1.5)
            if not targets:
                targets = target_ring(truth.lla[int(np.searchsorted(truth.time, parked[0]))], rng, spec.targets)
        speed = np.linalg.norm(truth.v_n, axis=1)
        moving = truth.time[speed > 1.0]
        driving = np.arange(moving[0], moving[-1], spec.exposure_interval_s) if len(moving) else np.zeros(0)
        if spec.roadside and not roadside and len(driving):
            k = np.searchsorted(truth.time, rng.uniform(driving[0], driving[-1], spec.roadside))
            roadside = points_beside_path(truth, rng, spec.roadside, sample=k)
        times = np.concatenate([parked, driving])
        names = [f"{spec.name}_{n:05d}.jpg" for n in range(len(times))]
        _, t_obs = observe(truth, model, mount, parked, targets, rng, spec.pixel_sd_px, names=names[:len(parked)],
                           max_range_m=spec.max_range_m)
        _, p_obs = observe(truth, model, mount, driving, roadside, rng, spec.pixel_sd_px,
                           names=names[len(parked):], max_range_m=spec.max_range_m)
        cameras[spec.name] = SimulatedCamera(model, mount, names, times, t_obs, p_obs)
    return cameras, targets, roadside


MAX_IMU_RATE_HZ = 10_000.0
"""Fastest IMU rate the simulator makes (no strapdown IMU logs faster)."""


def imu_sample_times(duration, rate_hz):
    """IMU sample times [s from start] ``k / rate_hz`` covering [0, duration]."""
    return np.arange(int(np.floor(duration * rate_hz + 1e-9)) + 1) / rate_hz


def simulate(scenario: Scenario, rng: np.random.Generator, imu_rate_hz=None, imu_grade=None,
             seed=None) -> SimulatedDataset:
    """Simulate ``scenario``; ``imu_rate_hz`` and ``imu_grade`` (a preset name or an
    :class:`~vanpos.sim.imu_errors.ImuGrade`) override the file's."""
    rate = scenario.imu.rate_hz if imu_rate_hz is None else float(imu_rate_hz)
    if not (np.isfinite(rate) and 0 < rate <= MAX_IMU_RATE_HZ):
        raise VanposInputError(f"expected an IMU rate above 0 and at most {MAX_IMU_RATE_HZ:.0f} Hz, got {imu_rate_hz}",
                               field="imu rate")
    if not isinstance(imu_grade, ImuGrade):
        imu_grade = grade(scenario.imu.grade if imu_grade is None else imu_grade)
    motion = scenario.motion()
    t = imu_sample_times(motion.duration, rate)
    gps_time0 = scenario.gps_time0
    truth = motion.trajectory(t, gps_time0)
    imu_ideal = motion.ideal_imu(t, gps_time0)
    gnss_spec, odometer_spec = scenario.gnss, scenario.odometer
    if any(scenario.imu.mount_rph_deg):
        # the IMU's axes b are the vehicle's v rotated by C_vb: it senses C_bv omega_v and C_bv f_v, its
        # attitude is C_nv C_vb, and the lever arms (given in b) point from it in v as C_vb l_b
        C_vb = mat_from_rph(np.radians(scenario.imu.mount_rph_deg))
        imu_ideal = ImuData(imu_ideal.time, imu_ideal.dtheta_b @ C_vb, imu_ideal.dv_b @ C_vb)
        rph = rph_from_mat(mat_from_rph(truth.rph) @ C_vb)
        rph[:, 2] = np.mod(rph[:, 2], 2.0 * np.pi)
        truth = Trajectory(truth.time, truth.lla, truth.v_n, rph)
        gnss_spec = replace(gnss_spec, antennas=[replace(a, lever_arm_m=C_vb @ np.asarray(a.lever_arm_m))
                                                 for a in gnss_spec.antennas])
        if odometer_spec is not None:
            odometer_spec = replace(odometer_spec, lever_arm_m=C_vb @ np.asarray(odometer_spec.lever_arm_m))
    errors = ImuErrors.draw(imu_grade, rng)
    imu = errors.apply(imu_ideal, rng)
    gnss = simulate_gnss(motion, gnss_spec, scenario.outages, rng, gps_time0)
    odometer = None if odometer_spec is None else simulate_odometer(motion, odometer_spec, gps_time0)
    ds = SimulatedDataset(scenario, truth, imu_ideal, imu, errors, gnss, odometer, seed)
    if scenario.cameras:  # drawn last: a scenario without cameras keeps its random stream
        ds.cameras, ds.targets, ds.roadside = simulate_cameras(scenario, truth, rng)
    return ds


def write_dataset(ds: SimulatedDataset, out_dir):
    """Write every file of ``ds`` into ``out_dir`` (created); each file is written atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_imu_csv(out / "imu.csv", ds.imu)
    for name, solution in ds.gnss.items():
        write_pos(out / f"gnss_{name}.pos", solution)
    if ds.odometer is not None:
        write_odometer_csv(out / "odometer.csv", ds.odometer)
    week = write_trajectory_csv(out / "truth.csv", ds.truth)
    camera_files = write_camera_files(ds, out)
    sc = ds.scenario
    e = ds.imu_errors
    manifest = {
        "scenario": sc.name,
        "seed": ds.seed,
        "gps_week": int(week),
        "start_gps_tow_s": float(week_tow(ds.truth.time[0])[1]),
        "imu": {"file": "imu.csv", "rate_hz": float(ds.imu.rate_hz), "grade": e.grade.name,
                "grade_source": e.grade.source},
        "gnss": [{"file": f"gnss_{a.name}.pos", "antenna": a.name,
                  "lever_arm_m": a.lever_arm_m.tolist()} for a in sc.gnss.antennas],
        "odometer": None if ds.odometer is None else {
            "file": "odometer.csv", "lever_arm_m": sc.odometer.lever_arm_m.tolist(),
            "true_scale_factor_error_ppm": sc.odometer.scale_factor_error_ppm},
        "truth": {"file": "truth.csv"},
        "cameras": camera_files,
        "outages_gps_tow_s": [[float(week_tow(sc.gps_time0 + start)[1]), float(week_tow(sc.gps_time0 + end)[1])]
                              for start, end in sc.outages],
        "true_imu_errors": {
            "gyro_turn_on_bias_rad_per_s": e.gyro.bias.tolist(),
            "gyro_scale_factor": e.gyro.scale_factor.tolist(),
            "gyro_misalignment_rad": e.gyro.misalignment.tolist(),
            "accel_turn_on_bias_mps2": e.accel.bias.tolist(),
            "accel_scale_factor": e.accel.scale_factor.tolist(),
            "accel_misalignment_rad": e.accel.misalignment.tolist(),
        },
    }
    with atomic_open(out / "dataset.json") as handle:
        json.dump(manifest, handle, indent=2)
    return out


def _write_rows(path, header, rows):
    with atomic_open(path) as handle:
        handle.write(",".join(header) + "\n")
        for row in rows:
            handle.write(",".join(row) + "\n")


def _write_points(path, points):
    _write_rows(path, ["id", "lat_deg", "lon_deg", "h_m"],
                [(k, f"{np.degrees(v[0]):.11f}", f"{np.degrees(v[1]):.11f}", f"{v[2]:.4f}") for k, v in points.items()])


def write_camera_files(ds: SimulatedDataset, out):
    """Per camera: exposures, target and road-side pixel measurements (points seen twice or more);
    ``targets.csv`` (the survey) and ``roadside_truth.csv``. Returns the manifest's entries."""
    entries = []
    if ds.targets:
        _write_points(out / "targets.csv", ds.targets)
    if ds.roadside:
        _write_points(out / "roadside_truth.csv", ds.roadside)
    for spec in ds.scenario.cameras:
        cam = ds.cameras[spec.name]
        week, tow = week_tow(cam.times)
        _write_rows(out / f"camera_{spec.name}_times.csv", ["image", "gps_week", "gps_tow_s"],
                    [(n, str(w), f"{t:.6f}") for n, w, t in zip(cam.names, week, tow)])

        def uv_rows(observations, min_views=1):
            views = {}
            for _, _, ids, _ in observations:
                for pid in ids:
                    views[pid] = views.get(pid, 0) + 1
            return [(img, pid, f"{u:.3f}", f"{v:.3f}") for img, _, ids, uv in observations
                    for pid, (u, v) in zip(ids, uv) if views[pid] >= min_views]

        header = ["image", "point", "u_px", "v_px"]
        _write_rows(out / f"camera_{spec.name}_targets_uv.csv", header, uv_rows(cam.target_observations))
        _write_rows(out / f"camera_{spec.name}_points_uv.csv", header, uv_rows(cam.point_observations, 2))
        entries.append({"name": spec.name, "intrinsics": spec.intrinsics, "axes": spec.axes,
                        "true_lever_arm_m": np.asarray(spec.lever_arm_m).tolist(),
                        "true_boresight_rph_deg": np.asarray(spec.boresight_rph_deg).tolist(),
                        "exposures": f"camera_{spec.name}_times.csv",
                        "target_measurements": f"camera_{spec.name}_targets_uv.csv",
                        "point_measurements": f"camera_{spec.name}_points_uv.csv"})
    return entries


def read_dataset(directory):
    """Read what :func:`write_dataset` wrote: dict with ``imu``, ``gnss`` (name -> solution),
    ``odometer``, ``truth`` and ``manifest``."""
    directory = Path(directory)
    manifest_path = directory / "dataset.json"
    if not manifest_path.is_file():
        raise VanposInputError("not a simulated data set (no dataset.json; make one with 'vanpos simulate')",
                               directory)
    manifest = json.loads(manifest_path.read_text())
    return {
        "manifest": manifest,
        "imu": read_imu_csv(directory / manifest["imu"]["file"]),
        "gnss": {g["antenna"]: read_pos(directory / g["file"]) for g in manifest["gnss"]},
        "odometer": None if manifest["odometer"] is None else read_odometer_csv(
            directory / manifest["odometer"]["file"]),
        "truth": read_trajectory_csv(directory / manifest["truth"]["file"], manifest["gps_week"]),
    }
