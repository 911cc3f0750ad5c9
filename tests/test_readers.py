"""Readers of other programs' files: RTKLIB .pos in every mode, IMU tables with declared units, axes
and time scales, KF-GINS text files, NMEA 0183 — on spec-exact samples and the real drive; bad input
is an error naming file, line and field, or a repair that is reported."""

import struct

import numpy as np
import pytest

from vanpos import geodesy
from vanpos.containers import ImuData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.imu_csv import ImuTableFormat, read_imu_table
from vanpos.io.kfgins import read_kfgins_gnss, read_kfgins_imu, read_kfgins_nav, write_kfgins_gnss, \
    write_kfgins_imu, write_kfgins_nav
from vanpos.io.nmea import read_nmea
from vanpos.io.rtklib_pos import read_pos
from vanpos.io.table import Repairs
from vanpos.rotation import mat_from_rph
from vanpos.timescale import gps_seconds, gps_seconds_from_calendar, utc_to_gps

# --- RTKLIB .pos -----------------------------------------------------------------------------------

LLH_HEADER = ("%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)"
              "  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n")
LLH_LINE = ("2025/07/08 19:34:18.499   40.096626800 -105.147448300  1601.4740   1  21   0.0300   0.0400   0.0500"
            "   0.0200  -0.0100   0.0000   0.00    0.0\n")


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_pos_llh_utc_and_cross_terms(tmp_path):
    sol = read_pos(_write(tmp_path, "a.pos", LLH_HEADER.replace("GPST", "UTC ") + LLH_LINE))
    t = gps_seconds_from_calendar(np.array(["2025/07/08"]), np.array(["19:34:18.499"]))[0]
    assert sol.time[0] == pytest.approx(t + 18.0)  # GPST - UTC = 18 s in 2025
    cov = sol.cov_ned[0]
    # sdne = 0.02 -> cov_ne = +0.0004; sdeu = -0.01 -> cov_eu = -0.0001, so cov_ed = +0.0001
    np.testing.assert_allclose(np.diag(cov), [0.03 ** 2, 0.04 ** 2, 0.05 ** 2])
    assert cov[0, 1] == pytest.approx(0.0004) and cov[1, 2] == pytest.approx(0.0001)


def test_pos_xyz_week_seconds_with_velocity(tmp_path):
    lla = np.array([np.radians(40.0966268), np.radians(-105.1474483), 1601.474])
    r = geodesy.lla2ecef(lla)
    v_n = np.array([3.0, -4.0, 0.5])
    C_en = geodesy.mat_en(lla[0], lla[1])
    v_e = C_en @ v_n
    header = ("%  GPST          x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns   sdx(m)   sdy(m)   sdz(m)  sdxy(m)"
              "  sdyz(m)  sdzx(m) age(s)  ratio    vx(m/s)    vy(m/s)    vz(m/s)      sdvx     sdvy     sdvz    sdvxy"
              "    sdvyz    sdvzx\n")
    line = (f"2374 243258.499 {r[0]:.4f} {r[1]:.4f} {r[2]:.4f}   2  12   0.1000   0.1000   0.1000   0.0000   0.0000"
            f"   0.0000   1.20    3.1 {v_e[0]:.5f} {v_e[1]:.5f} {v_e[2]:.5f}   0.0100   0.0100   0.0100   0.0000"
            "   0.0000   0.0000\n")
    sol = read_pos(_write(tmp_path, "x.pos", header + line))
    assert sol.time[0] == pytest.approx(gps_seconds(2374, 243258.499))
    np.testing.assert_allclose(sol.lla[0, :2], lla[:2], atol=1e-10)
    assert sol.lla[0, 2] == pytest.approx(lla[2], abs=1e-3)
    np.testing.assert_allclose(sol.v_n[0], v_n, atol=1e-4)
    np.testing.assert_allclose(np.diag(sol.cov_ned[0]), 0.01, atol=1e-9)  # isotropic stays isotropic in NED
    assert sol.quality[0] == 2 and sol.n_sat[0] == 12


# --- IMU tables --------------------------------------------------------------------------------------

def _imu_rows(n=200, rate=100.0, rng=None):
    rng = np.random.default_rng(1) if rng is None else rng
    t = 243000.0 + np.arange(n) / rate
    gyro_dps = rng.normal(0, 5.0, (n, 3))
    accel_g = np.array([0.01, -0.02, 1.0]) + rng.normal(0, 0.01, (n, 3))
    return t, gyro_dps, accel_g


def _csv(path, header, rows):
    with path.open("w") as handle:
        if header:
            handle.write(",".join(header) + "\n")
        for row in rows:
            handle.write(",".join(f"{x:.15g}" for x in row) + "\n")
    return path


COLUMNS = {"time": "t", "gx": "wx", "gy": "wy", "gz": "wz", "ax": "fx", "ay": "fy", "az": "fz"}


def test_imu_table_units_rotation_and_time(tmp_path):
    t, gyro, accel = _imu_rows()
    path = _csv(tmp_path / "imu.csv", ["fx", "fy", "fz", "wx", "wy", "wz", "t"],
                np.column_stack([accel, gyro, t * 1e3]))
    fmt = ImuTableFormat(COLUMNS, gps_week=2374, time_unit="ms", gyro_unit="deg/s", accel_unit="g",
                         sensor_to_body_rph_deg=((180.0, 0.0, 180.0), (0.0, -6.79, 5.35)))
    imu = read_imu_table(path, fmt)
    C_bs = mat_from_rph(np.radians([0.0, -6.79, 5.35])) @ mat_from_rph(np.radians([180.0, 0.0, 180.0]))
    np.testing.assert_allclose(imu.time, gps_seconds(2374, t), atol=1e-9)
    np.testing.assert_allclose(imu.omega_ib_b, np.radians(gyro) @ C_bs.T, atol=1e-9)
    np.testing.assert_allclose(imu.f_b, accel * 9.80665 @ C_bs.T, atol=1e-9)
    # the same numbers declared in SI, as increments, with Unix GPST time and no header
    dt = np.diff(t, prepend=t[0] - 0.01)
    unix = gps_seconds(2374, t) + 315964800.0
    path2 = _csv(tmp_path / "inc.csv", None,
                 np.column_stack([unix, np.radians(gyro) * dt[:, None], accel * 9.80665 * dt[:, None]]))
    fmt2 = ImuTableFormat({"time": 0, "gx": 1, "gy": 2, "gz": 3, "ax": 4, "ay": 5, "az": 6}, header=False,
                          time_reference="unix_gpst", gyro_unit="rad", accel_unit="m/s")
    imu2 = read_imu_table(path2, fmt2)
    np.testing.assert_allclose(imu2.time, imu.time, atol=1e-6)
    np.testing.assert_allclose(imu2.dtheta_b[1:], (imu.dtheta_b @ C_bs)[1:], rtol=1e-4)  # dt from GPS time (ulp 0.24 us)


def test_real_drive_imu_table_matches_its_columns(drive_0708):
    fmt = ImuTableFormat({"time": "gps_tow_s", "gx": "gx_dps", "gy": "gy_dps", "gz": "gz_dps", "ax": "ax_g",
                          "ay": "ay_g", "az": "az_g"}, week="gps_week")
    imu = read_imu_table(drive_0708 / "imu_gpst.csv", fmt)
    raw = np.loadtxt(drive_0708 / "imu_gpst.csv", delimiter=",", skiprows=1)
    assert len(imu) == len(raw) == 54858
    np.testing.assert_allclose(imu.omega_ib_b, np.radians(raw[:, 6:9]), atol=1e-12)
    # unfiltered at rest: ~ (0.118, 0.031, 1.005) g (README)
    np.testing.assert_allclose(np.median(imu.f_b[:3000], axis=0) / 9.80665, [0.118, 0.031, 1.005], atol=0.01)


def test_wrong_units_are_named(tmp_path):
    t, gyro, accel = _imu_rows()
    gyro[50] = [120.0, 0.0, 0.0]  # a turn at 120 deg/s: fine in deg/s, 6900 deg/s if rad/s
    path = _csv(tmp_path / "imu.csv", ["t", "wx", "wy", "wz", "fx", "fy", "fz"], np.column_stack([t, gyro, accel]))
    fmt = ImuTableFormat(COLUMNS, gps_week=2374, gyro_unit="rad/s", accel_unit="g")
    with pytest.raises(VanposInputError, match=r"deg/s\?") as info:
        read_imu_table(path, fmt)
    assert info.value.field == "imu.columns.gx" and str(path) in str(info.value)
    fmt = ImuTableFormat(COLUMNS, gps_week=2374, gyro_unit="deg/s", accel_unit="m/s^2")
    with pytest.raises(VanposInputError, match=r"in g\?"):
        read_imu_table(path, fmt)
    with pytest.raises(VanposInputError, match="no column 'wY'") as info:
        read_imu_table(path, ImuTableFormat({**COLUMNS, "gy": "wY"}, gps_week=2374))
    assert info.value.field == "imu.columns.gy"


def test_imu_table_repairs_are_reported(tmp_path):
    t, gyro, accel = _imu_rows()
    rows = np.column_stack([t, gyro, accel])
    rows[10, 3] = np.nan
    rows[11, 3] = np.nan
    rows = np.insert(rows, 21, rows[20], axis=0)  # a repeated stamp
    path = _csv(tmp_path / "imu.csv", ["t", "wx", "wy", "wz", "fx", "fy", "fz"], rows)
    with path.open("a") as handle:
        handle.write("243002.0,1.0,2.")  # the logger stopped mid-line
    repairs = Repairs()
    imu = read_imu_table(path, ImuTableFormat(COLUMNS, gps_week=2374), repairs)
    assert len(imu) == len(rows) - 3
    text = "\n".join(repairs.messages())
    assert "NaN" in text and "(2 rows)" in text and f"{path}:12" in text
    assert "repeated time stamp" in text and f"{path}:23" in text
    assert "truncated" in text and f"{path}:{len(rows) + 2}" in text
    # without a repair log the same file is an error at the first problem
    with pytest.raises(VanposInputError, match="truncated"):
        read_imu_table(path, ImuTableFormat(COLUMNS, gps_week=2374))


def test_imu_table_errors_name_the_line(tmp_path):
    t, gyro, accel = _imu_rows()
    rows = np.column_stack([t, gyro, accel])
    rows[30, 0] = rows[28, 0]  # backwards
    path = _csv(tmp_path / "imu.csv", ["t", "wx", "wy", "wz", "fx", "fy", "fz"], rows)
    with pytest.raises(VanposInputError, match="backwards") as info:
        read_imu_table(path, ImuTableFormat(COLUMNS, gps_week=2374), Repairs())
    assert info.value.line == 32 and info.value.field == "t"
    lines = path.read_text().splitlines()
    lines[5] = "243000.04,1,2"  # short line in the middle: not a repair
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(VanposInputError, match="expected 7 fields, got 3") as info:
        read_imu_table(path, ImuTableFormat(COLUMNS, gps_week=2374), Repairs())
    assert info.value.line == 6
    lines[5] = "243000.04,1,2,x,4,5,6"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(VanposInputError, match="expected a number, got 'x'") as info:
        read_imu_table(path, ImuTableFormat(COLUMNS, gps_week=2374), Repairs())
    assert info.value.line == 6 and info.value.field == "wz"


# --- KF-GINS -------------------------------------------------------------------------------------------

def test_kfgins_files(tmp_path, rng):
    t = gps_seconds(2374, 243000.0) + np.arange(50) * 0.005
    imu = ImuData(t, rng.normal(0, 1e-3, (50, 3)), rng.normal(0, 1e-2, (50, 3)))
    write_kfgins_imu(tmp_path / "imu.txt", imu)
    text = (tmp_path / "imu.txt").read_text().splitlines()
    assert len(text) == 50 and len(text[0].split()) == 7 and text[0].split()[0] == "243000.000000"
    back = read_kfgins_imu(tmp_path / "imu.txt", 2374)
    np.testing.assert_allclose(back.time, t, atol=1e-6)
    np.testing.assert_allclose(back.dtheta_b, imu.dtheta_b, rtol=1e-10)
    gnss = _write(tmp_path, "gnss.txt", "243000.000 40.0966268 -105.1474483 1601.474 0.010 0.020 0.030\n"
                                         "243001.000 40.0966270 -105.1474480 1601.480 0.010 0.020 0.030\n")
    sol = read_kfgins_gnss(gnss, 2374)
    np.testing.assert_allclose(np.degrees(sol.lla[:, 0]), [40.0966268, 40.0966270])
    np.testing.assert_allclose(np.sqrt(np.diagonal(sol.cov_ned[0])), [0.01, 0.02, 0.03])
    write_kfgins_gnss(tmp_path / "gnss_back.txt", sol, [1])  # the second epoch alone, back in the same format
    assert (tmp_path / "gnss_back.txt").read_text() == "243001.000 40.096627000 -105.147448000 1601.4800 0.0100 " \
                                                       "0.0200 0.0300\n"
    traj = Trajectory(t[:3], np.tile([0.7, -1.8, 1600.0], (3, 1)), np.ones((3, 3)), np.tile([0.01, -0.02, 3.0], (3, 1)))
    write_kfgins_nav(tmp_path / "nav.txt", traj)
    line = (tmp_path / "nav.txt").read_text().splitlines()[0].split()
    assert len(line) == 11 and line[0] == "2374" and float(line[10]) == pytest.approx(np.degrees(3.0), abs=1e-5)
    nav = read_kfgins_nav(tmp_path / "nav.txt")
    np.testing.assert_allclose(nav.lla, traj.lla, atol=1e-9)
    np.testing.assert_allclose(nav.rph, traj.rph, atol=1e-7)


# --- NMEA ----------------------------------------------------------------------------------------------

def _nmea(body):
    value = 0
    for ch in body:
        value ^= ord(ch)
    return f"${body}*{value:02X}"


def test_nmea_gga_rmc_vtg_hdt(tmp_path):
    lines = [
        _nmea("GNRMC,193418.00,A,4005.79761,N,10508.84690,W,19.438,90.0,080725,,,D"),
        _nmea("GNGGA,193418.00,4005.79761,N,10508.84690,W,4,21,0.8,1580.000,M,21.474,M,1.0,0000"),
        _nmea("GNHDT,91.5,T"),
        _nmea("GNGGA,193418.25,4005.79761,N,10508.84600,W,5,20,1.0,1580.100,M,21.474,M,1.0,0000"),
        _nmea("GNVTG,180.0,T,,M,10.0,N,18.52,K,D"),
        "$GNGGA,193418.50,4005.79761,N,10508.84600,W,4,20,1.0,1580.100,M,21.474,M,1.0,0000*00",  # bad checksum
        _nmea("GNGGA,193418.75,4005.79761,N,10508.84600,W,0,0,,,M,,M,,"),  # no fix: skipped
    ]
    path = _write(tmp_path, "log.nmea", "\n".join(lines) + "\n")
    repairs = Repairs()
    log = read_nmea(path, repairs=repairs)
    sol = log.solution
    assert len(sol) == 2
    t0 = gps_seconds_from_calendar(np.array(["2025-07-08"]), np.array(["19:34:18.00"]))[0]
    t0 = utc_to_gps(t0)
    np.testing.assert_allclose(sol.time, [t0, t0 + 0.25])
    np.testing.assert_allclose(np.degrees(sol.lla[0, :2]), [40 + 5.79761 / 60, -(105 + 8.84690 / 60)], atol=1e-12)
    assert sol.lla[0, 2] == pytest.approx(1601.474)  # geoid height + separation
    assert list(sol.quality) == [1, 2]  # RTK fixed, float
    np.testing.assert_allclose(sol.v_n[0, :2], [0.0, 19.438 * 1852 / 3600], atol=1e-9)  # east at 19.4 kn
    np.testing.assert_allclose(sol.v_n[1, :2], [-10.0 * 1852 / 3600, 0.0], atol=1e-9)  # south
    np.testing.assert_allclose(log.heading, [np.radians(91.5)])
    assert log.heading_time[0] == pytest.approx(t0)
    assert any("checksum" in m for m in repairs.messages())
    with pytest.raises(VanposInputError, match="no RMC") as info:
        read_nmea(_write(tmp_path, "g.nmea", lines[1] + "\n"))
    assert info.value.line == 1
    assert len(read_nmea(_write(tmp_path, "g.nmea", lines[1] + "\n"), date="2025-07-08").solution) == 1


def test_sbet_bytes_are_the_applanix_layout(tmp_path):
    """One record written and unpacked by hand: 17 little-endian doubles in the documented order."""
    from vanpos.io.sbet import read_sbet, read_smrmsg, write_sbet, write_smrmsg

    t = gps_seconds(2374, np.array([243000.0, 243000.01]))
    traj = Trajectory(t, [[0.7, -1.8, 1601.0], [0.7, -1.8, 1601.1]], [[1.0, 2.0, 3.0]] * 2,
                      [[0.01, -0.02, 3.5], [0.01, -0.02, 3.6]], [[0.1, 0.2, 0.3]] * 2, [[0.01, 0.02, 0.03]] * 2,
                      [[np.radians(1 / 60), np.radians(2 / 60), np.radians(3 / 60)]] * 2)
    accel, rate = np.array([[4.0, 5.0, 6.0]] * 2), np.array([[0.4, 0.5, 0.6]] * 2)
    write_sbet(tmp_path / "a.sbet", traj, accel, rate)
    raw = (tmp_path / "a.sbet").read_bytes()
    assert len(raw) == 2 * 17 * 8
    rec = struct.unpack("<17d", raw[:136])
    np.testing.assert_allclose(rec, [243000.0, 0.7, -1.8, 1601.0, 1, 2, 3, 0.01, -0.02, 3.5, 0.0, 4, 5, 6, 0.4, 0.5,
                                     0.6])
    write_smrmsg(tmp_path / "a_smrmsg.out", traj)
    rec = struct.unpack("<10d", (tmp_path / "a_smrmsg.out").read_bytes()[:80])
    np.testing.assert_allclose(rec, [243000.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 1.0, 2.0, 3.0])
    back = read_sbet(tmp_path / "a.sbet", 2374)
    np.testing.assert_allclose(back.time, t)
    np.testing.assert_allclose(back.rph, traj.rph)
    np.testing.assert_allclose(back.extra["rate_b"], rate)
    sd = read_smrmsg(tmp_path / "a_smrmsg.out", 2374)
    np.testing.assert_allclose(sd["sd_rph"], traj.sd_rph)
    (tmp_path / "cut.sbet").write_bytes(raw[:200])
    with pytest.raises(VanposInputError, match="not a whole number of 136-byte"):
        read_sbet(tmp_path / "cut.sbet")


def test_sbet_reader_undoes_a_wander_angle(tmp_path):
    from vanpos.io.sbet import read_sbet

    a = np.radians(30.0)
    v_n = np.array([3.0, 4.0, 0.5])
    x, y = v_n[0] * np.cos(a) - v_n[1] * np.sin(a), v_n[0] * np.sin(a) + v_n[1] * np.cos(a)
    heading = np.radians(50.0)
    rec = [100.0, 0.7, -1.8, 10.0, x, y, 0.5, 0.0, 0.0, heading + a, a] + [0.0] * 6
    (tmp_path / "w.sbet").write_bytes(struct.pack("<17d", *rec))
    back = read_sbet(tmp_path / "w.sbet")
    np.testing.assert_allclose(back.v_n[0], v_n, atol=1e-12)
    assert back.rph[0, 2] == pytest.approx(heading)


def test_time_tag_layout_and_bad_files(tmp_path):
    from vanpos.io.timetag import read_time_tag

    header = b"TIMETAG RTKLIB demo5".ljust(60, b"\0")
    body = struct.pack("<IId", 12345, 1752003261, 0.854) + struct.pack("<4I", 131, 37, 1131, 99)
    (tmp_path / "a.tag").write_bytes(header + body)
    tag = read_time_tag(tmp_path / "a.tag")
    assert tag.start == pytest.approx(1752003261.854 - 315964800.0)
    np.testing.assert_allclose(tag.ticks_s, [0.131, 1.131])
    assert tag.span_s == pytest.approx(1.0)
    (tmp_path / "b.tag").write_bytes(header + body[:-3])
    with pytest.raises(VanposInputError, match="not whole"):
        read_time_tag(tmp_path / "b.tag")
    (tmp_path / "c.tag").write_bytes(b"TIMETAG RTKLIB 2.4.3".ljust(60, b"\0") + body)
    with pytest.raises(VanposInputError, match="demo5"):
        read_time_tag(tmp_path / "c.tag")


def test_pos_latitude_out_of_range_is_an_error_naming_the_line(tmp_path):
    from vanpos.io.rtklib_pos import read_pos

    path = tmp_path / "bad.pos"
    path.write_text("%  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
                    "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n"
                    "2374 243300.000   40.0966  -105.1474  1601.47  1 21 0.01 0.01 0.01 0 0 0 0 0\n"
                    "2374 243300.250  140.0966  -105.1474  1601.47  1 21 0.01 0.01 0.01 0 0 0 0 0\n")
    with pytest.raises(VanposInputError, match="latitude within") as info:
        read_pos(path)
    assert info.value.line == 3 and info.value.field == "latitude(deg)"


@pytest.mark.parametrize("q, ns, field", [("1e30", "21", "Q"), ("1.5", "21", "Q"), ("1", "-3", "ns")])
def test_pos_quality_and_satellite_count_are_whole_numbers(tmp_path, q, ns, field):
    """A quality flag or satellite count that is no whole number is named with its line (1e30 was cast to any
    integer, with a RuntimeWarning, and filtered by the accepted flags as that)."""
    line = LLH_LINE.replace("   1  21   ", f"   {q}  {ns}   ")
    with pytest.raises(VanposInputError, match="whole number") as info:
        read_pos(_write(tmp_path, "q.pos", LLH_HEADER + LLH_LINE + line.replace("18.499", "18.749")))
    assert info.value.line == 3 and info.value.field == field
