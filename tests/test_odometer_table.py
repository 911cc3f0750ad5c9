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


def test_a_30_s_outage_coasts_on_wheel_speeds_as_on_distance_increments(tmp_path):
    """The same drive with a 30 s GNSS outage while driving: the forward coast on four CAN wheel speeds is
    within the figure of the distance-increment odometer (and both well inside the coast without one)."""
    from vanpos.process import process_file
    from vanpos.sim import parse_scenario, simulate, write_dataset

    from .conftest import SHORT_VAN_SCENARIO, sim_imu_tables
    from .test_process import ODOMETER

    ds = simulate(parse_scenario(SHORT_VAN_SCENARIO + ODOMETER), np.random.default_rng(8), seed=8)
    folder = write_dataset(ds, tmp_path / "data")
    odo = ds.odometer
    # the speed over each interval (with the simulated odometer's scale error and resolution) belongs to the
    # interval's middle: a wheel-speed record of the same wheel
    speed = odo.distance[1:] / np.diff(odo.time)
    week = int(odo.time[0] // 604800)
    tow = 0.5 * (odo.time[1:] + odo.time[:-1]) - week * 604800
    (tmp_path / "can.csv").write_text("tow,fl,fr,rl,rr\n" + "\n".join(
        f"{tow[k]:.6f},{speed[k]:.4f},{speed[k]:.4f},{speed[k]:.4f},{speed[k]:.4f}" for k in range(len(tow))) + "\n")
    base = f"""
{sim_imu_tables(folder)}[[gnss]]
name = "primary"
file = "{folder / 'gnss_primary.pos'}"
lever_arm_m = [0.0, 0.0, -1.6]
"""
    odometers = {
        "distance": f'[odometer]\nfile = "{folder / "odometer.csv"}"\nlever_arm_m = [-1.5, -0.8, 0.9]\n',
        "wheels": ('[odometer]\nfile = "can.csv"\nformat = "table"\ngps_week = ' + str(week)
                   + '\ncolumns = { time = "tow", fl = "fl", fr = "fr", rl = "rl", rr = "rr" }\n'
                   'lever_arm_m = [-1.5, -0.8, 0.9]\n'),
        "none": ""}
    start = ds.truth.time[0] - week * 604800 + 75.0  # cruising, then the first turn
    outage = f"{start:.3f}:{start + 30.0:.3f}"
    worst = {}
    for name, odometer in odometers.items():
        config = tmp_path / f"{name}.toml"
        config.write_text(base + odometer + f'[output]\ndir = "out_{name}"\nreport = false\n')
        log = process_file(config, outages_text=outage, progress=lambda m: None)
        worst[name] = log.evaluation.forward.mean_of_max_m
    print(f"30 s outage, forward max horizontal error: distance increments {worst['distance']:.3f} m, wheel speeds "
          f"{worst['wheels']:.3f} m, no odometer {worst['none']:.3f} m")
    assert worst["wheels"] <= 1.2 * worst["distance"] + 0.05
    assert max(worst["wheels"], worst["distance"]) < 0.5 * worst["none"]
