"""The integrated filter on simulation, scored against truth: accuracy, honesty (3 sigma, NEES), gating,
the paper's vertical reset, the propagation interval, and the fine alignment."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from vanpos.containers import GnssSolution, ImuData
from vanpos.evaluation import consistency
from vanpos.filter import NoiseModel
from vanpos.filter.alignment import fine_align
from vanpos.filter.integration import AidingOptions, Antenna, HeadingSeries, HeightSeries, IntegrationOptions, \
    NonholonomicAid, alignment_heading, integrate
from vanpos.filter.options import FilterOptions
from vanpos.simulated import dataset_inputs, static_windows
from vanpos.filter.layout import estimate_slice, layout
from vanpos.filter.measurements import FORCED, REALIGN
from vanpos.filter.noise import GnssErrorModel
from vanpos.filter.smoother import smooth_epochs
from vanpos.geodesy import lla_difference_ned
from vanpos import rotation
from vanpos.rotation import attitude_error, mat_from_rph, rph_from_mat, wrap_pi
from vanpos.sim import simulate
from vanpos.grades import grade


def _setup(scenario, seed, imu_grade=None):
    ds = simulate(scenario, np.random.default_rng(seed), imu_grade=imu_grade)
    inputs = dataset_inputs(ds, scenario)
    return ds, inputs.noise, inputs.gnss_error, inputs.antennas, inputs.static_windows


def _options(gnss_error, layout="full21", smoother=True, aiding=None, **filter_options):
    return IntegrationOptions(FilterOptions(layout, gnss_error, **filter_options), aiding or AidingOptions(),
                              smoother)


def _nav_error(traj_lla, traj_v, traj_q, truth, k):
    C_true = mat_from_rph(truth.rph[k])
    C = Rotation.from_quat(traj_q, scalar_first=True).as_matrix()
    return np.concatenate([lla_difference_ned(traj_lla, truth.lla[k]), traj_v - truth.v_n[k],
                           Rotation.from_matrix(C_true @ C.T).as_rotvec()])


def test_nees_over_seeds_inside_the_chi2_band(short_van_scenario):
    """Average NEES of position, velocity and attitude (9 dof) over 12 seeds, forward and smoothed."""
    seeds = range(12)
    nav = list(range(9))
    forward_nees, smoothed_nees = [], []
    for seed in seeds:
        ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, seed)
        result = integrate(ds.imu, antennas, windows, noise, _options(gnss_error))
        fwd = result.forward
        t_end = windows[-1][0] - 5.0  # still driving, after the turns
        e = int(np.searchsorted(fwd.imu.time[fwd.epoch_k], t_end))
        k = fwd.epoch_k[e]
        tr = fwd.trajectory
        err = _nav_error(tr.lla[k], tr.v_n[k], tr.extra["q_nb"][k], ds.truth, k)
        forward_nees.append(err @ np.linalg.solve(fwd.covariance(e)[np.ix_(nav, nav)], err))
        _, Ps = smooth_epochs(fwd)
        e = int(np.searchsorted(fwd.imu.time[fwd.epoch_k], windows[0][1] + 100.0))  # mid-drive
        k = fwd.epoch_k[e]
        sm = result.smoothed
        err = _nav_error(sm.lla[k], sm.v_n[k], sm.extra["q_nb"][k], ds.truth, k)
        smoothed_nees.append(err @ np.linalg.solve(Ps[e][np.ix_(nav, nav)], err))
    n = len(seeds)
    low, high = chi2.ppf([0.025, 0.975], 9 * n) / n
    print(f"average NEES over {n} seeds (9 dof): forward {np.mean(forward_nees):.2f}, smoothed "
          f"{np.mean(smoothed_nees):.2f}; 95 % band {low:.2f}..{high:.2f}")
    assert low <= np.mean(forward_nees) <= high, (np.mean(forward_nees), low, high, forward_nees)
    assert low <= np.mean(smoothed_nees) <= high, (np.mean(smoothed_nees), low, high, smoothed_nees)


@pytest.fixture(scope="module")
def van_run(short_van_scenario):
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 3)
    return ds, windows, integrate(ds.imu, antennas, windows, noise, _options(gnss_error))


def test_errors_inside_three_sigma_after_the_first_turn(van_run):
    ds, windows, result = van_run
    turn = windows[0][1] + 40.0
    for traj in (result.forward.trajectory, result.smoothed):
        cons = consistency(traj, ds.truth, traj.time >= turn)
        for quantity, components in cons.items():
            for name, c in components.items():
                assert c["inside_3sd"] >= 0.95, (quantity, name, c)


def test_smoother_beats_the_forward_filter_and_estimates_sensor_errors(van_run):
    ds, windows, result = van_run
    truth = ds.truth
    nav = truth.time >= windows[0][1]
    rms = {}
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        att = attitude_error(traj.rph, truth.rph)[nav]
        rms[label] = np.sqrt(np.mean(att ** 2, axis=0))
    assert np.all(rms["smoothed"] < rms["forward"])
    assert np.all(np.degrees(rms["smoothed"]) < [0.05, 0.05, 0.3])
    # the horizontal accelerometer biases are found to a tenth of their turn-on sigma
    est = result.smoothed.extra["sensor"][-1, estimate_slice("ba")][:2]
    true = ds.imu_errors.accel.bias_history[-1, :2]
    assert np.all(np.abs(est - true) < 0.1 * grade("vg600ca").accel.bias)


def test_outliers_are_rejected_and_reported(short_van_scenario):
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    g = antennas[0].gnss
    lla = g.lla.copy()
    bad = np.array([100, 150, 200])
    lla[bad, 0] += 30.0 / 6.37e6  # 30 m north
    antennas[0] = Antenna(antennas[0].name, GnssSolution(g.time, lla, g.cov_ned, g.v_n, g.cov_v_ned),
                          antennas[0].lever_arm_m)
    result = integrate(ds.imu, antennas, windows, noise, _options(gnss_error, smoother=False))
    rejected = [r for r in result.forward.rejected() if r["source"] == "primary position"]
    assert sorted(r["time"] for r in rejected) == pytest.approx(sorted(g.time[bad]))
    assert all(r["nis"] > 100 for r in rejected)
    pos = lla_difference_ned(result.forward.trajectory.lla, ds.truth.lla)
    assert np.max(np.abs(pos[:, 0])) < 1.5
    summary = result.forward.measurement_summary()["primary position"]
    assert summary["rejected"] == 3 and summary["used"] == len(g.time) - 3 - summary["outside_data"]


def test_paper19_resets_the_vertical_channel_from_gnss(short_van_scenario):
    ds, noise, _, antennas, windows = _setup(short_van_scenario, 5)
    result = integrate(ds.imu, antennas, windows, noise, _options(None, layout="paper19", misalignment=False))
    assert result.forward.layout.n == 19 and layout("paper19").block("pos").tolist() == [0, 1]
    traj = result.forward.trajectory
    # the height follows the DGPS height: its error is the GNSS vertical error, and so is its sigma
    down = lla_difference_ned(traj.lla, ds.truth.lla)[:, 2]
    sd_gnss = np.sqrt(0.5 ** 2 + 0.2 ** 2)
    assert np.sqrt(np.mean(down ** 2)) < 1.5 * sd_gnss
    assert np.allclose(traj.sd_ned[:, 2], sd_gnss)
    assert np.all(np.isfinite(result.smoothed.sd_ned))


def test_propagation_interval_does_not_change_the_result(short_van_scenario):
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 6)
    runs = {dt: integrate(ds.imu, antennas, windows, noise, _options(gnss_error, max_interval_s=dt))
            for dt in (1.0, 0.02)}
    coarse, fine = runs[1.0].smoothed, runs[0.02].smoothed
    att = np.degrees(attitude_error(coarse.rph, fine.rph))
    pos = lla_difference_ned(coarse.lla, fine.lla)
    print(f"1 s against 0.02 s propagation, smoothed: largest attitude difference {np.abs(att).max(axis=0)} deg, "
          f"position {np.abs(pos).max():.4f} m, sigma ratio {np.max(np.abs(coarse.sd_rph / fine.sd_rph - 1)):.4f}")
    assert np.max(np.abs(att[:, :2])) < 0.005 and np.max(np.abs(att[:, 2])) < 0.02
    assert np.max(np.abs(pos)) < 0.01
    assert np.allclose(coarse.sd_rph[:, :2], fine.sd_rph[:, :2], rtol=0.05)
    assert np.allclose(coarse.sd_ned, fine.sd_ned, rtol=0.05)


def _rotated(ds, scenario, C_bs):
    """The data set as seen by an IMU mounted with rotation C_bs (old body -> new axes C_bs^T)."""
    R = C_bs.T
    imu = ImuData(ds.imu.time, ds.imu.dtheta_b @ R.T, ds.imu.dv_b @ R.T)
    antennas = [Antenna(a.name, ds.gnss[a.name], R @ a.lever_arm_m) for a in scenario.gnss.antennas]
    rph_true = rph_from_mat(mat_from_rph(ds.truth.rph) @ C_bs)
    return imu, antennas, rph_true


@pytest.mark.parametrize("accel_errors", [False, True])
def test_fine_alignment_of_a_tilted_imu(van_scenario, accel_errors):
    """The 230 s parked start of 4s-van with the IMU tilted as the paper's van (roll 0.12, pitch
    -4.14 deg) and turned 30 deg in its mount.

    Without the accelerometer errors that look like a tilt while parked (turn-on bias, axis
    misalignment, scale factor on the tilted axes) the fine alignment levels to better than the
    paper's 0.02 deg; with them the tilt error is their sum over g, and the reported sigma says so —
    except along the antenna baseline, whose elevation the two antennas measure.
    """
    base = grade("vg600ca")
    g = base if accel_errors else replace(base, accel=replace(base.accel, bias=0.0, misalignment=0.0,
                                                               scale_factor=0.0))
    ds = simulate(van_scenario, np.random.default_rng(7), imu_grade=g)
    noise = NoiseModel.from_grade(g, ds.imu.rate_hz)
    C_bs = mat_from_rph(np.radians([0.12, -4.14, 30.0]))
    imu, antennas, rph_true = _rotated(ds, van_scenario, C_bs)
    window = static_windows(van_scenario, ds.truth.time[0])[0]
    heading, sd_heading, baseline, source = alignment_heading(imu, antennas, window)
    al = fine_align(imu, antennas[0].gnss, antennas[0].lever_arm_m, window, noise, heading,
                    sd_heading, baseline, source, FilterOptions("full21", GnssErrorModel((0.1, 0.1, 0.2), 60.0)))
    k = int(np.searchsorted(ds.truth.time, al.time))
    err = np.degrees(attitude_error(al.rph, rph_true[k]))
    sd = np.degrees(al.sd_rph)
    assert np.all(np.abs(err) <= 3 * sd), (err, sd)
    assert abs(np.degrees(wrap_pi(rph_true[k, 2] - al.coarse_rph[2]))) < 0.3  # eq. 1 with the tilt
    if accel_errors:
        level = np.degrees(base.accel.bias / 9.8)
        assert 0.8 * level < np.max(sd[:2]) < 1.5 * level  # the tilt across the baseline stays unknown
    else:
        assert np.all(np.abs(err[:2]) <= 0.02) and np.all(sd[:2] <= 0.02), (err, sd)


def test_gnss_is_used_at_its_own_time_stamps(short_van_scenario):
    """GNSS epochs 10 ms after the IMU samples (half an interval): the filter interpolates to them.

    Snapping them to the next IMU sample instead would put the antenna 0.1 m behind at 10 m/s; the
    along-track error shows which one the filter does.
    """
    from tests.conftest import SHORT_VAN_SCENARIO
    from vanpos.sim import parse_scenario

    text = SHORT_VAN_SCENARIO.replace("rate_hz = 1.0\nquality = 4", "rate_hz = 1.0\ntime_offset_s = 0.01\nquality = 4")
    scenario = parse_scenario(text, path="offset.toml")
    ds, noise, gnss_error, antennas, windows = _setup(scenario, 8)
    assert np.allclose(np.mod(antennas[0].gnss.time - ds.imu.time[0], 0.02), 0.01, atol=1e-6)
    along = {}
    for label, shift in (("own", 0.0), ("snapped", 0.01)):
        moved = []
        for a in antennas:
            g = a.gnss
            moved.append(Antenna(a.name, GnssSolution(g.time + shift, g.lla, g.cov_ned, g.v_n, g.cov_v_ned),
                                 a.lever_arm_m))
        result = integrate(ds.imu, moved, windows, noise, _options(gnss_error, smoother=False))
        traj = result.forward.trajectory
        err = lla_difference_ned(traj.lla, ds.truth.lla)
        v = ds.truth.v_n
        speed = np.linalg.norm(v[:, :2], axis=1)
        fast = speed > 9.0
        along[label] = np.mean(np.sum(err[fast, :2] * v[fast, :2], axis=1) / speed[fast])
    assert abs(along["own"]) < 0.03
    # read 10 ms late, each fix pulls the van 0.1 m back at 10 m/s
    assert along["own"] - along["snapped"] > 0.07


def test_noise_model_from_datasheet_units_matches_the_grade():
    from vanpos.errors import VanposInputError

    g = grade("tactical")  # a grade without rate-output rounding, so the two agree exactly
    from_grade = NoiseModel.from_grade(g, 200.0)
    sheet = NoiseModel.from_datasheet(arw_deg_per_sqrt_h=0.125, vrw_mps_per_sqrt_h=0.03, gyro_bias_deg_per_h=1.0,
                                      accel_bias_mg=1.0, gyro_bias_instability_deg_per_h=0.35,
                                      accel_bias_instability_ug=50.0, bias_correlation_time_s=3600.0,
                                      gyro_scale_factor_ppm=150.0, accel_scale_factor_ppm=300.0,
                                      gyro_misalignment_mrad=0.1, accel_misalignment_mrad=0.1)
    assert np.allclose(sheet.continuous_psd(), from_grade.continuous_psd(), rtol=1e-12)
    for block, sd in sheet.block_sd().items():
        assert np.allclose(sd, from_grade.block_sd()[block], rtol=1e-12), block
    with pytest.raises(VanposInputError, match="arw_deg_per_sqrt_h"):
        NoiseModel.from_datasheet(arw_deg_per_sqrt_h=-1.0, vrw_mps_per_sqrt_h=0.03, gyro_bias_deg_per_h=1.0,
                                  accel_bias_mg=1.0, gyro_bias_instability_deg_per_h=0.35,
                                  accel_bias_instability_ug=50.0, bias_correlation_time_s=3600.0,
                                  gyro_scale_factor_ppm=150.0, accel_scale_factor_ppm=300.0)


def test_noise_model_from_datasheet_under_a_profiler():
    """A profiler or debugger (sys.setprofile reading each frame's locals) adds to a function's ``locals()``
    while it is iterated: from_datasheet raised "dictionary changed size during iteration" under pyinstrument."""
    import sys

    def profile(frame, event, arg):
        frame.f_locals  # what a profiler's or debugger's look at the frame does

    figures = dict(arw_deg_per_sqrt_h=0.125, vrw_mps_per_sqrt_h=0.03, gyro_bias_deg_per_h=1.0, accel_bias_mg=1.0)
    sys.setprofile(profile)
    try:
        profiled = NoiseModel.from_datasheet(**figures)
    finally:
        sys.setprofile(None)
    assert np.array_equal(profiled.continuous_psd(), NoiseModel.from_datasheet(**figures).continuous_psd())


def test_alignment_heading_sources(short_van_scenario):
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 9)
    true_heading = ds.truth.rph[0, 2]
    heading, sd, baseline, source = alignment_heading(ds.imu, antennas, windows[0])
    assert "twin antennas" in source and baseline is not None
    assert abs(wrap_pi(heading - true_heading)) < 3 * sd + 1e-3 and sd < np.radians(0.1)
    heading, sd, baseline, source = alignment_heading(ds.imu, antennas[:1], windows[0])
    assert source.startswith("GNSS course ") and baseline is None
    # the course's few degrees (slip and mounting); the gyro's noise model adds to it
    assert abs(wrap_pi(heading - true_heading)) < np.radians(2.0) and sd == pytest.approx(np.radians(5.0), rel=0.05)
    _, sd_noise, _, _ = alignment_heading(ds.imu, antennas[:1], windows[0], noise=noise)
    assert sd_noise >= sd
    heading, sd, baseline, source = alignment_heading(ds.imu, antennas, windows[0], heading=1.0,
                                                      sd_heading=0.1)
    assert (heading, sd, baseline, source) == (1.0, 0.1, None, "given")
    # with one antenna and the course heading the filter still aligns and navigates
    result = integrate(ds.imu, antennas[:1], windows, noise, _options(gnss_error, smoother=False))
    att = attitude_error(result.forward.trajectory.rph, ds.truth.rph)
    late = result.forward.trajectory.time > windows[0][1] + 60
    assert np.degrees(np.sqrt(np.mean(att[late, 2] ** 2))) < 0.5


def _parts_are_the_records(forward):
    """The parts of the covariances a pass kept per epoch (made by the kernel as it recorded each epoch) are those
    of its records: after every change the epoch made to its record (a re-alignment's turn, a forced measurement's
    inflation)."""
    from vanpos.filter.kalman import unpack_stack

    n = forward.layout.n
    active = np.asarray(forward.layout.active, np.int64)
    att = np.asarray(forward.layout.block("att"), np.int64)
    expected = []
    for packed in (forward.P_plus, forward.P_minus):
        full = unpack_stack(packed, n)
        diag = np.diagonal(full, axis1=1, axis2=2)
        var = np.full((len(full), 6), np.nan)
        var[:, active[active < 6]] = diag[:, active < 6]
        expected.append((var, full[:, att][:, :, att], diag))
    (var_p, att_p, diag_p), (var_m, att_m, _) = expected
    for kept, read in zip(forward.parts, (var_p, att_p, var_m, att_m, diag_p)):
        np.testing.assert_array_equal(kept, read)


def test_a_lost_filter_is_brought_back_by_forced_measurements(short_van_scenario):
    """Started 20 deg off in heading with a 0.5 deg sigma, the filter rejects every GNSS fix once the
    van moves; after five in a row of one source the next re-aligns the heading to the course (a
    velocity) or is forced in with the covariance inflated to fit (a position), and the filter
    converges. With that switched off it stays lost."""
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 10)
    wrong = ds.truth.rph[0, 2] + np.radians(20.0)
    runs = {}
    for label, limit in (("recovering", 5), ("never", 10 ** 9)):
        result = integrate(ds.imu, antennas[:1], windows, noise, _options(
            gnss_error, smoother=False, max_rejections=limit, aiding=AidingOptions(heading=wrong, heading_sd=np.radians(0.5))))
        pos = lla_difference_ned(result.forward.trajectory.lla, ds.truth.lla)
        late = result.forward.trajectory.time > windows[-1][0] - 30.0
        runs[label] = (result, np.sqrt(np.mean(pos[late, :2] ** 2)))
    recovering, error = runs["recovering"]
    assert len(recovering.forward.rejected(FORCED)) + len(recovering.forward.rejected(REALIGN)) > 0
    _parts_are_the_records(recovering.forward)
    assert error < 1.0, error
    assert runs["never"][1] > 10 * error


def test_imu_time_offset_is_estimated(short_van_scenario):
    """IMU stamps 0.1 s late (the real drive's problem): the time-offset state finds it."""
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 11)
    late = ImuData(ds.imu.time + 0.1, ds.imu.dtheta_b, ds.imu.dv_b)
    shifted = [(a + 0.1, b + 0.1) for a, b in windows]
    result = integrate(late, antennas, shifted, noise, _options(gnss_error, time_offset_sd_s=0.2))
    fwd, sm = result.forward.trajectory, result.smoothed
    tau, sd = fwd.estimates["dt"].value[-1, 0], fwd.estimates["dt"].sd[-1, 0]
    print(f"estimated IMU delay {tau * 1e3:.1f} ms, sigma {sd * 1e3:.1f} ms")
    assert abs(tau - 0.1) < 3 * sd and sd < 0.01
    assert np.allclose(fwd.time, late.time - tau)  # the forward trajectory is on GPS time too
    tau_s = sm.estimates["dt"].value[0, 0]
    assert abs(tau_s - 0.1) < 3 * sm.estimates["dt"].sd[0, 0]
    # the smoothed trajectory is on GPS time again: read at the true times it matches the truth; read
    # on the IMU's late stamps it would be a metre off at 10 m/s
    assert np.allclose(sm.time, ds.truth.time + 0.1 - tau_s)

    def horizontal_rms(times):
        lla = np.column_stack([np.interp(times, sm.time, sm.lla[:, i]) for i in range(3)])
        d = lla_difference_ned(lla[50:-50], ds.truth.lla[50:-50])
        return np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))

    assert horizontal_rms(ds.truth.time) < 0.2
    assert horizontal_rms(ds.truth.time + 0.1) > 0.5


def test_imu_clock_drift_is_estimated(short_van_scenario):
    """IMU stamps late by 0.05 s at the start and running 300 ppm fast (an IMU clock at the wrong rate,
    as in the real drive's converted file): the offset and its drift are found, and both trajectories
    are on GPS time again."""
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 12)
    t0 = ds.imu.time[0]

    def stamp(t):
        return t + 0.05 + 300e-6 * (t - t0)

    late = ImuData(stamp(ds.imu.time), ds.imu.dtheta_b, ds.imu.dv_b)
    shifted = [(stamp(a), stamp(b)) for a, b in windows]
    result = integrate(late, antennas, shifted, noise, _options(gnss_error, time_offset_sd_s=0.2, time_drift_sd=1e-3))
    sm = result.smoothed
    tau, sd = sm.estimates["dt"].value[0, 0], sm.estimates["dt"].sd[0, 0]
    rate, sd_rate = sm.estimates["dtr"].value[0, 0], sm.estimates["dtr"].sd[0, 0]
    print(f"offset {tau * 1e3:.1f} ms (sigma {sd * 1e3:.1f}), drift {rate * 1e6:.0f} ppm (sigma {sd_rate * 1e6:.0f})")
    # the run starts after the alignment: its reference time is the first filtered sample
    t_ref = late.time[result.forward.start]
    expected = 0.05 + 300e-6 * (t_ref - 0.05 - t0) / (1 + 300e-6)
    assert abs(tau - expected) < 3 * sd and abs(rate - 300e-6) < 3 * sd_rate and sd_rate < 100e-6
    for traj in (result.forward.trajectory, sm):
        lla = np.column_stack([np.interp(ds.truth.time, traj.time, traj.lla[:, i]) for i in range(3)])
        inside = (ds.truth.time > traj.time[0] + 1) & (ds.truth.time < traj.time[-1] - 1)
        d = lla_difference_ned(lla[inside], ds.truth.lla[inside])
        assert np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)) < 0.3


def test_a_known_height_pins_the_vertical_channel(short_van_scenario):
    """The height kind: with the GNSS height withheld (its down row given an enormous variance), heights
    of the IMU point known to 3 cm at 1 Hz bring the down error from metres to centimetres, inside 3 sigma."""
    ds, noise, _, antennas, windows = _setup(short_van_scenario, 13)
    g = antennas[0].gnss
    cov = g.cov_ned.copy()
    cov[:, 2, :] = cov[:, :, 2] = 0.0
    cov[:, 2, 2] = 1e4  # 100 m: no height from the GNSS
    loose = [Antenna(antennas[0].name, GnssSolution(g.time, g.lla, cov, g.v_n, g.cov_v_ned * 1e4, g.quality,
                                                     g.n_sat), antennas[0].lever_arm_m)]
    rng = np.random.default_rng(0)
    t = ds.truth.time[::int(ds.imu.rate_hz)]
    h = ds.truth.lla[::int(ds.imu.rate_hz), 2] + rng.normal(0.0, 0.03, len(t))
    without = integrate(ds.imu, loose, windows, noise, _options(None, smoother=False, misalignment=False))
    aided = integrate(ds.imu, loose, windows, noise, _options(
        None, smoother=False, misalignment=False, aiding=AidingOptions(heights=(HeightSeries("benchmark", t, h, 0.03),))))
    late = ds.truth.time > windows[0][1] + 30
    down = {label: lla_difference_ned(r.forward.trajectory.lla, ds.truth.lla)[late, 2]
            for label, r in (("without", without), ("aided", aided))}
    rms = {k: float(np.sqrt(np.mean(v ** 2))) for k, v in down.items()}
    print(f"down RMS without the heights {rms['without']:.3f} m, with them {rms['aided']:.3f} m")
    assert rms["aided"] < 0.05 < rms["without"], rms
    sd = aided.forward.trajectory.sd_ned[late, 2]
    assert np.mean(np.abs(down["aided"]) <= 3 * sd) > 0.95
    assert aided.forward.measurement_summary()["benchmark"]["used"] > 0.9 * len(t)


def test_rejections_are_counted_per_source(short_van_scenario):
    """Two heading sources of the same kind, one right and one 30 deg off, interleaved: the wrong one's
    run of rejections is its own (counted per source, not per kind), so after five it is forced in and
    reported so; the right one is never rejected before that."""
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 14)
    t = ds.truth.time[::int(ds.imu.rate_hz)]
    t = t[(t > windows[0][1] + 5) & (t < windows[0][1] + 40)]
    idx = np.searchsorted(ds.truth.time, t)
    good = HeadingSeries("compass", t, ds.truth.rph[idx, 2], np.radians(0.5))
    bad = HeadingSeries("broken compass", t + 0.5, ds.truth.rph[idx, 2] + np.radians(30.0), np.radians(0.5))
    result = integrate(ds.imu, antennas, windows, noise, _options(
        gnss_error, smoother=False, aiding=AidingOptions(headings=(good, bad))))
    summary = result.forward.measurement_summary()
    assert summary["broken compass"]["rejected"] >= 5 and summary["broken compass"]["forced"] > 0, summary
    first_forced = min(r["time"] for r in result.forward.rejected(FORCED) if r["source"] == "broken compass")
    assert not [r for r in result.forward.rejected() if r["source"] == "compass" and r["time"] < first_forced]


def test_the_forward_pass_in_chunks_is_the_pass_in_one(short_van_scenario, monkeypatch):
    """The compiled forward pass resumes from its carried state: run in chunks of 997 samples and 61 epochs
    (stopping early where the epoch buffer fills, mid-outage, mid-stop), its records on disk, the smoother
    reading them back in blocks of 53 epochs and the trajectories made in blocks of 1009 samples (their
    time-offset resampling across block ends), it gives the one pass's numbers bit for bit."""
    import vanpos.filter.forward as forward
    import vanpos.filter.records as records
    import vanpos.filter.smoother as smoother

    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    aiding = AidingOptions(nonholonomic=NonholonomicAid())
    one = integrate(ds.imu, antennas, windows, noise, _options(gnss_error, aiding=aiding, time_offset_sd_s=0.05))
    assert not one.forward.records.on_disk
    monkeypatch.setattr(forward, "CHUNK_SAMPLES", 997)
    monkeypatch.setattr(forward, "CHUNK_EPOCHS", 61)
    monkeypatch.setattr(forward, "BLOCK_SAMPLES", 1009)  # trajectories made in blocks of samples
    monkeypatch.setattr(smoother, "EPOCH_BLOCK", 53)  # the backward pass in blocks of epochs
    monkeypatch.setattr(records, "MEMORY_BUDGET", 10000)  # the records on disk
    many = integrate(ds.imu, antennas, windows, noise, _options(gnss_error, aiding=aiding, time_offset_sd_s=0.05))
    assert many.forward.records.on_disk and many.forward.nav.on_disk
    a, b = one.forward, many.forward
    assert len(a.epoch_k) > 10 * 61 and len(a.imu) > 10 * 997  # many chunks, both ways
    for name in ("epoch_k", "P_minus", "P_plus", "Phi_top", "Phi_diag", "dx", "estimates", "status", "nis", "innovation"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    _parts_are_the_records(b)
    # the bound by which a chunk knows a next one is certain (and its buffers are made meanwhile) is one
    assert len(a.measurements.time) / 2 < forward.epochs_at_least(a.imu.time[a.start:], a.measurements.time) <= \
        len(a.epoch_k)
    for x, y in zip(a.states, b.states):
        np.testing.assert_array_equal(x, y)
    for name in ("time", "lla", "v_n", "rph", "sd_ned", "sd_rph"):
        np.testing.assert_array_equal(getattr(one.smoothed, name), getattr(many.smoothed, name), err_msg=name)
        np.testing.assert_array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name), err_msg=name)
    np.testing.assert_array_equal(one.smoothed.extra["sensor"], many.smoothed.extra["sensor"])
    np.testing.assert_array_equal(one.smoothed.estimates["bg"].sd, many.smoothed.estimates["bg"].sd)
    # the same chunks kept in memory: the store holds the kernel's buffers as they are, the smoother reads
    # across their ends
    monkeypatch.setattr(records, "MEMORY_BUDGET", 1 << 40)
    kept = integrate(ds.imu, antennas, windows, noise, _options(gnss_error, aiding=aiding, time_offset_sd_s=0.05))
    assert not kept.forward.records.on_disk and len(kept.forward.records._starts) > 10
    for name in ("time", "lla", "v_n", "rph", "sd_ned", "sd_rph"):
        np.testing.assert_array_equal(getattr(one.smoothed, name), getattr(kept.smoothed, name), err_msg=name)
    np.testing.assert_array_equal(a.P_plus, kept.forward.P_plus)



def test_the_backward_passs_own_gains_are_in_every_ahead_of_time_module(short_van_scenario, monkeypatch):
    """A run whose gains outgrow :data:`vanpos.filter.smoother.GAINS_AHEAD_BYTES` (a long one) has the backward
    pass make them from the records (read-only rows, in memory or read from their file): the argument types of those
    calls are declared for every module (:func:`vanpos.numba_cache.declare_ahead_of_time`), so no such run
    starts numba for them."""
    import vanpos.filter.records as records
    import vanpos.filter.smoother as smoother
    from vanpos import aot, numba_cache

    seen = set()
    real = numba_cache.Compiled._ahead

    def ahead(compiled, args):
        if compiled.qualified.startswith("vanpos.filter.smoother."):
            seen.add((compiled.qualified, numba_cache.argument_key(args)))
        return real(compiled, args)

    monkeypatch.setattr(numba_cache.Compiled, "_ahead", ahead)
    monkeypatch.setattr(smoother.GainsAhead.__init__, "__defaults__", (0,))  # no room: none made during the pass
    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    for budget in (records.MEMORY_BUDGET, 10000):  # the records in memory, and in their files
        monkeypatch.setattr(records, "MEMORY_BUDGET", budget)
        result = integrate(ds.imu, antennas, windows, noise, _options(gnss_error))
        assert result.forward.records.on_disk == (budget == 10000)
    assert {name for name, _ in seen} == {"vanpos.filter.smoother._gains", "vanpos.filter.smoother._recurse"}
    assert seen <= aot.declared()


def test_epoch_buffers_hand_out_the_set_touched_meanwhile_and_never_one_in_use():
    """The forward pass's buffers (:class:`vanpos.filter.forward.EpochBuffers`): each set has the kernel's
    shapes; the next set is the one made (and written, all zeros) while the last was in use; no set shares memory
    with another the pass still holds (the record store keeps them); a new capacity makes a new set; closing ends
    the thread."""
    import threading

    from vanpos.filter.forward import EpochBuffers
    from vanpos.filter.layout import N_ESTIMATES, N_PHYSICAL

    buffers = EpochBuffers(10, 3, 4)
    written = []  # (address, bytes) the thread wrote
    real = buffers._memset
    buffers._memset = lambda address, value, size: written.append((address, size)) or real(address, value, size)
    first = buffers.take(7)
    assert [a.shape for a in first] == [(7,), (7, 10), (7, 10), (7, 3, 4), (7, 4), (7, N_PHYSICAL), (7, N_ESTIMATES),
                                        (7, 4), (7, 4), (7, 6), (7, 6), (7, 3, 3), (7, 3, 3)]
    assert first[0].dtype == np.int64 and all(a.dtype == np.float64 for a in first[1:])
    ahead = buffers._ahead[1]
    for a in first:
        a.fill(7)  # the pass writes into the set it holds
    second = buffers.take(7)
    assert all(x is y for x, y in zip(second, ahead)) and all(not a.any() for a in second)
    assert set(written) >= {(a.ctypes.data, a.nbytes) for a in second}  # every array of it written whole
    held = [first, second, buffers.take(7), buffers.take(5)]
    assert held[3][1].shape == (5, 10)
    for i, a in enumerate(held):
        for b in held[i + 1:]:
            assert not any(np.shares_memory(x, y) for x in a for y in b)
    assert all((a == 7).all() for a in first)  # nothing wrote into a set once handed out
    # a chunk that may end the pass gets no next set made meanwhile (closing would wait for its writing)
    buffers._ahead[2].result()  # the set made beside the last one is written
    written.clear()
    last = buffers.take(5, more=False)
    assert buffers._ahead is None and not written
    assert not any(np.shares_memory(x, y) for x in last for y in held[3])
    buffers.close()
    assert not any(t.name.startswith("vanpos-epoch-buffers") for t in threading.enumerate())


def test_record_store_reads_across_blocks_read_only(tmp_path):
    """Rows across the ends of blocks kept in memory, and from the file, are the rows appended; what a read
    gives cannot be written to (a view of the store's own block where one holds the rows)."""
    from vanpos.filter.records import RecordStore

    rows = np.arange(60.0).reshape(30, 2)
    for budget in (1 << 20, 100):  # in memory; on disk after the first blocks
        store = RecordStore({"x": (float, (2,))}, budget=budget, folder=tmp_path)
        for a, b in ((0, 7), (7, 8), (8, 20), (20, 30)):
            store.append(own=True, x=rows[a:b].copy())
        assert store.on_disk == (budget == 100)
        for start, stop in ((0, 30), (3, 7), (6, 9), (7, 8), (5, 25), (19, 21), (29, 40)):
            got = store.read("x", start, stop)
            np.testing.assert_array_equal(got, rows[start:stop])
            assert not got.flags.writeable
        np.testing.assert_array_equal(store.take("x", [1, 7, 8, 29]), rows[[1, 7, 8, 29]])
        np.testing.assert_array_equal(store.array("x"), rows)
        store.close()


def test_sorted_union_is_numpys_union():
    """The trajectory's row union (a stable sort and a neighbour test) equals ``np.union1d`` of all its arrays:
    sorted, unsorted, repeated, empty."""
    from vanpos.filter.forward import sorted_union

    rng = np.random.default_rng(7)
    cases = [(np.arange(10), np.arange(10) + 1, [0, 10]), ([], []), ([5], []), (rng.integers(0, 50, 200),
             np.sort(rng.integers(0, 50, 30)), [49, 0, 0])]
    for arrays in cases:
        expected = np.array([], np.int64)
        for a in arrays:
            expected = np.union1d(expected, np.asarray(a, np.int64))
        got = sorted_union(*arrays)
        assert got.dtype == np.int64 and np.array_equal(got, expected), arrays


def test_gains_made_during_the_forward_pass_are_the_backward_passs_own(short_van_scenario, monkeypatch):
    """The gains :class:`GainsAhead` makes while the forward pass runs (its chunks of records not aligned with
    the gains' blocks) give the smoother's numbers bit for bit; where its memory runs out part way it keeps none
    and the smoother makes them all, to the same numbers; settled, or after a pass that fails, no thread of it
    is left."""
    import threading

    import vanpos.filter.forward as forward
    import vanpos.filter.integration as integration
    import vanpos.filter.smoother as smoother
    from vanpos.filter.smoother import GainsAhead, smooth_epoch_parts

    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    calls = []
    real_run = forward.run_forward
    monkeypatch.setattr(integration, "run_forward", lambda *a, **k: calls.append((a, k)) or real_run(*a, **k))
    integrate(ds.imu, antennas, windows, noise, _options(gnss_error))
    args, kwargs = calls[-1]  # the final pass
    kwargs = {k: v for k, v in kwargs.items() if k != "listener"}
    plain = real_run(*args, **kwargs)
    expected = smooth_epoch_parts(plain)
    monkeypatch.setattr(smoother, "EPOCH_BLOCK", 97)
    monkeypatch.setattr(forward, "LISTENED_CHUNK_EPOCHS", 61)
    n = plain.layout.n
    made, by = [], {}
    real_block = GainsAhead._block

    def block(self, *a):
        made.append(a[1])
        by[a[1]] = threading.current_thread().name
        if by[a[1]].startswith("vanpos-gains-ahead"):
            time.sleep(0.01)  # a thread slower than the pass: blocks are left behind when it ends
        return real_block(self, *a)

    monkeypatch.setattr(GainsAhead, "_block", block)
    blocks = -(-len(plain.epoch_k) // 97)
    for budget in (1 << 40, 8 * n * n * 98 * 3):  # room for all of them; for three blocks only
        made.clear()
        by.clear()
        ahead = GainsAhead(n, budget)
        result = real_run(*args, **kwargs, listener=ahead)
        ahead.settle()  # what a caller does before it forks
        assert not [t for t in threading.enumerate() if t.name.startswith("vanpos-gains-ahead")]
        if budget == 1 << 40:
            assert sorted(made) == [97 * i for i in range(blocks)] and len(ahead._blocks) == blocks
            # settle made the blocks the thread had not begun, here: the last ones, each once
            here = sorted(start for start, name in by.items() if name == threading.current_thread().name)
            assert here and here == [97 * i for i in range(blocks - len(here), blocks)], by
        else:  # those begun before it ran out are dropped with the rest
            assert set(made) <= {0, 97, 194} and not ahead._blocks
        for a, b in zip(smooth_epoch_parts(result, ahead), expected):
            np.testing.assert_array_equal(a, b)
        assert not ahead._blocks  # each taken once

    real_kernel, count = forward.kernel.run_forward, []

    def fails_on_the_third_chunk(*a):
        count.append(1)
        if len(count) == 3:
            raise MemoryError("no room for the records")
        return real_kernel(*a)

    monkeypatch.setattr(forward.kernel, "run_forward", fails_on_the_third_chunk)
    ahead = GainsAhead(n)
    with pytest.raises(MemoryError, match="no room"):
        real_run(*args, **kwargs, listener=ahead)
    assert not [t for t in threading.enumerate() if t.name.startswith("vanpos-gains-ahead")] and not ahead._blocks


def test_the_backward_pass_in_threads_is_the_pass_in_one(short_van_scenario, monkeypatch):
    """The smoother's gains computed in a pool of threads beside the recursion, block by block, give the
    numbers of one block in one thread bit for bit (error, covariances, the first epoch's); an error in a pool
    thread reaches the caller."""
    import vanpos.filter.smoother as smoother
    from vanpos.filter.smoother import smooth_epoch_parts

    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    result = integrate(ds.imu, antennas, windows, noise, _options(gnss_error)).forward
    assert len(result.epoch_k) > 4 * smoother.EPOCH_BLOCK
    threaded, threaded_parts = smooth_epochs(result), smooth_epoch_parts(result)
    monkeypatch.setattr(smoother, "GAIN_THREADS", 1)
    monkeypatch.setattr(smoother, "EPOCH_BLOCK", 1 << 30)
    single, single_parts = smooth_epochs(result), smooth_epoch_parts(result)
    for a, b in zip(threaded + threaded_parts, single + single_parts):
        np.testing.assert_array_equal(a, b)

    def broken(*args):
        raise MemoryError("no room for the gains")

    monkeypatch.setattr(smoother, "GAIN_THREADS", 2)
    monkeypatch.setattr(smoother, "EPOCH_BLOCK", 97)
    monkeypatch.setattr(smoother, "_gains", broken)
    with pytest.raises(MemoryError, match="no room"):
        smooth_epoch_parts(result)


@pytest.mark.parametrize("name, value", [("sg_x", np.nan), ("bg_x", np.inf), ("ba_z", -1e-6), ("sa_y", -1e-3)])
def test_a_covariance_that_is_no_covariance_stops_the_filter_naming_the_state(short_van_scenario, monkeypatch,
                                                                               name, value):
    """A variance that is not finite, or negative, ends the run with the state and the time named, never a
    trajectory with nonsense sigmas: a negative prior variance of a scale factor used to run through
    silently, a NaN one ended in numpy's LinAlgError from inside the smoother."""
    from vanpos.errors import FilterDiverged
    import vanpos.filter.forward as forward

    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    prior = forward.InitialConditions.covariance

    def covariance(self, state_layout, noise, options):
        P = prior(self, state_layout, noise, options)
        i = state_layout.names.index(name)
        P[i, i] = value
        return P

    monkeypatch.setattr(forward.InitialConditions, "covariance", covariance)
    with pytest.raises(FilterDiverged, match=rf"the filter diverged at GPS [0-9.]+ s .*the variance of {name} is "
                                             rf"{value:.6g}, not a variance"):
        integrate(ds.imu, antennas, windows, noise, _options(gnss_error))


@pytest.mark.parametrize("where, value", [("after", np.inf), ("before", np.inf), ("after", -np.inf),
                                          ("before", np.nan), ("after", -1e-300)])
def test_the_covariance_check_finds_each_kind_of_bad_variance_alone(where, value):
    """:func:`vanpos.filter.forward._check_covariance` on its own: one bad variance among good ones, after or
    before the update, is found and named with its epoch's time (an infinite one too, which in a real pass
    soon turns into NaNs); good ones pass."""
    from types import SimpleNamespace

    from vanpos.errors import FilterDiverged
    from vanpos.filter.forward import _check_covariance

    layout = SimpleNamespace(names=["a", "b", "c"])
    after, before, t = np.full((4, 3), 0.5), np.full((4, 3), 0.25), 100.0 + np.arange(4)
    _check_covariance(after, before, t, layout)
    _check_covariance(after[:0], before[:0], t[:0], layout)
    (after if where == "after" else before)[2, 1] = value
    with pytest.raises(FilterDiverged, match=rf"at GPS 102.000 s .*the variance of b is {value:.6g}, not a variance"):
        _check_covariance(after, before, t, layout)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_state_that_is_no_longer_finite_stops_the_filter_at_its_sample(short_van_scenario, value):
    """An increment that makes the navigation state non-finite (past the readers' checks: a value no reader
    would pass, put in after them) ends the pass with the first such sample's time named, never a trajectory
    of NaNs."""
    from vanpos.errors import FilterDiverged

    ds, noise, gnss_error, antennas, windows = _setup(short_van_scenario, 4)
    k = int(0.6 * len(ds.imu))
    ds.imu.dv_b = ds.imu.dv_b.copy()
    ds.imu.dv_b[k, 1] = value
    with pytest.raises(FilterDiverged, match=rf"the filter diverged at GPS {ds.imu.time[k]:.3f} s .*no longer finite"):
        integrate(ds.imu, antennas, windows, noise, _options(gnss_error))


def test_the_compiled_sample_assembly_gives_numpys_numbers_bit_for_bit():
    """The trajectory's samples are made in compiled code where it is at hand (the held states' resampling,
    :func:`vanpos.filter.kernel.resample_states`; the angles, :func:`vanpos.filter.kernel.rph_of_quats`): the
    numbers of numpy's :func:`vanpos.filter.forward.resample_pairs` and :func:`vanpos.rotation.rph_from_quat`,
    bit for bit, over random states, quaternions of either sign and unnormalised, held pairs of no span, times
    outside their pair, and gimbal lock."""
    from vanpos.filter import kernel
    from vanpos.filter.forward import resample_pairs, resampled

    rng = np.random.default_rng(8)
    n = 20000
    held0 = np.sort(rng.uniform(0, 100, n))
    held1 = held0 + np.where(rng.random(n) < 0.05, 0.0, rng.uniform(0, 0.02, n))  # some of no span
    time = held0 + rng.uniform(-0.005, 0.025, n)  # some before or after their pair
    lla = (rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    v_n = (rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    q = (rng.normal(size=(n, 4)), rng.normal(size=(n, 4)))  # either sign of the pair's dot, not normalised
    compiled, numpy = resampled(held0, held1, time, lla, v_n, q), resample_pairs(held0, held1, time, lla, v_n, q)
    for got, expected in zip(compiled, numpy):
        np.testing.assert_array_equal(got, expected)
    quats = rng.normal(size=(n, 4)) * rng.uniform(0.5, 2.0, (n, 1))
    locked = rotation.quat_from_mat(rotation.mat_from_rph(np.array([[0.3, np.pi / 2, 1.0], [-0.2, -np.pi / 2, 4.0]])))
    quats = np.concatenate([quats, locked, -locked])
    rph = np.empty((len(quats), 3))
    kernel.rph_of_quats(quats, rotation.GIMBAL_COS, rph)
    y, x = rng.normal(size=(2, 1000))
    if np.array_equal(np.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x)]):  # numpy's arctan2 is libm's
        np.testing.assert_array_equal(rph, rotation.rph_from_quat(quats))
    else:  # numpy's own (SVML's, on AVX-512), within an ulp or two of libm's
        np.testing.assert_allclose(rph, rotation.rph_from_quat(quats), rtol=0, atol=1e-15)
