"""Faults a real drive has, built with truth: a hole in the IMU record (driving and parked) and a GNSS
solution that jumps and stays there. Each is found and reported, and the sigmas stay honest."""

import numpy as np
import pytest

from vanpos.containers import GnssSolution, ImuData
from vanpos.evaluation import errors_against_truth
from vanpos.filter.integration import AidingOptions, Antenna, IntegrationOptions, integrate
from vanpos.filter.measurements import RESET
from vanpos.filter.options import FilterOptions
from vanpos.ins.gaps import COURSE_BRIDGE_SD, bridge_gaps, find_gaps
from vanpos.sim import simulate
from vanpos.simulated import dataset_inputs


@pytest.fixture(scope="module")
def van(short_van_scenario):
    ds = simulate(short_van_scenario, np.random.default_rng(11))
    return ds, dataset_inputs(ds, short_van_scenario)


def _run(ds, inputs, imu=None, antennas=None, smoother=True):
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error), AidingOptions(), smoother)
    return integrate(imu or ds.imu, antennas or inputs.antennas, inputs.static_windows, inputs.noise, options)


def _positions_only(antenna):
    g = antenna.gnss
    return Antenna(antenna.name, GnssSolution(g.time, g.lla, g.cov_ned, None, None, g.quality, g.n_sat),
                   antenna.lever_arm_m)


def _tilt_inside(result, ds, after_s):
    """Roll and pitch after ``after_s`` s: {product: fraction of the errors inside 3 sigma (2,)}, printed."""
    out = {}
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        if traj is None:
            continue
        err = errors_against_truth(traj, ds.truth)["attitude"][:, :2]
        later = traj.time > ds.truth.time[0] + after_s
        out[label] = np.mean(np.abs(err[later]) <= 3.0 * traj.sd_rph[later, :2], axis=0)
        print(f"    {label}: roll / pitch error up to {np.degrees(np.abs(err[later]).max(axis=0)).round(3)} deg, "
              f"{out[label].round(3)} inside 3 sigma")
    return out


def _drop(imu, t0, t1):
    keep = (imu.time <= t0) | (imu.time >= t1)
    return ImuData(imu.time[keep], imu.dtheta_b[keep], imu.dv_b[keep])


def test_bridging_keeps_the_record_at_its_rate():
    t = np.arange(0.0, 10.0, 0.01)
    imu = ImuData.from_rates(t, np.tile([0.0, 0.0, 0.1], (len(t), 1)), np.tile([0.0, 0.0, -9.8], (len(t), 1)))
    gappy = _drop(imu, 3.0, 5.0)
    after, nominal = find_gaps(gappy.time)
    assert len(after) == 1 and nominal == pytest.approx(0.01)
    bridged, gaps = bridge_gaps(gappy)
    assert len(gaps) == 1 and gaps[0].duration_s == pytest.approx(2.0, abs=0.011) and gaps[0].missing == 199
    assert len(bridged) == len(imu) and np.allclose(np.diff(bridged.time), 0.01)
    # a constant rate is bridged exactly; the increments keep their total
    np.testing.assert_allclose(bridged.dtheta_b.sum(axis=0), imu.dtheta_b.sum(axis=0), rtol=1e-9)
    inside = (bridged.time > 3.0) & (bridged.time <= 5.0 + 1e-9)
    assert np.all(bridged.bridge_psd[inside] > 0) and np.all(bridged.bridge_psd[~inside] == 0)
    assert bridge_gaps(imu)[1] == []


@pytest.mark.parametrize("where, t0", [("driving", 103.0), ("parked", 280.0)])
def test_imu_gap_is_reported_and_bridged_honestly(van, where, t0):
    ds, inputs = van
    start = ds.truth.time[0]
    gap = (start + t0, start + t0 + 5.0)
    result = _run(ds, inputs, _drop(ds.imu, *gap))
    assert len(result.imu_gaps) == 1
    g = result.imu_gaps[0]
    assert g.start == pytest.approx(gap[0], abs=0.03) and g.end == pytest.approx(gap[1], abs=0.03)
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)
        after = (traj.time >= gap[1]) & (traj.time <= gap[1] + 10.0)
        pos = np.abs(err["position"][after]) / traj.sd_ned[after]
        heading = np.degrees(np.abs(err["attitude"][after, 2]))
        print(f"{where}, {label}: after the 5 s gap, largest position error {np.abs(err['position'][after]).max():.2f} m"
              f" = {pos.max():.2f} sigma; heading error up to {heading.max():.2f} deg "
              f"(sigma up to {np.degrees(traj.sd_rph[after, 2]).max():.2f})")
        later = (traj.time >= gap[1] + 30.0) & (traj.time <= gap[1] + 40.0)
        if where == "driving":
            print(f"    30-40 s after it: heading error up to {np.degrees(np.abs(err['attitude'][later, 2])).max():.3f} deg")
        assert np.all(pos <= 3.0)
        assert heading.max() < 45.0  # no flip
        assert np.all(np.abs(err["attitude"][after, 2]) <= 3.0 * traj.sd_rph[after, 2])
        if where == "driving":  # and the GNSS brings it back (parked, nothing can): inside its sigma, and within
            # the 3 deg a course-bridged turn is taken to (over seeds 0-5 the error here is 1.8-2.2 deg on average;
            # this seed's was 0.86 deg before the bridge's specific force paid for the turn it misses, 1.63 after)
            assert np.all(np.abs(err["attitude"][later, 2]) <= 3.0 * traj.sd_rph[later, 2])
            assert np.abs(err["attitude"][later, 2]).max() < COURSE_BRIDGE_SD


@pytest.mark.parametrize("fixes", ["with velocity", "position-only"])
def test_a_long_imu_gap_in_a_turn_is_bridged_honestly(van, fixes):
    """15 s missing in the middle of the 180 deg turn: the straight line between the rates either side
    misses most of the turn (its rate peaks inside the gap) and the course puts it back; the straight line
    between the specific forces misses that turn's lateral force, and the bridge's velocity noise pays for
    it. Before it did, 40-48 % of the forward headings after the gap were inside 3 sigma with the
    receiver's velocity (up to 10 deg off at a 1.5 deg sigma for the minute after)."""
    ds, inputs = van
    start = ds.truth.time[0]
    gap = (start + 182.0, start + 197.0)
    antenna = inputs.antennas[0] if fixes == "with velocity" else _positions_only(inputs.antennas[0])
    result = _run(ds, inputs, _drop(ds.imu, *gap), antennas=[antenna])
    assert len(result.imu_gaps) == 1 and result.imu_gaps[0].course_bridged
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)["attitude"]
        after = traj.time > gap[1]
        inside = np.mean(np.abs(err[after]) <= 3.0 * traj.sd_rph[after], axis=0)
        print(f"{fixes}, {label}: roll / pitch / heading after the gap up to "
              f"{np.degrees(np.abs(err[after]).max(axis=0)).round(2)} deg, {inside.round(3)} inside 3 sigma")
        assert np.all(inside >= 0.95)
        assert np.degrees(np.abs(err[after, 2])).max() < 45.0  # no flip


def test_imu_gap_with_position_only_fixes_turns_through_their_course(van):
    """The same 5 s hole while driving, with fixes that have no velocity: the bridge turns through the
    course of the positions' differences (it had no course and took the rates either side), and after it
    the position and heading are inside 3 sigma."""
    ds, inputs = van
    start = ds.truth.time[0]
    gap = (start + 103.0, start + 108.0)
    result = _run(ds, inputs, _drop(ds.imu, *gap), antennas=[_positions_only(inputs.antennas[0])])
    assert len(result.imu_gaps) == 1 and result.imu_gaps[0].course_bridged
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)
        after = (traj.time >= gap[1]) & (traj.time <= gap[1] + 10.0)
        pos = np.abs(err["position"][after]) / traj.sd_ned[after]
        heading = np.abs(err["attitude"][after, 2]) / traj.sd_rph[after, 2]
        print(f"position-only, {label}: after the gap position up to {pos.max():.2f} sigma, heading error up to "
              f"{np.degrees(np.abs(err['attitude'][after, 2])).max():.2f} deg = {heading.max():.2f} sigma")
        assert np.all(pos <= 3.0) and np.all(heading <= 3.0)


@pytest.mark.parametrize("fixes", ["with velocity", "position-only"])
def test_persistent_gnss_step_reinitialises_the_position_not_the_attitude(van, fixes):
    """Position-only, the fixes' course across the step is tens of m/s off: the reset comes first (the
    run's innovations are one vector), so it never re-aligns the heading."""
    from vanpos.filter.measurements import REALIGN

    ds, inputs = van
    primary = inputs.antennas[0] if fixes == "with velocity" else _positions_only(inputs.antennas[0])
    g = primary.gnss
    step_at = ds.truth.time[0] + 215.0  # cruising, after the last turn
    lla = g.lla.copy()
    jumped = g.time >= step_at
    lla[jumped, 1] += 100.0 / (6.37e6 * np.cos(lla[0, 0]))  # 100 m east, and stays
    stepped = GnssSolution(g.time, lla, g.cov_ned, g.v_n, g.cov_v_ned, g.quality, g.n_sat)
    antennas = [Antenna(primary.name, stepped, primary.lever_arm_m)] + inputs.antennas[1:]
    result = _run(ds, inputs, antennas=antennas)
    fwd = result.forward
    m = fwd.measurements
    resets = m.time[fwd.status == RESET]
    print(f"{fixes}: resets at {resets - step_at} s after the step")
    assert len(resets) == 1 and step_at < resets[0] < step_at + 10.0
    assert not np.any(fwd.status == REALIGN)
    for label, traj in (("forward", fwd.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)
        heading = np.degrees(np.abs(err["attitude"][:, 2]))
        before = traj.time < step_at
        east = err["position"][before, 1]
        print(f"{label}: heading error up to {heading.max():.3f} deg; east error before the step up to "
              f"{np.abs(east).max():.2f} m")
        assert heading.max() < 1.0
        assert np.abs(east).max() < 1.0  # the smoother does not drag the step back in time


def test_time_offset_runaway_is_reported(van):
    from dataclasses import replace as dc_replace

    from vanpos.filter.integrity import doubtful_periods, verdict

    ds, inputs = van
    late = ImuData(ds.imu.time + 0.3, ds.imu.dtheta_b, ds.imu.dv_b)  # stamps 0.3 s late; the prior says 10 ms
    windows = [(a + 0.3, b - 0.3) for a, b in inputs.static_windows]
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error, time_offset_sd_s=0.01), AidingOptions())
    result = integrate(late, inputs.antennas, windows, inputs.noise, options)
    doubts = doubtful_periods(result, options.filter, inputs.noise)
    flagged = [d for d in doubts if d.kind == "estimate_outside_prior" and d.source == "dt"]
    offset = result.smoothed.estimates["dt"].value[-1, 0]
    print(f"estimated offset {offset * 1e3:.0f} ms; {flagged[0].message if flagged else 'not flagged'}")
    assert flagged and flagged[0].severe
    ok, reasons = verdict(doubts, result.forward.measurement_summary())
    assert not ok and any("time offset" in r or "dt" in r for r in reasons)
    # the same drive on time: nothing flagged
    clean = integrate(ds.imu, inputs.antennas, inputs.static_windows, inputs.noise, dc_replace(options))
    assert not [d for d in doubtful_periods(clean, options.filter, inputs.noise) if d.severe]


def test_a_wrong_given_heading_is_realigned_not_forced(van):
    """The operator gives the parked heading 180 deg off with a 1 deg sigma (the issue's reversed heading):
    once the van drives, the GNSS velocity's innovations grow past the gate, and the filter re-aligns to
    the course instead of forcing them into the reversed attitude; the re-alignment is reported."""
    from vanpos.filter.integrity import doubtful_periods
    from vanpos.filter.measurements import REALIGN

    ds, inputs = van
    wrong = np.radians(180.0)  # the van is parked facing north
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error),
                                 AidingOptions(heading=wrong, heading_sd=np.radians(1.0)))
    result = integrate(ds.imu, inputs.antennas[:1], inputs.static_windows, inputs.noise, options)
    fwd = result.forward
    m = fwd.measurements
    realigned = m.time[fwd.status == REALIGN] - ds.truth.time[0]
    err = errors_against_truth(fwd.trajectory, ds.truth)["attitude"][:, 2]
    later = fwd.trajectory.time > ds.truth.time[0] + 120.0
    end = fwd.trajectory.time > fwd.trajectory.time[-1] - 60.0
    print(f"re-aligned at {realigned.round(1)} s; heading error after 120 s up to "
          f"{np.degrees(np.abs(err[later])).max():.2f} deg (sigma up to "
          f"{np.degrees(fwd.trajectory.sd_rph[later, 2]).max():.2f}); over the last minute up to "
          f"{np.degrees(np.abs(err[end])).max():.2f} deg")
    assert len(realigned) >= 1 and realigned[0] < 80.0  # soon after it starts moving at 60 s
    assert np.degrees(np.abs(err[later])).max() < 10.0  # back from 180 deg
    inside = float(np.mean(np.abs(err[later]) <= 3.0 * fwd.trajectory.sd_rph[later, 2]))
    print(f"    after 120 s {inside:.3f} of the heading errors inside 3 sigma")
    assert inside >= 0.95
    assert np.degrees(np.abs(err[end])).max() < 2.0
    # the tilt learnt while parked is the body's: turned with the heading, not left pointing the old way
    # (it was: 0-2 % of the roll and pitch errors inside 3 sigma after a re-alignment)
    assert all(np.all(inside >= 0.95) for inside in _tilt_inside(result, ds, 120.0).values())
    doubts = doubtful_periods(result, options.filter, inputs.noise)
    assert any(d.kind == "realignment" and d.severe for d in doubts)


def test_a_wrong_given_heading_with_position_only_fixes_is_realigned_to_their_course(van):
    """The same reversed heading with fixes that have no velocity: the positions' innovations grow past the
    gate, and the forced one re-aligns the heading to the course of the fixes over 2 s (their noise in the
    heading's sigma) before it is taken, instead of forcing positions in tens of metres from the filter with
    the heading left reversed at a small sigma (what happened before: 30-120 m, verdict 'trustworthy')."""
    from vanpos.filter.integrity import doubtful_periods, verdict
    from vanpos.filter.measurements import FORCED, REALIGN

    ds, inputs = van
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error),
                                 AidingOptions(heading=np.radians(180.0), heading_sd=np.radians(1.0)))
    result = integrate(ds.imu, [_positions_only(inputs.antennas[0])], inputs.static_windows, inputs.noise, options)
    fwd = result.forward
    traj = fwd.trajectory
    realigned = fwd.measurements.time[fwd.status == REALIGN] - ds.truth.time[0]
    err = errors_against_truth(traj, ds.truth)["attitude"][:, 2]
    later = traj.time > ds.truth.time[0] + 120.0
    end = traj.time > traj.time[-1] - 60.0
    inside = float(np.mean(np.abs(err[later]) <= 3.0 * traj.sd_rph[later, 2]))
    print(f"re-aligned at {realigned.round(1)} s; heading error after 120 s up to "
          f"{np.degrees(np.abs(err[later])).max():.2f} deg, {inside:.3f} inside 3 sigma; over the last minute up to "
          f"{np.degrees(np.abs(err[end])).max():.2f} deg; {np.count_nonzero(fwd.status == FORCED)} forced")
    assert len(realigned) >= 1 and realigned[0] < 80.0  # soon after it starts moving at 60 s
    assert np.degrees(np.abs(err[later])).max() < 10.0  # back from 180 deg
    assert inside >= 0.95
    assert np.degrees(np.abs(err[end])).max() < 2.0
    assert all(np.all(inside >= 0.95) for inside in _tilt_inside(result, ds, 120.0).values())
    doubts = doubtful_periods(result, options.filter, inputs.noise)
    severe = [d for d in doubts if d.kind == "realignment" and d.severe]
    print(f"    {severe[0].message}")
    assert severe and "course of the fixes" in severe[0].message
    assert not verdict(doubts, fwd.measurement_summary())[0]


def test_a_position_forced_in_far_from_the_filter_is_severe_and_does_not_turn_the_heading(van):
    """Position-only fixes that drift off beyond their sigma for 20 s while cruising (a multipath ramp to
    10 m east, not a jump: the innovations grow): they are rejected, then forced in with the covariance
    inflated. Their course barely differs from the heading, so nothing re-aligns; a position forced in
    1 m or more from the filter is a severe doubt (the filter and the GNSS disagreed by that much at sigmas
    that said otherwise), and the verdict says so. (The real drive's forced positions are 0.10-0.35 m.)"""
    from vanpos.filter.integrity import doubtful_periods, verdict
    from vanpos.filter.measurements import FORCED, REALIGN

    ds, inputs = van
    antenna = _positions_only(inputs.antennas[0])
    g = antenna.gnss
    t = g.time - (ds.truth.time[0] + 200.0)
    ramp = np.clip(t, 0.0, 20.0) * 0.5 * (t < 20.0)  # 0.5 m/s east for 20 s, then back on the truth
    lla = g.lla.copy()
    lla[:, 1] += ramp / (6.37e6 * np.cos(lla[0, 0]))
    antenna = Antenna(antenna.name, GnssSolution(g.time, lla, g.cov_ned, None, None, g.quality, g.n_sat),
                      antenna.lever_arm_m)
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error), AidingOptions(), True)
    result = integrate(ds.imu, [antenna], inputs.static_windows, inputs.noise, options)
    fwd = result.forward
    doubts = doubtful_periods(result, options.filter, inputs.noise)
    severe = [d for d in doubts if d.kind == "forced" and d.severe]
    print(f"{np.count_nonzero(fwd.status == FORCED)} forced, {np.count_nonzero(fwd.status == REALIGN)} re-aligned; "
          f"severe: {severe[0].message if severe else None}")
    assert severe and "m from the filter" in severe[0].message
    assert not np.any(fwd.status == REALIGN)
    assert not verdict(doubts, fwd.measurement_summary())[0]
    for label, traj in (("forward", fwd.trajectory), ("smoothed", result.smoothed)):
        err = np.abs(errors_against_truth(traj, ds.truth)["attitude"][:, 2])
        inside = float(np.mean(err <= 3.0 * traj.sd_rph[:, 2]))
        print(f"{label}: heading error up to {np.degrees(err.max()):.3f} deg, {inside:.3f} inside 3 sigma")
        assert np.degrees(err.max()) < 5.0 and inside >= 0.95  # pulled by the ramp, not turned


def test_gnss_that_does_not_overlap_the_imu_is_an_error_saying_so(van):
    from vanpos.errors import VanposInputError

    ds, inputs = van
    g = inputs.antennas[0].gnss
    week_later = GnssSolution(g.time + 604800.0, g.lla, g.cov_ned, g.v_n, g.cov_v_ned, g.quality, g.n_sat)
    with pytest.raises(VanposInputError, match="does not overlap the IMU data.*wrong GPS week"):
        _run(ds, inputs, antennas=[Antenna("primary", week_later, inputs.antennas[0].lever_arm_m)])


REVERSING_OUT = """
name = "reversing-out"
[start]
gps_week = 1170
gps_tow_s = 259200.0
lat_deg = 36.385
lon_deg = 127.362
h_m = 70.0
heading_deg = 0.0
[imu]
rate_hz = 50.0
grade = "vg600ca"
[gnss]
rate_hz = 1.0
quality = 4
sd_white_ned_m = [0.25, 0.25, 0.5]
sd_correlated_ned_m = [0.1, 0.1, 0.2]
correlation_time_s = 60.0
sd_velocity_ned_mps = [0.03, 0.03, 0.05]
[[gnss.antenna]]
name = "primary"
lever_arm_m = [0.0, 0.0, -1.6]
[[segment]]
type = "static"
duration_s = 60.0
[[segment]]
type = "accelerate"
speed_mps = -7.0
duration_s = 8.0
[[segment]]
type = "cruise"
duration_s = 20.0
[[segment]]
type = "turn"
angle_deg = 45.0
duration_s = 8.0
[[segment]]
type = "cruise"
duration_s = 20.0
[[segment]]
type = "stop"
duration_s = 6.0
[[segment]]
type = "static"
duration_s = 5.0
[[segment]]
type = "accelerate"
speed_mps = 10.0
duration_s = 8.0
[[segment]]
type = "turn"
angle_deg = -90.0
duration_s = 10.0
[[segment]]
type = "cruise"
duration_s = 40.0
"""


def test_a_filter_lost_while_reversing_is_realigned_nose_against_the_course():
    """Given the parked heading 180 deg off, the van backs out: the course points the way it moves, its
    nose the other way. The filter's own velocity, integrated from the body's accelerations, points
    backwards in b whatever the heading error, so the re-alignment turns the nose against the course.
    (Turned to the course, as before, the heading stayed 180 deg off and this filter diverged.)"""
    from vanpos.filter.measurements import REALIGN
    from vanpos.sim import parse_scenario

    scenario = parse_scenario(REVERSING_OUT, path="reversing-out.toml")
    ds = simulate(scenario, np.random.default_rng(3))
    inputs = dataset_inputs(ds, scenario)
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error),
                                 AidingOptions(heading=np.radians(180.0), heading_sd=np.radians(1.0)), smoother=False)
    fwd = integrate(ds.imu, inputs.antennas, inputs.static_windows, inputs.noise, options).forward
    t0 = ds.truth.time[0]
    realigned = fwd.measurements.time[fwd.status == REALIGN] - t0
    err = np.degrees(np.abs(errors_against_truth(fwd.trajectory, ds.truth)["attitude"][:, 2]))
    sd = np.degrees(fwd.trajectory.sd_rph[:, 2])
    t = fwd.trajectory.time - t0
    assert len(realigned) >= 1 and realigned[0] < 80.0  # soon after it backs out at 60 s
    after = t > realigned[0] + 0.5
    reversing = after & (t < 116.0)
    print(f"re-aligned at {realigned.round(1)} s; heading error while still reversing up to "
          f"{err[reversing].max():.2f} deg (at most {np.max(err[reversing] / sd[reversing]):.2f} sigma), over the "
          f"last 30 s up to {err[t > t[-1] - 30.0].max():.2f} deg")
    assert err[reversing].max() < 15.0 and np.all(err[after] <= 3.0 * sd[after] + 0.5)
    assert err[t > t[-1] - 30.0].max() < 2.0


@pytest.mark.parametrize("fixes", ["with velocity", "position-only"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_realigned_filter_is_honest_in_every_angle_over_seeds(short_van_scenario, seed, fixes):
    """The reversed parked heading on four more drives, with the receiver's velocity and without: after
    the re-alignment (and 120 s from the start) roll, pitch and heading are inside 3 sigma, forward and
    smoothed (before the navigation-frame errors were turned with the heading, roll and pitch were 0-6 %)."""
    from vanpos.filter.measurements import REALIGN

    ds = simulate(short_van_scenario, np.random.default_rng(seed))
    inputs = dataset_inputs(ds, short_van_scenario)
    antenna = inputs.antennas[0] if fixes == "with velocity" else _positions_only(inputs.antennas[0])
    options = IntegrationOptions(FilterOptions("full21", inputs.gnss_error),
                                 AidingOptions(heading=np.radians(180.0), heading_sd=np.radians(1.0)))
    result = integrate(ds.imu, [antenna], inputs.static_windows, inputs.noise, options)
    realigned = result.forward.measurements.time[result.forward.status == REALIGN] - ds.truth.time[0]
    print(f"seed {seed}, {fixes}: re-aligned at {realigned.round(1)} s")
    assert len(realigned) >= 1 and realigned[0] < 80.0
    for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
        err = errors_against_truth(traj, ds.truth)["attitude"]
        later = traj.time > ds.truth.time[0] + 120.0
        inside = np.mean(np.abs(err[later]) <= 3.0 * traj.sd_rph[later], axis=0)
        print(f"    {label}: roll / pitch / heading up to {np.degrees(np.abs(err[later]).max(axis=0)).round(2)} deg, "
              f"{inside.round(3)} inside 3 sigma")
        assert np.all(inside >= 0.95)
        assert np.degrees(np.abs(err[later, 2])).max() < 5.0


def test_a_gap_between_two_fixes_takes_their_speed():
    """A gap too short to hold a fix (0.4 s between fixes 0.5 s apart) still gets the speed the fixes either
    side give it: the lateral force of the turn it may miss is that speed times the turn (it was 0 m/s)."""
    from types import SimpleNamespace

    from vanpos.ins.gaps import _course_change

    t = 100.0 + 0.5 * np.arange(10)
    courses = (np.radians(np.linspace(0.0, 9.0, 10)), np.full(10, 0.01), np.full(10, 12.0))
    turn, _, speed = _course_change(SimpleNamespace(time=t), courses, 102.05, 102.45)
    assert speed == pytest.approx(12.0) and turn == pytest.approx(np.radians(0.8))
