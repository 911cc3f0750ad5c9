"""A GNSS outage as the van pulls out of its first stop (the real drive's first outage window is one),
on simulation with truth: consumer MEMS (0.5 deg/s turn-on gyro bias), RTK-like fixes, no heading source
but the course, a 90 degree turn inside the outage.

What made the coast honest here (before, its horizontal error reached 138 m at 66 sigma): the parked heading
taken from the first course *after* the stop is turned back by what the gyro turned in between
(:func:`vanpos.filter.integration.parked_course`) and starts with the course's few degrees of sigma instead of
20 (a linearised filter with a 20 degree heading sigma invents tilt information when the van accelerates);
the stop holds the gyro biases through the zero angular rate
(:meth:`vanpos.filter.measurements.Measurements.add_zero_rate`), so the coast starts from a measured z
bias; and a start levelled several degrees off is linearised again (:data:`vanpos.filter.integration.RELINEARISE_DEG`)."""

import numpy as np
import pytest

from vanpos.evaluation import errors_against_truth
from vanpos.filter.integration import AidingOptions, IntegrationOptions, NonholonomicAid, integrate
from vanpos.filter.options import FilterOptions
from vanpos.filter.integration import parked_course
from vanpos.ins.alignment import heading_change
from vanpos.sim import parse_scenario, simulate
from vanpos.simulated import dataset_inputs

EARLY = """
name = "early-outage"
[start]
gps_week = 2300
gps_tow_s = 300000.0
lat_deg = 40.0
lon_deg = -105.0
h_m = 1600.0
heading_deg = 130.0
[imu]
rate_hz = 100.0
grade = "consumer_mems"
[gnss]
rate_hz = 4.0
quality = 1
sd_white_ned_m = [0.01, 0.01, 0.02]
sd_correlated_ned_m = [0.005, 0.005, 0.01]
correlation_time_s = 30.0
sd_velocity_ned_mps = [0.02, 0.02, 0.04]
[[gnss.antenna]]
name = "rover"
lever_arm_m = [0.0, -0.05, 0.0]
[[outage]]
start_s = 38.0
end_s = 53.0
[[outage]]
start_s = 83.0
end_s = 98.0
[[segment]]
type = "static"
duration_s = 36.0
[[segment]]
type = "accelerate"
speed_mps = 8.0
duration_s = 6.0
[[segment]]
type = "turn"
angle_deg = 90.0
duration_s = 6.0
[[segment]]
type = "accelerate"
speed_mps = 14.0
duration_s = 5.0
[[segment]]
type = "cruise"
duration_s = 10.0
[[segment]]
type = "turn"
angle_deg = -60.0
duration_s = 8.0
[[segment]]
type = "cruise"
duration_s = 20.0
[[segment]]
type = "turn"
angle_deg = 120.0
duration_s = 10.0
[[segment]]
type = "cruise"
duration_s = 20.0
"""
SEEDS = range(9)


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(EARLY, path="early.toml")


def _run(scenario, seed, zero_rate=True):
    ds = simulate(scenario, np.random.default_rng(seed))
    inputs = dataset_inputs(ds, scenario)
    aid = AidingOptions(nonholonomic=NonholonomicAid((0.0, 0.0, 0.0)), zero_rate=zero_rate)
    options = FilterOptions("full21", "auto", vehicle_misalignment_sd=np.radians(5.0))
    return ds, inputs, integrate(ds.imu, inputs.antennas, inputs.static_windows, inputs.noise,
                                 IntegrationOptions(options, aid))


def test_the_course_after_an_outage_is_turned_back_to_the_stop(scenario):
    """The first course comes 17 s and a 90 degree turn after the stop; less the gyro's turn it is the
    parked heading to the gyro's scale factor and noise (0.5 % of 90 degrees)."""
    ds = simulate(scenario, np.random.default_rng(0))
    inputs = dataset_inputs(ds, scenario)
    window, imu = inputs.static_windows[0], ds.imu
    heading, sd, t_course, baseline = parked_course(imu, inputs.antennas[0].gnss, window, inputs.noise)
    assert t_course - window[1] > 15.0 and baseline is None  # the receiver's velocity
    start, stop = np.searchsorted(imu.time, window[0]), np.searchsorted(imu.time, window[1], side="right")
    turn = heading_change(imu, start, stop, window[1], t_course)
    parked = ds.truth.rph[np.searchsorted(ds.truth.time, window[1]), 2]
    error = np.angle(np.exp(1j * (heading - parked)))
    print(f"course at {t_course - window[1]:.2f} s after the stop, gyro turn {np.degrees(turn):.2f} deg, parked "
          f"heading error {np.degrees(error):.3f} deg (sigma {np.degrees(sd):.2f})")
    assert abs(np.degrees(turn) - 90.0) < 1.0 and abs(np.degrees(error)) < 1.0


@pytest.fixture(scope="module")
def runs(scenario):
    """(dataset, result) per seed of :data:`SEEDS`."""
    out = []
    for seed in SEEDS:
        ds, _, result = _run(scenario, seed)
        out.append((ds, result))
    return out


def test_the_coast_out_of_the_first_stop_is_honest(scenario, runs):
    """Over both outage windows and nine seeds, forward and smoothed: at least 95 % of the north / east /
    down and roll / pitch / heading errors inside 3 sigma in each window on average over the seeds, at least
    80 % in every one, and the forward heading never beyond 3.5 sigma. Seeds whose levelling sat on a
    40-80 mg accelerometer bias (tilt 3-5 degrees off at the stop's end) are linearised again from the
    first pass's smoothed start; before that their smoothed pitch was 0 % inside 3 sigma after the turn."""
    inside = {}
    worst_heading, worst_m, relinearised = 0.0, 0.0, []
    for ds, result in runs:
        relinearised.append(result.relinearised_deg)
        t0 = ds.truth.time[0]
        for label, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
            err = errors_against_truth(traj, ds.truth)
            for w, (a, b) in enumerate(scenario.outages):
                sel = (traj.time >= t0 + a) & (traj.time <= t0 + b)
                inside.setdefault((label, w), []).append(np.concatenate([
                    np.mean(np.abs(err["position"][sel]) <= 3.0 * traj.sd_ned[sel], axis=0),
                    np.mean(np.abs(err["attitude"][sel]) <= 3.0 * traj.sd_rph[sel], axis=0)]))
                if label == "forward":
                    worst_heading = max(worst_heading,
                                        float(np.max(np.abs(err["attitude"][sel, 2]) / traj.sd_rph[sel, 2])))
                    worst_m = max(worst_m, float(np.max(np.hypot(err["position"][sel, 0], err["position"][sel, 1]))))
    print(f"relinearised [deg moved]: {[None if r is None else round(r, 2) for r in relinearised]}")
    for key, rows in inside.items():
        rows = np.array(rows)
        print(f"{key}: inside 3 sigma N/E/D/roll/pitch/heading mean {rows.mean(axis=0).round(3)}, "
              f"worst seed {rows.min(axis=0).round(2)}")
        assert np.all(rows.mean(axis=0) >= 0.95) and np.all(rows.min(axis=0) >= 0.8), key
    print(f"worst forward heading {worst_heading:.2f} sigma, worst forward horizontal {worst_m:.2f} m")
    assert worst_heading <= 3.5
    assert any(r is not None for r in relinearised) and any(r is None for r in relinearised)


def test_the_second_linearisation_counts_the_data_once(runs):
    """The smoothed accelerometer biases and scale factors and the gyro scale factors at the end, against the
    simulator's truth: within 3 sigma for 95 % of the components over the nine seeds, and never beyond 4. A
    second linearisation that started every sensor error from the first pass's smoothed value as its prior's
    mean counted the data twice for those the drive hardly excites: the z accelerometer's scale and bias (one
    against the other under gravity) ended 5.7-10.2 sigma off in the three seeds levelled 4-5 degrees off
    (:func:`vanpos.filter.integration.relinearised_start`)."""
    z = []
    for ds, result in runs:
        est = result.smoothed.estimates
        truth = {"ba": ds.imu_errors.accel.bias_history.mean(axis=0), "sa": ds.imu_errors.accel.scale_factor,
                 "sg": ds.imu_errors.gyro.scale_factor}
        z.append(np.concatenate([(est[b].value[-1] - truth[b]) / est[b].sd[-1] for b in ("ba", "sa", "sg")]))
    z = np.abs(np.array(z))
    relinearised = [r.relinearised_deg for _, r in runs]
    print(f"relinearised [deg]: {[None if r is None else round(r, 2) for r in relinearised]}; |error| / sigma of "
          f"ba, sa, sg: worst per component {z.max(axis=0).round(1)}, inside 3 sigma {np.mean(z < 3.0):.3f}")
    assert sum(r is not None and r > 3.0 for r in relinearised) >= 3  # the case in point is there
    assert np.mean(z < 3.0) >= 0.95 and z.max() < 4.0


def test_a_stop_holds_the_gyro_bias_and_the_heading(scenario):
    """Parked 36 s: with the zero rate the z gyro bias is measured to a small fraction of its 0.5 deg/s
    prior (here to 10 deg/h) and the heading's sigma does not grow while parked; without it the bias stays
    near its prior and the heading's sigma grows by the bias sigma times the stop's length (honest, but the
    coast that follows starts from it)."""
    ds, inputs, held = _run(scenario, 1)
    _, _, free = _run(scenario, 1, zero_rate=False)
    window = inputs.static_windows[0]
    k = np.searchsorted(held.forward.trajectory.time, window[1])
    history = ds.imu_errors.gyro.bias_history
    true_bias = float(history[np.searchsorted(ds.imu.time, window[1]), 2])
    for label, result in (("zero rate", held), ("without", free)):
        traj = result.forward.trajectory
        bg = traj.estimates["bg"]
        e = np.searchsorted(bg.time, window[1])
        print(f"{label}: z gyro bias {np.degrees(bg.value[e, 2]) * 3600:.0f} +- {np.degrees(bg.sd[e, 2]) * 3600:.0f} "
              f"deg/h (true {np.degrees(true_bias) * 3600:.0f}), heading "
              f"sigma {np.degrees(traj.sd_rph[k, 2]):.2f} deg at the stop's end")
    bg_held = held.forward.trajectory.estimates["bg"]
    e = np.searchsorted(bg_held.time, window[1])
    assert bg_held.sd[e, 2] < 0.05 * inputs.noise.gyro.bias_sd
    assert abs(bg_held.value[e, 2] - true_bias) < 3.0 * bg_held.sd[e, 2]
    traj = held.forward.trajectory
    assert traj.sd_rph[k, 2] <= traj.sd_rph[0, 2] + np.radians(0.1)
    assert free.forward.trajectory.sd_rph[k, 2] > traj.sd_rph[k, 2] + np.radians(3.0)


def test_zero_rate_measures_each_interval_mean_with_an_honest_sigma():
    """On a parked record with a known bias and white noise: one measurement per 0.1 s of the window, each
    the mean rate of the increments that end inside its interval; the sigma at least the white noise's over
    0.1 s, and the window's scatter where an idling engine shakes more (here the rows of the y axis)."""
    from vanpos.containers import ImuData
    from vanpos.filter.measurements import ZERO_RATE, Measurements

    rng = np.random.default_rng(4)
    rate_hz, density = 100.0, 1e-3  # [rad/s/sqrt(Hz)]
    time = 1000.0 + np.arange(0, 30 * rate_hz + 1) / rate_hz
    bias = np.array([2e-3, -1e-3, 5e-3])
    rates = bias + rng.normal(0.0, density * np.sqrt(rate_hz), (len(time), 3))
    rates[:, 1] += 0.05 * np.sin(2 * np.pi * 0.3 * time)  # a slow shake: scatter beyond the white noise
    imu = ImuData(time, rates / rate_hz, np.tile([0.0, 0.0, -9.8 / rate_hz], (len(time), 1)))
    meas = Measurements.empty().add_zero_rate(imu, [(1002.0, 1022.0)], density, rate_hz=10.0)
    packed = meas.pack()
    assert np.all(packed.kind == ZERO_RATE) and len(packed) == 200
    value = packed.value.reshape(-1, 3)
    # the first interval (1002.0, 1002.1]: rows 201..210 (stamps 1002.01 .. 1002.10)
    np.testing.assert_allclose(value[0], rates[201:211].mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(value[:, [0, 2]].mean(axis=0), bias[[0, 2]], atol=4 * density / np.sqrt(20.0))
    sd = np.sqrt(packed.cov[packed.cov_start[0]:packed.cov_start[1]].reshape(3, 3).diagonal())
    white = density / np.sqrt(0.1)
    assert sd[0] == pytest.approx(white, rel=0.15) and sd[2] == pytest.approx(white, rel=0.15)
    assert sd[1] > 5 * white  # the shake's scatter, not the datasheet's noise
