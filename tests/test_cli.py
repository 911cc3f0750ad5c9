"""The command line: simulate and ins end to end, and one-line errors for user mistakes."""

import numpy as np
import pytest

from vanpos.cli import main
from vanpos.io.trajectory_csv import read_trajectory_csv
from vanpos.sim import read_dataset
from tests.conftest import SHORT_SCENARIO


def test_simulate_then_ins(tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_SCENARIO)
    out = tmp_path / "data"
    assert main(["simulate", str(scenario), "--out", str(out), "--seed", "4"]) == 0
    data = read_dataset(out)
    assert set(data["gnss"]) == {"front", "rear"} and len(data["imu"]) > 5000
    assert main(["ins", str(out), "--plot", str(tmp_path / "ins.png")]) == 0
    printed = capsys.readouterr().out
    assert "error against truth" in printed
    nav = read_trajectory_csv(out / "pure_ins.csv", data["manifest"]["gps_week"])
    truth = data["truth"]
    # Ideal grade, written to text and read back: still closes to millimetres.
    from vanpos.geodesy import lla_difference_ned

    assert np.abs(lla_difference_ned(nav.lla, truth.lla)).max() < 5e-3
    assert (tmp_path / "ins.png").stat().st_size > 10_000
    assert not list(out.glob("*.part"))


def test_user_mistakes_print_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SHORT_SCENARIO.replace("duration_s = 10.0", "duration_s = -10.0"))
    assert main(["simulate", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "duration_s" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "x").exists()
    assert main(["ins", str(tmp_path)]) == 2
    assert "dataset.json" in capsys.readouterr().err
    assert main(["ins", "--imu", str(tmp_path / "none.csv"), "--init", "1,2"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_ins_from_an_imu_file_and_a_given_state(tmp_path, capsys):
    from vanpos import earth
    from vanpos.containers import ImuData
    from vanpos.io.imu_csv import write_imu_csv
    from vanpos.timescale import gps_seconds

    lat = np.radians(40.0)
    n, dt = 2001, 0.01
    g = earth.gravity(lat, 1600.0)
    imu = ImuData(gps_seconds(2374, 1000.0) + np.arange(n) * dt, np.tile(earth.rate_n(lat) * dt, (n, 1)),
                  np.tile([0.0, 0.0, -g * dt], (n, 1)))
    write_imu_csv(tmp_path / "imu.csv", imu)
    out = tmp_path / "nav.csv"
    assert main(["ins", "--imu", str(tmp_path / "imu.csv"), "--init", "40,-105,1600,0,0,0,0,0,0",
                 "--out", str(out)]) == 0
    nav = read_trajectory_csv(out, 2374)
    np.testing.assert_allclose(np.degrees(nav.lla[-1, :2]), [40.0, -105.0], atol=1e-9)
    np.testing.assert_allclose(nav.v_n[-1], 0.0, atol=1e-6)
    assert main(["ins", "--imu", str(tmp_path / "imu.csv"), "--init", "40,-105"]) == 2
    assert "expected 9 comma-separated numbers" in capsys.readouterr().err


def test_same_seed_same_data(short_scenario):
    from vanpos.sim import simulate

    grade = "consumer_mems"
    a = simulate(short_scenario, np.random.default_rng(7), imu_grade=grade)
    b = simulate(short_scenario, np.random.default_rng(7), imu_grade=grade)
    c = simulate(short_scenario, np.random.default_rng(8), imu_grade=grade)
    np.testing.assert_array_equal(a.imu.dtheta_b, b.imu.dtheta_b)
    assert not np.array_equal(a.imu.dtheta_b, c.imu.dtheta_b)


def test_demo_writes_its_files_and_prints_the_table(demo_run):
    import json

    out, printed, err = demo_run
    assert "paper table 2" in printed
    assert "8/8" in err  # progress
    summary = json.loads((out / "summary.json").read_text())
    runs, labels = summary["runs"], summary["labels"]
    # table 2 like for like: the paper's sensor model, no misalignment; every run named with its state count
    assert summary["imu_grade"] == "vg600ca_paper"
    assert labels["paper"] == "forward 19 states (paper)" and labels["smoothed"] == "smoothed 24 states"
    assert labels["misaligned_smoothed"] == "misaligned IMU, smoothed 36 states"
    # Every printed figure is in summary.json.
    for label in ("pure INS", labels["paper"], labels["forward"], labels["smoothed"], labels["plain"],
                  labels["misaligned_forward"], labels["misaligned_smoothed"]):
        assert label in printed, label
        assert f"{runs[label]['navigation_period']['yaw']['rms_deg']:.4f}" in printed, label
    rotation = summary["misalignment"]["accel_common_rotation_deg"]
    assert f"{rotation['roll']:.4f}, {rotation['pitch']:.4f} deg" in printed
    assert 1e-4 < np.hypot(rotation["roll"], rotation["pitch"]) < 0.3  # 1 mrad class
    # Pure INS diverges by degrees and kilometres; the integration stays at decimetres.
    assert runs["pure INS"]["navigation_period"]["yaw"]["rms_deg"] > 1.0
    assert runs["pure INS"]["navigation_period"]["position_rms_m"]["horizontal"] > 1000.0
    for label in (labels["forward"], labels["misaligned_forward"]):
        assert runs[label]["navigation_period"]["position_rms_m"]["horizontal"] < 0.5
    assert runs[labels["smoothed"]]["navigation_period"]["yaw"]["rms_deg"] < \
        runs[labels["forward"]]["navigation_period"]["yaw"]["rms_deg"]
    for name in ("truth.csv", "pure_ins.csv", "forward_paper19.csv", "forward_full21.csv", "smoothed_full21.csv",
                 "misaligned_smoothed.csv", "report.html", "track.png", "attitude.png",
                 "errors_smoothed_24_states.png", "sensor_errors.png", "imu.csv", "dataset.json",
                 "georef/metashape.csv", "georef/colmap/images.txt", "georef/images.gpkg", "georef/scanner.las",
                 "georef/report.html"):
        assert (out / name).stat().st_size > 0, name
    # the georeferencing part: the bars, and every printed figure in summary.json
    geo = summary["georef"]
    assert geo["calibration"]["boresight_error_deg"] < 0.05
    assert max(abs(x) for x in geo["calibration"]["lever_error_m"]) < 0.02
    assert geo["roadside_points"]["error_rms_3d_m"] < 0.10 and geo["roadside_points"]["count"] > 50
    assert f"{geo['roadside_points']['mean_nees']:.2f}" in printed
    html = (out / "report.html").read_text()
    for name in summary["plots"]:
        assert f"href='{name}'" in html
    smoothed = read_trajectory_csv(out / "smoothed_full21.csv", gps_week=summary_week(out))
    assert np.all(smoothed.sd_rph > 0) and np.all(np.isfinite(smoothed.sd_ned))


def summary_week(out):
    import json

    return json.loads((out / "dataset.json").read_text())["gps_week"]


def test_an_unwritable_output_folder_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["demo", "--out", str(blocker / "demo")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("vanpos demo: error: cannot use") and "file" in err


def test_bad_simulate_options_are_one_line_errors(tmp_path, capsys):
    import pytest

    from vanpos.errors import VanposInputError
    from vanpos.sim import load_scenario, simulate

    for option in (["--imu-grade", "toy"], ["--imu-rate", "0"], ["--imu-rate", "fast"]):
        with pytest.raises(SystemExit) as info:
            main(["simulate", "4s-van", "--out", str(tmp_path / "x"), *option])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert option[0] in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    scenario = load_scenario("4s-van")
    with pytest.raises(VanposInputError, match="unknown IMU grade 'toy'"):
        simulate(scenario, np.random.default_rng(0), imu_grade="toy")
    with pytest.raises(VanposInputError, match="IMU rate above 0"):
        simulate(scenario, np.random.default_rng(0), imu_rate_hz=0.0)


def test_simulate_refuses_an_impossible_imu_rate(tmp_path, capsys):
    from vanpos.cli import main

    for rate in ("inf", "1e9"):
        assert main(["simulate", "4s-van", "--imu-rate", rate, "--out", str(tmp_path / "x")]) == 2
        assert "'imu rate'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # refused by the argument parser itself
        main(["simulate", "4s-van", "--imu-rate", "0", "--out", str(tmp_path / "x")])
    assert info.value.code == 2 and "positive number" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_help_texts_have_no_raw_markup(capsys):
    from vanpos.cli import build_parser

    parser = build_parser()
    commands = [a for a in parser._actions if isinstance(a, __import__("argparse")._SubParsersAction)][0].choices
    for p in [parser, *commands.values()]:
        text = p.format_help()
        assert "``" not in text and ":class:" not in text and ":func:" not in text, text
