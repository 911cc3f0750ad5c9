"""Odometry as cars log it: distance increments, speed, or four wheel speeds from the CAN bus, on a device's
time base; and `vanpos process` with wheel speeds."""

import numpy as np
import pytest

from vanpos.errors import VanposInputError
from vanpos.io.odometer_table import OdometerTableFormat, read_odometer_table


def test_wheel_speeds_speed_and_distance_give_the_same_increments(tmp_path):
    t = 300000.0 + np.arange(11) * 0.1
    speed_kmh = np.linspace(36.0, 54.0, 11)  # 10 -> 15 m/s
    rows = ["sow,fl,fr,rl,rr,v,d"] + [f"{t[k]:.3f},{speed_kmh[k] + 1},{speed_kmh[k] + 1},{speed_kmh[k] - 0.5},"
                                      f"{speed_kmh[k] + 0.5},{speed_kmh[k]},{0.0 if k == 0 else 0.125 * (speed_kmh[k] + speed_kmh[k - 1]) / 3.6 * 0.4:.6f}"
                                      for k in range(11)]
    path = tmp_path / "can.csv"
    path.write_text("\n".join(rows) + "\n")
    base = dict(gps_week=2300, speed_unit="km/h")
    rear = read_odometer_table(path, OdometerTableFormat({"time": "sow", "fl": "fl", "fr": "fr", "rl": "rl",
                                                          "rr": "rr"}, **base))
    speed = read_odometer_table(path, OdometerTableFormat({"time": "sow", "speed": "v"}, **base))
    distance = read_odometer_table(path, OdometerTableFormat({"time": "sow", "distance": "d"}, gps_week=2300))
    np.testing.assert_allclose(rear.distance, speed.distance, atol=1e-12)  # the rear mean is the speed
    # (to 1e-5 m: a GPS time since 1980 resolves 0.1 s steps to ~2e-7 s)
    np.testing.assert_allclose(speed.distance, distance.distance, atol=1e-5)
    assert speed.distance.sum() == pytest.approx(0.5 * (10.0 + 15.0) * 1.0)  # trapezoid over 1 s
    with pytest.raises(VanposInputError, match="wheel-speed columns rl, rr") as info:
        read_odometer_table(path, OdometerTableFormat({"time": "sow", "fl": "fl", "fr": "fr"}, **base))
    assert info.value.field == "odometer.columns.rl"


def test_vanpos_process_with_can_wheel_speeds(tmp_path):
    """The simulated van's odometer as four CAN wheel speeds in km/h stamped in Unix GPST milliseconds."""
    from vanpos.process import process_file
    from vanpos.sim import parse_scenario, simulate, write_dataset
    from vanpos.timescale import UNIX_TO_GPS_S

    from .conftest import SHORT_VAN_SCENARIO, sim_imu_tables
    from .test_process import ODOMETER

    scenario = parse_scenario(SHORT_VAN_SCENARIO + ODOMETER)
    ds = simulate(scenario, np.random.default_rng(4))
    folder = write_dataset(ds, tmp_path / "data")
    odo = ds.odometer
    speed = np.concatenate([[0.0], odo.distance[1:] / np.diff(odo.time)]) * 3.6
    ms = (odo.time + UNIX_TO_GPS_S) * 1e3
    (tmp_path / "can.csv").write_text("ms,fl,fr,rl,rr\n" + "\n".join(
        f"{ms[k]:.0f},{speed[k]:.3f},{speed[k]:.3f},{speed[k]:.3f},{speed[k]:.3f}" for k in range(len(ms))) + "\n")
    config = tmp_path / "can.toml"
    config.write_text(f"""
{sim_imu_tables(folder)}[[gnss]]
name = "primary"
file = "{folder / 'gnss_primary.pos'}"
lever_arm_m = [0.0, 0.0, -1.6]
[odometer]
file = "can.csv"
format = "table"
time_reference = "unix_gpst"
time_unit = "ms"
speed_unit = "km/h"
columns = {{ time = "ms", fl = "fl", fr = "fr", rl = "rl", rr = "rr" }}
lever_arm_m = [-1.5, -0.8, 0.9]
[output]
dir = "out"
report = false
""")
    log = process_file(config, progress=lambda m: None)
    used = log.measurements["odometer"]["used"]
    scale = log.sensor_errors_smoothed_end["odometer_scale"][0]
    print(f"CAN wheel speeds: {used} odometer measurements used, scale {scale * 1e6:.0f} ppm (true 20000)")
    assert used > 1000 and abs(scale - 0.02) < 0.005
