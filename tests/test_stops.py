"""Stop detection against the scenario's parked segments and the real drive's README."""

import numpy as np

from vanpos.simulated import static_windows
from vanpos.filter.stops import detect_stops
from vanpos.sim import simulate


def test_stops_of_the_van_scenario(van_scenario):
    ds = simulate(van_scenario, np.random.default_rng(3), seed=3)
    truth = static_windows(van_scenario, ds.truth.time[0])
    found = detect_stops(ds.gnss["primary"], ds.imu)
    assert len(found) == len(truth)
    for (a, b), (ta, tb) in zip(found, truth):
        # inside the parked segment (to the last slow centimetre per second) and nearly all of it
        assert ta <= a and b <= tb + 0.1 and (b - a) > (tb - ta) - 2.5, ((a, b), (ta, tb))
        speed = np.linalg.norm(ds.truth.v_n[(ds.truth.time >= a) & (ds.truth.time <= b)], axis=1)
        assert speed.max() < 0.01


def test_stops_of_the_real_drive(drive_0708):
    from vanpos.io.rtklib_pos import read_pos
    from vanpos.timescale import gps_seconds

    gnss = read_pos(drive_0708 / "original" / "gnss_1934_sf.pos")
    tow = [(a - gps_seconds(2374, 0), b - gps_seconds(2374, 0)) for a, b in detect_stops(gnss)]
    # README: parked about 243261.9-243296, 243458-243467 and the last 19 s (the file ends at 243807.5)
    readme = [(243261.9, 243296.0), (243458.0, 243467.0), (243788.5, 243807.5)]
    for ra, rb in readme:
        overlap = [min(b, rb) - max(a, ra) for a, b in tow]
        assert max(overlap) > 0.8 * (rb - ra) - 2.0, (ra, rb, tow)


def test_stops_from_noisy_fixes_without_velocity():
    """u-blox-like fixes (2 m white + 1 m correlated, 10 Hz) with no velocity in the file: the neighbouring
    epochs' difference is 14 m/s of noise and found no stop at all (the parked van then started as a moving
    one, without its zero velocity). A straight-line fit over 10 s finds the stop, inside the parked segment,
    and takes neither the drive nor a 2 m/s creep for one."""
    from tests.test_moving_start import PARKED, _no_sigma
    from vanpos.containers import GnssSolution
    from vanpos.sim import parse_scenario

    creep = PARKED.replace('type = "static"\nduration_s = 30.0\n', 'type = "static"\nduration_s = 30.0\n'
                           '[[segment]]\ntype = "accelerate"\nspeed_mps = 2.0\nduration_s = 2.0\n'
                           '[[segment]]\ntype = "cruise"\nduration_s = 60.0\n', 1)
    for text in (PARKED, creep):
        scenario = parse_scenario(text, path="parked.toml")
        for seed in (0, 1):
            ds = simulate(scenario, np.random.default_rng(seed))
            g = _no_sigma(ds.gnss[scenario.gnss.antennas[0].name])
            positions = GnssSolution(g.time, g.lla, g.cov_ned, None, None, g.quality, g.n_sat, sigma_source="assumed")
            truth = static_windows(scenario, ds.truth.time[0])
            found = detect_stops(positions, ds.imu)
            print(f"{'creep' if text is creep else 'parked'} seed {seed}: found "
                  f"{[(round(a - ds.truth.time[0], 1), round(b - ds.truth.time[0], 1)) for a, b in found]}, parked "
                  f"{[(round(a - ds.truth.time[0], 1), round(b - ds.truth.time[0], 1)) for a, b in truth]}")
            assert len(found) == 1
            (a, b), (ta, tb) = found[0], truth[0]
            assert ta <= a and b <= tb and b - a >= 5.0  # the 30 s stop less the fit's reach and its noise



def test_the_body_rate_check_is_each_epochs_median_over_the_second_before_it(van_scenario):
    """:func:`quiet_epochs` takes the whole windows' medians at once and those the IMU record's ends cut one by
    one: the same answers as epoch by epoch, also where the IMU starts late into a stop or ends early."""
    from vanpos.containers import ImuData
    from vanpos.filter.stops import quiet_epochs

    ds = simulate(van_scenario, np.random.default_rng(3), seed=3)
    gnss, imu = ds.gnss["primary"], ds.imu

    def epoch_by_epoch(imu, max_rate_dps):
        rate = np.degrees(np.linalg.norm(imu.omega_ib_b, axis=1))
        window = max(1, int(round(imu.rate_hz)))
        ok = np.ones(len(gnss), bool)
        for i, k in enumerate(np.searchsorted(imu.time, gnss.time)):
            lo, hi = max(0, k - window), min(len(rate), k + 1)
            ok[i] = hi > lo and np.median(rate[lo:hi]) < max_rate_dps
        return ok

    for a, b in ((0, len(imu)), (int(2.3 * imu.rate_hz), len(imu) - int(7.7 * imu.rate_hz))):
        cut = ImuData(imu.time[a:b], imu.dtheta_b[a:b], imu.dv_b[a:b])
        for limit in (0.3, 1.0, 3.0):
            expected = epoch_by_epoch(cut, limit)
            assert 0 < np.count_nonzero(expected) < len(expected)
            assert np.array_equal(quiet_epochs(cut, gnss.time, limit), expected)
