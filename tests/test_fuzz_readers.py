"""Every reader, fed random bytes, truncations, swapped columns, NaN / inf / 1e30 / junk fields, unsorted
and repeated rows, a binary tail: it reads, or raises the project's own error (VanposInputError) —
never anything else (no traceback reaches a user). ``VANPOS_FUZZ_EXAMPLES=2000`` runs more examples per
reader than the suite's 60."""

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vanpos.containers import GnssSolution, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.gnss_table import GnssTableFormat, read_gnss_table
from vanpos.io.imu_csv import ImuTableFormat, read_imu_csv, read_imu_table, write_imu_csv
from vanpos.io.kfgins import read_kfgins_gnss, read_kfgins_imu, read_kfgins_nav, write_kfgins_imu, write_kfgins_nav
from vanpos.io.nmea import read_nmea
from vanpos.io.odometer_csv import read_odometer_csv, write_odometer_csv
from vanpos.io.odometer_table import OdometerTableFormat, read_odometer_table
from vanpos.io.rtklib_pos import read_pos, write_pos
from vanpos.io.sbet import read_sbet, read_smrmsg, write_sbet, write_smrmsg
from vanpos.io.table import Repairs
from vanpos.io.toml_table import read_toml
from vanpos.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv

WEEK = 1170


def _nmea(body):
    value = 0
    for ch in body:
        value ^= ord(ch)
    return f"${body}*{value:02X}\n"


@pytest.fixture(scope="module")
def seeds():
    """name -> (valid file bytes, reader of a path) for every reader."""
    return make_seeds()


def make_seeds():
    """name -> (valid file bytes, reader of a path) for every reader (:func:`seeds`)."""
    from vanpos.sim import parse_scenario, simulate

    from .conftest import SHORT_VAN_SCENARIO
    from .test_process import ODOMETER

    ds = simulate(parse_scenario(SHORT_VAN_SCENARIO + ODOMETER, path="short-van.toml"), np.random.default_rng(5), seed=5)
    folder = Path(tempfile.mkdtemp(prefix="vanpos-fuzz-seeds-"))
    imu = ds.imu
    imu = type(imu)(imu.time[:120], imu.dtheta_b[:120], imu.dv_b[:120])
    gnss = next(iter(ds.gnss.values()))
    gnss = GnssSolution(gnss.time[:20], gnss.lla[:20], gnss.cov_ned[:20], gnss.v_n[:20], gnss.cov_v_ned[:20],
                        gnss.quality[:20], gnss.n_sat[:20])
    truth = ds.truth
    t = Trajectory(truth.time[:80], truth.lla[:80], truth.v_n[:80], truth.rph[:80], np.full((80, 3), 0.01),
                   np.full((80, 3), 0.01), np.full((80, 3), 1e-4))
    write_imu_csv(folder / "imu.csv", imu)
    write_pos(folder / "gnss.pos", gnss)
    write_trajectory_csv(folder / "traj.csv", t)
    write_sbet(folder / "traj.sbet", t)
    write_smrmsg(folder / "traj_smrmsg.out", t)
    write_kfgins_imu(folder / "imu.txt", imu)
    write_kfgins_nav(folder / "nav.txt", t)
    if ds.odometer is not None:
        odo = type(ds.odometer)(ds.odometer.time[:50], ds.odometer.distance[:50])
        write_odometer_csv(folder / "odo.csv", odo)
    (folder / "gnss_kf.txt").write_text("".join(f"{300000.0 + k:.3f} 36.38500000{k} 127.362 70.0 0.02 0.02 0.04\n"
                                                for k in range(20)))
    (folder / "table.csv").write_text("sow,lat,lon,alt,sd,kmh,course\n" + "".join(
        f"{259200.0 + 0.2 * k:.1f},36.385{k:02d},127.362,70.0,0.03,36.0,90.0\n" for k in range(30)))
    (folder / "imu_table.csv").write_text("sow,gx,gy,gz,ax,ay,az\n" + "".join(
        f"{259200.0 + 0.01 * k:.2f},0.01,-0.02,0.003,0.001,0.002,-1.0\n" for k in range(200)))
    (folder / "wheels.csv").write_text("sow,fl,fr,rl,rr\n" + "".join(
        f"{259200.0 + 0.1 * k:.1f},10.0,10.1,9.9,10.0\n" for k in range(60)))
    (folder / "log.nmea").write_text("".join(
        _nmea(f"GPRMC,0000{k:02d}.00,A,3623.100,N,12721.720,E,10.0,90.0,110702,,,A")
        + _nmea(f"GPGGA,0000{k:02d}.00,3623.100,N,12721.720,E,4,10,0.9,70.0,M,0.0,M,1.0,0000")
        for k in range(20)))
    (folder / "project.toml").write_text('[project]\nname = "x"\n[imu]\nfile = "imu.csv"\n[[gnss]]\nname = "a"\n'
                                         'file = "gnss.pos"\nlever_arm_m = [0.0, 0.0, -1.6]\n[filter]\nlayout = "full21"\n')
    gnss_fmt = GnssTableFormat({"time": "sow", "lat": "lat", "lon": "lon", "height": "alt", "sd_h": "sd",
                                "speed": "kmh", "course": "course"}, gps_week=WEEK, speed_unit="km/h")
    imu_fmt = ImuTableFormat({"time": "sow", "gx": "gx", "gy": "gy", "gz": "gz", "ax": "ax", "ay": "ay", "az": "az"},
                             gps_week=WEEK)
    odo_fmt = OdometerTableFormat({"time": "sow", "fl": "fl", "fr": "fr", "rl": "rl", "rr": "rr"}, gps_week=WEEK,
                                  wheels="rear")
    readers = {
        "imu.csv": read_imu_csv,
        "gnss.pos": read_pos,
        "traj.csv": lambda p: read_trajectory_csv(p, WEEK),
        "traj.sbet": lambda p: read_sbet(p, WEEK),
        "traj_smrmsg.out": lambda p: read_smrmsg(p, WEEK),
        "imu.txt": lambda p: read_kfgins_imu(p, WEEK, Repairs()),
        "nav.txt": lambda p: read_kfgins_nav(p, Repairs()),
        "gnss_kf.txt": lambda p: read_kfgins_gnss(p, WEEK, Repairs()),
        "table.csv": lambda p: read_gnss_table(p, gnss_fmt, Repairs()),
        "imu_table.csv": lambda p: read_imu_table(p, imu_fmt, Repairs()),
        "wheels.csv": lambda p: read_odometer_table(p, odo_fmt, Repairs()),
        "log.nmea": lambda p: read_nmea(p, None, Repairs()),
        "project.toml": read_toml,
    }
    if (folder / "odo.csv").exists():
        readers["odo.csv"] = read_odometer_csv
    out = {}
    for name, reader in readers.items():
        data = (folder / name).read_bytes()
        reader(folder / name)  # the seed itself reads
        out[name] = (data, reader)
    return out


JUNK = [b"nan", b"NaN", b"inf", b"-inf", b"1e30", b"-1e30", b"1e-300", b"", b"x", b"0", b"-0", b"1e999",
        b"\xff\xfe", b"9" * 40, b",", b" "]


@st.composite
def mutations(draw, data: bytes):
    """A damaged copy of ``data``: one or more of the faults users' files have."""
    lines = data.split(b"\n")
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["bytes", "truncate", "field", "swap_lines", "repeat_line", "swap_header",
                                     "binary_tail", "insert_byte", "drop_column"]))
        if kind == "bytes":
            return draw(st.binary(max_size=400))
        if kind == "truncate" and data:
            data = data[:draw(st.integers(0, len(data)))]
            lines = data.split(b"\n")
            continue
        if kind in ("field", "swap_header", "drop_column") and lines:
            k = 0 if kind == "swap_header" else draw(st.integers(0, len(lines) - 1))
            sep = b"," if b"," in lines[k] else b" "
            fields = lines[k].split(sep)
            if kind == "field":
                fields[draw(st.integers(0, len(fields) - 1))] = draw(st.sampled_from(JUNK))
            elif kind == "drop_column" and len(fields) > 1:
                del fields[draw(st.integers(0, len(fields) - 1))]
            elif len(fields) > 1:
                i, j = draw(st.integers(0, len(fields) - 1)), draw(st.integers(0, len(fields) - 1))
                fields[i], fields[j] = fields[j], fields[i]
            lines[k] = sep.join(fields)
        elif kind == "swap_lines" and len(lines) > 2:
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "repeat_line" and lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
        elif kind == "binary_tail":
            lines.append(draw(st.binary(min_size=1, max_size=64)))
        elif kind == "insert_byte" and data:
            joined = b"\n".join(lines)
            at = draw(st.integers(0, len(joined)))
            lines = (joined[:at] + bytes([draw(st.integers(0, 255))]) + joined[at:]).split(b"\n")
        data = b"\n".join(lines)
    return data


READERS = ["imu.csv", "gnss.pos", "traj.csv", "traj.sbet", "traj_smrmsg.out", "imu.txt", "nav.txt", "gnss_kf.txt",
           "table.csv", "imu_table.csv", "wheels.csv", "log.nmea", "project.toml", "odo.csv"]


@pytest.mark.parametrize("name", READERS)
def test_a_damaged_file_reads_or_raises_our_error(seeds, name):
    if name not in seeds:
        pytest.skip(f"the simulated data set has no {name}")
    data, reader = seeds[name]
    folder = Path(tempfile.mkdtemp(prefix="vanpos-fuzz-"))
    path = folder / name

    @settings(max_examples=int(os.environ.get("VANPOS_FUZZ_EXAMPLES", 60)), deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                      HealthCheck.function_scoped_fixture])
    @given(mutations(data))
    def check(damaged):
        path.write_bytes(damaged)
        try:
            reader(path)
        except VanposInputError as exc:
            assert str(exc)  # a message, naming what it can
        # anything else propagates and fails the test with the input that caused it

    check()
