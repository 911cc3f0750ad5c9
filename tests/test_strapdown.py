"""Mechanization physics: noiseless closure against the continuous-time truth, and divergence with errors."""

import numpy as np
import pytest

from vanpos import earth
from vanpos.containers import ImuData
from vanpos.geodesy import lla_difference_ned
from vanpos.ins import mechanize
from vanpos.rotation import attitude_error
from vanpos.sim import simulate
from vanpos.sim.dataset import imu_sample_times


def _closure(motion, rate):
    t = imu_sample_times(motion.duration, rate)
    imu = motion.ideal_imu(t)
    truth = motion.trajectory(t)
    nav = mechanize(imu, truth.lla[0], truth.v_n[0], truth.rph[0])
    pos = np.linalg.norm(lla_difference_ned(nav.lla, truth.lla), axis=1)
    att = np.abs(np.degrees(attitude_error(nav.rph, truth.rph))).max(axis=1)
    return pos, att


@pytest.fixture(scope="module")
def van_closure(van_scenario):
    motion = van_scenario.motion()
    assert motion.duration >= 30 * 60
    return {rate: _closure(motion, rate) for rate in (50, 200)}


def test_ideal_imu_closes_within_a_centimetre_after_30_minutes(van_closure):
    pos, att = van_closure[50]
    assert pos.max() < 0.01, f"position closure {pos.max():.4f} m"
    assert att.max() < 0.001, f"attitude closure {att.max():.2e} deg"


def test_closure_error_shrinks_with_rate(van_closure):
    pos50, att50 = van_closure[50]
    pos200, att200 = van_closure[200]
    # The algorithm is second order: 4x the rate should cut the error well over 4x.
    assert pos200.max() < pos50.max() / 4
    # Attitude closure is already at the double-precision floor (~1e-9 deg) at 50 Hz; it still shrinks.
    assert att200.max() < att50.max()


def test_closure_on_climbs_turns_and_high_latitude(short_scenario):
    pos, att = _closure(short_scenario.motion(), 100)
    assert pos.max() < 1e-3 and att.max() < 1e-5


def test_at_rest_stays_at_rest():
    lla = np.array([np.radians(60.0), 0.3, 500.0])
    n = 6001
    t = np.arange(n) * 0.01
    g = earth.gravity(lla[0], lla[2])
    w = earth.rate_n(lla[0])
    # Level, north-facing body at rest: f_b = -g_n, omega_ib_b = omega_ie_n.
    imu = ImuData(t, np.tile(w * 0.01, (n, 1)), np.tile([0.0, 0.0, -g * 0.01], (n, 1)))
    nav = mechanize(imu, lla, np.zeros(3), np.zeros(3))
    assert np.abs(lla_difference_ned(nav.lla, np.tile(lla, (n, 1)))).max() < 1e-6
    assert np.abs(nav.v_n).max() < 1e-8


def test_pure_ins_with_vg600ca_errors_diverges_like_the_paper(van_scenario):
    """The paper's figures 6-7: with the table-1 IMU alone, degrees of attitude error and a trajectory
    that leaves the rectangle (a 600 m x 400 m loop)."""
    ds = simulate(van_scenario, np.random.default_rng(1))
    truth = ds.truth
    nav = mechanize(ds.imu, truth.lla[0], truth.v_n[0], truth.rph[0])
    att = np.abs(np.degrees(attitude_error(nav.rph, truth.rph)))
    horizontal = np.hypot(*lla_difference_ned(nav.lla, truth.lla)[:, :2].T)
    assert att[:, 2].max() > 10.0, "heading error should reach tens of degrees"
    assert att[:, :2].max() > 1.0, "roll/pitch errors should reach degrees"
    assert horizontal.max() > 10_000.0, "the trajectory should leave the rectangle by kilometres"
    # ... while the ideal IMU of the same run stays on it.
    ideal = mechanize(ds.imu_ideal, truth.lla[0], truth.v_n[0], truth.rph[0])
    assert np.hypot(*lla_difference_ned(ideal.lla, truth.lla)[:, :2].T).max() < 0.01
