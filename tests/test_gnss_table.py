"""The GNSS table reader: positions (llh or ECEF), sigmas stated or assumed, velocity as NED or speed and
course, any time base; errors name the file, line and column; and `vanpos process` on such a file."""

import numpy as np
import pytest

from vanpos import geodesy
from vanpos.errors import VanposInputError
from vanpos.io.gnss_table import GnssTableFormat, read_gnss_table
from vanpos.io.nmea import SD_BY_QUALITY
from vanpos.timescale import UNIX_TO_GPS_S, gps_to_utc

GPS0 = 1_400_000_000.0  # 2024-05-19


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(str(x) for x in r) for r in rows) + "\n")
    return path


def test_llh_speed_course_unix_utc_ms_without_sigma(tmp_path):
    t = GPS0 + np.arange(5) * 0.1
    unix_ms = (gps_to_utc(t) + UNIX_TO_GPS_S) * 1e3
    rows = [(f"{ms:.0f}", 40.0 + 1e-6 * k, -105.0, 1600.0 + k, 36.0, 90.0) for k, ms in enumerate(unix_ms)]
    path = _write(tmp_path / "ublox.csv", "ms,lat,lon,alt,kmh,course", rows)
    fmt = GnssTableFormat({"time": "ms", "lat": "lat", "lon": "lon", "height": "alt", "speed": "kmh",
                           "course": "course"}, time_unit="ms", time_reference="unix_utc", speed_unit="km/h")
    sol = read_gnss_table(path, fmt)
    np.testing.assert_allclose(sol.time, t, atol=1e-3)
    np.testing.assert_allclose(np.degrees(sol.lla[:, 0]), 40.0 + 1e-6 * np.arange(5))
    np.testing.assert_allclose(sol.v_n[:, :2], np.tile([0.0, 10.0], (5, 1)), atol=1e-9)  # 36 km/h east
    assert sol.sigma_source == "assumed" and np.all(sol.quality == 5)
    np.testing.assert_allclose(np.sqrt(sol.cov_ned[:, 0, 0]), SD_BY_QUALITY[5])
    assert np.all(np.sqrt(sol.cov_v_ned[:, 2, 2]) >= 100.0)  # speed and course say nothing of the vertical


def test_ecef_ned_velocity_stated_sigmas_week_seconds(tmp_path):
    lla = np.array([[np.radians(48.0), np.radians(11.0), 500.0]] * 3)
    xyz = geodesy.lla2ecef(lla)
    rows = [(2300, 300000.0 + k, *xyz[k], 0.02, 0.02, 0.04, 1, 1.0, 2.0, -0.1) for k in range(3)]
    path = _write(tmp_path / "rtk.csv", "week,sow,x,y,z,sdn,sde,sdu,q,vn,ve,vd", rows)
    fmt = GnssTableFormat({"week": "week", "time": "sow", "x": "x", "y": "y", "z": "z", "sd_n": "sdn",
                           "sd_e": "sde", "sd_u": "sdu", "quality": "q", "vn": "vn", "ve": "ve", "vd": "vd"})
    sol = read_gnss_table(path, fmt)
    np.testing.assert_allclose(sol.lla, lla, atol=1e-9)
    assert sol.sigma_source == "stated" and np.allclose(np.sqrt(sol.cov_ned[:, 2, 2]), 0.04)
    np.testing.assert_allclose(sol.v_n[0], [1.0, 2.0, -0.1])
    assert np.all(sol.quality == 1) and sol.time[0] == pytest.approx(2300 * 604800 + 300000.0)


@pytest.mark.parametrize("change, field, message", [
    ("lat", "gnss.columns.lat", "latitude within"),
    ("sd", "gnss.columns.sd_n", "sigma > 0"),
    ("column", "gnss.columns.height", "no column 'alt'"),
])
def test_bad_tables_name_file_line_and_column(tmp_path, change, field, message):
    rows = [(300000.0 + k, 40.0, -105.0, 1600.0, 0.02) for k in range(4)]
    header = "sow,lat,lon,alt,sd"
    if change == "lat":
        rows[2] = (300002.0, 140.0, -105.0, 1600.0, 0.02)
    elif change == "sd":
        rows[1] = (300001.0, 40.0, -105.0, 1600.0, 0.0)
    else:
        header = "sow,lat,lon,height,sd"
    path = _write(tmp_path / "bad.csv", header, rows)
    fmt = GnssTableFormat({"time": "sow", "lat": "lat", "lon": "lon", "height": "alt", "sd_h": "sd"}, gps_week=2300)
    if change == "sd":
        fmt.columns = {"time": "sow", "lat": "lat", "lon": "lon", "height": "alt", "sd_n": "sd", "sd_e": "sd"}
    with pytest.raises(VanposInputError, match=message) as info:
        read_gnss_table(path, fmt)
    assert info.value.field == field and str(path) in str(info.value)
    if change != "column":
        assert info.value.line == {"lat": 4, "sd": 3}[change]


def test_vanpos_process_on_a_ublox_style_table(tmp_path):
    """The simulated van's primary antenna as a u-blox-style CSV (Unix UTC milliseconds, lat/lon/alt, speed
    and course, no sigma), one antenna: `vanpos process` reads it and the result stays near the truth."""
    from vanpos.io.trajectory_csv import read_trajectory_csv
    from vanpos.process import process_file
    from vanpos.sim import parse_scenario, simulate, write_dataset

    from .conftest import SHORT_VAN_SCENARIO, sim_imu_tables

    scenario = parse_scenario(SHORT_VAN_SCENARIO)
    ds = simulate(scenario, np.random.default_rng(3))
    folder = write_dataset(ds, tmp_path / "data")
    g = ds.gnss["primary"]
    ms = (gps_to_utc(g.time) + UNIX_TO_GPS_S) * 1e3
    speed, course = np.hypot(g.v_n[:, 0], g.v_n[:, 1]), np.degrees(np.arctan2(g.v_n[:, 1], g.v_n[:, 0]))
    rows = [(f"{ms[k]:.0f}", f"{np.degrees(g.lla[k, 0]):.9f}", f"{np.degrees(g.lla[k, 1]):.9f}", f"{g.lla[k, 2]:.3f}",
             f"{speed[k]:.3f}", f"{course[k]:.2f}", 4) for k in range(len(g))]
    _write(tmp_path / "ublox.csv", "unix_ms,lat,lon,alt,speed,course,fix", rows)
    config = tmp_path / "ublox.toml"
    config.write_text(f"""
{sim_imu_tables(folder)}[[gnss]]
name = "ublox"
file = "ublox.csv"
format = "table"
time_reference = "unix_utc"
time_unit = "ms"
columns = {{ time = "unix_ms", lat = "lat", lon = "lon", height = "alt", speed = "speed", course = "course", quality = "fix" }}
lever_arm_m = [0.0, 0.0, -1.6]
[output]
dir = "out"
report = false
""")
    log = process_file(config, progress=lambda m: None)
    smoothed = read_trajectory_csv(tmp_path / "out" / "smoothed.csv", int(ds.truth.time[0] // 604800))
    idx = np.searchsorted(ds.truth.time, smoothed.time)
    d = geodesy.lla_difference_ned(smoothed.lla, ds.truth.lla[idx])
    rms = float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))
    print(f"u-blox-style table: {log.measurements['ublox position']['used']} fixes used, model {log.gnss_model}, "
          f"smoothed horizontal RMS {rms:.3f} m")
    assert log.measurements["ublox position"]["used"] > 250 and rms < 1.0


def test_device_clock_fit_with_an_outlier():
    from vanpos.io.table import fit_device_clock

    t_gps = GPS0 + np.arange(100) * 0.1
    t_dev = 5000.0 + (t_gps - GPS0) * (1 + 250e-6)
    t_dev[40] += 0.3  # one row stamped late by a busy logger
    clock = fit_device_clock(t_dev, t_gps)
    assert clock.pairs == 99 and clock.drift == pytest.approx(1 / (1 + 250e-6) - 1, abs=1e-9)
    np.testing.assert_allclose(clock.to_gps(t_dev[[0, 99]]), t_gps[[0, 99]], atol=1e-6)


def test_imu_on_a_device_clock_mapped_through_the_gnss_rows(tmp_path):
    """An IMU table stamped only with its logger's millisecond counter (running 300 ppm fast), and a GNSS table
    stamped with both that counter and UTC: the clock is fitted and reported, and the run lands on GPS time."""
    from vanpos.io.trajectory_csv import read_trajectory_csv
    from vanpos.process import process_file
    from vanpos.sim import parse_scenario, simulate

    from .conftest import SHORT_VAN_SCENARIO

    scenario = parse_scenario(SHORT_VAN_SCENARIO)
    ds = simulate(scenario, np.random.default_rng(5))
    imu, g = ds.imu, ds.gnss["primary"]
    t0 = imu.time[0]

    def device_ms(t):
        return 1234.5 + (t - t0) * (1 + 300e-6) * 1e3

    np.savetxt(tmp_path / "imu.csv", np.column_stack([device_ms(imu.time), np.degrees(imu.omega_ib_b), imu.f_b]),
               delimiter=",", header="tick_ms,gx,gy,gz,ax,ay,az", comments="", fmt="%.6f")
    ms_utc = (gps_to_utc(g.time) + UNIX_TO_GPS_S) * 1e3
    rows = [(f"{ms_utc[k]:.0f}", f"{device_ms(g.time[k]):.3f}", f"{np.degrees(g.lla[k, 0]):.9f}",
             f"{np.degrees(g.lla[k, 1]):.9f}", f"{g.lla[k, 2]:.3f}", *(f"{v:.3f}" for v in g.v_n[k]), 0.3, 0.5)
            for k in range(len(g))]
    _write(tmp_path / "gnss.csv", "utc_ms,tick_ms,lat,lon,h,vn,ve,vd,sdh,sdu", rows)
    config = tmp_path / "device.toml"
    config.write_text("""
[imu]
file = "imu.csv"
format = "table"
time_reference = "device"
time_unit = "ms"
gyro_unit = "deg/s"
accel_unit = "m/s^2"
columns = { time = "tick_ms", gx = "gx", gy = "gy", gz = "gz", ax = "ax", ay = "ay", az = "az" }
estimate_time_offset = false
[imu.noise]
preset = "vg600ca"
[[gnss]]
name = "primary"
file = "gnss.csv"
format = "table"
time_reference = "unix_utc"
time_unit = "ms"
device_time_unit = "ms"
columns = { time = "utc_ms", device_time = "tick_ms", lat = "lat", lon = "lon", height = "h", vn = "vn", ve = "ve", vd = "vd", sd_h = "sdh", sd_u = "sdu" }
quality = 4
lever_arm_m = [0.0, 0.0, -1.6]
[output]
dir = "out"
report = false
""")
    log = process_file(config, progress=lambda m: None)
    clock = log.inputs["device_clock"]
    print(f"device clock: {clock}")
    assert clock["pairs"] == len(g) and clock["drift_ppm"] == pytest.approx(-300.0, abs=1.0)
    assert clock["residual_rms_s"] < 2e-3
    smoothed = read_trajectory_csv(tmp_path / "out" / "smoothed.csv", int(ds.truth.time[0] // 604800))
    # the IMU's stamps came back onto GPS time: the trajectory's samples sit on the true IMU grid
    near = np.searchsorted(ds.truth.time, smoothed.time[5:-5] - 0.005)
    assert np.max(np.abs(ds.truth.time[near] - smoothed.time[5:-5])) < 1e-3
    idx = np.searchsorted(ds.truth.time, smoothed.time[5:-5])
    d = geodesy.lla_difference_ned(smoothed.lla[5:-5], ds.truth.lla[idx])
    assert float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))) < 0.5


def test_a_device_clock_that_is_not_one_is_an_error():
    from vanpos.io.table import fit_device_clock

    t_gps = GPS0 + np.arange(100) * 0.1
    with pytest.raises(VanposInputError, match="wrong device_time_unit"):
        fit_device_clock(5000.0 + (t_gps - GPS0) * 1e3, t_gps)  # milliseconds read as seconds
    for at in (50, 80):  # the logger restarted its counter half-way, or near the end
        reset = 5000.0 + (t_gps - GPS0)
        reset[at:] -= 40.0
        with pytest.raises(VanposInputError, match="reset or jump"):
            fit_device_clock(reset, t_gps)


def pos_as_table(pos, csv):
    """The RTKLIB solution ``pos`` rewritten as a GNSS table (week, seconds of week, lat/lon/height, sigmas,
    quality, satellites, NED... as ENU velocity with its sigmas): the same numbers in another format. Returns
    the ``[[gnss]]`` lines that declare it."""
    from vanpos.io.rtklib_pos import read_pos
    from vanpos.timescale import week_tow

    sol = read_pos(pos)
    assert not np.any(sol.cov_ned[:, 0, 1]) and not np.any(sol.cov_v_ned[:, 0, 1])  # no cross terms to lose
    week, tow = week_tow(sol.time)
    sd, sd_v = np.sqrt(np.diagonal(sol.cov_ned, axis1=1, axis2=2)), np.sqrt(np.diagonal(sol.cov_v_ned, axis1=1, axis2=2))
    rows = [(int(week[k]), f"{tow[k]:.6f}", f"{np.degrees(sol.lla[k, 0]):.11f}", f"{np.degrees(sol.lla[k, 1]):.11f}",
             f"{sol.lla[k, 2]:.5f}", *(f"{x:.6f}" for x in sd[k]), int(sol.quality[k]), int(sol.n_sat[k]),
             f"{sol.v_n[k, 0]:.6f}", f"{sol.v_n[k, 1]:.6f}", f"{-sol.v_n[k, 2]:.6f}", *(f"{x:.6f}" for x in sd_v[k]))
            for k in range(len(sol))]
    _write(csv, "week,tow,lat,lon,h,sdn,sde,sdu,q,ns,vn,ve,vu,sdvn,sdve,sdvu", rows)
    return (f'file = "{csv}"\nformat = "table"\ncolumns = {{ week = "week", time = "tow", lat = "lat", lon = "lon", '
            'height = "h", sd_n = "sdn", sd_e = "sde", sd_u = "sdu", quality = "q", n_sat = "ns", vn = "vn", '
            've = "ve", vu = "vu", sd_vn = "sdvn", sd_ve = "sdve", sd_vu = "sdvu" }\n')


def _smoothed_difference_m(out_a, out_b, week):
    from vanpos.io.trajectory_csv import read_trajectory_csv

    a, b = (read_trajectory_csv(o / "smoothed.csv", week) for o in (out_a, out_b))
    # with the IMU time offset estimated the samples' times are the stamps less the estimate: equal to a few us
    assert len(a) == len(b) and np.max(np.abs(a.time - b.time)) < 1e-4
    lla_b = np.column_stack([np.interp(a.time, b.time, b.lla[:, i]) for i in range(3)])
    d = geodesy.lla_difference_ned(a.lla, lla_b)
    dh = np.degrees(np.angle(np.exp(1j * (a.rph - b.rph))))
    return float(np.max(np.linalg.norm(d, axis=1))), float(np.max(np.abs(dh)))


def test_the_simulated_drive_through_the_table_reader_is_the_pos_trajectory(tmp_path):
    """Both antennas of a simulated drive as tables: the same smoothed trajectory as from the .pos (1 mm)."""
    from vanpos.process import process_file
    from vanpos.sim import parse_scenario, simulate, write_dataset

    from .conftest import SHORT_VAN_SCENARIO
    from .test_process import ODOMETER, project_text

    ds = simulate(parse_scenario(SHORT_VAN_SCENARIO + ODOMETER), np.random.default_rng(21), seed=21)
    folder = write_dataset(ds, tmp_path / "data")
    text = project_text(folder, "nonholonomic = true")
    (tmp_path / "pos.toml").write_text(text.replace('dir = "out"', 'dir = "out_pos"\nreport = false'))
    for antenna in ("primary", "secondary"):
        table = pos_as_table(folder / f"gnss_{antenna}.pos", tmp_path / f"{antenna}.csv")
        text = text.replace(f'file = "{folder / f"gnss_{antenna}.pos"}"\n', table)
    (tmp_path / "table.toml").write_text(text.replace('dir = "out"', 'dir = "out_table"\nreport = false'))
    process_file(tmp_path / "pos.toml", progress=lambda m: None)
    process_file(tmp_path / "table.toml", progress=lambda m: None)
    position, attitude = _smoothed_difference_m(tmp_path / "out_pos", tmp_path / "out_table",
                                                int(ds.truth.time[0] // 604800))
    assert position < 1e-3 and attitude < 1e-4, (position, attitude)


def test_the_real_drive_through_the_table_reader_is_the_pos_trajectory(drive_0708, tmp_path):
    """The real drive's RTKLIB solution as a table: the same smoothed trajectory as from the .pos (1 mm)."""
    from pathlib import Path

    from vanpos.process import process_file

    example = (Path(__file__).parents[1] / "examples" / "drive_0708.toml").read_text()
    pos = drive_0708 / "original" / "gnss_1934_sf.pos"
    text = example.replace('file = "../../shared/data/drive_0708/', f'file = "{drive_0708}/')
    text = text.replace("report = true", "report = false")
    (tmp_path / "pos.toml").write_text(text.replace('dir = "drive_0708-out"', 'dir = "out_pos"'))
    table = pos_as_table(pos, tmp_path / "rover.csv")
    text = text.replace(f'file = "{pos}"\nformat = "rtklib"                # "rtklib" (.pos), "nmea", "kfgins"\n', table)
    assert 'format = "table"\ncolumns = { week' in text
    (tmp_path / "table.toml").write_text(text.replace('dir = "drive_0708-out"', 'dir = "out_table"'))
    log_pos = process_file(tmp_path / "pos.toml", progress=lambda m: None)
    log_table = process_file(tmp_path / "table.toml", progress=lambda m: None)
    position, attitude = _smoothed_difference_m(tmp_path / "out_pos", tmp_path / "out_table", 2374)
    print(f"real drive, .pos vs table: smoothed position differs by at most {position * 1e3:.4f} mm, attitude "
          f"{attitude:.2e} deg; verdicts {log_pos.trustworthy} / {log_table.trustworthy}")
    assert position < 1e-3 and attitude < 1e-4, (position, attitude)
