"""A drive that starts moving, as users bring them: consumer MEMS IMU mounted 3 deg pitch / 1 deg yaw off the
car, 10 Hz GNSS with ~2 m white + 1 m correlated error and no sigma in the file (the reader's figure for a
single fix), wheel speed; the car at 18 m/s from the first sample. The run starts from the GNSS course and
acceleration, estimates the vehicle frame's misalignment against the non-holonomic constraint, and after 20 s
the smoothed attitude is within the issue's bounds with honest sigmas, on every seed (the start is linearised
twice: see :func:`vanpos.filter.integration.integrate`)."""

import numpy as np
import pytest

from vanpos.containers import GnssSolution, OdometerData
from vanpos.evaluation import consistency, errors_against_truth
from vanpos.filter.integrity import doubtful_periods
from vanpos.filter.integration import AidingOptions, Antenna, IntegrationOptions, NonholonomicAid, OdometerAid, \
    integrate, parked_course
from vanpos.filter.measurements import KIND, USED
from vanpos.filter.options import FilterOptions
from vanpos.ins.alignment import gnss_velocity
from vanpos.io.nmea import SD_BY_QUALITY
from vanpos.sim import parse_scenario, simulate
from vanpos.simulated import dataset_inputs

MOVING = """
name = "moving-start"
[start]
gps_week = 2300
gps_tow_s = 300000.0
lat_deg = 48.0
lon_deg = 11.0
h_m = 500.0
heading_deg = 75.0
speed_mps = 18.0
[imu]
rate_hz = 100.0
grade = "consumer_mems"
mount_rph_deg = [0.0, 3.0, 1.0]
[gnss]
rate_hz = 10.0
quality = 5
sd_white_ned_m = [2.0, 2.0, 3.0]
sd_correlated_ned_m = [1.0, 1.0, 1.5]
correlation_time_s = 30.0
sd_velocity_ned_mps = [0.1, 0.1, 0.15]
[[gnss.antenna]]
name = "ublox"
lever_arm_m = [0.5, 0.0, -1.2]
[odometer]
rate_hz = 10.0
scale_factor_error_ppm = 5000.0
resolution_m = 0.02
lever_arm_m = [-1.5, 0.0, 0.8]
[[segment]]
type = "cruise"
duration_s = 8.0
[[segment]]
type = "accelerate"
speed_mps = 22.0
duration_s = 6.0
[[segment]]
type = "turn"
angle_deg = 60.0
duration_s = 8.0
[[segment]]
type = "cruise"
duration_s = 15.0
[[segment]]
type = "turn"
angle_deg = -90.0
duration_s = 12.0
[[segment]]
type = "accelerate"
speed_mps = 15.0
duration_s = 6.0
[[segment]]
type = "climb"
height_m = 5.0
duration_s = 15.0
[[segment]]
type = "turn"
angle_deg = 45.0
duration_s = 6.0
[[segment]]
type = "cruise"
duration_s = 14.0
"""


def _no_sigma(g):
    """The fixes as a file without covariance gives them: the NMEA reader's single-fix figure at HDOP 1."""
    sd = SD_BY_QUALITY[5]
    cov = np.zeros((len(g), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = sd ** 2
    cov[:, 2, 2] = (2.0 * sd) ** 2
    cov_v = np.zeros((len(g), 3, 3))
    cov_v[:, 0, 0] = cov_v[:, 1, 1] = 0.1 ** 2
    cov_v[:, 2, 2] = 100.0 ** 2
    return GnssSolution(g.time, g.lla, cov, g.v_n, cov_v, g.quality, g.n_sat, sigma_source="assumed")


def _run(seed, misalignment=True, odometer=True, text=MOVING, unsigned=False, signed=None):
    scenario = parse_scenario(text, path="moving.toml")
    ds = simulate(scenario, np.random.default_rng(seed))
    inputs = dataset_inputs(ds, scenario)
    antenna = inputs.antennas[0]
    wheel = tuple(scenario.odometer.lever_arm_m)
    data = OdometerData(ds.odometer.time, np.abs(ds.odometer.distance)) if unsigned else ds.odometer
    # the simulated car does not slide at its reference point, the IMU's: the non-holonomic point is there
    aid = AidingOptions(nonholonomic=NonholonomicAid((0.0, 0.0, 0.0)),
                        odometer=OdometerAid(data, wheel, 0.05, 0.02, signed=signed) if odometer else None)
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0) if misalignment else None)
    result = integrate(ds.imu, [Antenna(antenna.name, _no_sigma(antenna.gnss), antenna.lever_arm_m)], [],
                       inputs.noise, IntegrationOptions(options, aid))
    return ds, result


@pytest.mark.parametrize("seed, odometer", [(0, True), (1, True), (2, True), (3, True), (0, False), (1, False)])
def test_moving_start_converges_with_honest_sigmas(seed, odometer):
    """With the wheel speed (the issue's case) and, for two seeds, with the non-holonomic constraint alone."""
    ds, result = _run(seed, odometer=odometer)
    assert result.alignment.heading_source.startswith("GNSS course while moving")
    assert result.forward.trajectory.time[0] - ds.truth.time[0] < 2.0  # from the first seconds, not a stop
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        after = traj.time > traj.time[0] + 20.0
        err = errors_against_truth(traj, ds.truth)["attitude"]
        rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
        c = consistency(traj, ds.truth, after)["attitude"]
        inside = [c[n]["inside_3sd"] for n in ("roll", "pitch", "heading")]
        print(f"seed {seed} {label}: roll / pitch / heading RMS {rms.round(3)} deg, inside 3 sigma "
              f"{np.round(inside, 3)}")
        # never a reversed heading with a small sigma
        assert not np.any((np.abs(err[:, 2]) > np.radians(90.0)) & (traj.sd_rph[:, 2] < np.radians(10.0)))
        if label == "smoothed":
            mv = result.smoothed.estimates["mv"]
            print(f"    vehicle misalignment pitch / yaw {np.degrees(mv.value[-1]).round(2)} deg "
                  f"(sigma {np.degrees(mv.sd[-1]).round(2)}), true -3 / -1")
            assert rms[0] <= 1.0 and rms[1] <= 0.5 and rms[2] <= 0.5
            assert min(inside) >= 0.95
            assert np.all(np.abs(mv.value[-1] - np.radians([-3.0, -1.0])) <= 3.0 * mv.sd[-1] + np.radians(0.1))


def test_without_the_vehicle_misalignment_nhc_bends_the_attitude():
    """The same drive without the ``mv`` block: the non-holonomic constraint pulls the IMU's attitude to the
    car's axes and the sigmas do not know it (what the issue saw)."""
    ds, result = _run(0, misalignment=False)
    traj = result.smoothed
    after = traj.time > traj.time[0] + 20.0
    c = consistency(traj, ds.truth, after)["attitude"]
    print(f"without mv: inside 3 sigma roll / pitch / heading "
          f"{[round(c[n]['inside_3sd'], 3) for n in ('roll', 'pitch', 'heading')]}")
    assert min(c[n]["inside_3sd"] for n in ("pitch", "heading")) < 0.5


def _doubts(result):
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    return doubtful_periods(result, options, result.forward.noise)


_HEAD = MOVING.split("[[segment]]")[0]
REVERSING = _HEAD.replace("speed_mps = 18.0", "speed_mps = -6.0") + """
[[segment]]
type = "cruise"
duration_s = 3.0
[[segment]]
type = "turn"
angle_deg = 40.0
duration_s = 6.0
[[segment]]
type = "accelerate"
speed_mps = -3.0
duration_s = 3.0
[[segment]]
type = "stop"
duration_s = 3.0
[[segment]]
type = "accelerate"
speed_mps = 15.0
duration_s = 8.0
[[segment]]
type = "turn"
angle_deg = -60.0
duration_s = 8.0
[[segment]]
type = "cruise"
duration_s = 20.0
[[segment]]
type = "turn"
angle_deg = 45.0
duration_s = 6.0
[[segment]]
type = "cruise"
duration_s = 20.0
"""
"""Backing out at 6 m/s from the first sample (turning, slowing, stopping), then driving off forward."""


@pytest.mark.parametrize("seed, odometer", [(0, True), (1, True), (0, False), (1, False)])
def test_a_reversing_start_is_told_from_driving_forward(seed, odometer):
    """The course points against the nose: the heading bank runs both hypotheses and the data decide (with
    the signed wheel speed, and from the accelerations and turns alone); after it, the issue's bounds hold."""
    ds, result = _run(seed, odometer=odometer, text=REVERSING)
    alignment = result.alignment
    scores = {h["label"]: h["score"] for h in alignment.hypotheses}
    print(f"seed {seed}, odometer {odometer}: summed NIS {scores}")
    assert alignment.heading_source == "GNSS course while reversing (+180 deg)" and not alignment.ambiguous
    assert not any(d.kind == "heading_ambiguous" for d in _doubts(result))
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)["attitude"]
        assert not np.any((np.abs(err[:, 2]) > np.radians(90.0)) & (traj.sd_rph[:, 2] < np.radians(10.0)))
        after = traj.time > traj.time[0] + 20.0
        rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
        c = consistency(traj, ds.truth, after)["attitude"]
        inside = [c[n]["inside_3sd"] for n in ("roll", "pitch", "heading")]
        print(f"    {label}: roll / pitch / heading RMS {rms.round(3)} deg, inside 3 sigma {np.round(inside, 3)}")
        assert min(inside) >= 0.95
        if label == "smoothed":
            assert rms[0] <= 1.0 and rms[1] <= 0.5 and rms[2] <= 0.5


def test_a_forward_start_is_decided_forward():
    """The same bank on the issue's forward start: forward, by far (the other hypothesis's summed NIS is
    many times the measurements' degrees of freedom)."""
    _, result = _run(0)
    first, second = result.alignment.hypotheses
    assert first["chosen"] and not second["chosen"] and not result.alignment.ambiguous
    assert second["score"] > 10.0 * first["score"]


def test_reversing_straight_at_constant_speed_is_ambiguous_and_said():
    """Backing straight at a constant 6 m/s for 90 s: without a signed wheel speed nothing tells the nose
    from the tail (every acceleration is zero, the Earth rate is below this IMU's noise), so the run keeps
    the forward hypothesis and says, severely, that its heading may be 180 degrees off; with the wheel's
    signed speed the data decide, and rightly."""
    straight = _HEAD.replace("speed_mps = 18.0", "speed_mps = -6.0") + '[[segment]]\ntype = "cruise"\nduration_s = 90.0\n'
    _, result = _run(0, odometer=False, text=straight)
    assert result.alignment.ambiguous and result.alignment.hypotheses[0]["chosen"]
    assert result.alignment.hypotheses[0]["span_s"] > 80.0  # every span tried, up to the whole run
    doubt = [d for d in _doubts(result) if d.kind == "heading_ambiguous"]
    assert len(doubt) == 1 and doubt[0].severe and "180 deg off" in doubt[0].message
    _, result = _run(0, odometer=True, text=straight)
    assert not result.alignment.ambiguous
    assert result.alignment.heading_source == "GNSS course while reversing (+180 deg)"


def test_a_reversing_start_with_a_wheel_speed_without_a_sign():
    """A CAN bus's wheel speed has no sign: the same backing-out drive with the odometer's increments all
    positive. With no negative value the odometer is taken as a speed without a sign (the norm of the
    wheel's velocity), which agrees with both hypotheses, and the accelerations decide; read as signed it
    contradicts the reversing car (rejected, forced, and the smoothed heading turned 180 degrees)."""
    ds, result = _run(0, text=REVERSING, unsigned=True)
    assert result.alignment.heading_source == "GNSS course while reversing (+180 deg)"
    m = result.forward.measurements
    odometer = m.source == m.sources.index("odometer")
    assert np.all(m.kind[odometer] == KIND["odometer_unsigned"].code)
    rejected = float(np.mean(result.forward.status[odometer] != USED))
    traj = result.smoothed
    err = errors_against_truth(traj, ds.truth)["attitude"]
    after = traj.time > traj.time[0] + 20.0
    rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
    c = consistency(traj, ds.truth, after)["attitude"]
    inside = [c[n]["inside_3sd"] for n in ("roll", "pitch", "heading")]
    _, wrong = _run(0, text=REVERSING, unsigned=True, signed=True)
    w = wrong.forward.measurements
    wrong_rejected = float(np.mean(wrong.forward.status[w.source == w.sources.index("odometer")] != USED))
    wrong_err = np.degrees(np.abs(errors_against_truth(wrong.smoothed, ds.truth)["attitude"][:, 2])).max()
    print(f"without a sign: odometer not used {rejected:.3f}, smoothed RMS {rms.round(3)} deg, inside 3 sigma "
          f"{np.round(inside, 3)}; read as signed: not used {wrong_rejected:.3f}, smoothed heading error up to "
          f"{wrong_err:.1f} deg")
    assert rejected < 0.02 and min(inside) >= 0.95
    assert rms[0] <= 1.0 and rms[1] <= 0.5 and rms[2] <= 0.5
    assert wrong_rejected > 0.1


def test_a_hypothesis_whose_filter_diverges_loses_and_all_diverging_is_an_error():
    """A hypothesis whose filter leaves the finite numbers is not the drive: the bank scores it out; where
    every one does, the run stops with the filter's own error, not a traceback."""
    from dataclasses import replace

    from vanpos.errors import FilterDiverged
    from vanpos.filter.alignment import kinematic_start
    from vanpos.filter.integration import heading_bank
    from vanpos.filter.measurements import Measurements

    scenario = parse_scenario(MOVING, path="moving.toml")
    ds = simulate(scenario, np.random.default_rng(0))
    inputs = dataset_inputs(ds, scenario)
    antenna = inputs.antennas[0]
    gnss = _no_sigma(antenna.gnss)
    good = kinematic_start(ds.imu, gnss, antenna.lever_arm_m, inputs.noise)
    broken = (replace(good[0], rph=np.full(3, np.nan)), good[1], replace(good[2], heading_source="broken"))
    meas = Measurements.empty().add_gnss(antenna.name, gnss, antenna.lever_arm_m)
    options = FilterOptions("full21", None)
    _, _, alignment = heading_bank(ds.imu, [broken, good], meas, inputs.noise, options)
    assert alignment.heading_source == good[2].heading_source and not alignment.ambiguous
    assert alignment.hypotheses[0]["score"] == np.inf
    with pytest.raises(FilterDiverged, match="every moving-start hypothesis"):
        heading_bank(ds.imu, [broken, broken], meas, inputs.noise, options)


def test_vanpos_process_says_which_way_a_moving_start_went(tmp_path, capsys):
    """End to end: the backing-out drive written as files (IMU table, RTKLIB .pos), `vanpos process` on it
    prints the chosen hypothesis with both scores, and log.json and the report carry them."""
    import json

    from vanpos.cli import main
    from vanpos.sim import write_dataset

    from .test_process import sim_imu_tables

    ds = simulate(parse_scenario(REVERSING, path="reversing.toml"), np.random.default_rng(0), seed=0)
    folder = write_dataset(ds, tmp_path / "sim")
    (folder / "rev.toml").write_text(f"""
[project]
name = "rev"
{sim_imu_tables(folder)}[[gnss]]
name = "ublox"
file = "{folder / 'gnss_ublox.pos'}"
lever_arm_m = [0.5, 0.0, -1.2]
[aiding]
nonholonomic = true
[output]
dir = "out"
""")
    assert main(["process", str(folder / "rev.toml")]) == 0
    printed = capsys.readouterr().out
    assert "moving start: GNSS course while reversing (+180 deg) (summed NIS over 60 s" in printed, printed
    log = json.loads((folder / "out" / "log.json").read_text())
    chosen = [h for h in log["alignment"]["hypotheses"] if h["chosen"]]
    assert [h["label"] for h in chosen] == ["GNSS course while reversing (+180 deg)"]
    assert "hypotheses[1].chosen" in (folder / "out" / "report.html").read_text()


@pytest.mark.parametrize("text", [MOVING, REVERSING], ids=["forward", "reversing"])
def test_a_moving_start_from_position_only_fixes(text):
    """Position-only fixes (2 m, 10 Hz, no velocity): the course and acceleration come from positions a second
    either side, not from neighbouring epochs (whose difference is 14 m/s of noise: the start's heading sigma
    was 37 deg, its smoothed heading 8 deg RMS at 0 % inside 3 sigma, and the reversing drive was called
    forward). Now: the bank decides, and the attitude after 20 s is within the issue's bounds, honestly."""
    scenario = parse_scenario(text, path="moving.toml")
    ds = simulate(scenario, np.random.default_rng(0))
    inputs = dataset_inputs(ds, scenario)
    antenna = inputs.antennas[0]
    fixes = _no_sigma(antenna.gnss)
    positions = GnssSolution(fixes.time, fixes.lla, fixes.cov_ned, None, None, fixes.quality, fixes.n_sat,
                             sigma_source="assumed")
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    result = integrate(ds.imu, [Antenna(antenna.name, positions, antenna.lever_arm_m)], [], inputs.noise,
                       IntegrationOptions(options, AidingOptions(nonholonomic=NonholonomicAid((0.0, 0.0, 0.0)))))
    reversing = text is REVERSING
    assert ("reversing" in result.alignment.heading_source) == reversing
    assert not [d for d in doubtful_periods(result, options, inputs.noise) if d.severe]
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)["attitude"]
        after = traj.time > traj.time[0] + 20.0
        rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
        c = consistency(traj, ds.truth, after)["attitude"]
        inside = [c[n]["inside_3sd"] for n in ("roll", "pitch", "heading")]
        print(f"{'reversing' if reversing else 'forward'}, position-only, {label}: RMS {rms.round(3)} deg, inside 3 "
              f"sigma {np.round(inside, 3)}")
        assert min(inside) >= 0.95
        if label == "smoothed":
            assert rms[0] <= 1.0 and rms[1] <= 0.5 and rms[2] <= 0.5


PARKED = MOVING.replace("speed_mps = 18.0\n", "").replace("""[[segment]]
type = "cruise"
duration_s = 8.0""", """[[segment]]
type = "static"
duration_s = 30.0
[[segment]]
type = "accelerate"
speed_mps = 18.0
duration_s = 8.0""", 1)


def _parked_course_of(text, seed):
    """A drive of ``text`` with position-only fixes (no velocity, no sigma in the file) and its parked course:
    (ds, inputs, positions, window, (heading, sd, time, baseline), the heading's error [deg]); printed."""
    scenario = parse_scenario(text, path="parked.toml")
    ds = simulate(scenario, np.random.default_rng(seed))
    inputs = dataset_inputs(ds, scenario)
    fixes = _no_sigma(inputs.antennas[0].gnss)
    positions = GnssSolution(fixes.time, fixes.lla, fixes.cov_ned, None, None, fixes.quality, fixes.n_sat,
                             sigma_source="assumed")
    window = inputs.static_windows[0]
    course = parked_course(ds.imu, positions, window, inputs.noise)
    heading, sd, t_course, baseline = course
    parked = ds.truth.rph[np.searchsorted(ds.truth.time, window[1]), 2]
    error = float(np.degrees(np.angle(np.exp(1j * (heading - parked)))))
    print(f"seed {seed}: course {t_course - window[1]:.1f} s after the stop over {baseline} s, parked heading error "
          f"{error:.2f} deg, sigma {np.degrees(sd):.2f}")
    return ds, inputs, positions, window, course, error


@pytest.mark.parametrize("seed", [0, 1])
def test_a_parked_start_from_position_only_fixes(seed):
    """The same car parked for 30 s first, u-blox fixes without velocity: the course of the neighbouring
    epochs as it pulls out is 14 m/s of noise over 3 m/s, so the parked heading was 64-120 deg off at a sigma
    of 31-62 deg and after it 0-54 % of the heading errors inside 3 sigma, with no doubt said. Now the course
    comes from a longer difference at speed (:func:`vanpos.filter.integration.parked_course`): its sigma is a
    few degrees, the heading error inside it, and the attitude after the first 50 s honest."""
    ds, inputs, positions, window, (_, sd, _, baseline), error = _parked_course_of(PARKED, seed)
    antenna = inputs.antennas[0]
    assert baseline is not None and np.degrees(sd) < 10.0 and abs(error) < 3.0 * np.degrees(sd)
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    result = integrate(ds.imu, [Antenna(antenna.name, positions, antenna.lever_arm_m)], inputs.static_windows,
                       inputs.noise, IntegrationOptions(options, AidingOptions(nonholonomic=NonholonomicAid())))
    assert not result.alignment.moving
    assert not [d for d in doubtful_periods(result, options, inputs.noise) if d.severe]
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)["attitude"]
        after = traj.time > window[1] + 20.0
        rms = np.degrees(np.sqrt(np.mean(err[after] ** 2, axis=0)))
        c = consistency(traj, ds.truth, after)["attitude"]
        inside = [c[n]["inside_3sd"] for n in ("roll", "pitch", "heading")]
        print(f"    {label}: RMS {rms.round(3)} deg, inside 3 sigma {np.round(inside, 3)}")
        assert min(inside) >= 0.95 and rms[2] <= 0.5


def test_a_parked_start_whose_first_course_comes_minutes_later():
    """Out of the stop the van creeps at 2 m/s for 150 s (a car park) before it drives: the course comes from
    the first epoch at speed, more than two minutes after the stop, turned back through the gyro; its sigma
    says what the gyro allows over that time, and the heading is inside it."""
    text = PARKED.replace("""type = "static"
duration_s = 30.0
""", """type = "static"
duration_s = 30.0
[[segment]]
type = "accelerate"
speed_mps = 2.0
duration_s = 2.0
[[segment]]
type = "turn"
angle_deg = 90.0
duration_s = 30.0
[[segment]]
type = "cruise"
duration_s = 120.0
""", 1)
    scenario = parse_scenario(text, path="creep.toml")
    ds = simulate(scenario, np.random.default_rng(3))
    inputs = dataset_inputs(ds, scenario)
    antenna = inputs.antennas[0]
    window = inputs.static_windows[0]
    heading, sd, t_course, _ = parked_course(ds.imu, _no_sigma(antenna.gnss), window, inputs.noise)
    parked = ds.truth.rph[np.searchsorted(ds.truth.time, window[1]), 2]
    error = np.degrees(np.angle(np.exp(1j * (heading - parked))))
    print(f"course {t_course - window[1]:.1f} s after the stop: parked heading error {error:.2f} deg, sigma "
          f"{np.degrees(sd):.2f}")
    assert t_course - window[1] > 150.0 and abs(error) < 3.0 * np.degrees(sd) and np.degrees(sd) < 10.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_parked_course_across_a_gnss_gap_is_a_chord_of_its_real_span(seed):
    """Position-only fixes with a 10 s gap as the van pulls out, accelerates and starts a 60 deg turn: a
    difference across the gap is a chord over its real span, turned back from the span's middle, with its
    chord term over that span (a difference reaching back into the stop is no course). The course taken is
    inside its sigma."""
    text = PARKED + """
[[outage]]
start_s = 31.0
end_s = 41.0
"""
    ds, _, positions, window, (_, sd, t_course, baseline), error = _parked_course_of(text, seed)
    assert abs(error) < 3.0 * np.degrees(sd)
    _, _, t_lo, t_hi = gnss_velocity(positions, baseline_s=baseline, spans=True)
    last = int(np.searchsorted(positions.time, ds.truth.time[0] + 31.0)) - 1  # the last fix before the gap
    assert t_hi[last] - t_lo[last] > 10.0  # its difference spans the gap
    middle = np.isclose(0.5 * (t_lo + t_hi), t_course, rtol=0.0, atol=1e-6)
    assert np.any(middle)  # the course is dated at a span's middle
    assert np.all(t_lo[middle] >= window[1])  # its span does not reach into the stop


def test_a_start_too_uncertain_for_the_linear_filter_is_said_parked_too():
    """A parked start given a heading at 45 deg sigma (a user's rough guess) is flagged like a moving one."""
    scenario = parse_scenario(PARKED, path="parked.toml")
    ds = simulate(scenario, np.random.default_rng(0))
    inputs = dataset_inputs(ds, scenario)
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    aid = AidingOptions(nonholonomic=NonholonomicAid(), heading=float(ds.truth.rph[0, 2]) + 0.5,
                        heading_sd=np.radians(45.0))
    result = integrate(ds.imu, inputs.antennas, inputs.static_windows, inputs.noise,
                       IntegrationOptions(options, aid, smoother=False))
    doubts = [d for d in doubtful_periods(result, options, inputs.noise) if d.kind == "start_uncertain"]
    assert len(doubts) == 1 and doubts[0].severe and "parked start" in doubts[0].message


def test_a_moving_start_too_uncertain_for_the_linear_filter_is_said():
    """Position-only fixes stated at 15 m (a phone's): the course over two seconds at 18 m/s is tens of degrees
    uncertain, more than the linearised filter that takes over can carry, so the run says so, severely, over
    its whole span; the same drive with the receiver's velocity says nothing of it."""
    scenario = parse_scenario(MOVING, path="moving.toml")
    ds = simulate(scenario, np.random.default_rng(0))
    inputs = dataset_inputs(ds, scenario)
    antenna = inputs.antennas[0]
    fixes = _no_sigma(antenna.gnss)
    positions = GnssSolution(fixes.time, fixes.lla, fixes.cov_ned * 7.5 ** 2, None, None, fixes.quality,
                             fixes.n_sat, sigma_source="assumed")
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    aid = AidingOptions(nonholonomic=NonholonomicAid((0.0, 0.0, 0.0)))
    for gnss, expected in ((positions, True), (fixes, False)):
        result = integrate(ds.imu, [Antenna(antenna.name, gnss, antenna.lever_arm_m)], [], inputs.noise,
                           IntegrationOptions(options, aid))
        doubts = [d for d in doubtful_periods(result, options, inputs.noise) if d.kind == "start_uncertain"]
        print(f"velocity {gnss.v_n is not None}: start sigma {np.degrees(result.alignment.sd_rph).round(1)} deg, "
              f"doubt {bool(doubts)}")
        assert bool(doubts) == expected
        if expected:
            assert doubts[0].severe and doubts[0].end == result.forward.trajectory.time[-1]
