"""`vanpos init`: from a drive's files to a project file that runs — on simulated data with truth (the mount
of a raw sensor-axis IMU table recovered, the trajectory right) and on the real drive; what it cannot guess
is an error naming the file."""

import re

import numpy as np
import pytest

from vanpos.errors import VanposInputError
from vanpos.init import write_init
from vanpos.process import process_file
from vanpos.rotation import mat_from_rph, rotvec_from_mat
from vanpos.sim import parse_scenario, simulate, write_dataset

from .conftest import SHORT_VAN_SCENARIO
from .test_process import ODOMETER, _errors

MOUNT = [178.0, -4.0, 180.0]
"""A sensor mounted upside down and backwards on a 4 deg wedge: sensor_to_body (roll, pitch, yaw) [deg]."""


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    ds = simulate(parse_scenario(SHORT_VAN_SCENARIO + ODOMETER, path="short-van.toml"), np.random.default_rng(11),
                  seed=11)
    folder = write_dataset(ds, tmp_path_factory.mktemp("sim"))
    # the same IMU as a logger writes it: sensor axes, deg/s and g, a header
    imu = ds.imu
    C_bs = mat_from_rph(np.radians(MOUNT))
    dt = np.diff(imu.time, prepend=imu.time[0] - (imu.time[1] - imu.time[0]))[:, None]
    rate_s = np.degrees(imu.dtheta_b / dt) @ C_bs  # v_s = C_bs^T v_b
    force_s = (imu.dv_b / dt) / 9.80665 @ C_bs
    week = np.floor(imu.time / 604800.0)
    rows = np.column_stack([week, imu.time - week * 604800.0, rate_s, force_s])
    np.savetxt(folder / "logger_imu.csv", rows, fmt=["%d", "%.4f"] + ["%.5f"] * 6, delimiter=",",
               header="gps_week,gps_tow_s,gyro_x_dps,gyro_y_dps,gyro_z_dps,acc_x_g,acc_y_g,acc_z_g", comments="")
    return folder, ds


def _mount_in(text):
    return [float(x) for x in re.search(r"sensor_to_body_rph_deg = \[([^\]]*)\]", text).group(1).split(",")]


def test_init_on_our_files_runs_and_the_trajectory_is_right(sim, tmp_path):
    folder, ds = sim
    config = tmp_path / "van.toml"
    notes, check = write_init(folder / "imu.csv", [folder / "gnss_primary.pos"], config, folder / "odometer.csv",
                              progress=lambda m: None)
    assert any("lever arm" in c for c in check)
    text = config.read_text()
    assert 'format = "vanpos"' in text and "CHECK" in text
    assert "velocity = true" in text  # the simulated velocity agrees with the positions: kept
    # the antenna is 1.6 m above the IMU in the simulation: the user's lever arm, as the file tells them to
    config.write_text(text.replace("lever_arm_m = [0.0, 0.0, 0.0]    # CHECK: IMU centre to this antenna",
                                   "lever_arm_m = [0.0, 0.0, -1.6]    # IMU centre to this antenna", 1)
                      .replace("[odometer]\n", "[odometer]\nsd_mps = 0.02\nscale_sd = 0.05\n")
                      .replace("lever_arm_m = [0.0, 0.0, 0.0]    # CHECK: IMU centre to the wheel",
                               "lever_arm_m = [-1.5, -0.8, 0.9]    # IMU centre to the wheel"))
    log = process_file(config, progress=lambda m: None)
    from vanpos.io.trajectory_csv import read_trajectory_csv

    smoothed = read_trajectory_csv(tmp_path / "van-out" / "smoothed.csv", 1170)
    _, err = _errors(smoothed, ds.truth)
    assert np.sqrt(np.mean(err ** 2)) < 0.3, np.sqrt(np.mean(err ** 2))  # DGPS-grade fixes: decimetres
    assert log.trustworthy


def test_init_recovers_the_mount_of_a_raw_sensor_table(sim, tmp_path):
    folder, ds = sim
    config = tmp_path / "logger.toml"
    notes, _ = write_init(folder / "logger_imu.csv", [folder / "gnss_primary.pos"], config, progress=lambda m: None)
    text = config.read_text()
    assert 'gyro_unit = "deg/s"' in text and 'accel_unit = "g"' in text and 'gx = "gyro_x_dps"' in text
    found = mat_from_rph(np.radians(_mount_in(text)))
    true = mat_from_rph(np.radians(MOUNT))
    error = np.degrees(rotvec_from_mat(found @ true.T))
    # levelled as the van stood (it parks level): roll and pitch off by what the accelerometer bias tilts the
    # specific force (bias / g, the levelling's limit; 0.5 deg for this grade), and 0.1 deg of noise; the forward
    # axis from the accelerations (its yaw to a few degrees: the mv state takes the rest)
    tilt = np.degrees(np.hypot(*ds.imu_errors.accel.bias[:2]) / 9.80665)
    assert np.hypot(error[0], error[1]) < tilt + 0.1 and abs(error[2]) < 3.0, (error, tilt)
    config.write_text(text.replace("lever_arm_m = [0.0, 0.0, 0.0]", "lever_arm_m = [0.0, 0.0, -1.6]", 1))
    log = process_file(config, progress=lambda m: None)
    from vanpos.io.trajectory_csv import read_trajectory_csv

    _, err = _errors(read_trajectory_csv(tmp_path / "logger-out" / "smoothed.csv", 1170), ds.truth)
    assert np.sqrt(np.mean(err ** 2)) < 0.3 and log.trustworthy


def test_init_on_the_real_drive(drive_0708, tmp_path):
    config = tmp_path / "drive.toml"
    notes, check = write_init(drive_0708 / "imu_gpst.csv", [drive_0708 / "original" / "gnss_1934_sf.pos"], config,
                              progress=lambda m: None)
    text = config.read_text()
    # the README's mount: R(0, -6.79, 5.35) R(180, 0, 180); the levelling and the forward axis found, the
    # residual 5.35 deg of yaw is not in the accelerations (the mv state's)
    readme = mat_from_rph(np.radians([0.0, -6.79, 5.35])) @ mat_from_rph(np.radians([180.0, 0.0, 180.0]))
    error = np.degrees(np.linalg.norm(rotvec_from_mat(mat_from_rph(np.radians(_mount_in(text))) @ readme.T)))
    assert error < 7.0, error
    assert "velocity = false" in text  # RTKLIB's velocity disagrees with its positions in the turns
    log = process_file(config, progress=lambda m: None)
    assert log.trustworthy and log.evaluation.smoothed.rms_not_withheld_m < 0.05
    assert abs(log.time_offset.best[1].drift_ppm - 290.0) < 60.0  # the file's README: a 1.00029 scaling


def test_what_init_cannot_guess_is_an_error(sim, tmp_path):
    folder, _ = sim
    bad = tmp_path / "odd.csv"
    bad.write_text("gps_week,gps_tow_s,p,q,r,s,t,u\n" + "".join(f"1170,{259200 + 0.02 * k:.2f},0,0,0,0,0,1\n"
                                                              for k in range(50)))
    with pytest.raises(VanposInputError, match="no column recognised for gx") as info:
        write_init(bad, [folder / "gnss_primary.pos"], tmp_path / "x.toml", progress=lambda m: None)
    assert info.value.path == str(bad)
    late = tmp_path / "late.csv"
    late.write_text("gps_week,gps_tow_s,gx,gy,gz,ax,ay,az\n" + "".join(f"1170,{400000 + 0.02 * k:.2f},0,0,0,0,0,-1\n"
                                                                     for k in range(600)))
    with pytest.raises(VanposInputError, match="share under 10 s"):
        write_init(late, [folder / "gnss_primary.pos"], tmp_path / "x.toml", progress=lambda m: None)
    (tmp_path / "x.toml").write_text("# mine")
    with pytest.raises(VanposInputError, match="exists already"):
        write_init(folder / "imu.csv", [folder / "gnss_primary.pos"], tmp_path / "x.toml", progress=lambda m: None)
    assert (tmp_path / "x.toml").read_text() == "# mine"


def test_init_reads_a_receiver_csv_and_the_project_runs(sim, tmp_path):
    """A u-blox-style GNSS CSV (Unix UTC milliseconds, lat / lon / alt, speed in km/h and course, satellites, a
    fix-type column, no sigma): init recognises its columns, says what it could not tell (the altitude's
    datum, the fix numbering), and the project it writes runs to the truth."""
    from vanpos.io.trajectory_csv import read_trajectory_csv
    from vanpos.timescale import UNIX_TO_GPS_S, gps_to_utc

    folder, ds = sim
    g = ds.gnss["primary"]
    ms = (gps_to_utc(g.time) + UNIX_TO_GPS_S) * 1e3
    speed = np.hypot(g.v_n[:, 0], g.v_n[:, 1]) * 3.6
    course = np.degrees(np.arctan2(g.v_n[:, 1], g.v_n[:, 0])) % 360.0
    rows = [f"{ms[k]:.0f},{np.degrees(g.lla[k, 0]):.9f},{np.degrees(g.lla[k, 1]):.9f},{g.lla[k, 2]:.3f},"
            f"{speed[k]:.3f},{course[k]:.2f},9,3" for k in range(len(g))]
    (tmp_path / "receiver.csv").write_text("utc_unix_ms,lat,lon,alt,speed_kmh,cog,numSV,fixType\n"
                                           + "\n".join(rows) + "\n")
    config = tmp_path / "van.toml"
    notes, check = write_init(folder / "imu.csv", [tmp_path / "receiver.csv"], config, progress=lambda m: None)
    text = config.read_text()
    assert 'format = "table"' in text and 'speed_unit = "km/h"' in text
    assert 'time = "utc_unix_ms"' in text and 'height = "alt"' in text and 'n_sat = "numSV"' in text
    assert any("'alt' is taken as the ellipsoidal height" in c for c in check)
    assert any("'fixType' is not read as the fix class" in c for c in check)
    config.write_text(text.replace("lever_arm_m = [0.0, 0.0, 0.0]    # CHECK: IMU centre to this antenna",
                                   "lever_arm_m = [0.0, 0.0, -1.6]    # IMU centre to this antenna", 1))
    process_file(config, progress=lambda m: None)
    smoothed = read_trajectory_csv(tmp_path / "van-out" / "smoothed.csv", 1170)
    _, err = _errors(smoothed, ds.truth)
    assert np.sqrt(np.mean(err ** 2)) < 1.0, np.sqrt(np.mean(err ** 2))  # no sigma stated: metres-grade at worst


def test_init_says_which_gnss_columns_it_missed(tmp_path):
    (tmp_path / "gnss.csv").write_text("time,northing,easting\n" + "\n".join(f"{i},{i},{i}" for i in range(20)) + "\n")
    from vanpos.init import _gnss

    with pytest.raises(VanposInputError, match="no lat, lon, height column recognised"):
        _gnss(tmp_path / "gnss.csv")


def test_init_says_a_course_in_radians_must_be_checked(sim, tmp_path):
    folder, ds = sim
    g = ds.gnss["primary"]
    rows = [f"{int(t // 604800)},{t % 604800:.3f},{np.degrees(g.lla[k, 0]):.9f},{np.degrees(g.lla[k, 1]):.9f},"
            f"{g.lla[k, 2]:.3f},{np.hypot(*g.v_n[k, :2]):.3f},{np.arctan2(g.v_n[k, 1], g.v_n[k, 0]) % (2 * np.pi):.4f}"
            for k, t in enumerate(g.time)]
    (tmp_path / "gnss.csv").write_text("gps_week,gps_tow_s,lat,lon,height,speed_mps,course_rad\n" + "\n".join(rows) + "\n")
    from vanpos.init import _gnss

    _, notes, _ = _gnss(tmp_path / "gnss.csv")
    assert any("CHECK: every value of the course column 'course_rad' lies within ±2π" in n for n in notes)
