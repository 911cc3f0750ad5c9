"""`vanpos calibrate` and `vanpos georef` end to end on the built-in mapping van, from the files
`vanpos simulate` writes: the drive is processed (`vanpos process`); its right camera photographed a
surveyed target ring while parked and road-side points while driving (pixels from the true trajectory
and mount, 0.5 px noise); the mount is calibrated against the *smoothed* trajectory, then the points are
intersected and a profiler's returns placed, each compared with the truth."""

import json
import subprocess
import sys

import numpy as np
import pytest

from vanpos.georef.crs import MappingGrid
from vanpos.georef.exterior import Mount
from vanpos.georef.project import AXES
from vanpos.timescale import week_tow

from .test_process import project_text


@pytest.fixture(scope="module")
def mapping_drive(tmp_path_factory):
    """The built-in mapping van (tactical IMU, RTK at 5 Hz, twin antennas, odometer, a right camera)
    simulated and written as files, its camera's exposures and pixel measurements included."""
    from vanpos.sim import load_scenario, simulate, write_dataset

    ds = simulate(load_scenario("mapping-van"), np.random.default_rng(8), seed=8)
    return write_dataset(ds, tmp_path_factory.mktemp("mapping")), ds


TRUE_LEVER = (0.85, 0.62, -1.95)
TRUE_BORESIGHT = (0.6, -3.2, 1.4)
CAMERA = dict(fx_px=1150.0, fy_px=1148.0, cx_px=962.0, cy_px=598.0, width_px=1920, height_px=1200, k1=-0.11,
              k2=0.025, p1=3e-4, p2=-1e-4, k3=0.0)


def _write_csv(path, header, rows):
    with path.open("w") as handle:
        handle.write(",".join(header) + "\n")
        for row in rows:
            handle.write(",".join(str(x) for x in row) + "\n")


def _camera_table(exposures, boresight=(0.0, 0.0, 0.0), lever=(0.8, 0.6, -1.9), sd=""):
    keys = "\n".join(f"{k} = {v}" for k, v in CAMERA.items())
    return (f'\n[[camera]]\nname = "right"\naxes = "right"\nexposures = "{exposures}"\n{keys}\n'
            f"lever_arm_m = {list(lever)}\nboresight_rph_deg = {list(boresight)}\n{sd}")


def test_calibrate_then_georeference(mapping_drive, tmp_path):
    folder, ds = mapping_drive
    rng = np.random.default_rng(21)
    truth = ds.truth
    mount = Mount.from_angles(TRUE_LEVER, TRUE_BORESIGHT, np.array(AXES["right"], float))
    grid = MappingGrid.for_positions(truth.lla)
    t0 = truth.time[0]
    roadside = ds.roadside
    exposures = folder / "camera_right_times.csv"
    text = project_text(folder, "nonholonomic = true", out="drive").replace('preset = "vg600ca"',
                                                                             'preset = "tactical"')
    text = text.replace("gnss_error_sd_m = [0.1, 0.1, 0.2]", "gnss_error_sd_m = [0.005, 0.005, 0.01]")
    # a profiler scanner's returns from the ground 3-15 m to the right (5 mm ranging noise)
    from vanpos.sim.cameras import ground_returns

    scanner = Mount.from_angles((0.3, 0.0, -2.1), (0.0, 0.0, 0.0), np.eye(3))
    t_scan = np.sort(rng.uniform(t0 + 72.0, t0 + 250.0, 3000))
    ground, p_s = ground_returns(truth, scanner, t_scan, rng)
    w_s, tow_s = week_tow(t_scan)
    _write_csv(tmp_path / "scan.csv", ["gps_week", "gps_tow_s", "x_m", "y_m", "z_m", "intensity"],
               [(w, f"{t:.6f}", f"{x:.4f}", f"{y:.4f}", f"{z:.4f}", 100) for w, t, (x, y, z) in zip(w_s, tow_s, p_s)])
    points_uv = tmp_path / "points_uv.csv"
    points_uv.write_text((folder / "camera_right_points_uv.csv").read_text())
    text += ('\n[georef]\ntrajectory = "drive/smoothed.csv"\nout = "georef"\npoints = "points_uv.csv"\n'
             + _camera_table(exposures) + f'\n[calibration]\ncamera = "right"\ntargets = "{folder / "targets.csv"}"\n'
             f'measurements = "{folder / "camera_right_targets_uv.csv"}"\n'
             '\n[[scanner]]\nname = "profiler"\npoints = "scan.csv"\nlever_arm_m = [0.3, 0.0, -2.1]\n')
    (tmp_path / "van.toml").write_text(text)

    def cli(*args):
        done = subprocess.run([sys.executable, "-m", "vanpos.cli", *args], capture_output=True, text=True,
                              cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        return done.stdout

    cli("process", "van.toml")
    printed = cli("calibrate", "van.toml")
    cal = json.loads((tmp_path / "georef" / "calibration_right.json").read_text())
    from vanpos.georef.calibrate import boresight_error

    found = Mount.from_angles(cal["lever_arm_m"], cal["boresight_rph_deg"], np.array(AXES["right"], float))
    angle = np.degrees(boresight_error(found.C_bc, mount.C_bc))
    d_lever = np.array(cal["lever_arm_m"]) - TRUE_LEVER
    print(printed)
    print(f"boresight error {angle:.4f} deg, lever error {np.round(d_lever * 100, 2)} cm")
    assert angle < 0.05 and np.all(np.abs(d_lever) < 0.02)
    # the calibrated mount into the project, then georeference
    sd = f"sd_lever_arm_m = {cal['sd_lever_arm_m']}\nsd_boresight_deg = {max(cal['sd_boresight_deg'])}\n"
    (tmp_path / "van.toml").write_text(text.replace(_camera_table(exposures),
                                                    _camera_table(exposures, tuple(cal["boresight_rph_deg"]),
                                                                  tuple(cal["lever_arm_m"]), sd)))
    cli("georef", "van.toml")
    for name in ("right/metashape.csv", "right/pix4d.csv", "right/geo.txt", "right/exterior.csv",
                 "right/colmap/images.txt", "images_right.gpkg", "points.csv"):
        assert (tmp_path / "georef" / name).is_file(), name
    laspy = pytest.importorskip("laspy")
    las = laspy.read(tmp_path / "georef" / "profiler.las")
    d = np.column_stack([las.x, las.y, las.z]) - grid.to_grid(ground)
    print(f"{len(d)} laser returns: error RMS {np.sqrt(np.mean(d ** 2, axis=0)).round(4)} m")
    assert len(d) == 3000 and np.all(np.sqrt(np.mean(d ** 2, axis=0)) < 0.03)
    np.testing.assert_allclose(las.gps_time + 1e9, t_scan, atol=1e-5)
    table = np.genfromtxt(tmp_path / "georef" / "points.csv", delimiter=",", skip_header=2, dtype=None,
                          encoding=None)
    errors, nees = [], []
    for row in table:
        pid = row[0]
        X = grid.to_grid(roadside[pid][None])[0]
        e = np.array([row[1], row[2], row[3]]) - X
        P = np.diag([row[4] ** 2, row[5] ** 2, row[6] ** 2])
        P[0, 1] = P[1, 0] = row[7]
        P[0, 2] = P[2, 0] = row[8]
        P[1, 2] = P[2, 1] = row[9]
        errors.append(e)
        nees.append(e @ np.linalg.solve(P, e))
    errors = np.array(errors)
    rms = np.sqrt(np.mean(np.sum(errors ** 2, axis=1)))
    print(f"{len(errors)} road-side points: 3D RMS {rms:.3f} m, mean NEES {np.mean(nees):.2f}")
    assert len(errors) > 50 and rms < 0.10
    # the images' EO error taken as common to a point's images (conservative: the trajectory's error over
    # seconds is partly common); taken as independent the NEES was 6.1 (overconfident)
    assert 1.0 < np.mean(nees) < 4.5
    # a trajectory from elsewhere: the same drive's SBET + smrmsg, in a file with no [imu]: the same poses
    only = ('[georef]\ntrajectory = "drive/smoothed.sbet"\nout = "from_sbet"\nexports = ["csv"]\n'
            + _camera_table(exposures, tuple(cal["boresight_rph_deg"]), tuple(cal["lever_arm_m"]), sd))
    (tmp_path / "sbet.toml").write_text(only)
    cli("georef", "sbet.toml")
    a = np.genfromtxt(tmp_path / "georef" / "right" / "exterior.csv", delimiter=",", skip_header=2)[:, 5:14]
    b = np.genfromtxt(tmp_path / "from_sbet" / "right" / "exterior.csv", delimiter=",", skip_header=2)[:, 5:14]
    np.testing.assert_allclose(b[:, :3], a[:, :3], atol=2e-4)  # centres; the CSV keeps 1e-11 deg, the SBET all
    np.testing.assert_allclose(b[:, 3:], a[:, 3:], atol=2e-5)  # OPK and YPR [deg]
    # a scanner alone on the SBET: the week comes from the returns
    (tmp_path / "scan_only.toml").write_text('[georef]\ntrajectory = "drive/smoothed.sbet"\nout = "scan_only"\n'
                                             '[[scanner]]\nname = "profiler"\npoints = "scan.csv"\n'
                                             'lever_arm_m = [0.3, 0.0, -2.1]\n')
    cli("georef", "scan_only.toml")
    las2 = laspy.read(tmp_path / "scan_only" / "profiler.las")
    np.testing.assert_allclose(np.column_stack([las2.x, las2.y, las2.z]), np.column_stack([las.x, las.y, las.z]),
                               atol=2e-3)
    # a point seen in one image only is an error naming it
    lines = (tmp_path / "points_uv.csv").read_text().splitlines()
    (tmp_path / "points_uv.csv").write_text("\n".join(lines[:1] + ["right_00030.jpg,lonely,100.0,200.0"]) + "\n")
    done = subprocess.run([sys.executable, "-m", "vanpos.cli", "intersect", "van.toml"], capture_output=True,
                          text=True, cwd=tmp_path)
    assert done.returncode == 2 and "'lonely'" in done.stderr and "two or more" in done.stderr


def test_axes_are_rotations():
    for name, m in AXES.items():
        assert np.allclose(np.array(m) @ np.array(m).T, np.eye(3)) and np.linalg.det(m) == pytest.approx(1), name


def test_simulated_camera_files(tmp_path):
    """`vanpos simulate mapping-van` writes the camera's exposures and pixel measurements; the pixels
    agree with the truth to the declared 0.5 px noise."""
    from vanpos.cli import main
    from vanpos.georef.exterior import exterior_orientation
    from vanpos.georef.project import read_exposures, read_measurements, read_points_lla
    from vanpos.sim import read_dataset

    assert main(["simulate", "mapping-van", "--out", str(tmp_path)]) == 0
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    (cam,) = manifest["cameras"]
    assert cam["true_boresight_rph_deg"] == [0.6, -3.2, 1.4] and cam["axes"] == "right"
    truth = read_dataset(tmp_path)["truth"]
    names, times = read_exposures(tmp_path / cam["exposures"])
    i = cam["intrinsics"]
    from vanpos.georef.camera import CameraModel

    model = CameraModel.from_intrinsics(i)
    mount = Mount.from_angles(cam["true_lever_arm_m"], cam["true_boresight_rph_deg"], np.array(AXES["right"], float))
    eo = exterior_orientation(truth, times, mount, names=names)
    targets = read_points_lla(tmp_path / "targets.csv")
    index = {n: k for k, n in enumerate(names)}
    residuals = []
    for image, (ids, uv) in read_measurements(tmp_path / cam["target_measurements"]).items():
        k = index[image]
        X = eo.grid.to_grid(np.array([targets[t] for t in ids]))
        residuals.append(uv - model.project((X - eo.xyz[k]) @ eo.C_mc[k]))
    residuals = np.concatenate(residuals)
    assert len(residuals) > 300 and 0.4 < np.std(residuals) < 0.6
    assert (tmp_path / cam["point_measurements"]).stat().st_size > 1000


def test_georef_project_errors_name_the_key(tmp_path):
    from vanpos.errors import VanposInputError
    from vanpos.georef.project import load_georef

    cases = [
        ('[georef]\ntrajectory = "x.sbet"\n[[cameras]]\nname = "a"\n', "cameras", "unknown key"),
        ('[georef]\n[[scanner]]\npoints = "s.csv"\nlever_arm_m = [0, 0, 0]\n', "georef.trajectory", "missing"),
        ('[georef]\ntrajectory = "x.sbet"\nexports = ["kml"]\n[[scanner]]\npoints = "s.csv"\nlever_arm_m = [0, 0, 0]\n',
         "georef.exports", "unknown export"),
        ('[georef]\ntrajectory = "x.sbet"\n[[camera]]\nexposures = "t.csv"\nfx_px = 1000.0\nfy_px = 1000.0\n'
         'cx_px = 500.0\ncy_px = 400.0\nwidth_px = 1000\nheight_px = 800\naxes = "up"\nlever_arm_m = [0, 0, 0]\n',
         "camera[0].axes", "expected one of"),
    ]
    for text, field, message in cases:
        path = tmp_path / "g.toml"
        path.write_text(text)
        with pytest.raises(VanposInputError, match=message) as info:
            load_georef(path)
        assert info.value.field == field, (field, info.value)


def test_an_exposure_file_with_a_header_only_is_an_error(tmp_path):
    from vanpos.errors import VanposInputError
    from vanpos.georef.project import read_exposures

    path = tmp_path / "exposures.csv"
    path.write_text("image,gps_week,gps_tow_s\n")
    with pytest.raises(VanposInputError, match="no exposure rows") as info:
        read_exposures(path)
    assert str(path) in str(info.value)


def test_a_batch_drive_with_a_camera_is_georeferenced_into_the_catalogue(mapping_drive, tmp_path):
    """`vanpos batch` on the mapping van's project with its camera (the true mount): the drive's folder, its
    georef folder beside it, and every exposure in the catalogue, found near its true place."""
    pytest.importorskip("distributed")
    from vanpos.batch import run_batch
    from vanpos.catalogue import open_catalogue
    from vanpos.georef.exterior import exterior_orientation

    folder, ds = mapping_drive
    exposures = folder / "camera_right_times.csv"
    text = project_text(folder, "nonholonomic = true", out="drive").replace('preset = "vg600ca"',
                                                                             'preset = "tactical"')
    text = text.replace("gnss_error_sd_m = [0.1, 0.1, 0.2]", "gnss_error_sd_m = [0.005, 0.005, 0.01]")
    text = text.replace('name = "sim"', 'name = "mapping"')
    text += '\n[georef]\nexports = ["csv"]\n' + _camera_table(exposures, TRUE_BORESIGHT, TRUE_LEVER)
    (tmp_path / "mapping.toml").write_text(text)
    catalogue = tmp_path / "fleet.gpkg"
    rows = run_batch([tmp_path / "mapping.toml"], tmp_path / "out", workers=1, catalogue=str(catalogue),
                     progress=lambda m: None)
    assert [(r["drive"], r["status"]) for r in rows] == [("mapping", "done")], rows
    cam = ds.cameras["right"]
    assert rows[0]["images"] == len(cam.names)
    assert (tmp_path / "out" / "mapping" / "smoothed.csv").is_file()
    assert (tmp_path / "out" / "mapping.georef" / "right" / "exterior.csv").is_file()
    grid = MappingGrid.for_positions(ds.truth.lla)
    true_eo = exterior_orientation(ds.truth, cam.times, Mount.from_angles(TRUE_LEVER, TRUE_BORESIGHT,
                                                                           np.array(AXES["right"], float)),
                                   grid, cam.names)
    k = len(cam.names) // 2
    lat, lon = np.degrees(grid.to_lla(true_eo.xyz[k][None])[0, :2])
    with open_catalogue(catalogue) as cat:
        assert [d["images"] for d in cat.drives()] == [len(cam.names)]
        hits = cat.images_near(lat, lon, 0.5, cam.times[k] - 1.0, cam.times[k] + 1.0)
    assert [h.name for h in hits] == [cam.names[k]] and hits[0].distance_m < 0.05  # centimetres from the truth
    again = run_batch([tmp_path / "mapping.toml"], tmp_path / "out", workers=1, catalogue=str(catalogue),
                      progress=lambda m: None)
    assert again[0]["status"] == "skipped" and again[0]["images"] == len(cam.names)
