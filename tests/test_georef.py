"""Direct georeferencing: the camera model, the attitude conventions (pinned by hand-worked cases),
the mapping grid's convergence, and the exterior orientation of eq. 8 against a trajectory with
known motion."""

import numpy as np
import pytest

from vanpos.containers import Trajectory
from vanpos.errors import VanposInputError
from vanpos.geodesy import lla_offset
from vanpos.georef.angles import C_ENU_NED, matrix_from_opk, matrix_from_ypr, opk_from_matrix, ypr_from_matrix
from vanpos.georef.camera import CameraModel
from vanpos.georef.crs import MappingGrid, utm_epsg
from vanpos.georef.exterior import FORWARD_CAMERA, Mount, exterior_orientation
from vanpos.rotation import mat_from_rph

CAMERA = CameraModel(1200.0, 1190.0, 960.3, 600.7, 1920, 1200, k1=-0.12, k2=0.03, p1=4e-4, p2=-2e-4, k3=-0.004)


def test_projection_by_hand_and_round_trip(rng):
    plain = CameraModel(1000.0, 1000.0, 640.0, 480.0, 1280, 960)
    np.testing.assert_allclose(plain.project([[0.0, 0.0, 5.0], [1.0, -0.5, 10.0]]), [[640, 480], [740, 430]])
    # k1 alone: x' = 0.1 -> x'' = 0.1 (1 + k1 0.01)
    k1 = CameraModel(1000.0, 1000.0, 640.0, 480.0, 1280, 960, k1=-0.2)
    assert k1.project([[1.0, 0.0, 10.0]])[0, 0] == pytest.approx(640 + 1000 * 0.1 * (1 - 0.2 * 0.01))
    uv = np.column_stack([rng.uniform(0, 1919, 200), rng.uniform(0, 1199, 200)])
    rays = CAMERA.rays(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
    np.testing.assert_allclose(CAMERA.project(rays * 7.0), uv, atol=1e-7)
    assert np.isnan(CAMERA.project([[0.0, 0.0, -1.0]])).all()  # behind the camera


def _c_in_enu(right, down, forward):
    """C_mc with the camera axes given as ENU vectors (a grid without convergence)."""
    return np.column_stack([right, down, forward]).astype(float)


HAND = [  # camera axes (right, down, forward) in ENU -> (omega, phi, kappa), (yaw, pitch, roll) [deg]
    ("down, image top north", ((1, 0, 0), (0, -1, 0), (0, 0, -1)), (0, 0, 0), (0, 0, 0)),
    ("north, horizontal, upright", ((1, 0, 0), (0, 0, -1), (0, 1, 0)), (90, 0, 0), (0, 90, 0)),
    ("east, horizontal, upright", ((0, -1, 0), (0, 0, -1), (1, 0, 0)), (90, -90, 0), (90, 90, 0)),
    ("down, image top east", ((0, -1, 0), (-1, 0, 0), (0, 0, -1)), (0, 0, -90), (90, 0, 0)),
]


@pytest.mark.parametrize("label, axes, opk, ypr", HAND, ids=[h[0] for h in HAND])
def test_attitude_conventions_by_hand(label, axes, opk, ypr):
    C = _c_in_enu(*axes)
    np.testing.assert_allclose(np.degrees(opk_from_matrix(C)), opk, atol=1e-9)
    np.testing.assert_allclose(np.degrees(ypr_from_matrix(C)), ypr, atol=1e-9)
    np.testing.assert_allclose(matrix_from_opk(np.radians(opk)), C, atol=1e-12)
    np.testing.assert_allclose(matrix_from_ypr(np.radians(ypr)), C, atol=1e-12)


def test_attitude_round_trips(rng):
    for _ in range(50):
        C = mat_from_rph(rng.uniform(-np.pi, np.pi, 3))
        np.testing.assert_allclose(matrix_from_opk(opk_from_matrix(C)), C, atol=1e-10)
        np.testing.assert_allclose(matrix_from_ypr(ypr_from_matrix(C)), C, atol=1e-10)


@pytest.mark.parametrize("side, convergence_deg", [("east", -2.1223), ("west", 2.1223)])
def test_grid_convergence_east_and_west_of_the_central_meridian(side, convergence_deg):
    """45 deg N, 3 deg east / west of UTM 18N's central meridian (75 W): true north lies
    sin(45) * 3 = 2.12 deg west / east of grid north. A camera looking true north, horizontal and
    upright, has grid yaw -2.12 / +2.12 deg, and omega-phi-kappa (90, +2.12 / -2.12, 0) (a turn about
    the vertical is phi for a camera with omega = 90); a camera looking down, top to true north, has
    kappa +2.12 / -2.12."""
    lon = -75.0 + (3.0 if side == "east" else -3.0)
    lla = np.array([[np.radians(45.0), np.radians(lon), 100.0]])
    grid = MappingGrid(32618)
    assert np.degrees(grid.convergence(lla))[0] == pytest.approx(convergence_deg, abs=1e-3)
    R = grid.rotation(lla)[0]
    north_camera = R @ _c_in_enu((1, 0, 0), (0, 0, -1), (0, 1, 0))
    yaw = np.degrees(ypr_from_matrix(north_camera))[0]
    assert (yaw + 180) % 360 - 180 == pytest.approx(convergence_deg, abs=1e-3)
    np.testing.assert_allclose(np.degrees(opk_from_matrix(north_camera)), [90, -convergence_deg, 0], atol=1e-3)
    down_camera = R @ _c_in_enu((1, 0, 0), (0, -1, 0), (0, 0, -1))
    np.testing.assert_allclose(np.degrees(opk_from_matrix(down_camera)), [0, 0, -convergence_deg], atol=1e-3)


def test_crs_choice_and_errors():
    assert utm_epsg(np.radians(40.1), np.radians(-105.15)) == 32613
    assert utm_epsg(np.radians(-33.9), np.radians(151.2)) == 32756
    with pytest.raises(VanposInputError, match="unknown EPSG code 999999"):
        MappingGrid(999999)
    with pytest.raises(VanposInputError, match="not a projected CRS"):
        MappingGrid(4326)


def _straight_turning_trajectory(sd_pos=(0.02, 0.03, 0.05), sd_att_deg=(0.01, 0.01, 0.05)):
    """Constant speed and yaw rate: a circle, sampled at 100 Hz; its exact state at any time."""
    lla0 = np.array([np.radians(40.0), np.radians(-105.0), 1600.0])
    speed, rate = 10.0, np.radians(10.0)

    def state(t):
        heading = np.radians(30.0) + rate * t
        r = speed / rate
        north = r * (np.sin(heading) - np.sin(np.radians(30.0)))
        east = -r * (np.cos(heading) - np.cos(np.radians(30.0)))
        lla = lla_offset(np.tile(lla0, (len(t), 1)), np.column_stack([north, east, np.zeros(len(t))]))
        v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.zeros(len(t))])
        rph = np.column_stack([np.full(len(t), 0.02), np.full(len(t), -0.01), heading])
        return lla, v, rph

    t = np.arange(0, 20.0, 0.01)
    lla, v, rph = state(t)
    sd = np.tile(sd_pos, (len(t), 1))
    sd_rph = np.tile(np.radians(sd_att_deg), (len(t), 1))
    return Trajectory(t, lla, v, rph, sd, sd * 0.1, sd_rph), state


def test_exterior_orientation_between_samples():
    traj, state = _straight_turning_trajectory()
    mount = Mount.from_angles((1.5, -0.3, -2.0), (0.5, -1.0, 2.0))
    t = np.array([3.3333, 7.777, 12.005])
    eo = exterior_orientation(traj, t, mount)
    lla, _, rph = state(t)
    C_nb = mat_from_rph(rph)
    expected = lla_offset(lla, C_nb @ np.asarray(mount.lever_arm_m))
    d = eo.grid.to_grid(expected) - eo.xyz
    assert np.abs(d).max() < 2e-4  # Hermite on a 10 m/s circle sampled at 100 Hz
    C_expected = eo.grid.rotation(expected) @ C_ENU_NED @ C_nb @ mount.C_bc
    assert np.abs(eo.C_mc - C_expected).max() < 1e-8  # slerp on a constant rate
    assert eo.grid.epsg == 32613
    # sigma: the lever arm (2.5 m) turns the heading sigma (0.05 deg) into ~2 mm horizontally
    assert np.all(eo.sd_xyz[:, :2] >= np.array([0.02, 0.02]) - 1e-9) and np.all(eo.sd_xyz[:, 2] >= 0.05 - 1e-9)
    with pytest.raises(VanposInputError, match="outside the trajectory") as info:
        exterior_orientation(traj, [5.0, 25.0], mount, names=["a.jpg", "b.jpg"])
    assert info.value.field == "b.jpg"


def test_forward_camera_mount_by_hand():
    """A van heading east with a forward camera: the camera looks east, horizontal, upright."""
    C_nb = mat_from_rph([0.0, 0.0, np.pi / 2])
    C_enu_c = C_ENU_NED @ C_nb @ FORWARD_CAMERA
    np.testing.assert_allclose(np.degrees(ypr_from_matrix(C_enu_c)), [90, 90, 0], atol=1e-9)


def _eo_for_exports():
    traj, _ = _straight_turning_trajectory()
    mount = Mount.from_angles((1.5, -0.3, -2.0), (0.5, -1.0, 2.0))
    return exterior_orientation(traj, np.arange(1.0, 19.0, 1.5), mount), traj, mount


def test_exports_hold_the_same_poses(tmp_path):
    from vanpos.georef.export import write_exterior_csv, write_metashape, write_odm_geo, write_pix4d

    eo, _, _ = _eo_for_exports()
    write_metashape(tmp_path / "metashape.csv", eo)
    write_pix4d(tmp_path / "pix4d.csv", eo)
    write_odm_geo(tmp_path / "geo.txt", eo)
    write_exterior_csv(tmp_path / "exterior.csv", eo)
    meta = np.loadtxt(tmp_path / "metashape.csv", delimiter=",", skiprows=2, usecols=range(1, 7))
    pix = np.loadtxt(tmp_path / "pix4d.csv", delimiter=",", skiprows=1, usecols=range(1, 7))
    geo_lines = (tmp_path / "geo.txt").read_text().splitlines()
    assert geo_lines[0] == "EPSG:32613" and geo_lines[1].split()[0] == "image_00001"
    geo = np.array([line.split()[1:7] for line in geo_lines[1:]], float)
    for table in (meta, pix, geo):
        np.testing.assert_allclose(table[:, :3], eo.xyz, atol=1e-4)
    np.testing.assert_allclose([matrix_from_ypr(np.radians(r)) for r in meta[:, 3:6]], eo.C_mc, atol=1e-6)
    np.testing.assert_allclose([matrix_from_opk(np.radians(r)) for r in pix[:, 3:6]], eo.C_mc, atol=1e-6)
    np.testing.assert_allclose([matrix_from_ypr(np.radians(r)) for r in geo[:, 3:6]], eo.C_mc, atol=1e-6)


def test_colmap_model_read_back_by_pycolmap(tmp_path):
    """The COLMAP text model, read by COLMAP's own library, gives back the same projection centres and
    projects a world point to the same pixel as our camera model (COLMAP's pixel origin is half a
    pixel off OpenCV's)."""
    pycolmap = pytest.importorskip("pycolmap")
    from vanpos.georef.export import write_colmap

    eo, _, _ = _eo_for_exports()
    write_colmap(tmp_path, eo, CAMERA)
    rec = pycolmap.Reconstruction(str(tmp_path))
    assert len(rec.images) == len(eo.names)
    for image_id, image in rec.images.items():
        k = image_id - 1
        assert image.name == eo.names[k]
        np.testing.assert_allclose(image.projection_center(), eo.xyz[k], atol=1e-5)
        point = eo.xyz[k] + eo.C_mc[k] @ np.array([0.8, -0.4, 12.0])  # 12 m in front, off axis
        ours = CAMERA.project((eo.C_mc[k].T @ (point - eo.xyz[k]))[None])[0]
        theirs = image.project_point(point)
        np.testing.assert_allclose(theirs, ours + 0.5, atol=1e-4)


def test_road_side_points_error_and_nees():
    """Road-side points 10-30 m from a side camera (looking right, as a mapping van's), each seen in 2-4
    consecutive images 5 m apart (0.5 px noise); each image's exterior orientation off by an independent
    draw of its own sigma — that of a smoothed RTK/INS trajectory (1 cm horizontal, 2 cm vertical as on
    the real drive; 0.01 / 0.01 / 0.03 deg). The error is inside 0.10 m RMS and the NEES matches the 3
    degrees of freedom of the reported covariance. With 2-5 cm per image it is 0.14 m (NEES 2.9); a
    forward camera sees the same points with little parallax (0.6 m)."""
    import dataclasses

    from vanpos.georef.intersect import intersect
    from vanpos.rotation import mat_from_rotvec

    rng = np.random.default_rng(5)
    traj, _ = _straight_turning_trajectory((0.01, 0.01, 0.02), (0.01, 0.01, 0.03))
    mount = Mount.from_angles((1.0, 0.5, -1.8), (0.0, -5.0, 90.0))  # looking right, 5 deg down
    truth = exterior_orientation(traj, np.arange(0.5, 19.5, 0.5), mount)
    estimated = dataclasses.replace(
        truth, xyz=truth.xyz + rng.normal(size=truth.xyz.shape) * truth.sd_xyz,
        C_mc=np.array([mat_from_rotvec(rng.normal(size=3) * s) @ C for s, C in zip(truth.sd_att, truth.C_mc)]))
    errors, nees = [], []
    while len(errors) < 300:
        first = int(rng.integers(0, len(truth.time) - 4))
        seen = list(range(first, first + int(rng.integers(2, 5))))
        # a point 10-30 m ahead of the first image, up to 8 m aside, near the road surface
        p_c = np.array([rng.uniform(-8, 8), rng.uniform(0.5, 2.0), rng.uniform(10, 30)])
        X = truth.xyz[first] + truth.C_mc[first] @ p_c
        uv = np.array([CAMERA.project((truth.C_mc[i].T @ (X - truth.xyz[i]))[None])[0] for i in seen])
        if not np.all(CAMERA.inside(uv)):
            continue
        uv += rng.normal(0.0, 0.5, uv.shape)
        point = intersect(estimated, CAMERA, seen, uv, sd_px=0.5, eo_errors="independent")
        e = point.xyz - X
        errors.append(e)
        nees.append(e @ np.linalg.solve(point.cov, e))
    errors = np.array(errors)
    rms = np.sqrt(np.mean(np.sum(errors ** 2, axis=1)))
    print(f"{len(errors)} points: 3D error RMS {rms:.3f} m, mean NEES {np.mean(nees):.2f} (3 expected)")
    assert rms < 0.10
    assert 2.5 < np.mean(nees) < 3.6  # 300 draws of chi2(3): mean 3 +- 0.14 (1 sigma)


def test_a_point_in_one_image_is_an_error():
    from vanpos.georef.intersect import intersect

    eo, _, _ = _eo_for_exports()
    with pytest.raises(VanposInputError, match="needs two or more") as info:
        intersect(eo, CAMERA, [3, 3], [[100.0, 200.0], [101.0, 201.0]], name="lamp post 7")
    assert info.value.field == "lamp post 7"


def test_mount_calibration_recovers_boresight_and_lever():
    """A side camera (boresight 0.8 / -4.3 / 91.2 deg, lever 1.10 / 0.62 / -1.85 m) images 80 surveyed
    targets along 20 s of driving; 0.5 px noise; the trajectory used is off by a smooth 1 cm / 0.01 deg
    (a smoothed RTK/INS trajectory's error). Resection + mount adjustment recover the boresight within
    0.05 deg and the lever arm within 2 cm, the error inside 3 sigma."""
    from vanpos.georef.calibrate import boresight_error, calibrate_mount

    rng = np.random.default_rng(11)
    traj, _ = _straight_turning_trajectory((0.01, 0.01, 0.02), (0.01, 0.01, 0.03))
    true_mount = Mount.from_angles((1.10, 0.62, -1.85), (0.8, -4.3, 91.2))
    times = np.arange(0.5, 19.5, 0.5)
    truth = exterior_orientation(traj, times, true_mount)
    grid = truth.grid
    from vanpos.sim.cameras import points_beside_path

    surveyed = points_beside_path(traj, rng, 80, prefix="T")
    targets = dict(zip(surveyed, grid.to_grid(np.array(list(surveyed.values())))))
    observations = []
    for k, t in enumerate(times):
        ids, uv = [], []
        for tid, X in targets.items():
            p = CAMERA.project((truth.C_mc[k].T @ (X - truth.xyz[k]))[None])[0]
            if CAMERA.inside(p, margin=5):
                ids.append(tid)
                uv.append(p + rng.normal(0.0, 0.5, 2))
        if len(ids) >= 8:
            observations.append((truth.names[k], t, ids, np.array(uv)))
    assert len(observations) >= 20
    # the trajectory the calibration sees: off by a smooth error
    phase = rng.uniform(0, 2 * np.pi, 6)
    wave = np.sin(2 * np.pi * traj.time[:, None] / 15.0 + phase)
    est = Trajectory(traj.time, lla_offset(traj.lla, 0.01 * wave[:, :3]), traj.v_n,
                     traj.rph + np.radians(0.01) * wave[:, 3:], traj.sd_ned, traj.sd_v_n, traj.sd_rph)
    cal = calibrate_mount(CAMERA, est, grid, observations, targets, sd_px=0.5)
    angle = np.degrees(boresight_error(cal.mount.C_bc, true_mount.C_bc))
    d_lever = np.asarray(cal.mount.lever_arm_m) - np.asarray(true_mount.lever_arm_m)
    sd = np.sqrt(np.diag(cal.cov))
    print(f"{len(observations)} images; boresight error {angle:.4f} deg (sigma {np.degrees(sd[:3]).round(4)}), "
          f"lever error {np.round(d_lever * 100, 2)} cm (sigma {np.round(sd[3:] * 100, 2)}), sigma0 {cal.sigma0:.2f}, "
          f"worst image RMS {max(cal.rms_px_per_image.values()):.2f} px")
    assert angle < 0.05 and np.all(np.abs(d_lever) < 0.02)
    err = rotvec_between(cal.mount.C_bc, true_mount.C_bc)
    assert np.all(np.abs(np.concatenate([err, d_lever])) < 3 * sd + 1e-12)
    # a target not in the surveyed list is named
    bad = [(observations[0][0], observations[0][1], ["T999"] + observations[0][2][1:], observations[0][3])]
    with pytest.raises(VanposInputError, match="'T999'") as info:
        calibrate_mount(CAMERA, est, grid, bad, targets)
    assert info.value.field == observations[0][0]


def rotvec_between(C, C_true):
    """Rotation vector of C_true^T C (the error in the rotated frame, as the adjustment's parameters)."""
    from vanpos.rotation import rotvec_from_mat

    return rotvec_from_mat(C_true.T @ C)


def test_laser_points_and_las_read_back(tmp_path):
    """Scanner returns made from known points come back to those points, and the LAS file read by
    laspy gives back the same points, times and CRS."""
    laspy = pytest.importorskip("laspy")
    from vanpos.geodesy import lla_difference_ned
    from vanpos.georef.exterior import pose_at
    from vanpos.georef.products import laser_points, write_las

    rng = np.random.default_rng(2)
    traj, _ = _straight_turning_trajectory()
    scanner = Mount.from_angles((0.4, 0.0, -2.1), (0.0, 30.0, 90.0), base=np.eye(3))
    t = np.sort(rng.uniform(0.1, 19.9, 2000))
    lla_imu, C_nb, _, _ = pose_at(traj, t)
    world = lla_offset(lla_imu, np.column_stack([rng.uniform(-20, 20, len(t)), rng.uniform(-20, 20, len(t)),
                                                 rng.uniform(-1, 3, len(t))]))
    # the scanner-frame coordinates of those points: p_s = C_bs^T (C_nb^T d_n - r_b)
    d_n = lla_difference_ned(world, lla_imu)
    p_s = np.einsum("ij,nj->ni", scanner.C_bc.T, np.einsum("nji,nj->ni", C_nb, d_n) - np.asarray(scanner.lever_arm_m))
    xyz, grid = laser_points(traj, t, p_s, scanner)
    np.testing.assert_allclose(xyz, grid.to_grid(world), atol=1e-6)
    intensity = rng.integers(0, 4000, len(t))
    write_las(tmp_path / "points.las", xyz, t, intensity, grid)
    las = laspy.read(tmp_path / "points.las")
    assert las.header.version.minor == 4 and las.header.point_format.id == 6
    np.testing.assert_allclose(np.column_stack([las.x, las.y, las.z]), xyz, atol=0.0006)
    np.testing.assert_allclose(las.gps_time + 1e9, t, atol=1e-6)
    np.testing.assert_array_equal(las.intensity, intensity)
    assert las.header.parse_crs().to_epsg() == grid.epsg


def test_image_catalogue_read_back_with_gdal(tmp_path):
    pyogrio = pytest.importorskip("pyogrio")
    from vanpos.georef.products import write_image_catalogue

    eo, _, _ = _eo_for_exports()
    write_image_catalogue(tmp_path / "images.gpkg", eo, "front")
    assert set(name for name, _ in pyogrio.list_layers(tmp_path / "images.gpkg")) == {"images", "image_views"}
    info = pyogrio.read_info(tmp_path / "images.gpkg", layer="images")
    assert info["features"] == len(eo.names) and info["crs"] == f"EPSG:{eo.grid.epsg}"
    _, _, geometry, fields = pyogrio.raw.read(tmp_path / "images.gpkg", layer="images")
    import struct

    points = np.array([struct.unpack("<BI3d", bytes(g))[2:] for g in geometry])
    np.testing.assert_allclose(points, eo.xyz, atol=1e-6)
    names = list(info["fields"])
    np.testing.assert_allclose(fields[names.index("omega_deg")], np.degrees(eo.opk[:, 0]))
    assert list(fields[names.index("name")]) == eo.names
    _, _, lines, _ = pyogrio.raw.read(tmp_path / "images.gpkg", layer="image_views")
    v = np.array([struct.unpack("<BII6d", bytes(g))[3:] for g in lines])
    np.testing.assert_allclose(v[:, 3:] - v[:, :3], 10.0 * eo.C_mc[:, :, 2], atol=1e-6)


def test_a_point_seen_by_two_cameras():
    """A stereo pair at one instant — a forward camera and one turned 40 deg right, 1 m apart — places
    points 12-20 m ahead-right of the van from a single exposure of each: depth from a 1 m base at 16 m
    with 0.3 px is ~6 cm (z^2 sigma / f b), which the covariance says (NEES ~3)."""
    from vanpos.georef.intersect import intersect

    rng = np.random.default_rng(9)
    traj, _ = _straight_turning_trajectory((0.005, 0.005, 0.01), (0.005, 0.005, 0.01))
    left = Mount.from_angles((1.5, -0.5, -1.8), (0.0, 0.0, 0.0))
    right = Mount.from_angles((1.5, 0.5, -1.8), (0.0, 0.0, 40.0))
    t = np.array([5.0, 10.0, 15.0])
    eo_l = exterior_orientation(traj, t, left, names=["L1", "L2", "L3"])
    eo_r = exterior_orientation(traj, t, right, eo_l.grid, names=["R1", "R2", "R3"])
    errors, nees = [], []
    for k in range(3):
        for _ in range(40):
            ahead = eo_l.C_mc[k] @ np.array([rng.uniform(2, 6), rng.uniform(-1, 1.5), rng.uniform(12, 20)])
            X = eo_l.xyz[k] + ahead
            uv = [CAMERA.project(((X - e.xyz[k]) @ e.C_mc[k])[None])[0] for e in (eo_l, eo_r)]
            assert all(CAMERA.inside(p)[0] for p in uv)
            point = intersect([eo_l, eo_r], [CAMERA, CAMERA], [k, k], np.array(uv) + rng.normal(0, 0.3, (2, 2)),
                              sd_px=0.3, eo_errors="none")  # the orientations here are exact
            e = point.xyz - X
            errors.append(e)
            nees.append(e @ np.linalg.solve(point.cov, e))
            assert point.images == [eo_l.names[k], eo_r.names[k]]
    rms = np.sqrt(np.mean(np.sum(np.array(errors) ** 2, axis=1)))
    print(f"stereo pair, 120 points: 3D RMS {rms:.3f} m, mean NEES {np.mean(nees):.2f}")
    assert rms < 0.15 and 2.0 < np.mean(nees) < 4.2
