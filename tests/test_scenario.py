"""Scenario files: the built-in scenario's shape, and clear errors for bad files."""

import numpy as np
import pytest

from vanpos.errors import VanposInputError
from vanpos.sim import load_scenario, parse_scenario

GOOD = """name = "t"
[start]
gps_week = 2000
gps_tow_s = 100.0
lat_deg = 10.0
lon_deg = 20.0

[[segment]]
type = "static"
duration_s = 5.0

[[segment]]
type = "accelerate"
speed_mps = 5.0
duration_s = 4.0
"""


def test_builtin_4s_van_is_the_papers_rectangle(van_scenario):
    assert van_scenario.imu.rate_hz == 50.0 and van_scenario.gnss.rate_hz == 1.0
    assert van_scenario.imu.grade == "vg600ca"
    assert van_scenario.segments[0].kind == "static" and van_scenario.segments[0].params["duration_s"] == 230.0
    motion = van_scenario.motion()
    turns = [s for s in van_scenario.segments if s.kind == "turn"]
    assert len(turns) == 28 and all(s.params["angle_deg"] == 90.0 for s in turns)
    # North-aligned start, and the loops close: each lap ends where it began, but for the few
    # centimetres by which a leg east at the top is longer in longitude than the leg west at the bottom
    # (meridian convergence: 400 m x tan(lat) x 600 m / R ~ 3 cm).
    seg = motion.segments
    lap_starts = [seg.start[i] for i, s in enumerate(van_scenario.segments) if s.kind == "cruise"][::4]
    lla = motion.position(np.array(lap_starts))
    from vanpos.geodesy import lla_difference_ned

    np.testing.assert_allclose(lla_difference_ned(lla[1:], lla[:-1]), 0.0, atol=0.05)
    v_n = motion.state(np.array([lap_starts[0]])).v_n
    np.testing.assert_allclose(v_n[0], [10.0, 0.0, 0.0], atol=1e-12)


def test_good_file_parses(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(GOOD)
    sc = load_scenario(path)
    assert sc.motion().duration == 9.0


@pytest.mark.parametrize(
    "change, key, expected",
    [
        (("duration_s = 4.0", "duration_s = 4.0\nspeed_limit = 3"), "segment[1].speed_limit", "unknown key"),
        (("duration_s = 5.0", "duration_s = -5.0"), "segment[0].duration_s", "expected a value > 0"),
        (("lat_deg = 10.0\n", ""), "start.lat_deg", "missing required key"),
        (('type = "static"', 'type = "hover"'), "segment[0].type", "unknown segment type"),
        (("duration_s = 5.0", 'duration_s = "5"'), "segment[0].duration_s", "a number"),
        (("speed_mps = 5.0\n", ""), "segment[1].speed_mps", "missing required key"),
        (("lat_deg = 10.0", "lat_deg = 95.0"), "start.lat_deg", "latitude"),
        (("[start]", "[imu]\ngrade = \"toy\"\n[start]"), "imu.grade", "unknown IMU grade"),
    ],
)
def test_bad_scenario_names_file_line_and_key(tmp_path, change, key, expected):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*change, 1))
    with pytest.raises(VanposInputError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message and key in message and expected in message, message
    assert info.value.line is not None, message
    line = path.read_text().splitlines()[info.value.line - 1]
    assert key.split(".")[-1] in line or line.startswith("["), (line, message)


def test_impossible_sequences_are_errors():
    with pytest.raises(VanposInputError, match="at rest"):
        parse_scenario(GOOD + '\n[[segment]]\ntype = "static"\nduration_s = 3.0\n')
    with pytest.raises(VanposInputError, match="needs the vehicle moving"):
        parse_scenario(GOOD.replace('type = "accelerate"\nspeed_mps = 5.0\nduration_s = 4.0',
                                    'type = "turn"\nangle_deg = 90.0\nduration_s = 4.0'))
    with pytest.raises(VanposInputError, match="exactly one of"):
        parse_scenario(GOOD + '\n[[segment]]\ntype = "turn"\nangle_deg = 9.0\nduration_s = 3.0\nradius_m = 9.0\n')
    with pytest.raises(VanposInputError, match="not valid TOML"):
        parse_scenario("name = ")
    with pytest.raises(VanposInputError, match="no such scenario file"):
        load_scenario("does-not-exist.toml")


def test_a_negative_speed_reverses_and_the_gear_changes_only_at_rest():
    """Reversing: the vehicle moves against its body x axis (its velocity is the heading's opposite), the
    wheel's distance counts down; forward to reverse needs a stop in between."""
    reverse = GOOD.replace("speed_mps = 5.0", "speed_mps = -3.0") + \
        '\n[[segment]]\ntype = "turn"\nangle_deg = 30.0\nduration_s = 4.0\n' \
        '\n[[segment]]\ntype = "stop"\nduration_s = 3.0\n' \
        '\n[[segment]]\ntype = "accelerate"\nspeed_mps = 4.0\nduration_s = 3.0\n'
    motion = parse_scenario(reverse).motion()
    t = np.array([9.0, 11.0, 19.0])  # reversing straight, reversing in the turn, forward again
    state = motion.state(t)
    nose = np.stack([np.cos(state.rph[:, 2]), np.sin(state.rph[:, 2])], axis=1)
    along = np.einsum("ni,ni->n", nose, state.v_n[:, :2])
    np.testing.assert_allclose(along[:2], -np.hypot(state.v_n[:2, 0], state.v_n[:2, 1]), rtol=1e-9)
    assert along[0] == pytest.approx(-3.0, rel=1e-9) and along[2] > 0.0
    with pytest.raises(VanposInputError, match="between forward and reverse: add a 'stop'") as info:
        parse_scenario(reverse.replace('type = "stop"\nduration_s = 3.0', 'type = "cruise"\nduration_s = 3.0'))
    assert info.value.field == "segment[4].speed_mps"
