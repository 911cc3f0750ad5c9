"""File formats: round trips, the real RTKLIB file of drive_0708, and clear errors for bad files."""

import numpy as np
import pytest

from vanpos.containers import GnssSolution, ImuData, OdometerData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.imu_csv import read_imu_csv, write_imu_csv
from vanpos.io.odometer_csv import read_odometer_csv, write_odometer_csv
from vanpos.io.rtklib_pos import read_pos, write_pos
from vanpos.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv
from vanpos.timescale import calendar_strings, gps_seconds, gps_seconds_from_calendar


def test_gps_calendar():
    t = gps_seconds(2374, 243258.499)
    assert calendar_strings(t)[0] == "2025/07/08 19:34:18.499"
    np.testing.assert_allclose(gps_seconds_from_calendar(["2025/07/08"], ["19:34:18.499"])[0], t, atol=1e-6)


def test_imu_and_odometer_round_trip(tmp_path, rng):
    t = gps_seconds(2100, 604799.0) + np.arange(300) * 0.005  # across the week boundary
    imu = ImuData(t, rng.normal(0, 1e-3, (300, 3)), rng.normal(0, 1e-1, (300, 3)))
    write_imu_csv(tmp_path / "imu.csv", imu)
    back = read_imu_csv(tmp_path / "imu.csv")
    np.testing.assert_allclose(back.time - t[0], t - t[0], atol=1e-6)
    np.testing.assert_allclose(back.dtheta_b, imu.dtheta_b, rtol=1e-11)
    np.testing.assert_allclose(back.dv_b, imu.dv_b, rtol=1e-11)
    odo = OdometerData(t[::10], rng.uniform(0, 1, 30))
    write_odometer_csv(tmp_path / "odo.csv", odo)
    np.testing.assert_allclose(read_odometer_csv(tmp_path / "odo.csv").distance, odo.distance, atol=1e-6)


def test_trajectory_round_trip(tmp_path, rng):
    n = 50
    t = gps_seconds(1500, 1000.0) + np.arange(n) * 0.1
    lla = np.column_stack([np.radians(rng.uniform(-80, 80, n)), np.radians(rng.uniform(-180, 180, n)),
                           rng.uniform(-100, 3000, n)])
    rph = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0, 6.28, n)])
    traj = Trajectory(t, lla, rng.normal(0, 10, (n, 3)), rph, np.full((n, 3), 0.1), np.full((n, 3), 0.01),
                      np.full((n, 3), 1e-3))
    week = write_trajectory_csv(tmp_path / "t.csv", traj)
    assert week == 1500
    header = (tmp_path / "t.csv").read_text().splitlines()[0]
    assert header.startswith("time,lat_deg,lon_deg,h_m,vn_mps") and header.endswith("sd_heading_deg")
    back = read_trajectory_csv(tmp_path / "t.csv", week)
    np.testing.assert_allclose(back.time, t, atol=1e-6)
    np.testing.assert_allclose(back.lla[:, :2], lla[:, :2], atol=1e-12)  # 1e-11 deg ~ 1 mm
    np.testing.assert_allclose(back.rph, rph, atol=1e-9)
    np.testing.assert_allclose(back.sd_rph, 1e-3, atol=1e-9)


def test_pos_round_trip_with_covariance_cross_terms(tmp_path, rng):
    n = 20
    t = gps_seconds(2374, 243258.499) + np.arange(n) * 0.25
    lla = np.column_stack([np.full(n, 0.7), np.full(n, -1.8), np.full(n, 1601.0)])
    a = rng.normal(0, 0.05, (n, 3, 3))
    cov = a @ a.transpose(0, 2, 1) + np.eye(3) * 1e-4
    sol = GnssSolution(t, lla, cov, rng.normal(0, 5, (n, 3)), cov * 0.1, np.full(n, 2), np.full(n, 17))
    write_pos(tmp_path / "a.pos", sol)
    back = read_pos(tmp_path / "a.pos")
    np.testing.assert_allclose(back.time, t, atol=1e-6)
    np.testing.assert_allclose(back.cov_ned, cov, atol=2e-4)  # 4 decimals of signed roots
    np.testing.assert_allclose(back.v_n, sol.v_n, atol=1e-5)
    np.testing.assert_allclose(back.cov_v_ned, cov * 0.1, atol=2e-4)
    assert np.all(back.quality == 2) and np.all(back.n_sat == 17)


def test_real_rtklib_file_of_drive_0708(drive_0708):
    sol = read_pos(drive_0708 / "original" / "gnss_1934_sf.pos")
    assert len(sol) == 2197
    assert np.sum(sol.quality == 1) == 2189
    np.testing.assert_allclose(sol.time[0], gps_seconds(2374, 243258.499), atol=1e-6)
    np.testing.assert_allclose(np.degrees(sol.lla[0, :2]), [40.0966268, -105.1474483])
    np.testing.assert_allclose(np.sqrt(sol.cov_ned[0, 0, 0]), 0.0098995)
    # RTKLIB's vu is up; our v_n is down.
    np.testing.assert_allclose(sol.v_n[0], [0.01, -0.002, -0.009])
    np.testing.assert_allclose(np.diff(sol.time), 0.25, atol=1e-5)


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


IMU_HEADER = "gps_week,gps_tow_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dv_x_mps,dv_y_mps,dv_z_mps\n"


@pytest.mark.parametrize(
    "body, line, expected",
    [
        ("2000,1.0,0,0,0,0,0,0\n2000,1.01,0,0,0,0\n", 3, "truncated"),
        ("2000,1.0,0,0,0,0,0,0\n2000,1.01,0,0,x,0,0,0\n", 3, "expected a number"),
        ("2000,1.0,0,0,0,0,0,0\n2000,1.01,0,0,nan,0,0,0\n", 3, "finite"),
        ("2000,1.0,0,0,0,0,0,0\n2000,1.0,0,0,0,0,0,0\n", 3, "duplicate"),
        ("2000,1.0,0,0,0,0,0,0\n2000,0.5,0,0,0,0,0,0\n", 3, "backwards"),
    ],
)
def test_bad_imu_csv_names_the_line(tmp_path, body, line, expected):
    path = _write(tmp_path, "imu.csv", IMU_HEADER + body)
    with pytest.raises(VanposInputError) as info:
        read_imu_csv(path)
    assert info.value.line == line and expected in str(info.value) and str(path) in str(info.value)


def test_missing_column_and_missing_file(tmp_path):
    path = _write(tmp_path, "imu.csv", IMU_HEADER.replace("dv_z_mps", "dv_up") + "2000,1,0,0,0,0,0,0\n")
    with pytest.raises(VanposInputError, match="missing column 'dv_z_mps'"):
        read_imu_csv(path)
    with pytest.raises(VanposInputError, match="no such file"):
        read_pos(tmp_path / "none.pos")


def test_bad_pos_files(tmp_path):
    good = ("%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)"
            "  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n"
            "2025/07/08 19:34:18.499   40.096626800 -105.147448300  1601.4740   1  21   0.0099   0.0099   0.0100"
            "   0.0000   0.0000   0.0000   0.00    0.0\n")
    assert len(read_pos(_write(tmp_path, "ok.pos", good))) == 1
    assert read_pos(_write(tmp_path, "ok.pos", good)).v_n is None
    with pytest.raises(VanposInputError, match="truncated") as info:
        read_pos(_write(tmp_path, "t.pos", good + good.splitlines()[1][:60] + "\n"))
    assert info.value.line == 3
    with pytest.raises(VanposInputError, match="column header"):
        read_pos(_write(tmp_path, "h.pos", good.splitlines()[1] + "\n"))
    with pytest.raises(VanposInputError, match="expected a number"):
        read_pos(_write(tmp_path, "n.pos", good.replace("1601.4740", "16O1.4740")))
    with pytest.raises(VanposInputError, match="expected a time") as info:
        read_pos(_write(tmp_path, "d.pos", good + good.splitlines()[1].replace("19:34:18.499", "19:34") + "\n"))
    assert info.value.line == 3 and info.value.field == "time"
    with pytest.raises(VanposInputError, match="expected a time"):
        read_pos(_write(tmp_path, "m.pos", good.replace("2025/07/08", "2025/13/08")))


def test_a_table_read_in_blocks_is_the_table_read_whole(tmp_path, rng, monkeypatch):
    """The IMU CSV is read block by block (the file's text never whole in memory): cut at line ends in
    blocks of 1000 bytes it gives the careful reader's numbers and line numbers; a comment line, a NaN
    row or a cut last line still go to the careful reader, which says where."""
    import vanpos.io.table as table

    n = 2000
    imu = ImuData(2374 * 604800.0 + 1000.0 + np.arange(n) * 0.005, rng.normal(0, 1e-3, (n, 3)), rng.normal(0, 0.05, (n, 3)))
    path = tmp_path / "imu.csv"
    write_imu_csv(path, imu)
    whole = read_imu_csv(path)
    monkeypatch.setattr(table, "STREAM_BLOCK", 1000)
    streamed = table._stream_rows(path, 8, ",", 1, "#")
    assert streamed is not None and streamed[0].shape == (n, 8)
    np.testing.assert_array_equal(streamed[1], np.arange(2, n + 2))
    blocks = read_imu_csv(path)
    np.testing.assert_array_equal(blocks.time, whole.time)
    np.testing.assert_array_equal(blocks.dv_b, whole.dv_b)
    text = path.read_text().splitlines(keepends=True)
    for damaged, message in ((text[:500] + ["# a comment\n"] + text[500:], None),
                             (text[:700] + [text[700].replace(text[700].split(",")[3], "x")] + text[701:],
                              r"imu.csv:701 'dtheta_y_rad': expected a number, got 'x'")):
        path.write_text("".join(damaged))
        assert table._stream_rows(path, 8, ",", 1, "#") is None
        if message is None:
            np.testing.assert_array_equal(read_imu_csv(path).time, whole.time)
        else:
            with pytest.raises(VanposInputError, match=message):
                read_imu_csv(path)
