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
