import os

os.environ.setdefault("VANPOS_AOT", "0")  # numba only (tests/test_aot.py builds and checks the ahead-of-time module)

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("vanpos", deadline=None, max_examples=60)
settings.load_profile("vanpos")

from vanpos.sim import load_scenario, parse_scenario

SHARED_DRIVE = Path(__file__).resolve().parents[2] / "shared" / "data" / "drive_0708"

SHORT_SCENARIO = """
name = "short"
[start]
gps_week = 2000
gps_tow_s = 604700.0          # crosses the week boundary on purpose
lat_deg = 45.0
lon_deg = -75.0
h_m = 100.0
heading_deg = 30.0
[imu]
rate_hz = 100.0
grade = "ideal"
[gnss]
rate_hz = 5.0
time_offset_s = 0.05
sd_white_ned_m = [0.0, 0.0, 0.0]
sd_velocity_ned_mps = [0.0, 0.0, 0.0]
sd_baseline_m = 0.0
[[gnss.antenna]]
name = "front"
lever_arm_m = [1.0, 0.2, -1.5]
[[gnss.antenna]]
name = "rear"
lever_arm_m = [-1.0, 0.2, -1.5]
[odometer]
rate_hz = 10.0
scale_factor_error_ppm = 1000.0
lever_arm_m = [-1.2, -0.8, 0.8]
[[segment]]
type = "static"
duration_s = 10.0
[[segment]]
type = "accelerate"
speed_mps = 8.0
acceleration_mps2 = 1.0
[[segment]]
type = "turn"
angle_deg = -120.0
radius_m = 30.0
[[segment]]
type = "climb"
height_m = 6.0
duration_s = 15.0
[[segment]]
type = "turn"
angle_deg = 200.0
rate_deg_s = 15.0
[[segment]]
type = "stop"
deceleration_mps2 = 2.0
[[segment]]
type = "static"
duration_s = 5.0
[[outage]]
start_s = 20.0
end_s = 25.0
"""

SHORT_VAN_SCENARIO = resources.files("vanpos.sim").joinpath("scenarios/short-van.toml").read_text()
"""The built-in ``short-van``: the 4s-van sensors on a 5-minute drive (parked, out, turns, back, parked)."""


@pytest.fixture(scope="session")
def short_van_scenario():
    return parse_scenario(SHORT_VAN_SCENARIO, path="short-van.toml")


@pytest.fixture(scope="session")
def short_scenario():
    return parse_scenario(SHORT_SCENARIO, path="short.toml")


@pytest.fixture(scope="session")
def van_scenario():
    return load_scenario("4s-van")


@pytest.fixture(scope="session")
def drive_0708():
    if not SHARED_DRIVE.is_dir():
        pytest.skip(f"real drive not found at {SHARED_DRIVE} (it lives in ../shared/data beside the repo)")
    return SHARED_DRIVE


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """``vanpos demo --seed 2`` run once for the session: (output folder, printed text, progress text)."""
    import contextlib
    import io

    from vanpos.cli import main

    out = tmp_path_factory.mktemp("demo") / "demo"
    printed, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(err):
        assert main(["demo", "--out", str(out), "--seed", "2"]) == 0
    return out, printed.getvalue(), err.getvalue()


@pytest.fixture
def rng():
    return np.random.default_rng(20021104)


def sim_imu_tables(folder, preset="vg600ca"):
    """The project file's ``[imu]`` and ``[imu.noise]`` tables for a simulated data set's ``imu.csv`` in
    ``folder`` (our IMU CSV, no time-offset state, the noise of a preset grade)."""
    return (f'[imu]\nfile = "{folder / "imu.csv"}"\nformat = "vanpos"\nestimate_time_offset = false\n'
            f'[imu.noise]\npreset = "{preset}"\n')
