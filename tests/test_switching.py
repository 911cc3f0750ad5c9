"""Users switching from other tools: the real drive given as KF-GINS files, or its GNSS as an NMEA log,
processes to the same trajectory as from the original files."""

import numpy as np

from vanpos.io.kfgins import write_kfgins_gnss, write_kfgins_imu
from vanpos.io.rtklib_pos import read_pos
from vanpos.io.table import Repairs
from vanpos.process import read_imu, run_project
from vanpos.project import load_project
from vanpos.timescale import SECONDS_PER_WEEK, gps_to_utc

from .test_drive_0708 import EXAMPLE


def _nmea(body):
    value = 0
    for ch in body:
        value ^= ord(ch)
    return f"${body}*{value:02X}"


def _dm(value, degree_digits):
    hemi = value >= 0
    value = abs(value)
    deg = int(value)
    return f"{deg:0{degree_digits}d}{(value - deg) * 60:011.8f}", hemi


def write_nmea_from_pos(sol, path, heading=None):
    """GGA + RMC per epoch (UTC, geoid separation 0, HDOP 1.0) from a GNSS solution; with ``heading``
    (N,) [rad] an HDT after each."""
    lines = []
    for k in range(len(sol)):
        utc = gps_to_utc(sol.time[k])
        day = np.datetime64("1980-01-06") + np.timedelta64(int(utc // 86400), "D")
        sod = utc % 86400
        hh, mm, ss = int(sod // 3600), int(sod % 3600 // 60), sod % 60
        clock = f"{hh:02d}{mm:02d}{ss:05.2f}"
        lat, north = _dm(np.degrees(sol.lla[k, 0]), 2)
        lon, east = _dm(np.degrees(sol.lla[k, 1]), 3)
        q = {1: 4, 2: 5, 4: 2}.get(int(sol.quality[k]), 1)
        vn, ve = sol.v_n[k, 0], sol.v_n[k, 1]
        knots = np.hypot(vn, ve) * 3600 / 1852
        course = np.degrees(np.arctan2(ve, vn)) % 360
        y, m, d = str(day).split("-")
        lines.append(_nmea(f"GPRMC,{clock},A,{lat},{'N' if north else 'S'},{lon},{'E' if east else 'W'},"
                           f"{knots:.3f},{course:.2f},{d}{m}{y[2:]},,,D"))
        lines.append(_nmea(f"GPGGA,{clock},{lat},{'N' if north else 'S'},{lon},{'E' if east else 'W'},{q},"
                           f"{int(sol.n_sat[k])},1.0,{sol.lla[k, 2]:.4f},M,0.000,M,1.0,0000"))
        if heading is not None:
            lines.append(_nmea(f"GPHDT,{np.degrees(heading[k]) % 360:.3f},T"))
    path.write_text("\n".join(lines) + "\n")


def _run(project, out):
    project.output.report = False
    return run_project(project, out, [], progress=lambda m: None)


def test_drive_as_kfgins_and_nmea_files(drive_0708, tmp_path):
    reference = _run(load_project(EXAMPLE), tmp_path / "ref")
    # KF-GINS: the IMU as body-frame increments in seconds of week, the GNSS as its 7-column file
    project = load_project(EXAMPLE)
    imu = read_imu(project, Repairs())
    imu.time = imu.time + project.imu.time_offset_s  # the file keeps the IMU's own (late) stamps
    write_kfgins_imu(tmp_path / "imu.txt", imu)
    sol = read_pos(drive_0708 / "original" / "gnss_1934_sf.pos")
    week = int(sol.time[0] // SECONDS_PER_WEEK)
    write_kfgins_gnss(tmp_path / "gnss.txt", sol, np.isin(sol.quality, [1, 2]))
    text = EXAMPLE.read_text()
    start = text.index('file = "../../shared/data/drive_0708/imu_gpst.csv"')
    end = text.index("time_offset_s = 0.1")
    text = text[:start] + f'file = "imu.txt"\nformat = "kfgins"\ngps_week = {week}\n' + text[end:]
    text = text.replace('file = "../../shared/data/drive_0708/original/gnss_1934_sf.pos"\nformat = "rtklib"',
                        f'file = "gnss.txt"\nformat = "kfgins"\ngps_week = {week}')
    text = text.replace("velocity = false", "velocity = true")  # KF-GINS files have none: ignored
    # no GNSS velocity: the stops and the course come from the positions' differences
    config = tmp_path / "kfgins.toml"
    config.write_text(text)
    kf = load_project(config)
    log = _run(kf, tmp_path / "kf")
    rms_ref = reference.evaluation.smoothed.rms_not_withheld_m
    rms_kf = log.evaluation.smoothed.rms_not_withheld_m
    print(f"smoothed RMS from the fixes: original files {rms_ref * 100:.2f} cm, KF-GINS files {rms_kf * 100:.2f} cm; "
          f"stops {len(log.stops)} (from the GNSS velocity {len(reference.stops)}); heading from "
          f"{log.alignment['heading_source']}")
    assert rms_kf < rms_ref + 0.005
    assert len(log.stops) >= len(reference.stops) - 1
    # and with the stops and a heading given, as a user without either would
    stops = ", ".join(f"[{w['start_tow_s']:.3f}, {w['end_tow_s']:.3f}]" for w in reference.stops)
    config.write_text(text.replace('zero_velocity = "auto"', f'zero_velocity = "windows"\nzero_velocity_windows = [{stops}]'))
    kf = load_project(config)
    kf.aiding.heading_deg = reference.alignment["fine_deg"]["heading"]
    kf.aiding.heading_sd_deg = 5.0
    log = _run(kf, tmp_path / "kf2")
    assert log.evaluation.smoothed.rms_not_withheld_m < rms_ref + 0.005
    # NMEA: GGA + RMC from the RTK solution (no covariance: HDOP 1 x 2 cm for a fix)
    write_nmea_from_pos(sol, tmp_path / "gnss.nmea")
    text = EXAMPLE.read_text().replace('file = "../../shared/data/drive_0708/original/gnss_1934_sf.pos"\n'
                                       'format = "rtklib"', 'file = "gnss.nmea"\nformat = "nmea"')
    text = text.replace("../../shared", str(drive_0708.parents[1]))
    config = tmp_path / "nmea.toml"
    config.write_text(text)
    log = _run(load_project(config), tmp_path / "nmea")
    rms_nmea = log.evaluation.smoothed.rms_not_withheld_m
    print(f"NMEA: {rms_nmea * 100:.2f} cm; stops {len(log.stops)} (original {len(reference.stops)})")
    assert rms_nmea < 0.03 and len(log.stops) == len(reference.stops)
