"""One catalogue for the fleet: every drive's track and every image's exterior orientation, queried by
place and time (the 4S-Van's "Video GIS" database).

Two stores with one interface (:func:`open_catalogue`):

* **GeoPackage** (a ``.gpkg`` path; the default): written with the standard library's sqlite3 as an
  OGC GeoPackage 1.4 — ``drives`` (LineStringZ track) and ``images`` (PointZ) feature tables with the
  ``gpkg_rtree_index`` spatial index and its standard triggers, readable by GDAL / QGIS as it is.
* **PostGIS** (a ``postgresql://`` URL; psycopg 3): ``vanpos_drives`` and ``vanpos_images`` with
  ``geometry(…, EPSG)`` columns, GiST indexes and a time index.

The catalogue's CRS is fixed when it is created (the first drive's mapping grid, or ``epsg``); later
drives are transformed into it from WGS-84. Times are GPS week and seconds of week (``gps_week``,
``gps_tow_s``), as in every vanpos output; queries compare ``gps_week * 604800 + gps_tow_s`` (indexed).

:meth:`Catalogue.replace_drive` replaces one drive's rows in one transaction (a rerun is idempotent);
writers serialise on the store's locks (SQLite's write lock taken with ``BEGIN IMMEDIATE``, a PostgreSQL
advisory lock per drive), so two batches writing at once cannot corrupt it.
:meth:`Catalogue.images_near` answers "the images within R m of this point between these times".

The SQL a GIS user runs on PostGIS for the same question (``:lon :lat :r :t0 :t1``, GPS seconds since
1980 for the times)::

    SELECT drive, camera, name, gps_week, gps_tow_s FROM vanpos_images
    WHERE ST_DWithin(geom, ST_Transform(ST_SetSRID(ST_MakePoint(:lon, :lat), 4326), ST_SRID(geom)), :r)
      AND gps_week * 604800.0 + gps_tow_s BETWEEN :t0 AND :t1;
"""

import functools
import math
import re
import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.timescale import week_tow

IMAGE_FIELDS = ("drive", "camera", "name", "gps_week", "gps_tow_s", "lat_deg", "lon_deg", "h_m", "x_m", "y_m",
                "z_m", "source_epsg", "omega_deg", "phi_deg", "kappa_deg", "yaw_deg", "pitch_deg", "roll_deg",
                "sd_x_m", "sd_y_m", "sd_z_m", "sd_east_axis_deg", "sd_north_axis_deg", "sd_up_axis_deg")
"""Columns of the images table (besides its geometry); angles in ``source_epsg``'s grid (that of the
georeferencing run); x, y, z in the catalogue's CRS."""
DRIVE_FIELDS = ("drive", "project", "start_week", "start_tow_s", "end_week", "end_tow_s", "duration_s",
                "distance_m", "verdict", "doubtful", "images", "processed_utc")
"""Columns of the drives table (besides its track)."""
_TEXT = {"drive", "camera", "name", "project", "verdict", "processed_utc"}
_INT = {"gps_week", "source_epsg", "start_week", "end_week", "doubtful", "images"}


TRACK_INTERVAL_S = 1.0
"""Vertex spacing of a drive's track in the catalogue [s]."""


@dataclass
class DriveRecord:
    """One drive: its id, where it came from, its span, length, verdict and track (lla rad, (K, 3))."""

    drive: str
    project: str
    time: tuple
    """(start, end) GPS seconds."""
    distance_m: float
    verdict: str
    doubtful: int
    track_lla: np.ndarray

    @classmethod
    def from_track(cls, drive, project, time, track_lla, verdict="", doubtful=0):
        """The record of a drive whose track (K, 3) is given: its length measured along it."""
        return cls(drive, str(project), (float(time[0]), float(time[1])), track_distance_m(track_lla), verdict,
                   int(doubtful), np.asarray(track_lla))

    @classmethod
    def from_trajectory(cls, drive, project, traj, verdict="", doubtful=0):
        """The record of a drive from its trajectory: the track a vertex every :data:`TRACK_INTERVAL_S`."""
        from vanpos.io.track import thin_index

        track = traj.lla[thin_index(traj.time, TRACK_INTERVAL_S)]
        return cls.from_track(drive, project, (traj.time[0], traj.time[-1]), track, verdict, doubtful)


@dataclass
class ImageSet:
    """One camera's exposures of a drive (an :class:`~vanpos.georef.exterior.ExteriorOrientation` flattened)."""

    camera: str
    names: list
    time: np.ndarray
    lla: np.ndarray
    source_epsg: int
    opk_deg: np.ndarray
    ypr_deg: np.ndarray
    sd_xyz: np.ndarray
    sd_att_deg: np.ndarray

    @classmethod
    def from_exterior(cls, camera, eo):
        """The image set of ``eo`` (an ExteriorOrientation) for ``camera``."""
        return cls(camera, list(eo.names), np.asarray(eo.time), np.asarray(eo.lla), eo.grid.epsg,
                   np.degrees(eo.opk), np.degrees(eo.ypr), np.asarray(eo.sd_xyz), np.degrees(eo.sd_att))


@dataclass
class Hit:
    """An image found by :meth:`Catalogue.images_near`."""

    drive: str
    camera: str
    name: str
    gps_week: int
    gps_tow_s: float
    distance_m: float
    extra: dict = field(default_factory=dict)


# --- WKB and GeoPackage geometry blobs ---------------------------------------------------------------

def wkb_point_z(x, y, z):
    """ISO WKB of a PointZ, little-endian."""
    return struct.pack("<BI3d", 1, 1001, x, y, z)


def wkb_linestring_z(xyz):
    """ISO WKB of a LineStringZ, little-endian."""
    xyz = np.ascontiguousarray(xyz, dtype="<f8")
    return struct.pack("<BII", 1, 1002, len(xyz)) + xyz.tobytes()


def gpkg_blob(srs_id, wkb, xyz):
    """A GeoPackage geometry blob: the 'GP' header with an xyz envelope, then the WKB."""
    xyz = np.atleast_2d(xyz)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    flags = 0b0000_0101  # little-endian, envelope [minx, maxx, miny, maxy, minz, maxz]
    return struct.pack("<2sBBi6d", b"GP", 0, flags, srs_id, lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]) + wkb


def _envelope(blob):
    """(minx, maxx, miny, maxy) of a GeoPackage blob with an envelope, or None (empty / none)."""
    if blob is None or len(blob) < 8:
        return None
    flags = blob[3]
    if flags & 0b1_0000:  # empty
        return None
    kind = (flags >> 1) & 0b111
    if kind == 0:
        return None
    little = flags & 1
    return struct.unpack(("<" if little else ">") + "4d", blob[8:40])


def _st(i):
    def f(blob):
        e = _envelope(blob)
        return None if e is None else e[i]
    return f


def _st_is_empty(blob):
    return 1 if _envelope(blob) is None else 0


# --- the stores ------------------------------------------------------------------------------------

class Catalogue:
    """The interface both stores implement."""

    epsg: int | None

    def replace_drive(self, drive: DriveRecord, images=(), epsg=None):
        """Replace every row of ``drive`` (its track and ``images``, a list of :class:`ImageSet`) in one
        transaction; ``epsg`` fixes the CRS of a catalogue that has none yet (default: the track's UTM zone)."""
        raise NotImplementedError

    def images_near(self, lat_deg, lon_deg, radius_m, start=None, end=None):
        """The images within ``radius_m`` (horizontal, in the catalogue's grid) of (lat, lon) taken between
        GPS times ``start`` and ``end`` [s since 1980] (None: open), nearest first: a list of :class:`Hit`."""
        raise NotImplementedError

    def drives(self):
        """Every drive as a dict of :data:`DRIVE_FIELDS`."""
        raise NotImplementedError

    def close(self):
        """Close the connection."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _grid(self, lla, epsg):
        from vanpos.georef.crs import MappingGrid

        if self.epsg is None:
            self._set_epsg(MappingGrid.for_positions(lla, epsg).epsg)
        return MappingGrid(self.epsg)

    def _set_epsg(self, epsg):
        raise NotImplementedError


def _drive_values(d: DriveRecord, images):
    from datetime import datetime, timezone

    (w0, t0), (w1, t1) = (tuple(x.item() for x in week_tow(v)) for v in d.time)
    return {"drive": d.drive, "project": d.project, "start_week": w0, "start_tow_s": t0, "end_week": w1,
            "end_tow_s": t1, "duration_s": float(d.time[1] - d.time[0]), "distance_m": float(d.distance_m),
            "verdict": d.verdict, "doubtful": int(d.doubtful), "images": int(sum(len(s.names) for s in images)),
            "processed_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}


def _image_rows(drive, s: ImageSet, xyz):
    week, tow = week_tow(s.time)
    lat, lon = np.degrees(s.lla[:, 0]), np.degrees(s.lla[:, 1])
    for k, name in enumerate(s.names):
        yield (drive, s.camera, str(name), int(week[k]), float(tow[k]), float(lat[k]), float(lon[k]),
               float(s.lla[k, 2]), *map(float, xyz[k]), int(s.source_epsg), *map(float, s.opk_deg[k]),
               *map(float, s.ypr_deg[k]), *map(float, s.sd_xyz[k]), *map(float, s.sd_att_deg[k]))


def _script(db, text):
    """Run the SQL statements of ``text`` one by one (``executescript`` would commit the open transaction)."""
    statement = ""
    for line in text.splitlines(keepends=True):
        statement += line
        if sqlite3.complete_statement(statement):
            db.execute(statement)
            statement = ""
    if statement.strip():
        raise ValueError(f"incomplete SQL: {statement!r}")


def _sql_type(name):
    return "TEXT" if name in _TEXT else "INTEGER" if name in _INT else "DOUBLE"


def _sqlite_named(method):
    """A :class:`GeoPackageCatalogue` method whose SQLite error of the file or its place (a file that is no
    database, a full disk, a lock held beyond the timeout, a folder that cannot be written: SQLite's
    ``DatabaseError`` itself and its ``OperationalError``) is a :class:`VanposInputError` naming the catalogue and
    SQLite's reason, not a traceback. Its other errors (``ProgrammingError``, ``IntegrityError``: this code's
    mistakes) stay as they are."""
    @functools.wraps(method)
    def named(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except sqlite3.DatabaseError as exc:
            if type(exc) is not sqlite3.DatabaseError and not isinstance(exc, sqlite3.OperationalError):
                raise
            reason = str(exc)
            if "not a database" in reason:
                reason = f"expected a GeoPackage (an SQLite file) for the catalogue, got a file SQLite cannot read ({exc})"
            else:
                reason = f"cannot use the catalogue: {exc}"
            raise VanposInputError(reason, self.path) from None

    return named


def _postgis_named(method):
    """A :class:`PostgisCatalogue` method whose error of the database or the server (a read-only or full
    database, the connection lost, no right to a table: psycopg's ``OperationalError``, ``InternalError`` and
    ``InsufficientPrivilege``) is a :class:`VanposInputError` with the server's reason, not a traceback (the URL is
    not repeated: it may hold a password). Its other errors (a syntax error: this code's mistake) stay as they are."""
    @functools.wraps(method)
    def named(self, *args, **kwargs):
        import psycopg
        from psycopg.errors import InsufficientPrivilege

        try:
            return method(self, *args, **kwargs)
        except (psycopg.OperationalError, psycopg.InternalError, InsufficientPrivilege) as exc:
            raise VanposInputError(f"cannot use the catalogue: {str(exc).strip()}", field="catalogue") from None

    return named


def _rollback(db):
    """Roll the open transaction back, where SQLite has not already (it may, after a full disk or an I/O error:
    a second ROLLBACK would then raise and hide the first error)."""
    if db.in_transaction:
        db.execute("ROLLBACK")


class GeoPackageCatalogue(Catalogue):
    """The catalogue as a GeoPackage (sqlite3; no GDAL needed to write it)."""

    APPLICATION_ID = 0x47504B47  # "GPKG"
    USER_VERSION = 10400  # 1.4.0

    @_sqlite_named
    def __init__(self, path, timeout_s=300.0):
        self.path = Path(path)
        if self.path.is_dir():
            raise VanposInputError("expected a GeoPackage file for the catalogue, got a folder", self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=timeout_s, isolation_level=None)
        try:
            self._open()
        except BaseException:
            self.db.close()
            raise

    def _open(self):
        """SQLite's functions the spatial index needs, the tables where they are not yet, the catalogue's CRS."""
        for name, fn in (("ST_MinX", _st(0)), ("ST_MaxX", _st(1)), ("ST_MinY", _st(2)), ("ST_MaxY", _st(3)),
                         ("ST_IsEmpty", _st_is_empty)):
            self.db.create_function(name, 1, fn, deterministic=True)
        self.db.execute("BEGIN IMMEDIATE")
        try:
            self._create()
            self.db.execute("COMMIT")
        except BaseException:
            _rollback(self.db)
            raise
        row = self.db.execute("SELECT srs_id FROM gpkg_geometry_columns WHERE table_name = 'images'").fetchone()
        self.epsg = None if row is None or row[0] <= 0 else int(row[0])

    def _create(self):
        db = self.db
        app = db.execute("PRAGMA application_id").fetchone()[0]
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if tables and app != self.APPLICATION_ID:
            raise VanposInputError("expected a GeoPackage (or a new file) for the catalogue: this SQLite file is "
                                   "something else", self.path)
        if "gpkg_contents" in tables and "vanpos_meta" not in tables:
            raise VanposInputError("this GeoPackage is not a vanpos catalogue (no vanpos_meta table)", self.path)
        if "vanpos_meta" in tables:
            return
        db.execute(f"PRAGMA application_id = {self.APPLICATION_ID}")
        db.execute(f"PRAGMA user_version = {self.USER_VERSION}")
        _script(db, """
CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT NOT NULL, srs_id INTEGER PRIMARY KEY, organization TEXT NOT NULL,
  organization_coordsys_id INTEGER NOT NULL, definition TEXT NOT NULL, description TEXT);
CREATE TABLE gpkg_contents (table_name TEXT NOT NULL PRIMARY KEY, data_type TEXT NOT NULL, identifier TEXT UNIQUE,
  description TEXT DEFAULT '', last_change DATETIME NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now')),
  min_x DOUBLE, min_y DOUBLE, max_x DOUBLE, max_y DOUBLE, srs_id INTEGER,
  CONSTRAINT fk_gc_r_srs_id FOREIGN KEY (srs_id) REFERENCES gpkg_spatial_ref_sys(srs_id));
CREATE TABLE gpkg_geometry_columns (table_name TEXT NOT NULL, column_name TEXT NOT NULL,
  geometry_type_name TEXT NOT NULL, srs_id INTEGER NOT NULL, z TINYINT NOT NULL, m TINYINT NOT NULL,
  CONSTRAINT pk_geom_cols PRIMARY KEY (table_name, column_name),
  CONSTRAINT uk_gc_table_name UNIQUE (table_name),
  CONSTRAINT fk_gc_tn FOREIGN KEY (table_name) REFERENCES gpkg_contents(table_name),
  CONSTRAINT fk_gc_srs FOREIGN KEY (srs_id) REFERENCES gpkg_spatial_ref_sys (srs_id));
CREATE TABLE gpkg_extensions (table_name TEXT, column_name TEXT, extension_name TEXT NOT NULL,
  definition TEXT NOT NULL, scope TEXT NOT NULL, CONSTRAINT ge_tce UNIQUE (table_name, column_name, extension_name));
INSERT INTO gpkg_spatial_ref_sys VALUES ('Undefined cartesian SRS', -1, 'NONE', -1, 'undefined',
  'undefined cartesian coordinate reference system');
INSERT INTO gpkg_spatial_ref_sys VALUES ('Undefined geographic SRS', 0, 'NONE', 0, 'undefined',
  'undefined geographic coordinate reference system');
CREATE TABLE vanpos_meta (key TEXT PRIMARY KEY, value TEXT);
INSERT INTO gpkg_contents (table_name, data_type, identifier, description)
  VALUES ('vanpos_meta', 'attributes', 'vanpos_meta', 'vanpos catalogue: format version');
INSERT INTO vanpos_meta VALUES ('format', 'vanpos catalogue 1');
""")
        from pyproj import CRS

        wgs84 = CRS.from_epsg(4326).to_wkt("WKT1_GDAL")
        db.execute("INSERT INTO gpkg_spatial_ref_sys VALUES ('WGS 84 geodetic', 4326, 'EPSG', 4326, ?, "
                   "'longitude/latitude coordinates in decimal degrees on the WGS 84 spheroid')", (wgs84,))
        for table, geom, kind, fields, description in (
                ("drives", "track", "LINESTRING", DRIVE_FIELDS, "vanpos drives: the track of each"),
                ("images", "geom", "POINT", IMAGE_FIELDS, "vanpos images: every exposure's projection centre")):
            columns = ", ".join(f"{f} {_sql_type(f)}" + (" NOT NULL UNIQUE" if table == "drives" and f == "drive"
                                                         else "") for f in fields)
            db.execute(f"CREATE TABLE {table} (fid INTEGER PRIMARY KEY AUTOINCREMENT, {geom} {kind}Z, {columns})")
            db.execute("INSERT INTO gpkg_contents (table_name, data_type, identifier, description, srs_id) "
                       "VALUES (?, 'features', ?, ?, 0)", (table, table, description))
            db.execute("INSERT INTO gpkg_geometry_columns VALUES (?, ?, ?, 0, 1, 0)", (table, geom, kind))
            self._rtree(table, geom)
        db.execute("CREATE INDEX images_time ON images ((gps_week * 604800.0 + gps_tow_s))")
        db.execute("CREATE INDEX images_drive ON images (drive)")

    def _rtree(self, t, c):
        r = f"rtree_{t}_{c}"
        values = f"VALUES (NEW.fid, ST_MinX(NEW.{c}), ST_MaxX(NEW.{c}), ST_MinY(NEW.{c}), ST_MaxY(NEW.{c}))"
        _script(self.db, f"""
CREATE VIRTUAL TABLE {r} USING rtree(id, minx, maxx, miny, maxy);
CREATE TRIGGER {r}_insert AFTER INSERT ON {t} WHEN (new.{c} NOT NULL AND NOT ST_IsEmpty(NEW.{c}))
BEGIN INSERT OR REPLACE INTO {r} {values}; END;
CREATE TRIGGER {r}_update1 AFTER UPDATE OF {c} ON {t} WHEN OLD.fid = NEW.fid AND
  (NEW.{c} NOTNULL AND NOT ST_IsEmpty(NEW.{c})) BEGIN INSERT OR REPLACE INTO {r} {values}; END;
CREATE TRIGGER {r}_update2 AFTER UPDATE OF {c} ON {t} WHEN OLD.fid = NEW.fid AND
  (NEW.{c} ISNULL OR ST_IsEmpty(NEW.{c})) BEGIN DELETE FROM {r} WHERE id = OLD.fid; END;
CREATE TRIGGER {r}_update3 AFTER UPDATE ON {t} WHEN OLD.fid != NEW.fid AND
  (NEW.{c} NOTNULL AND NOT ST_IsEmpty(NEW.{c}))
BEGIN DELETE FROM {r} WHERE id = OLD.fid; INSERT OR REPLACE INTO {r} {values}; END;
CREATE TRIGGER {r}_update4 AFTER UPDATE ON {t} WHEN OLD.fid != NEW.fid AND
  (NEW.{c} ISNULL OR ST_IsEmpty(NEW.{c})) BEGIN DELETE FROM {r} WHERE id IN (OLD.fid, NEW.fid); END;
CREATE TRIGGER {r}_delete AFTER DELETE ON {t} WHEN old.{c} NOT NULL BEGIN DELETE FROM {r} WHERE id = OLD.fid; END;
""")
        self.db.execute("INSERT INTO gpkg_extensions VALUES (?, ?, 'gpkg_rtree_index', "
                        "'http://www.geopackage.org/spec120/#extension_rtree', 'write-only')", (t, c))

    def _set_epsg(self, epsg):
        from pyproj import CRS

        crs = CRS.from_epsg(epsg)
        self.db.execute("INSERT OR IGNORE INTO gpkg_spatial_ref_sys VALUES (?, ?, 'EPSG', ?, ?, '')",
                        (crs.name, epsg, epsg, crs.to_wkt("WKT1_GDAL")))
        for table in ("drives", "images"):
            self.db.execute("UPDATE gpkg_geometry_columns SET srs_id = ? WHERE table_name = ?", (epsg, table))
            self.db.execute("UPDATE gpkg_contents SET srs_id = ? WHERE table_name = ?", (epsg, table))
        self.epsg = epsg

    @_sqlite_named
    def replace_drive(self, drive: DriveRecord, images=(), epsg=None):
        """:meth:`Catalogue.replace_drive` in the GeoPackage."""
        db = self.db
        db.execute("BEGIN IMMEDIATE")  # the write lock: concurrent writers wait here
        try:
            row = db.execute("SELECT srs_id FROM gpkg_geometry_columns WHERE table_name = 'images'").fetchone()
            self.epsg = None if row[0] <= 0 else int(row[0])  # another writer may have fixed it meanwhile
            grid = self._grid(drive.track_lla, epsg)
            db.execute("DELETE FROM images WHERE drive = ?", (drive.drive,))
            db.execute("DELETE FROM drives WHERE drive = ?", (drive.drive,))
            track = grid.to_grid(drive.track_lla)
            values = _drive_values(drive, images)
            db.execute(f"INSERT INTO drives (track, {', '.join(DRIVE_FIELDS)}) VALUES (?{', ?' * len(DRIVE_FIELDS)})",
                       (gpkg_blob(self.epsg, wkb_linestring_z(track), track), *(values[f] for f in DRIVE_FIELDS)))
            for s in images:
                xyz = grid.to_grid(s.lla)
                rows = [(gpkg_blob(self.epsg, wkb_point_z(*p), p), *r)
                        for p, r in zip(xyz, _image_rows(drive.drive, s, xyz))]
                db.executemany(f"INSERT INTO images (geom, {', '.join(IMAGE_FIELDS)}) "
                               f"VALUES (?{', ?' * len(IMAGE_FIELDS)})", rows)
            self._extents()
            db.execute("COMMIT")
        except BaseException:
            _rollback(db)
            raise

    def _extents(self):
        for table, r in (("drives", "rtree_drives_track"), ("images", "rtree_images_geom")):
            e = self.db.execute(f"SELECT min(minx), min(miny), max(maxx), max(maxy) FROM {r}").fetchone()
            self.db.execute("UPDATE gpkg_contents SET min_x = ?, min_y = ?, max_x = ?, max_y = ?, last_change = "
                            "strftime('%Y-%m-%dT%H:%M:%fZ','now') WHERE table_name = ?", (*e, table))

    @_sqlite_named
    def images_near(self, lat_deg, lon_deg, radius_m, start=None, end=None):
        """:meth:`Catalogue.images_near` in the GeoPackage."""
        if self.epsg is None:
            return []
        from vanpos.georef.crs import MappingGrid

        x, y, _ = MappingGrid(self.epsg).to_grid([[math.radians(lat_deg), math.radians(lon_deg), 0.0]])[0]
        t0 = -math.inf if start is None else float(start)
        t1 = math.inf if end is None else float(end)
        rows = self.db.execute(
            "SELECT i.drive, i.camera, i.name, i.gps_week, i.gps_tow_s, i.x_m, i.y_m FROM images i "
            "JOIN rtree_images_geom r ON i.fid = r.id WHERE r.minx <= ? AND r.maxx >= ? AND r.miny <= ? AND "
            "r.maxy >= ? AND i.gps_week * 604800.0 + i.gps_tow_s BETWEEN ? AND ?",
            (x + radius_m, x - radius_m, y + radius_m, y - radius_m, t0, t1)).fetchall()
        hits = [Hit(d, c, n, w, t, math.hypot(px - x, py - y)) for d, c, n, w, t, px, py in rows]
        return sorted((h for h in hits if h.distance_m <= radius_m), key=lambda h: h.distance_m)

    @_sqlite_named
    def drives(self):
        """:meth:`Catalogue.drives` in the GeoPackage."""
        cur = self.db.execute(f"SELECT {', '.join(DRIVE_FIELDS)} FROM drives ORDER BY drive")
        return [dict(zip(DRIVE_FIELDS, r)) for r in cur.fetchall()]

    def close(self):
        """:meth:`Catalogue.close` in the GeoPackage."""
        self.db.close()


class PostgisCatalogue(Catalogue):
    """The catalogue in PostgreSQL + PostGIS (psycopg 3)."""

    SCHEMA_LOCK = 72_601_902  # advisory lock key while the tables are created

    def __init__(self, url):
        try:
            import psycopg
        except ImportError:
            raise VanposInputError("a PostGIS catalogue needs psycopg: pip install 'vanpos[batch]'") from None
        self.url = url
        try:
            self.db = psycopg.connect(url, autocommit=True)  # transactions explicit: db.transaction()
        except psycopg.OperationalError as exc:
            raise VanposInputError(f"cannot connect to the catalogue: {str(exc).strip()}",
                                   field="catalogue") from None
        try:
            self._create()
        except BaseException:
            self.db.close()
            raise

    @_postgis_named
    def _create(self):
        """The extension and the meta table, where the database has them not yet; the catalogue's CRS."""
        import psycopg

        with self.db.transaction():
            self.db.execute("SELECT pg_advisory_xact_lock(%s)", (self.SCHEMA_LOCK,))
            try:
                self.db.execute("CREATE EXTENSION IF NOT EXISTS postgis")
            except psycopg.Error as exc:
                raise VanposInputError(f"the catalogue's database has no PostGIS: {str(exc).strip()}",
                                       field="catalogue") from None
            self.db.execute("CREATE TABLE IF NOT EXISTS vanpos_meta (key text PRIMARY KEY, value text)")
            row = self.db.execute("SELECT value FROM vanpos_meta WHERE key = 'epsg'").fetchone()
        self.epsg = None if row is None else int(row[0])

    def _set_epsg(self, epsg):
        db = self.db
        db.execute("INSERT INTO vanpos_meta VALUES ('epsg', %s)", (str(epsg),))
        cols = ", ".join(f"{f} {_sql_type(f).replace('DOUBLE', 'double precision')}" for f in DRIVE_FIELDS
                         if f != "drive")
        db.execute(f"CREATE TABLE vanpos_drives (drive text PRIMARY KEY, {cols}, "
                   f"track geometry(LineStringZ, {epsg}))")
        cols = ", ".join(f"{f} {_sql_type(f).replace('DOUBLE', 'double precision')}" for f in IMAGE_FIELDS
                         if f != "drive")
        db.execute(f"CREATE TABLE vanpos_images (id bigserial PRIMARY KEY, drive text NOT NULL REFERENCES "
                   f"vanpos_drives ON DELETE CASCADE, {cols}, geom geometry(PointZ, {epsg}))")
        db.execute("CREATE INDEX vanpos_images_geom ON vanpos_images USING GIST (geom)")
        db.execute("CREATE INDEX vanpos_images_time ON vanpos_images ((gps_week * 604800.0 + gps_tow_s))")
        db.execute("CREATE INDEX vanpos_images_drive ON vanpos_images (drive)")
        db.execute("CREATE INDEX vanpos_drives_track ON vanpos_drives USING GIST (track)")
        self.epsg = epsg

    @_postgis_named
    def replace_drive(self, drive: DriveRecord, images=(), epsg=None):
        """:meth:`Catalogue.replace_drive` in PostGIS."""
        db = self.db
        with db.transaction():
            # one writer at a time (the tables may be created by this one): concurrent batches queue here
            db.execute("SELECT pg_advisory_xact_lock(%s)", (self.SCHEMA_LOCK,))
            row = db.execute("SELECT value FROM vanpos_meta WHERE key = 'epsg'").fetchone()
            self.epsg = None if row is None else int(row[0])
            grid = self._grid(drive.track_lla, epsg)
            db.execute("DELETE FROM vanpos_drives WHERE drive = %s", (drive.drive,))  # cascades to its images
            track = grid.to_grid(drive.track_lla)
            values = _drive_values(drive, images)
            db.execute(f"INSERT INTO vanpos_drives ({', '.join(DRIVE_FIELDS)}, track) VALUES "
                       f"({', '.join(['%s'] * len(DRIVE_FIELDS))}, ST_GeomFromWKB(%s, %s))",
                       (*(values[f] for f in DRIVE_FIELDS), wkb_linestring_z(track), self.epsg))
            for s in images:
                xyz = grid.to_grid(s.lla)
                with db.cursor().copy(f"COPY vanpos_images ({', '.join(IMAGE_FIELDS)}) FROM STDIN") as copy:
                    for r in _image_rows(drive.drive, s, xyz):
                        copy.write_row(r)
            db.execute("UPDATE vanpos_images SET geom = ST_SetSRID(ST_MakePoint(x_m, y_m, z_m), %s) "
                       "WHERE drive = %s AND geom IS NULL", (self.epsg, drive.drive))

    @_postgis_named
    def images_near(self, lat_deg, lon_deg, radius_m, start=None, end=None):
        """:meth:`Catalogue.images_near` in PostGIS."""
        if self.epsg is None:
            return []
        t0 = -1e300 if start is None else float(start)
        t1 = 1e300 if end is None else float(end)
        with self.db.transaction():
            rows = self.db.execute(
                "WITH p AS (SELECT ST_Transform(ST_SetSRID(ST_MakePoint(%s, %s), 4326), %s) AS g) "
                "SELECT drive, camera, name, gps_week, gps_tow_s, ST_Distance(geom, p.g) FROM vanpos_images, p "
                "WHERE ST_DWithin(geom, p.g, %s) AND gps_week * 604800.0 + gps_tow_s BETWEEN %s AND %s "
                "ORDER BY 6", (lon_deg, lat_deg, self.epsg, radius_m, t0, t1)).fetchall()
        return [Hit(*r) for r in rows]

    @_postgis_named
    def drives(self):
        """:meth:`Catalogue.drives` in PostGIS."""
        if self.epsg is None:
            return []
        with self.db.transaction():
            cur = self.db.execute(f"SELECT {', '.join(DRIVE_FIELDS)} FROM vanpos_drives ORDER BY drive")
            return [dict(zip(DRIVE_FIELDS, r)) for r in cur.fetchall()]

    def close(self):
        """:meth:`Catalogue.close` in PostGIS."""
        self.db.close()


def check_target(target, field="catalogue"):
    """``target`` (a .gpkg path or a postgresql:// URL) as text; anything else is an error naming ``field``."""
    text = str(target)
    if not (re.match(r"^postgres(ql)?://", text) or text.lower().endswith(".gpkg")):
        raise VanposInputError(f"expected a .gpkg file or a postgresql:// URL for the catalogue, got {text!r}",
                               field=field)
    return text


def open_catalogue(target, create=True):
    """The catalogue at ``target``: a ``postgresql://`` (or ``postgres://``) URL, or a GeoPackage path
    (made when absent, unless not ``create``)."""
    text = check_target(target)
    if re.match(r"^postgres(ql)?://", text):
        return PostgisCatalogue(text)
    if not create and not Path(text).is_file():
        raise VanposInputError("no such catalogue", text)
    return GeoPackageCatalogue(text)


def catalogue_label(target):
    """``target`` as it may be written down: a URL's password removed."""
    return re.sub(r"^(postgres(?:ql)?://[^:/@]+):[^@]*@", r"\1@", str(target))


def track_distance_m(lla):
    """Length of a track (K, 3) [rad, rad, m] along the ground [m] (local flat steps)."""
    from vanpos.geodesy import lla_difference_ned

    if len(lla) < 2:
        return 0.0
    d = lla_difference_ned(lla[1:], lla[:-1])
    return float(np.sum(np.hypot(d[:, 0], d[:, 1])))
