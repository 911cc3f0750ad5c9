"""Simulator physics: ideal IMU at rest, sensor-error statistics, GNSS lever arms, twin antennas, odometer."""

import numpy as np
import pytest

from vanpos import earth, geodesy, units
from vanpos.containers import ImuData
from vanpos.sim import simulate
from vanpos.ins.alignment import baseline_angles
from vanpos.grades import PRESETS, ImuGrade, SensorGrade
from vanpos.sim.imu_errors import ImuErrors


def test_ideal_imu_at_rest_senses_gravity_and_earth_rate(van_scenario):
    motion = van_scenario.motion()
    t = np.arange(0.0, 10.0, 0.02)
    imu = motion.ideal_imu(t)
    lat, h = van_scenario.lla0[0], van_scenario.lla0[2]
    np.testing.assert_allclose(imu.f_b[1:], np.tile([0, 0, -earth.gravity(lat, h)], (len(t) - 1, 1)), atol=1e-9)
    np.testing.assert_allclose(imu.omega_ib_b[1:], np.tile(earth.rate_n(lat), (len(t) - 1, 1)), atol=1e-15)


def test_turn_rate_and_radius(short_scenario):
    motion = short_scenario.motion()
    seg = motion.segments
    # Segment 2: -120 deg at a mean radius of 30 m at 8 m/s.
    t = np.linspace(seg.start[2], seg.start[2] + seg.duration[2], 2001)
    st = motion.state(t)
    v_n, rph = st.v_n, st.rph
    np.testing.assert_allclose(np.degrees(rph[-1, 2] - rph[0, 2]), -120.0, atol=1e-9)
    np.testing.assert_allclose(seg.duration[2], np.radians(120.0) * 30.0 / 8.0)
    np.testing.assert_allclose(np.linalg.norm(v_n, axis=1), 8.0)
    # Segment 3: the climb gains 6 m.
    lla = motion.position(np.array([seg.start[3], seg.start[3] + seg.duration[3]]))
    np.testing.assert_allclose(lla[1, 2] - lla[0, 2], 6.0, atol=1e-6)


def _static_imu(n=200_000, dt=0.01):
    t = np.arange(n) * dt
    return ImuData(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -9.8 * dt], (n, 1)))


def test_random_walk_and_bias_statistics(rng):
    arw = 0.5 * units.DEG_PER_SQRT_H
    g = ImuGrade("test", SensorGrade(bias=0.01, noise_density=arw, bias_instability=1e-4,
                                     bias_correlation_time=50.0), SensorGrade())
    imu = _static_imu()
    errors = ImuErrors.draw(g, rng)
    out = errors.apply(imu, rng)
    rate = out.omega_ib_b - errors.gyro.bias_history
    # White rate noise of root-PSD N sampled at dt has std N / sqrt(dt).
    np.testing.assert_allclose(rate.std(axis=0), arw / np.sqrt(0.01), rtol=0.02)
    gm = errors.gyro.bias_history - errors.gyro.bias
    np.testing.assert_allclose(gm.std(axis=0), 1e-4, rtol=0.35)
    lag = 500  # 5 s: correlation exp(-0.1)
    corr = np.mean([np.corrcoef(gm[:-lag, i], gm[lag:, i])[0, 1] for i in range(3)])
    assert abs(corr - np.exp(-0.1)) < 0.1


def test_scale_factor_misalignment_saturation_and_quantization(rng):
    grade = ImuGrade("q", SensorGrade(scale_factor=0.01, misalignment=0.001, resolution=0.001, range=1.0),
                     SensorGrade(), quantization_carry=True)
    n, dt = 1000, 0.01
    rate = np.tile([0.3, -0.2, 5.0], (n, 1))  # z over range
    imu = ImuData(np.arange(n) * dt, rate * dt, np.zeros((n, 3)))
    errors = ImuErrors.draw(grade, rng)
    out = errors.apply(imu, rng)
    expected = rate @ errors.gyro.matrix.T
    # Quantised with carry: the running sum stays within one quantum of the true sum.
    quantum = 0.001 * dt
    np.testing.assert_allclose(np.cumsum(out.dtheta_b[:, :2], axis=0), np.cumsum(expected[:, :2] * dt, axis=0),
                               atol=quantum)
    np.testing.assert_allclose(out.omega_ib_b[:, 2], 1.0, atol=0.001)
    rounded = out.dtheta_b / quantum
    np.testing.assert_allclose(rounded, np.round(rounded), atol=1e-6)


def test_presets_are_documented():
    for name, preset in PRESETS.items():
        assert preset.source, name
    vg = PRESETS["vg600ca"]
    np.testing.assert_allclose(vg.gyro.bias, np.radians(0.03))
    np.testing.assert_allclose(vg.accel.bias, 8.5e-3 * units.G0)
    np.testing.assert_allclose(vg.gyro.resolution, np.radians(0.025))


@pytest.fixture(scope="module")
def short_data(short_scenario):
    return simulate(short_scenario, np.random.default_rng(3))


def test_gnss_lever_arm_outage_and_time_stamps(short_scenario, short_data):
    gnss = short_data.gnss["front"]
    rel = gnss.time - short_scenario.gps_time0
    np.testing.assert_allclose(rel[:3], [0.05, 0.25, 0.45], atol=1e-6)  # float64 GPS seconds: ~2e-7 s
    assert not np.any((rel >= 20.0) & (rel < 25.0))
    motion = short_scenario.motion()
    st = motion.state(rel)
    lla_imu = st.lla
    from vanpos.rotation import mat_from_rph

    lever_n = np.einsum("nij,j->ni", mat_from_rph(st.rph), [1.0, 0.2, -1.5])
    np.testing.assert_allclose(geodesy.lla_difference_ned(gnss.lla, lla_imu), lever_n, atol=1e-6)
    # Velocity of the antenna against a finite difference of its position.
    k = np.searchsorted(rel, 40.0)
    eps = 1e-3
    lla_a, _, _ = motion.point(np.array([rel[k] - eps, rel[k] + eps]), [1.0, 0.2, -1.5])
    v_fd = geodesy.lla_difference_ned(lla_a[1], lla_a[0]) / (2 * eps)
    np.testing.assert_allclose(gnss.v_n[k], v_fd, atol=1e-4)


def test_twin_antenna_heading_is_the_vehicle_heading(short_scenario, short_data):
    t, heading, _ = baseline_angles(short_data.gnss["front"], short_data.gnss["rear"])
    rph = short_data.truth.rph[np.searchsorted(short_data.truth.time, t)]
    d = np.angle(np.exp(1j * (heading - rph[:, 2])))
    # Pitch in the climb tilts the baseline but leaves its azimuth.
    assert np.abs(d).max() < 1e-6


def test_odometer_counts_the_wheel_distance(short_scenario, short_data):
    odo = short_data.odometer
    truth = short_data.truth
    # Straight-line run: the body-x path length at the IMU; the wheel's lever arm changes it in turns
    # by omega x lever, which integrates to the heading change times the lateral offset.
    speed = np.linalg.norm(truth.v_n, axis=1)
    path = np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(truth.time))
    heading_change = np.radians(-120.0 + 200.0)
    wheel = path - heading_change * (-0.8)
    np.testing.assert_allclose(odo.distance.sum(), wheel * 1.001, rtol=2e-5)


def test_rates_and_increments_agree():
    t = np.arange(5) * 0.02
    omega = np.tile([0.1, -0.2, 0.3], (5, 1))
    f = np.tile([0.0, 1.0, -9.8], (5, 1))
    imu = ImuData.from_rates(t, omega, f)
    np.testing.assert_allclose(imu.dtheta_b, omega * 0.02)
    np.testing.assert_allclose(imu.omega_ib_b, omega)
    np.testing.assert_allclose(imu.f_b, f)
