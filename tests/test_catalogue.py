"""The fleet catalogue (GeoPackage and PostGIS): exact place-and-time queries, reruns that replace a
drive's rows, concurrent writers, and the demo's mapping-van images found as the truth says. PostGIS
runs against a real server (tests/postgres.py: VANPOS_TEST_POSTGRES or a private one started here),
skipped, saying why, where none can be had."""

import math
import multiprocessing
import subprocess
import sys

import numpy as np
import pytest

from vanpos.catalogue import DriveRecord, ImageSet, open_catalogue
from vanpos.cli import main
from vanpos.errors import VanposInputError

from . import postgres

LAT0, LON0 = math.radians(36.385), math.radians(127.362)
T0 = 1170 * 604800.0 + 604700.0  # 100 s before the end of week 1170: the drives cross into 1171


@pytest.fixture(scope="module")
def postgis_url():
    try:
        url, stop = postgres.start()
    except postgres.Unavailable as exc:
        pytest.skip(f"no PostgreSQL with PostGIS: {exc}")
    yield url
    stop()


@pytest.fixture(params=["gpkg", "postgis"])
def catalogue(request, tmp_path):
    if request.param == "gpkg":
        return str(tmp_path / "fleet.gpkg")
    url = request.getfixturevalue("postgis_url")
    import psycopg

    with psycopg.connect(url, autocommit=True) as db:  # a fresh catalogue per test
        db.execute("DROP TABLE IF EXISTS vanpos_images, vanpos_drives, vanpos_meta")
    return url


def drive(name, north_m=0.0, n=200, dt=1.0, start=T0):
    """A straight drive north at 5 m/s from a point ``north_m`` north of the origin, an image per ``dt``."""
    t = start + np.arange(n) * dt
    lat = LAT0 + (north_m + 5.0 * np.arange(n) * dt) / 6_371_000.0
    lla = np.column_stack([lat, np.full(n, LON0), np.full(n, 70.0)])
    record = DriveRecord(name, f"{name}.toml", (t[0], t[-1]), 5.0 * dt * (n - 1), "trustworthy", 0, lla)
    images = ImageSet("front", [f"{name}_{i:04d}" for i in range(n)], t, lla, 32652, np.zeros((n, 3)),
                      np.zeros((n, 3)), np.full((n, 3), 0.01), np.full((n, 3), 0.005))
    return record, images


def test_the_query_is_exact_in_place_and_time_across_a_week_boundary(catalogue):
    record, images = drive("a")
    with open_catalogue(catalogue) as cat:
        cat.replace_drive(record, [images])
        assert cat.epsg == 32652
        # images every 5 m north: within 12 m of image 100 are 98..102; the time window keeps 99..101
        lat = math.degrees(images.lla[100, 0])
        hits = cat.images_near(lat, math.degrees(LON0), 12.0)
        assert sorted(h.name for h in hits) == [f"a_{i:04d}" for i in range(98, 103)]
        assert hits[0].name == "a_0100" and hits[0].distance_m < 0.01  # nearest first
        hits = cat.images_near(lat, math.degrees(LON0), 12.0, T0 + 99, T0 + 101)
        assert sorted(h.name for h in hits) == ["a_0099", "a_0100", "a_0101"]
        # GPS time written one way, week and seconds of week: image 100 is the first second of week 1171
        assert {(h.gps_week, round(h.gps_tow_s, 6)) for h in hits} == {(1170, 604799.0), (1171, 0.0), (1171, 1.0)}
        assert cat.images_near(lat, math.degrees(LON0), 12.0, T0 + 500, T0 + 600) == []


def test_a_rerun_replaces_the_drive_and_leaves_the_others(catalogue):
    a, images_a = drive("a")
    b, images_b = drive("b", north_m=5000.0, n=50)
    with open_catalogue(catalogue) as cat:
        cat.replace_drive(a, [images_a])
        cat.replace_drive(b, [images_b])
        short_a, short_images = drive("a", n=20)
        cat.replace_drive(short_a, [short_images])  # a rerun with fewer images
        cat.replace_drive(short_a, [short_images])  # and again: idempotent
        counts = {d["drive"]: d["images"] for d in cat.drives()}
        assert counts == {"a": 20, "b": 50}
        everything = cat.images_near(math.degrees(LAT0), math.degrees(LON0), 1e6)
        assert len(everything) == 70 and len({(h.drive, h.name) for h in everything}) == 70


def _writer(target, names, rounds):
    with open_catalogue(target) as cat:
        for _ in range(rounds):
            for k, name in enumerate(names):
                record, images = drive(name, north_m=1000.0 * k, n=30)
                cat.replace_drive(record, [images])


def test_two_writers_at_once_leave_a_consistent_catalogue(catalogue):
    ctx = multiprocessing.get_context("spawn")
    # both write drive "shared", each its own other drive, many times over
    procs = [ctx.Process(target=_writer, args=(catalogue, ["shared", own], 8)) for own in ("p1", "p2")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    with open_catalogue(catalogue) as cat:
        assert {d["drive"]: d["images"] for d in cat.drives()} == {"shared": 30, "p1": 30, "p2": 30}
        hits = cat.images_near(math.degrees(LAT0), math.degrees(LON0), 1e6)
        assert len(hits) == 90 and len({(h.drive, h.name) for h in hits}) == 90


def test_the_geopackage_is_a_standard_one_gdal_reads_with_its_spatial_index(tmp_path):
    pyogrio = pytest.importorskip("pyogrio")
    from pyogrio.raw import read

    record, images = drive("a")
    path = tmp_path / "fleet.gpkg"
    with open_catalogue(path) as cat:
        cat.replace_drive(record, [images])
    info = pyogrio.read_info(path, layer="images")
    assert info["features"] == 200 and info["crs"] == "EPSG:32652" and info["geometry_type"] == "Point Z"
    assert info["capabilities"]["fast_spatial_filter"]  # GDAL found the R-tree
    x0, y0, x1, y1 = pyogrio.read_info(path, layer="images", force_total_bounds=True)["total_bounds"]
    names = read(path, layer="images", bbox=(x0 - 1, y0 + 497, x1 + 1, y0 + 503))[3][2]
    assert sorted(names) == ["a_0100"]  # 5 m apart: one image in a 6 m band 500 m north
    assert pyogrio.read_info(path, layer="drives")["geometry_type"] == "LineString Z"


def test_a_bad_catalogue_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "not.gpkg").write_bytes(b"SQLite format 3\x00" + b"\x00" * 100)
    with pytest.raises(VanposInputError, match="expected a .gpkg file or a postgresql:// URL"):
        open_catalogue(tmp_path / "fleet.csv")
    with pytest.raises(VanposInputError, match="catalogue"):
        open_catalogue("postgresql://nobody@/nodb?host=/nonexistent&port=1")
    assert main(["query", str(tmp_path / "missing.gpkg"), "--drives"]) == 2
    assert "no such catalogue" in capsys.readouterr().err
    assert not (tmp_path / "missing.gpkg").exists()


def test_a_file_sqlite_cannot_read_or_a_full_catalogue_is_a_clear_error(tmp_path, capsys):
    """A catalogue path that holds something other than SQLite, or a GeoPackage that can take no more (a full
    disk: here SQLite's page limit), is a one-line error naming the file and SQLite's reason (they were
    tracebacks); the full one keeps what it held."""
    text = tmp_path / "notes.gpkg"
    text.write_text("not a database\n")
    with pytest.raises(VanposInputError, match=r"notes.gpkg: expected a GeoPackage \(an SQLite file\).*not a database"):
        open_catalogue(text)
    assert main(["query", str(text), "--drives"]) == 2
    err = capsys.readouterr().err
    assert "notes.gpkg: expected a GeoPackage" in err and "Traceback" not in err
    path = tmp_path / "fleet.gpkg"
    with open_catalogue(path) as cat:
        record, images = drive("a", n=50)
        cat.replace_drive(record, [images])
        before = cat.drives()
        pages = cat.db.execute("PRAGMA page_count").fetchone()[0]
        cat.db.execute(f"PRAGMA max_page_count = {pages}")
        with pytest.raises(VanposInputError, match="fleet.gpkg: cannot use the catalogue: database or disk is full"):
            record, images = drive("b", north_m=300.0, n=5000)
            cat.replace_drive(record, [images])
        assert cat.drives() == before and not cat.db.in_transaction


def test_only_errors_of_the_database_or_its_place_become_user_errors():
    """The catalogue's error naming turns SQLite's and psycopg's errors of the file, disk, server or rights into
    one-line errors, and leaves the others (a malformed statement: the code's mistake) as they are."""
    import sqlite3

    import psycopg

    from vanpos.catalogue import _postgis_named, _sqlite_named

    class Raises:
        path = "fleet.gpkg"

        def __init__(self, error):
            self.error = error

        @_sqlite_named
        def sqlite(self):
            raise self.error

        @_postgis_named
        def postgis(self):
            raise self.error

    for error in (sqlite3.OperationalError("database or disk is full"), sqlite3.DatabaseError("file is not a database")):
        with pytest.raises(VanposInputError, match="fleet.gpkg"):
            Raises(error).sqlite()
    for error in (sqlite3.ProgrammingError("bad parameter"), sqlite3.IntegrityError("UNIQUE constraint failed")):
        with pytest.raises(type(error)):
            Raises(error).sqlite()
    for error in (psycopg.OperationalError("connection lost"), psycopg.errors.ReadOnlySqlTransaction("read-only"),
                  psycopg.errors.InsufficientPrivilege("permission denied for table vanpos_drives")):
        with pytest.raises(VanposInputError, match="cannot use the catalogue"):
            Raises(error).postgis()
    with pytest.raises(psycopg.errors.SyntaxError):
        Raises(psycopg.errors.SyntaxError("syntax error at or near")).postgis()


def test_a_postgis_catalogue_that_refuses_a_write_is_a_clear_error(postgis_url):
    """A database error after the connection (here a read-only session; a full disk, a missing right or a
    lost connection alike) is a one-line error with the server's reason, not a traceback; the catalogue keeps
    what it held."""
    import psycopg

    with psycopg.connect(postgis_url, autocommit=True) as db:
        db.execute("DROP TABLE IF EXISTS vanpos_images, vanpos_drives, vanpos_meta")
    with open_catalogue(postgis_url) as cat:
        record, images = drive("a", n=20)
        cat.replace_drive(record, [images])
        before = cat.drives()
        cat.db.execute("SET default_transaction_read_only = on")
        record, images = drive("b", north_m=300.0, n=20)
        with pytest.raises(VanposInputError, match="'catalogue': cannot use the catalogue: .*read-only transaction"):
            cat.replace_drive(record, [images])
        assert cat.drives() == before


def test_vanpos_query_prints_the_images_as_csv(tmp_path):
    record, images = drive("a")
    path = tmp_path / "fleet.gpkg"
    with open_catalogue(path) as cat:
        cat.replace_drive(record, [images])
    lat = math.degrees(images.lla[10, 0])
    out = subprocess.run([sys.executable, "-m", "vanpos.cli", "query", str(path), "--near",
                          f"{lat},{math.degrees(LON0)}", "--radius", "6", "--from", "1170:604705",
                          "--to", "1170:604711"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "drive,camera,name,gps_week,gps_tow_s,distance_m"
    assert [line.split(",")[2] for line in lines[1:]] == ["a_0010", "a_0009", "a_0011"]


def test_the_demo_images_in_postgis_are_found_as_the_truth_says(postgis_url, tmp_path):
    from vanpos.georef.demo import run_georef_demo

    import psycopg

    with psycopg.connect(postgis_url, autocommit=True) as db:
        db.execute("DROP TABLE IF EXISTS vanpos_images, vanpos_drives, vanpos_meta")
    first = run_georef_demo(tmp_path, seed=2, progress=lambda m: None, catalogue=postgis_url)["catalogue"]
    assert first["as_truth"] and len(first["found"]) >= 5
    assert first["nearest_true_centre_to_the_circle_m"] > 0.05  # no image within its error of the edge
    again = run_georef_demo(tmp_path, seed=2, progress=lambda m: None, catalogue=postgis_url)["catalogue"]
    assert again["found"] == first["found"] and again["drives"] == 1  # rerun: replaced, not doubled
    with open_catalogue(postgis_url) as cat:
        assert [d["images"] for d in cat.drives()] == [first["images"]]


def test_the_demo_catalogue_is_found_as_the_truth_says(demo_run):
    import json

    out, printed, _ = demo_run
    cat = json.loads((out / "summary.json").read_text())["georef"]["catalogue"]
    assert cat["as_truth"] and cat["found"] and "by the truth (the same" in printed
    assert (out / "georef" / "catalogue.gpkg").stat().st_size > 0


def test_a_catalogue_that_is_neither_a_geopackage_nor_postgis_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "geo.toml").write_text('[georef]\ntrajectory = "t.csv"\ncatalogue = "fleet.csv"\n[[scanner]]\n'
                                       'points = "s.csv"\nlever_arm_m = [0.0, 0.0, 0.0]\n')
    assert main(["georef", str(tmp_path / "geo.toml")]) == 2
    err = capsys.readouterr().err
    assert "geo.toml:3 'georef.catalogue': expected a .gpkg file or a postgresql:// URL" in err
    assert main(["batch", str(tmp_path / "geo.toml"), "--out", str(tmp_path / "o"), "--catalogue", "x.txt"]) == 2
    assert "'--catalogue': expected a .gpkg file" in capsys.readouterr().err and not (tmp_path / "o").exists()
