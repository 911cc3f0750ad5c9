"""The one validated-TOML reader: every error names the file, the line and the dotted key."""

import pytest

from vanpos.errors import VanposInputError
from vanpos.io.toml_table import parse_toml, read_toml

TEXT = """name = "x"   # top level
values = [
  1.0,
  2.0,
]
[[gnss]]
name = "a"
lever_arm_m = [0.0, 0.0, -1.6]

[[gnss]]
name = "b"
lever_arm_m = [1.0,
               0.0, -1.6]
[gnss.antenna]
type = "helix"

[imu]
noise.arw = 0.1
"bad" = 3
"""


def test_lines_of_keys_in_arrays_of_tables_and_dotted_keys():
    root = parse_toml(TEXT, "f.toml")
    assert root.line("name") == 1 and root.line("values") == 2
    first, second = root.tables("gnss")
    assert (first.name, second.name) == ("gnss[0]", "gnss[1]")
    assert first.line("lever_arm_m") == 8 and second.line("lever_arm_m") == 12 and second.line() == 10
    antenna = second.table("antenna")
    assert antenna.name == "gnss[1].antenna" and antenna.line("type") == 15
    imu = root.table("imu")
    assert imu.table("noise").line("arw") == 18 and imu.line("bad") == 19
    with pytest.raises(VanposInputError) as info:
        first.get("name", float)
    assert info.value.line == 7 and info.value.field == "gnss[0].name" and "f.toml:7" in str(info.value)


def test_unknown_missing_and_bad_values():
    root = parse_toml(TEXT, "f.toml")
    imu = root.table("imu")
    with pytest.raises(VanposInputError, match="unknown key") as info:
        imu.done()
    assert info.value.field == "imu.noise" and info.value.line == 18
    with pytest.raises(VanposInputError, match="missing required key") as info:
        imu.get("rate_hz", float, required=True)
    assert info.value.line == 17  # the table's header
    with pytest.raises(VanposInputError, match="expected 3 numbers"):
        root.vector("values", 3)
    with pytest.raises(VanposInputError, match="> 0"):
        parse_toml("x = 0.0").get("x", float, minimum=0.0, exclusive=True)
    with pytest.raises(VanposInputError, match="finite"):
        parse_toml("x = inf").get("x", float)
    with pytest.raises(VanposInputError, match="true or false"):
        parse_toml("x = 1").get("x", bool)
    with pytest.raises(VanposInputError, match="a window must end after it starts"):
        parse_toml("w = [[2.0, 1.0]]").windows("w")


def test_files_that_are_not_toml(tmp_path):
    with pytest.raises(VanposInputError, match="no such project file"):
        read_toml(tmp_path / "nothing.toml", "project file")
    with pytest.raises(VanposInputError, match="got a folder"):
        read_toml(tmp_path, "project file")
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"x = 1\n\xff\xfe")
    with pytest.raises(VanposInputError, match="UTF-8"):
        read_toml(binary)
    (tmp_path / "bad.toml").write_text("[imu\n")
    with pytest.raises(VanposInputError, match="not valid TOML"):
        read_toml(tmp_path / "bad.toml")
