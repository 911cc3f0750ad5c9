"""The filter on the real car drive (../shared/data/drive_0708). The first two tests call the library
directly with GNSS position and velocity (axes, lever arm and a 0.1 s delay from the data's README, the
noise measured at rest); the others run the example project file, which is the issue's score: GNSS
withheld in 11 windows, the coast measured at the withheld RTK fixes."""

from pathlib import Path

import numpy as np
import pytest

from vanpos import units
from vanpos.containers import ImuData
from vanpos.filter import NoiseModel
from vanpos.filter.integration import Antenna, IntegrationOptions, integrate
from vanpos.filter.options import FilterOptions
from vanpos.filter.noise import TriadModel
from vanpos.filter.stops import detect_stops
from vanpos.evaluation import horizontal_errors
from vanpos.io.rtklib_pos import read_pos
from vanpos.rotation import mat_from_rph
from vanpos.timescale import gps_seconds

IMU_DELAY_S = 0.1  # README: the IMU stamps run 0.07-0.125 s late


def _load(drive):
    raw = np.loadtxt(drive / "imu_gpst.csv", delimiter=",", skiprows=1)
    t = gps_seconds(raw[:, 0], raw[:, 1]) - IMU_DELAY_S
    # README: sensor -> body = rph (180, 0, 180) deg, then the residual (0, -6.79, 5.35) deg
    C_bs = mat_from_rph(np.radians([0.0, -6.79, 5.35])) @ mat_from_rph(np.radians([180.0, 0.0, 180.0]))
    imu = ImuData.from_rates(t, np.radians(raw[:, 6:9]) @ C_bs.T, raw[:, 3:6] * units.G0 @ C_bs.T)
    gnss = read_pos(drive / "original" / "gnss_1934_sf.pos")
    return imu, gnss, detect_stops(gnss, imu)


LEVER = np.array([0.0, -0.05, 0.0])
# Noise as measured at rest (vibration included), not the README's much smaller figures.
NOISE = NoiseModel(TriadModel(0.05 * units.DEG, np.radians(0.5), 3.8e-4 * units.DEG, 0.01),
                   TriadModel(0.01, 0.05 * units.G0, 7e-5 * units.G0, 0.01))


def _horizontal_rms(traj, gnss):
    """RMS distance of the trajectory's antenna, read at the fixes' GPS times, from the RTK fixes."""
    _, err = horizontal_errors(traj, gnss, LEVER)
    return float(np.sqrt(np.mean(err ** 2)))


def test_real_drive_stays_at_centimetres_from_rtk(drive_0708):
    imu, gnss, parked = _load(drive_0708)
    result = integrate(imu, [Antenna("rover", gnss, LEVER)], parked, NOISE,
                       IntegrationOptions(FilterOptions(misalignment=False)))
    assert result.alignment.heading_source.startswith("GNSS course ")
    for traj, limit in ((result.forward.trajectory, 0.10), (result.smoothed, 0.08)):
        rms = _horizontal_rms(traj, gnss)
        print(f"horizontal RMS against the RTK fixes: {rms:.3f} m")
        assert rms < limit


def test_real_drive_imu_delay_is_estimated(drive_0708):
    """The README puts the IMU delay at 0.07-0.125 s; 0.1 s is removed and the state finds the rest.

    Estimated, the smoothed track (on GPS time) comes closer to the RTK fixes than with the delay fixed
    at 0.1 s (0.048 m in the test above)."""
    imu, gnss, parked = _load(drive_0708)
    # the converted file's clock runs 290 ppm fast (see the example's comment): 0.16 s over the drive, so the
    # offset at the start is found with its drift (without it, the estimate is the drive's mean offset)
    result = integrate(imu, [Antenna("rover", gnss, LEVER)], parked, NOISE,
                       IntegrationOptions(FilterOptions(misalignment=False, time_offset_sd_s=0.1,
                                                        time_drift_sd=1e-3)))
    tau, sd = result.smoothed.estimates["dt"].value[0, 0], result.smoothed.estimates["dt"].sd[0, 0]
    rms = _horizontal_rms(result.smoothed, gnss)
    print(f"IMU delay beyond {IMU_DELAY_S} s: {tau * 1e3:.1f} ms (sigma {sd * 1e3:.1f} ms); smoothed horizontal "
          f"RMS against the RTK fixes {rms:.3f} m")
    assert abs(tau) < 0.06 and sd < 0.005
    assert rms < 0.05


EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "drive_0708.toml"
OUTAGES = [(243298.499 + 45 * i, 243313.249 + 45 * i) for i in range(11)]
"""The issue's score: 11 windows of 15 s, every 45 s (GPS seconds of week 2374)."""


def test_example_project_scores_on_the_outage_windows(drive_0708, tmp_path):
    """`vanpos process examples/drive_0708.toml` with GNSS withheld in the 11 windows: the coasting
    error at the withheld RTK fixes (forward mean of the per-window maxima <= 4.5 m, smoothed <= 0.40 m),
    and, with nothing withheld, the smoothed track <= 2 cm RMS from the fixes; the IMU delay estimated."""
    from vanpos.process import run_project
    from vanpos.project import load_project

    project = load_project(EXAMPLE)
    project.output.report = False
    log = run_project(project, tmp_path / "outages", OUTAGES, progress=lambda m: None)
    fwd, smo = log.evaluation.forward, log.evaluation.smoothed
    print(f"forward mean of max {fwd.mean_of_max_m:.3f} m (worst {fwd.worst['max_m']:.3f} m), smoothed "
          f"{smo.mean_of_max_m:.3f} m (worst {smo.worst['max_m']:.3f} m)")
    assert fwd.mean_of_max_m <= 4.5 and smo.mean_of_max_m <= 0.40
    assert all(w["epochs"] >= 50 for w in fwd.windows)  # 15 s at 4 Hz: 59 fixes (51 in the first: floats)
    log = run_project(project, tmp_path / "all", [], progress=lambda m: None)
    rms = log.evaluation.smoothed.rms_not_withheld_m
    to = log.time_offset.smoothed
    print(f"no outage: smoothed RMS {rms * 100:.2f} cm; IMU delay {to.offset_s * 1e3:.1f} ms "
          f"(sigma {to.sd_s * 1e3:.1f} ms) at the start, drift {to.drift_ppm:.0f} ppm "
          f"(sigma {to.drift_sd_ppm:.0f})")
    assert rms <= 0.020
    # README: 0.07-0.125 s late; its time column is scaled by 1.00029 (see the example's comment)
    assert 0.07 < to.offset_s < 0.125 and to.sd_s < 0.005
    assert abs(to.drift_ppm - 290) < 5 * to.drift_sd_ppm


def test_unscaled_imu_clock_has_no_drift(drive_0708, tmp_path):
    """Read the IMU's own millisecond counter instead of the scaled column: the drift vanishes."""
    from vanpos.process import run_project
    from vanpos.project import load_project

    project = load_project(EXAMPLE)
    project.output.report = False
    table = project.imu.table
    table.columns["time"], table.time_unit, table.time_origin = "imu_ms", "ms", 243261.854 - 261.916
    to = run_project(project, tmp_path, [], progress=lambda m: None).time_offset.smoothed
    print(f"IMU delay {to.offset_s * 1e3:.1f} ms, drift {to.drift_ppm:.1f} ppm "
          f"(sigma {to.drift_sd_ppm:.1f})")
    assert abs(to.drift_ppm) < 3 * to.drift_sd_ppm


def test_original_files_with_the_time_tag(drive_0708, tmp_path):
    """The drive as published — the headerless CSV (IMU milliseconds since power-up) and its RTKLIB
    time-tag file — processes as the converted file does. Trusting the IMU's counter the time offset
    does not drift; stretched to the span of the tag's ticks (18 ppm longer) it drifts by that much.
    (The converted file's 290 ppm comes from its own scaling, see the example's comment.)"""
    from vanpos.io.timetag import read_time_tag
    from vanpos.process import run_project
    from vanpos.project import load_project

    tag = read_time_tag(drive_0708 / "original" / "imu_1934.csv.tag")
    assert tag.start == pytest.approx(gps_seconds(2374, 243261.854), abs=1e-6)  # README: 19:34:21.854 GPST
    text = EXAMPLE.read_text()
    start, end = text.index('file = "../../shared/data/drive_0708/imu_gpst.csv"'), text.index("gyro_unit")
    imu = (f'file = "{drive_0708 / "original" / "imu_1934.csv"}"\nformat = "table"\nheader = false\n'
           f'time_tag = "{drive_0708 / "original" / "imu_1934.csv.tag"}"\ntime_unit = "ms"\n'
           'columns = { ax = 0, ay = 1, az = 2, gx = 3, gy = 4, gz = 5, time = 6 }\n')
    text = (text[:start] + imu + text[end:]).replace("../../shared", str(drive_0708.parents[1]))
    (tmp_path / "original.toml").write_text(text)
    results = {}
    for stretch in (False, True):
        project = load_project(tmp_path / "original.toml")
        project.output.report = False
        project.imu.table.time_tag_scale = stretch
        log = run_project(project, tmp_path / str(stretch), [], progress=lambda m: None)
        results[stretch] = log
        to = log.time_offset.smoothed
        print(f"stretched to the tag: {stretch}: offset {to.offset_s * 1e3:.1f} ms, drift "
              f"{to.drift_ppm:.1f} ppm (sigma {to.drift_sd_ppm:.1f}); smoothed "
              f"{log.evaluation.smoothed.rms_not_withheld_m * 100:.2f} cm from the fixes")
        assert log.evaluation.smoothed.rms_not_withheld_m < 0.02
    raw, stretched = results[False].time_offset.smoothed, results[True].time_offset.smoothed
    assert abs(raw.drift_ppm) < 3 * raw.drift_sd_ppm
    assert abs(stretched.drift_ppm - 1e6 * (tag.span_s / 548.590 - 1)) < 3 * stretched.drift_sd_ppm
    # the README's range, within the estimate's own sigma (125.4 +- 2.6 ms with the default GNSS error model
    # and vehicle misalignment; 124.5 ms without the latter): at the range's upper edge
    assert 0.07 - 3 * raw.sd_s < raw.offset_s < 0.125 + 3 * raw.sd_s and raw.sd_s < 0.005
