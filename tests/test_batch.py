"""`vanpos batch` on a real two-worker Dask LocalCluster: several short simulated drives, one broken;
each drive's folder as `vanpos process` writes it, the summary (CSV, GeoPackage, report), reruns
that skip what is up to date, the catalogue; and the same through a scheduler's address."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from vanpos.batch import expand_projects, run_batch  # noqa: E402
from vanpos.catalogue import open_catalogue  # noqa: E402
from vanpos.cli import main  # noqa: E402
from vanpos.errors import VanposInputError  # noqa: E402
from vanpos.sim import parse_scenario, simulate, write_dataset  # noqa: E402

from .conftest import SHORT_VAN_SCENARIO  # noqa: E402
from .test_process import ODOMETER, project_text  # noqa: E402


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Three simulated drives (seeds 0-2) and a project whose GNSS file does not exist."""
    root = tmp_path_factory.mktemp("fleet")
    scenario = parse_scenario(SHORT_VAN_SCENARIO + ODOMETER, path="short-van-odometer.toml")
    projects = root / "projects"
    projects.mkdir()
    for i in range(3):
        ds = simulate(scenario, np.random.default_rng(100 + i), seed=100 + i)
        folder = write_dataset(ds, root / f"data{i}")
        (projects / f"van{i}.toml").write_text(project_text(folder).replace('name = "sim"', f'name = "van{i}"'))
    (projects / "broken.toml").write_text(project_text(root / "nowhere").replace('name = "sim"', 'name = "broken"'))
    return root, projects


def rows_by_drive(out):
    with open(out / "batch.csv") as handle:
        return {r["drive"]: r for r in csv.DictReader(handle)}


def test_a_batch_on_two_workers_processes_every_drive_and_reports_the_broken_one(fleet, capsys):
    root, projects = fleet
    out, catalogue = root / "out", root / "fleet.gpkg"
    assert main(["batch", str(projects), "--out", str(out), "--workers", "2", "--catalogue", str(catalogue)]) == 1
    printed = capsys.readouterr()
    assert "FAILED broken" in printed.out and "no such file" in printed.out
    assert "running or queued 0" in printed.err  # the batch's progress
    rows = rows_by_drive(out)
    assert {d: r["status"] for d, r in rows.items()} == {"broken": "failed", "van0": "done", "van1": "done",
                                                         "van2": "done"}
    for i in range(3):
        folder = out / f"van{i}"
        log = json.loads((folder / "log.json").read_text())
        for entry in log["outputs"]:  # every drive's folder is a complete `vanpos process` set
            assert (folder / entry["file"]).stat().st_size == entry["bytes"]
        assert {"smoothed.csv", "smoothed.sbet", "report.html", "track.geojson"} <= {e["file"] for e in log["outputs"]}
        row = rows[f"van{i}"]
        assert row["verdict"] == ("trustworthy" if log["trustworthy"] else "not trustworthy")
        assert 1900 < float(row["distance_m"]) < 2100 and float(row["duration_s"]) == pytest.approx(300.0, abs=1)
        assert int(row["gnss_used"]) == log["measurements"]["primary position"]["used"] > 250
    import pyogrio

    info = pyogrio.read_info(out / "batch.gpkg")
    assert info["features"] == 4 and info["geometry_type"] == "LineString Z" and info["crs"] == "EPSG:4326"
    report = (out / "report.html").read_text()
    assert "href='van0/report.html'" in report and "no such file" in report
    with open_catalogue(catalogue) as cat:
        assert sorted(d["drive"] for d in cat.drives()) == ["van0", "van1", "van2"]


def test_a_rerun_skips_what_is_up_to_date_and_reruns_what_changed(fleet):
    root, projects = fleet
    out = root / "out2"
    first = {r["drive"]: r["status"] for r in run_batch([projects], out, workers=2, progress=lambda m: None)}
    assert first == {"broken": "failed", "van0": "done", "van1": "done", "van2": "done"}
    again = {r["drive"]: r["status"] for r in run_batch([projects], out, workers=2, progress=lambda m: None)}
    assert again == {"broken": "failed", "van0": "skipped", "van1": "skipped", "van2": "skipped"}
    changed = projects / "van1.toml"
    changed.write_text(changed.read_text() + "\n# edited\n")  # an input whose checksum changed
    (out / "van2" / "smoothed.csv").write_text("cut short")  # an output no longer complete
    third = {r["drive"]: r["status"] for r in run_batch([projects / "van*.toml"], out, workers=2,
                                                         progress=lambda m: None)}
    assert third == {"van0": "skipped", "van1": "done", "van2": "done"}


def test_the_same_batch_through_a_scheduler_address_largest_drive_first(fleet):
    """Through a one-worker scheduler's address: the drives run one after the other, the largest IMU file
    first (a long drive handed out last would keep one worker busy while the others wait), and the rows keep
    the project files' order."""
    from distributed import LocalCluster

    root, projects = fleet
    short = root / "short"  # van0's drive cut to its first 40 %: a smaller IMU file
    short.mkdir()
    for f in (root / "data0").iterdir():
        lines = f.read_text().splitlines(keepends=True)
        (short / f.name).write_text("".join(lines[:max(2, int(0.4 * len(lines)))]))
    (root / "more").mkdir()
    (root / "more" / "a-short.toml").write_text(project_text(short).replace('name = "sim"', 'name = "short"'))
    messages = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = run_batch([root / "more" / "a-short.toml", projects / "van0.toml"], root / "out3",
                         scheduler=cluster.scheduler_address, progress=messages.append)
    assert [(r["drive"], r["status"]) for r in rows] == [("short", "done"), ("van0", "done")]
    finished = [m.split()[1] for m in messages if m.startswith("[")]
    assert finished == ["van0", "short"]
    assert (root / "out3" / "van0" / "smoothed.csv").is_file()


def test_batch_input_mistakes_are_clear_errors(tmp_path):
    with pytest.raises(VanposInputError, match="no project file here"):
        expand_projects([tmp_path / "none*.toml"])
    (tmp_path / "a.toml").write_text('[project]\nname = "same"\n')
    (tmp_path / "b.toml").write_text('[project]\nname = "same"\n')
    with pytest.raises(VanposInputError, match="named by two project files"):
        run_batch([tmp_path], tmp_path / "out", workers=1, progress=lambda m: None)
    assert not (tmp_path / "out").exists()  # refused before anything ran
    assert main(["batch", str(Path(tmp_path) / "nothing"), "--out", str(tmp_path / "o")]) == 2


def test_montecarlo_on_two_workers_the_nees_of_an_honest_filter(tmp_path):
    from vanpos.montecarlo import nees_band

    out = tmp_path / "mc"
    assert main(["montecarlo", "short-van", "--runs", "6", "--workers", "2", "--out", str(out)]) == 0
    stats = json.loads((out / "montecarlo.json").read_text())
    assert stats["runs"] == 6 and not stats["failed"] and stats["epochs"] > 200
    low, high = nees_band(6)
    assert stats["band"] == pytest.approx([low, high]) and low < 3.0 < high
    for kind in ("forward", "smoothed"):
        for block in ("position", "attitude"):
            # over every epoch the mean NEES of 6 runs averages to about 3 for an honest filter: a filter
            # overconfident by a factor 1.5 in sigma would sit at 6.75, one twice too cautious at 0.75
            assert 1.5 < stats[kind][block]["mean_nees"] < 4.5, (kind, block)
        assert min(stats[kind]["inside_3sd"].values()) > 0.97, kind
    lines = (out / "nees.csv").read_text().splitlines()
    assert lines[0].startswith("t_s,nees_forward_position") and len(lines) == stats["epochs"] + 1
    assert (out / "report.html").stat().st_size > 1e6  # the page with its plotly bundle


def test_montecarlo_mistakes_are_clear_errors(tmp_path, capsys):
    assert main(["montecarlo", "no-such-scenario", "--runs", "3", "--out", str(tmp_path / "o")]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert main(["montecarlo", "short-van", "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_counts_and_radii_that_cannot_be_are_clear_errors(fleet, tmp_path, capsys):
    _, projects = fleet
    assert main(["batch", str(projects), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "'--workers': expected at least 1 worker, got 0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["montecarlo", "short-van", "--runs", "3", "--workers", "0", "--out", str(tmp_path / "m")]) == 2
    assert "expected at least 1 worker" in capsys.readouterr().err
    assert main(["query", str(tmp_path / "c.gpkg"), "--near", "36.4,127.4", "--radius", "-5"]) == 2
    assert "'--radius': expected a radius above 0 m, got -5" in capsys.readouterr().err


def test_a_batch_gpkg_gdal_cannot_write_is_an_oserror_naming_it_and_leaves_nothing(tmp_path, monkeypatch):
    """GDAL's error while writing ``batch.gpkg`` (a full disk) is an OSError naming the file, which the command
    line prints as one line ('cannot use <file>: GDAL could not write it (...)'), not GDAL's exception; no
    temporary file is left."""
    pytest.importorskip("pyogrio")
    import pyogrio.raw
    from pyogrio.errors import DataSourceError

    from vanpos.batch import _write_gpkg

    def full(path, *args, **kwargs):
        Path(path).write_bytes(b"half")
        raise DataSourceError("sqlite3_exec() failed: database or disk is full")

    monkeypatch.setattr(pyogrio.raw, "write", full)
    with pytest.raises(OSError) as raised:
        _write_gpkg(tmp_path / "batch.gpkg", [{"drive": "a"}])
    assert raised.value.filename == str(tmp_path / "batch.gpkg") and "disk is full" in raised.value.strerror
    assert not list(tmp_path.iterdir())
