"""`vanpos process` end to end on a simulated drive (truth known): every product written and read back,
the vehicle aids shortening an outage's coast, the odometer scale factor found, and bad project
files stopped with an error naming the key before anything is written."""

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from vanpos.cli import main
from vanpos.errors import VanposInputError
from vanpos.runlog import RunLog
from vanpos.geodesy import lla_difference_ned
from vanpos.io.sbet import read_sbet, read_smrmsg
from vanpos.io.trajectory_csv import read_trajectory_csv
from vanpos.process import process_file, run_project
from vanpos.project import load_project
from vanpos.sim import parse_scenario, simulate, write_dataset

from .conftest import SHORT_VAN_SCENARIO, sim_imu_tables

ODOMETER = """
[odometer]
rate_hz = 10.0
scale_factor_error_ppm = 20000.0
resolution_m = 0.01
lever_arm_m = [-1.5, -0.8, 0.9]
"""
OUTAGE = (259200.0 + 205.0, 259200.0 + 235.0)
"""30 s without GNSS in the last straight (the van cruises 200..260 s after the start)."""


@pytest.fixture(scope="module")
def sim_drive(tmp_path_factory):
    return make_sim_drive(tmp_path_factory.mktemp("sim"))


def make_sim_drive(folder):
    """(folder, data set) of the short van drive with an odometer, simulated (seed 7) into ``folder``."""
    scenario = parse_scenario(SHORT_VAN_SCENARIO + ODOMETER, path="short-van-odometer.toml")
    ds = simulate(scenario, np.random.default_rng(7), seed=7)
    return write_dataset(ds, folder), ds


def project_text(folder, aids="", odometer=True, out="out"):
    text = f"""
[project]
name = "sim"
{sim_imu_tables(folder)}[[gnss]]
name = "primary"
file = "{folder / 'gnss_primary.pos'}"
lever_arm_m = [0.0, 0.0, -1.6]
[[gnss]]
name = "secondary"
file = "{folder / 'gnss_secondary.pos'}"
lever_arm_m = [-2.0, 0.0, -1.6]
[aiding]
{aids}
[filter]
gnss_error_sd_m = [0.1, 0.1, 0.2]
gnss_error_tau_s = 60.0
[output]
dir = "{out}"
"""
    if odometer:
        text += f"""
[odometer]
file = "{folder / 'odometer.csv'}"
lever_arm_m = [-1.5, -0.8, 0.9]
sd_mps = 0.02
scale_sd = 0.05
"""
    return text


def _errors(traj, truth):
    lla = np.column_stack([np.interp(truth.time, traj.time, traj.lla[:, i]) for i in range(3)])
    inside = (truth.time > traj.time[0]) & (truth.time < traj.time[-1])
    d = lla_difference_ned(lla[inside], truth.lla[inside])
    return truth.time[inside], np.hypot(d[:, 0], d[:, 1])


def test_every_product_is_written_and_reads_back(sim_drive, tmp_path):
    folder, ds = sim_drive
    config = tmp_path / "sim.toml"
    config.write_text(project_text(folder, "nonholonomic = true").replace('dir = "out"', 'dir = "out"\nkfgins_nav = true\npng = true'))
    log = process_file(config, progress=lambda m: None)
    out = tmp_path / "out"  # relative to the project file
    for name in ("forward.csv", "smoothed.csv", "smoothed.sbet", "smoothed_smrmsg.out", "track.kml",
                 "track.geojson", "log.json", "report.html", "track.png", "innovations.png"):  # PNGs: png = true
        assert (out / name).is_file(), name
    assert not list(out.glob(".*part"))  # no temporary left behind
    html = (out / "report.html").read_text()
    verdict = "<b>Trustworthy</b>" if log.trustworthy else "<b>Not trustworthy</b>"
    assert log.trustworthy is not None and html.index(verdict) < html.index("Every figure is in")  # first
    from vanpos.io.kfgins import read_kfgins_nav

    nav = read_kfgins_nav(out / "smoothed.nav")  # for tools built around KF-GINS
    assert len(nav) == len(read_trajectory_csv(out / "smoothed.csv", int(ds.truth.time[0] // 604800)))
    week = int(ds.truth.time[0] // 604800)
    smoothed = read_trajectory_csv(out / "smoothed.csv", week)
    sbet = read_sbet(out / "smoothed.sbet", week)
    np.testing.assert_allclose(sbet.time, smoothed.time, atol=1e-6)
    np.testing.assert_allclose(sbet.lla[:, :2], smoothed.lla[:, :2], atol=1e-10)
    np.testing.assert_allclose(sbet.rph[:, 2], smoothed.rph[:, 2], atol=1e-7)
    sd = read_smrmsg(out / "smoothed_smrmsg.out", week)
    np.testing.assert_allclose(sd["sd_ned"], smoothed.sd_ned, atol=1e-6)
    # parked at the end: the SBET's body acceleration is ~0 and its rates ~Earth rate (gravity removed)
    end = sbet.time > sbet.time[-1] - 20
    assert np.all(np.abs(np.median(sbet.extra["accel_b"][end], axis=0)) < 0.05)
    assert np.all(np.abs(np.median(sbet.extra["rate_b"][end], axis=0)) < np.radians(0.05))
    t, err = _errors(smoothed, ds.truth)
    assert np.sqrt(np.mean(err ** 2)) < 0.25  # DGPS at 0.25 m white + 0.1 m correlated
    geo = json.loads((out / "track.geojson").read_text())
    coords = np.array(geo["features"][0]["geometry"]["coordinates"])
    assert coords.shape[1] == 3 and abs(coords[0, 1] - np.degrees(smoothed.lla[0, 0])) < 1e-6
    kml = ET.parse(out / "track.kml").getroot()
    text = kml.find(".//{http://www.opengis.net/kml/2.2}coordinates").text.split()
    assert len(text) == len(coords)
    written = RunLog.read(out / "log.json")
    assert written.measurements["odometer"]["used"] > 1000
    assert "twin antennas" in written.alignment["heading_source"]
    assert written == RunLog.from_dict(log.as_dict())
    # the manifest lists exactly what is in the folder (but itself), with sizes and checksums
    from vanpos.io.outputset import file_entry

    assert sorted(o["file"] for o in log.outputs) == sorted(p.name for p in out.iterdir() if p.name != "log.json")
    assert all(file_entry(out, o["file"]) == o for o in log.outputs)


def _coast(folder, ds, tmp_path, aids, odometer):
    config = tmp_path / "c.toml"
    config.write_text(project_text(folder, aids, odometer, out=str(tmp_path / "o")))
    project = load_project(config)
    project.output.report = project.output.sbet = project.output.kml = project.output.geojson = False
    week_seconds = [(a % 604800, b % 604800) for a, b in [OUTAGE]]
    log = run_project(project, outages=week_seconds, progress=lambda m: None)
    fwd = read_trajectory_csv(tmp_path / "o" / "forward.csv", int(ds.truth.time[0] // 604800))
    t, err = _errors(fwd, ds.truth)
    inside = (t >= OUTAGE[0] + 1170 * 604800) & (t <= OUTAGE[1] + 1170 * 604800)
    return err[inside].max(), log


def test_vehicle_aids_shorten_the_coast(sim_drive, tmp_path):
    folder, ds = sim_drive
    bare, _ = _coast(folder, ds, tmp_path, "nonholonomic = false", odometer=False)
    # the simulated van moves along its body x axis at the IMU (no side slip there): the NHC point
    nhc, _ = _coast(folder, ds, tmp_path, "nonholonomic = true", odometer=False)
    both, log = _coast(folder, ds, tmp_path, "nonholonomic = true", odometer=True)
    print(f"largest horizontal error in a 30 s outage: INS alone {bare:.2f} m, + NHC {nhc:.2f} m, "
          f"+ NHC and odometer {both:.2f} m")
    assert nhc < 0.7 * bare and both < 0.5 * nhc
    scale = log.sensor_errors_forward_end["odometer_scale"][0]
    sd = log.sensor_errors_forward_end["sd_odometer_scale"][0]
    print(f"odometer scale factor {scale * 1e6:.0f} ppm (sigma {sd * 1e6:.0f}), true 20000 ppm")
    assert abs(scale - 0.02) < 3 * sd and sd < 0.005


@pytest.mark.parametrize("edit, field, message", [
    (("[imu.noise]", "[imu.noise]\nbogus = 1"), "imu.noise.bogus", "unknown key"),
    (('format = "vanpos"', 'format = "vanpos"\ngyro_units = "deg/s"'), "imu.gyro_units", "unknown key"),
    (("lever_arm_m = [0.0, 0.0, -1.6]", "lever_arm_m = [0.0, -1.6]"), "gnss[0].lever_arm_m", "expected 3 numbers"),
    (("sd_mps = 0.02", "sd_mps = -0.02"), "odometer.sd_mps", "expected a value > 0"),
    (("sd_mps = 0.02", "sd_mps = \"fast\""), "odometer.sd_mps", "expected a number"),
    (('format = "vanpos"', 'format = "vanpos"\ntime_offset_s = 100.0'), "imu.time_offset_s", "at most 10 s"),
    (("[aiding]", "[aiding]\nzero_velocity = \"sometimes\""), "aiding.zero_velocity", "expected one of"),
    (('name = "primary"', 'name = "secondary"'), "gnss.name", "must differ"),
])
def test_project_file_errors_name_the_key(sim_drive, tmp_path, edit, field, message):
    folder, _ = sim_drive
    config = tmp_path / "bad.toml"
    text = project_text(folder)
    assert edit[0] in text
    config.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(VanposInputError, match=message) as info:
        load_project(config)
    assert info.value.field == field and str(config) in str(info.value)
    # the line is the key's own (or its table's header, for a table-wide check such as 'must differ')
    line = config.read_text().splitlines()[info.value.line - 1]
    assert field.split(".")[-1] in line or line.lstrip().startswith("["), (line, str(info.value))


def test_relative_paths_and_toml_syntax(sim_drive, tmp_path):
    folder, _ = sim_drive
    (tmp_path / "p").mkdir()
    config = tmp_path / "p" / "rel.toml"
    config.write_text(project_text(folder).replace(str(folder / "imu.csv"), "../data/imu.csv"))
    assert load_project(config).imu.file == tmp_path / "p" / ".." / "data" / "imu.csv"
    config.write_text("[imu\nfile = 1\n")
    with pytest.raises(VanposInputError, match="not valid TOML.*line 1"):
        load_project(config)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "vanpos.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_bad_input_is_one_line_and_writes_nothing(sim_drive, tmp_path):
    folder, ds = sim_drive
    # an IMU table whose gyro is deg/s but declared rad/s
    raw = np.column_stack([ds.imu.time - 1170 * 604800, np.degrees(ds.imu.omega_ib_b), ds.imu.f_b / 9.80665])
    np.savetxt(tmp_path / "imu_table.csv", raw, delimiter=",", header="t,wx,wy,wz,fx,fy,fz", comments="",
               fmt="%.9f")
    text = project_text(folder).replace(
        f'file = "{folder / "imu.csv"}"\nformat = "vanpos"',
        'file = "imu_table.csv"\nformat = "table"\ngps_week = 1170\ngyro_unit = "rad/s"\n'
        'columns = { time = "t", gx = "wx", gy = "wy", gz = "wz", ax = "fx", ay = "fy", az = "fz" }')
    (tmp_path / "bad.toml").write_text(text)
    done = _cli("process", "bad.toml", cwd=tmp_path)
    assert done.returncode == 2
    errors = [line for line in done.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "Traceback" not in done.stderr
    assert "imu_table.csv" in errors[0] and "deg/s?" in errors[0] and "imu.columns.gz" in errors[0]  # the yaw gyro turns fastest
    assert not (tmp_path / "out").exists()
    # declared right, it runs
    (tmp_path / "good.toml").write_text(text.replace('gyro_unit = "rad/s"', 'gyro_unit = "deg/s"'))
    done = _cli("process", "good.toml", "--out", "o2", "--outages", f"{OUTAGE[0] % 604800}:{OUTAGE[1] % 604800}",
                cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "outages: mean of max" in done.stdout and (tmp_path / "o2" / "smoothed.sbet").is_file()
    assert "start heading: " in done.stdout and " deg" in done.stdout.split("start heading: ")[1].splitlines()[0]
    done = _cli("process", "good.toml", "--outages", "5:4", cwd=tmp_path)
    assert done.returncode == 2 and "'--outages'" in done.stderr and "end after it starts" in done.stderr


def test_outage_windows_from_text_and_file(tmp_path):
    from vanpos.evaluation import parse_outages

    path = tmp_path / "outages.txt"
    path.write_text("# the issue's first two windows\n243298.499:243313.249\n243343.499 243358.249  # spaces too\n\n")
    assert parse_outages("243400:243410", path) == [(243298.499, 243313.249), (243343.499, 243358.249),
                                                     (243400.0, 243410.0)]
    path.write_text("243298.499:243313.249\n243300:243320\n")
    with pytest.raises(VanposInputError, match="overlap"):
        parse_outages(path=path)
    path.write_text("243298.499-243313.249\n")
    with pytest.raises(VanposInputError, match="START:END") as info:
        parse_outages(path=path)
    assert info.value.line == 1 and str(path) in str(info.value)
    with pytest.raises(VanposInputError, match="seconds of week"):
        parse_outages("700000:700010")


def _heading_rms(log_dir, ds, name="forward.csv"):
    """RMS heading error against the truth and mean heading sigma [deg], while moving."""
    from vanpos.rotation import wrap_pi

    traj = read_trajectory_csv(log_dir / name, int(ds.truth.time[0] // 604800))
    h = np.interp(ds.truth.time, traj.time, np.unwrap(traj.rph[:, 2]))
    sd = np.interp(ds.truth.time, traj.time, traj.sd_rph[:, 2])
    moving = np.linalg.norm(ds.truth.v_n, axis=1) > 1.0
    return (float(np.degrees(np.sqrt(np.mean(wrap_pi(h - ds.truth.rph[:, 2])[moving] ** 2)))),
            float(np.degrees(np.mean(sd[moving]))))


def test_heading_aids_twin_antennas_throughout_and_hdt(sim_drive, tmp_path):
    """Twin-antenna baseline throughout (not only in the alignment) tightens the forward heading's sigma
    and keeps it honest; a GNSS compass's HDT through an NMEA log brings the forward heading closer to
    the truth than the GNSS alone does."""
    from .test_switching import write_nmea_from_pos

    folder, ds = sim_drive
    rms = {}
    for label, aids in (("alignment", 'twin_antenna = "alignment"'), ("always", 'twin_antenna = "always"')):
        config = tmp_path / f"{label}.toml"
        config.write_text(project_text(folder, aids, odometer=False, out=label))
        log = process_file(config, progress=lambda m: None)
        rms[label] = _heading_rms(tmp_path / label, ds)
        used = log.measurements["twin-antenna baseline"]["used"]
        print(f"twin antennas in the {label}: {used} baselines used, forward heading RMS {rms[label][0]:.3f} deg, "
              f"mean sigma {rms[label][1]:.3f} deg")
        assert used > (250 if label == "always" else 40)
    assert rms["always"][1] < 0.95 * rms["alignment"][1] and rms["always"][0] < 2 * rms["always"][1]
    # one antenna as NMEA, with a GNSS compass's HDT (truth + 0.1 deg noise) at every fix
    primary = ds.gnss["primary"]
    truth_heading = np.interp(primary.time, ds.truth.time, np.unwrap(ds.truth.rph[:, 2]))
    noisy = truth_heading + np.radians(0.1) * np.random.default_rng(3).normal(size=len(primary))
    write_nmea_from_pos(primary, tmp_path / "gnss.nmea", noisy)
    base = project_text(folder, "", odometer=False)
    second = base.index("[[gnss]]", base.index("[[gnss]]") + 1)
    one = base[:second] + base[base.index("[aiding]"):]
    one = one.replace(f'file = "{folder / "gnss_primary.pos"}"', 'file = "gnss.nmea"\nformat = "nmea"')
    for label, extra in (("no HDT", ""), ("HDT", "heading = true\nheading_sd_deg = 0.1\n")):
        config = tmp_path / "nmea.toml"
        config.write_text(one.replace('lever_arm_m = [0.0, 0.0, -1.6]', 'lever_arm_m = [0.0, 0.0, -1.6]\n' + extra)
                          .replace('dir = "out"', f'dir = "{label}"'))
        log = process_file(config, progress=lambda m: None)
        rms[label] = _heading_rms(tmp_path / label, ds)[0]
        print(f"NMEA, {label}: forward heading RMS {rms[label]:.3f} deg ({log.alignment['heading_source']})")
    assert log.measurements["primary heading"]["used"] > 200
    assert rms["HDT"] < 0.5 * rms["no HDT"] and rms["HDT"] < 0.1


def test_gyro_in_rad_per_s_declared_deg_per_s_is_an_error_naming_the_unit(sim_drive, tmp_path):
    from vanpos.io.imu_csv import read_imu_csv
    from vanpos.io.rtklib_pos import read_pos
    from vanpos.process import check_gyro_unit, read_imu
    from vanpos.io.table import Repairs

    folder, _ = sim_drive
    imu = read_imu_csv(folder / "imu.csv")
    table = tmp_path / "imu_table.csv"
    rows = np.column_stack([imu.time, imu.omega_ib_b, imu.f_b])
    np.savetxt(table, rows, delimiter=",", header="t,gx,gy,gz,ax,ay,az", comments="", fmt="%.9f")
    text = project_text(folder).replace(f'file = "{folder / "imu.csv"}"\nformat = "vanpos"',
                                        f'file = "{table}"\nformat = "table"\ntime_reference = "gps_seconds"\n'
                                        'gyro_unit = "UNIT"\naccel_unit = "m/s^2"\n'
                                        'columns = { time = "t", gx = "gx", gy = "gy", gz = "gz", ax = "ax", '
                                        'ay = "ay", az = "az" }')
    from vanpos.containers import GnssSolution

    gnss = read_pos(folder / "gnss_primary.pos")
    positions = GnssSolution(gnss.time, gnss.lla, gnss.cov_ned, quality=gnss.quality, n_sat=gnss.n_sat)
    for unit, wrong in (("rad/s", False), ("deg/s", True)):
        config = tmp_path / f"{unit.replace('/', '_')}.toml"
        config.write_text(text.replace("UNIT", unit))
        project = load_project(config)
        imu_read = read_imu(project, Repairs())
        for fixes in (gnss, positions):  # with the receiver's velocity, and a course from the positions alone
            if not wrong:
                check_gyro_unit(project, imu_read, fixes)  # the right unit passes
                continue
            with pytest.raises(VanposInputError, match="rad/s declared as deg/s") as info:
                check_gyro_unit(project, imu_read, fixes)
            assert info.value.field == "imu.gyro_unit"
            print(info.value)
        if not wrong:
            continue
        done = subprocess.run([sys.executable, "-m", "vanpos.cli", "process", str(config), "--out",
                               str(tmp_path / "out")], capture_output=True, text=True)
        assert done.returncode == 2 and "imu.gyro_unit" in done.stderr and "Traceback" not in done.stderr
        assert not (tmp_path / "out").exists()


def test_a_drive_that_starts_moving_is_processed(tmp_path):
    """`vanpos process` on a drive already at 18 m/s at its first sample (the moving-start scenario with its
    odometer): no stop to align in, so the run starts from the GNSS course and acceleration."""
    from vanpos.evaluation import errors_against_truth

    from .test_moving_start import MOVING

    scenario = parse_scenario(MOVING, path="moving.toml")
    ds = simulate(scenario, np.random.default_rng(2))
    folder = write_dataset(ds, tmp_path / "data")
    config = tmp_path / "moving.toml"
    config.write_text(f"""
{sim_imu_tables(folder, "consumer_mems")}[[gnss]]
name = "ublox"
file = "{folder / 'gnss_ublox.pos'}"
lever_arm_m = [0.5, 0.0, -1.2]
[odometer]
file = "{folder / 'odometer.csv'}"
lever_arm_m = [-1.5, 0.0, 0.8]
[output]
dir = "out"
report = false
""")
    log = process_file(config, progress=lambda m: None)
    assert log.alignment["heading_source"].startswith("GNSS course while moving") and log.stops == []
    smoothed = read_trajectory_csv(tmp_path / "out" / "smoothed.csv", int(ds.truth.time[0] // 604800))
    err = errors_against_truth(smoothed, ds.truth)["attitude"]
    after = smoothed.time > smoothed.time[0] + 20.0
    rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
    print(f"moving start through vanpos process: roll / pitch / heading RMS {rms.round(3)} deg after 20 s; "
          f"vehicle misalignment {log.sensor_errors_smoothed_end['vehicle_misalignment_deg']}")
    assert np.all(rms < [1.0, 0.5, 0.5])


def test_an_outage_window_withholds_every_fix_from_its_start_to_its_end():
    """4 Hz fixes stamped 243298.499 ... 243313.249 (60 of them) in week 2374, as an RTKLIB file gives them,
    and the window 243298.499:243313.249: all 60 are withheld, the fix at the end too (its stamp, via GPS
    seconds since 1980 and back, comes out a float's resolution off)."""
    from vanpos.containers import GnssSolution
    from vanpos.evaluation import withhold
    from vanpos.timescale import gps_seconds

    tow = np.round(243290.0 + 0.249 + 0.25 * np.arange(120), 3)
    t = gps_seconds(2374, tow)
    n = len(t)
    gnss = GnssSolution(t, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), quality=np.ones(n, int),
                        n_sat=np.full(n, 10))
    kept = withhold(gnss, [(243298.499, 243313.249)])
    assert n - len(kept) == 60


def test_project_outage_windows_may_not_overlap(sim_drive, tmp_path):
    folder, _ = sim_drive
    config = tmp_path / "overlap.toml"
    config.write_text(project_text(folder) + "\n[evaluation]\noutages = [[100.0, 120.0], [110.0, 130.0]]\n")
    with pytest.raises(VanposInputError, match="overlap") as info:
        load_project(config)
    assert info.value.field == "evaluation.outages" and "outages" in config.read_text().splitlines()[info.value.line - 1]
    config.write_text(project_text(folder) + "\n[evaluation]\noutages = [[100.0, inf]]\n")
    with pytest.raises(VanposInputError, match="pairs"):
        load_project(config)


@pytest.mark.parametrize("case, message", [
    ("value_1e30", "beyond any vehicle's IMU"),
    ("three_rows", "too short to align"),
    ("binary_tail", "not a text \\(UTF-8\\) file"),
    ("folder", "is a folder, not a file"),
    ("lever_1e6", "longer than any vehicle"),
])
def test_bad_inputs_are_named_errors_not_tracebacks(sim_drive, tmp_path, case, message):
    folder, _ = sim_drive
    lines = (folder / "imu.csv").read_text().splitlines()
    imu = tmp_path / "imu.csv"
    text = project_text(folder, odometer=False)
    if case == "value_1e30":
        cells = lines[2000].split(",")
        cells[3] = "1e30"
        lines[2000] = ",".join(cells)
        imu.write_text("\n".join(lines) + "\n")
    elif case == "three_rows":
        imu.write_text("\n".join(lines[:4]) + "\n")
    elif case == "binary_tail":
        imu.write_bytes(("\n".join(lines[:3000]) + "\n").encode() + b"\xff\xfe\x00\x01" * 64)
    elif case == "folder":
        imu = tmp_path
    else:
        imu = folder / "imu.csv"
        text = text.replace("lever_arm_m = [0.0, 0.0, -1.6]", "lever_arm_m = [0.0, 0.0, -1600.0]")
    config = tmp_path / "bad.toml"
    config.write_text(text.replace(str(folder / "imu.csv"), str(imu)).replace('dir = "out"', f'dir = "{tmp_path / "o"}"'))
    done = subprocess.run([sys.executable, "-m", "vanpos.cli", "process", str(config)], capture_output=True,
                          text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert re.search(message, done.stderr), done.stderr
    assert not (tmp_path / "o").exists()


def test_position_only_gnss_is_processed(sim_drive, tmp_path):
    """A `.pos` without velocity columns (and `velocity = false`): stops and the course come from the
    positions' differences; the result stays near the truth."""
    from vanpos.containers import GnssSolution
    from vanpos.io.rtklib_pos import read_pos, write_pos

    folder, ds = sim_drive
    g = read_pos(folder / "gnss_primary.pos")
    write_pos(tmp_path / "primary.pos", GnssSolution(g.time, g.lla, g.cov_ned, quality=g.quality, n_sat=g.n_sat))
    base = project_text(folder, odometer=False)
    second = base.index("[[gnss]]", base.index("[[gnss]]") + 1)
    text = (base[:second] + base[base.index("[aiding]"):]).replace(str(folder / "gnss_primary.pos"),
                                                                   str(tmp_path / "primary.pos"))
    text = text.replace("lever_arm_m = [0.0, 0.0, -1.6]", "lever_arm_m = [0.0, 0.0, -1.6]\nvelocity = false")
    config = tmp_path / "posonly.toml"
    config.write_text(text.replace('dir = "out"', f'dir = "{tmp_path / "o"}"'))
    log = process_file(config, progress=lambda m: None)
    smoothed = read_trajectory_csv(tmp_path / "o" / "smoothed.csv", int(ds.truth.time[0] // 604800))
    t, err = _errors(smoothed, ds.truth)
    print(f"position-only GNSS: {len(log.stops)} stops, heading from {log.alignment['heading_source']}, "
          f"smoothed horizontal RMS {np.sqrt(np.mean(err ** 2)):.3f} m")
    truth_static = [(259200.0, 259260.0), (259470.0, 259500.0)]  # the scenario's parked segments
    assert all(any(a <= w["start_tow_s"] and w["end_tow_s"] <= b for a, b in truth_static) for w in log.stops)
    assert {next(i for i, (a, b) in enumerate(truth_static) if a <= w["start_tow_s"] <= b) for w in log.stops} == {0, 1}
    assert np.sqrt(np.mean(err ** 2)) < 0.35


def test_an_imu_gap_is_a_doubtful_period_in_the_log_and_the_report(sim_drive, tmp_path):
    folder, _ = sim_drive
    lines = (folder / "imu.csv").read_text().splitlines()
    gappy = tmp_path / "imu.csv"
    gappy.write_text("\n".join(lines[:6000] + lines[6250:]) + "\n")  # 5 s missing at 50 Hz, while driving
    config = tmp_path / "gap.toml"
    config.write_text(project_text(folder).replace(str(folder / "imu.csv"), str(gappy))
                      .replace('dir = "out"', f'dir = "{tmp_path / "o"}"'))
    log = RunLog.read(process_file(config, progress=lambda m: None).outputs_dir + "/log.json")
    gaps = [d for d in log.doubtful if d.kind == "imu_gap"]
    assert len(gaps) == 1 and abs(gaps[0].end_tow_s - gaps[0].start_tow_s - 5.0) < 0.05, log.doubtful
    assert "gap in the IMU record" in (tmp_path / "o" / "report.html").read_text()


def test_a_zero_sigma_and_outages_over_all_gnss_are_named(sim_drive, tmp_path):
    """A GNSS sigma of 0 is an error naming the file, line and column (not an alignment message); outage
    windows that withhold every GNSS epoch say so (not "the GNSS does not overlap the IMU")."""
    folder, _ = sim_drive
    lines = (folder / "gnss_primary.pos").read_text().splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if not line.startswith("%"))
    fields = lines[first + 3].split()
    fields[8] = "0.0000"  # sde of the fourth epoch
    lines[first + 3] = "  ".join(fields) + "\n"
    (tmp_path / "zero.pos").write_text("".join(lines))
    config = tmp_path / "zero.toml"
    config.write_text(project_text(folder).replace(str(folder / "gnss_primary.pos"), str(tmp_path / "zero.pos")))
    with pytest.raises(VanposInputError, match=r"zero.pos:%d 'sde\(m\)': expected a sigma above 0" % (first + 4)):
        process_file(config, progress=lambda m: None)
    config.write_text(project_text(folder) + "\n[evaluation]\noutages = [[0.0, 604799.0]]\n")
    with pytest.raises(VanposInputError, match="withhold every epoch of the primary GNSS") as info:
        process_file(config, progress=lambda m: None)
    assert info.value.field == "evaluation.outages" and not (tmp_path / "out").exists()


def test_a_column_the_header_does_not_name_and_a_nan_mount_are_named(sim_drive, tmp_path):
    """An IMU CSV with one field more per row than its header names is an error at line 2 saying so (not a
    duplicate time stamp from shifted columns); a NaN in the mount rotation is the project file's key."""
    folder, _ = sim_drive
    lines = (folder / "imu.csv").read_text().splitlines(keepends=True)
    (tmp_path / "imu.csv").write_text(lines[0] + "".join("7," + line for line in lines[1:]))
    config = tmp_path / "extra.toml"
    config.write_text(project_text(folder).replace(str(folder / "imu.csv"), str(tmp_path / "imu.csv")))
    with pytest.raises(VanposInputError, match=r"imu.csv:2: the row has 9 fields, the header names 8"):
        process_file(config, progress=lambda m: None)
    table = project_text(folder).replace('format = "vanpos"', 'format = "table"\ncolumns = { week = "gps_week", '
                                         'time = "gps_tow_s", gx = "dtheta_x_rad", gy = "dtheta_y_rad", gz = '
                                         '"dtheta_z_rad", ax = "dv_x_mps", ay = "dv_y_mps", az = "dv_z_mps" }\n'
                                         'gyro_unit = "rad"\naccel_unit = "m/s"\nsensor_to_body_rph_deg = [nan, 0.0, 0.0]')
    config.write_text(table)
    with pytest.raises(VanposInputError, match="sensor_to_body_rph_deg': expected .* finite degrees") as info:
        process_file(config, progress=lambda m: None)
    assert info.value.path == str(config)


def test_parquet_output_holds_the_csvs_numbers(sim_drive, tmp_path):
    """``[output] parquet = true``: the final trajectory as Parquet, the CSV's columns at full precision (the CSV
    rounds them), the week beside the seconds of week; listed in the manifest."""
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow (the parquet extra) is not installed")
    folder, ds = sim_drive
    config = tmp_path / "pq.toml"
    config.write_text(project_text(folder).replace('dir = "out"', 'dir = "out"\nparquet = true\nreport = false'))
    log = process_file(config, progress=lambda m: None)
    table = pq.read_table(tmp_path / "out" / "smoothed.parquet")
    csv = np.loadtxt(tmp_path / "out" / "smoothed.csv", delimiter=",", skiprows=1)
    assert table.num_rows == len(csv) and table.column_names[0] == "gps_week"
    assert set(table.column("gps_week").to_numpy()) == {1170}
    for i, name in enumerate(("time", "lat_deg", "lon_deg", "h_m", "heading_deg", "sd_north_m")):
        col = {"time": 0, "lat_deg": 1, "lon_deg": 2, "h_m": 3, "heading_deg": 9, "sd_north_m": 10}[name]
        decimals = [6, 11, 11, 5, 8, 6][i]
        np.testing.assert_allclose(table.column(name).to_numpy(), csv[:, col], atol=0.51 * 10.0 ** -decimals, rtol=0)
    assert "smoothed.parquet" in [o["file"] for o in log.outputs]


def test_a_noise_table_without_scale_factors_runs(sim_drive, tmp_path):
    """Only the four required datasheet keys (no scale factors, so their priors are 0): the smoother's
    predicted covariance then has zero rows, which it solved as they were (LinAlgError: singular, a traceback
    for the user), and the second linearisation whitened by them. Now the run ends with every product and
    the scale-factor estimates held at 0."""
    folder, ds = sim_drive
    text = project_text(folder).replace(
        'preset = "vg600ca"', "arw_deg_per_sqrt_h = 0.85\nvrw_mps_per_sqrt_h = 0.1\ngyro_bias_deg_per_h = 108.0\n"
                              "accel_bias_mg = 8.5")
    assert "preset" not in text
    (tmp_path / "p.toml").write_text(text.replace('dir = "out"', f'dir = "{tmp_path / "out"}"'))
    assert main(["process", str(tmp_path / "p.toml")]) == 0
    log = json.loads((tmp_path / "out" / "log.json").read_text())
    assert {"smoothed.csv", "smoothed.sbet"} <= {e["file"] for e in log["outputs"]}
    assert log["sensor_errors_smoothed_end"]["gyro_scale_factor_ppm"] == [0.0, 0.0, 0.0]
    traj = read_trajectory_csv(tmp_path / "out" / "smoothed.csv", int(ds.truth.time[0] // 604800))
    t, err = _errors(traj, ds.truth)
    print(f"smoothed horizontal RMS {np.sqrt(np.mean(err ** 2)):.3f} m")
    assert np.sqrt(np.mean(err ** 2)) < 0.5


def test_importing_the_command_line_and_the_processing_does_not_load_numba():
    """numba's start (~0.3-0.6 s) runs while a forked process reads the inputs (``_read_beside``): that needs
    the command line, the processing and the project and input modules to load without it."""
    code = ("import sys, vanpos.cli, vanpos.process, vanpos.project, vanpos.io.imu_csv, vanpos.io.rtklib_pos, "
            "vanpos.filter.integrity, vanpos.filter.stops; "
            "print(sorted(m for m in sys.modules if m.startswith('numba')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_inputs_read_beside_are_the_inputs_read_here(sim_drive, tmp_path, monkeypatch):
    """The forked reading hands over what reading here gives; where the reading process dies, or the inputs
    are too large to hand over, they are read here instead, and the products are the same."""
    import os

    from vanpos import process as process_module
    from vanpos.io.outputset import OutputSet

    folder, _ = sim_drive
    config = tmp_path / "p.toml"
    config.write_text(project_text(folder))
    project = load_project(config)
    here = process_module.read_inputs(project)
    parent, real, readers = os.getpid(), process_module.read_inputs, []
    monkeypatch.setattr(process_module, "read_inputs", lambda p: readers.append(os.getpid()) or real(p))
    with OutputSet(tmp_path / "set") as outputs:
        beside = process_module._read_beside(outputs, project)()
    assert readers == []  # read by the forked process only: the parent did not read again
    monkeypatch.setattr(process_module, "read_inputs", real)
    gnss_h, gnss_b = here[0], beside[0]
    assert len(gnss_h) == len(gnss_b) == 2
    for a, b in zip(gnss_h, gnss_b):
        assert np.array_equal(a.time, b.time) and np.array_equal(a.lla, b.lla) and np.array_equal(a.cov_ned, b.cov_ned)
    assert np.array_equal(here[3].time, beside[3].time) and np.array_equal(here[3].dtheta_b, beside[3].dtheta_b)
    assert np.array_equal(here[3].dv_b, beside[3].dv_b) and here[5].items == beside[5].items
    process_file(config, tmp_path / "normal", progress=lambda m: None)

    readers = []

    def dies_in_the_child(p):
        readers.append(os.getpid())
        if os.getpid() != parent:
            os._exit(3)  # the reading process killed
        return real(p)

    monkeypatch.setattr(process_module, "read_inputs", dies_in_the_child)
    process_file(config, tmp_path / "died", progress=lambda m: None)
    assert readers == [parent]  # the child's append stayed in the child: the parent read once, after it died
    monkeypatch.setattr(process_module, "READ_BESIDE_BYTES", 0)  # too large to hand over: read here only
    seen = []
    monkeypatch.setattr(process_module, "read_inputs", lambda p: seen.append(os.getpid()) or real(p))
    process_file(config, tmp_path / "large", progress=lambda m: None)
    assert seen == [parent]
    for name in ("forward.csv", "smoothed.csv", "smoothed.sbet"):
        normal = (tmp_path / "normal" / name).read_bytes()
        assert (tmp_path / "died" / name).read_bytes() == normal and (tmp_path / "large" / name).read_bytes() == normal


def test_a_reading_error_in_the_forked_reader_is_raised_as_reading_here_raises_it(sim_drive, tmp_path):
    """A user mistake found by the forked reading is raised in this process with its file, line and field."""
    folder, _ = sim_drive
    imu = tmp_path / "imu.csv"
    lines = (folder / "imu.csv").read_text().splitlines()
    lines[40] = lines[40].replace(",", ",x", 1)
    imu.write_text("\n".join(lines) + "\n")
    config = tmp_path / "p.toml"
    config.write_text(project_text(folder).replace(str(folder / "imu.csv"), str(imu)))
    with pytest.raises(VanposInputError) as beside:
        process_file(config, tmp_path / "out", progress=lambda m: None)
    from vanpos import process as process_module

    with pytest.raises(VanposInputError) as here:
        process_module.read_inputs(load_project(config))
    assert str(beside.value) == str(here.value) and beside.value.line == 41 and str(imu) in str(beside.value)


def test_the_first_run_of_an_install_says_it_compiles(sim_drive, tmp_path, monkeypatch, capsys):
    """A run that finds no compiled forward loop in the cache folder says it compiles first (a minute without
    output looks like a hang); once a run has filled the folder, runs do not."""
    from vanpos import cli, numba_cache

    folder, _ = sim_drive
    config = tmp_path / "p.toml"
    config.write_text(project_text(folder))
    process_file(config, tmp_path / "out", progress=lambda m: None)
    assert numba_cache.filled()  # numba's own layout of the folder, as this run left it
    assert not numba_cache.filled(tmp_path / "empty")
    other = tmp_path / "shared" / "filter_0123456789abcdef0123456789abcdef01234567"  # another install's loops
    other.mkdir(parents=True)
    (other / "kernel.run_forward-600.py311.nbi").write_bytes(b"")
    assert not numba_cache.filled(tmp_path / "shared")
    capsys.readouterr()
    assert main(["process", str(config), "--out", str(tmp_path / "warm")]) == 0
    assert numba_cache.FIRST_RUN_MESSAGE not in capsys.readouterr().err
    monkeypatch.setattr(numba_cache, "filled", lambda folder=None: False)
    cli._note_first_compile()
    assert capsys.readouterr().err == f"[vanpos] {numba_cache.FIRST_RUN_MESSAGE}\n"
