"""``vanpos batch``: a fleet's drives, one task each on Dask, one summary and one catalogue.

Data flow: the project files (files, folders of ``*.toml``, globs) -> one task per drive on a
``dask.distributed`` cluster (a :class:`~distributed.LocalCluster` of processes with one thread each —
the kernels are compiled and single-threaded — or the scheduler at ``--scheduler``) -> each task runs
:func:`vanpos.process.run_project` into ``OUT/<drive>/`` exactly as ``vanpos process`` does, then, when
the project has cameras or scanners, ``vanpos georef`` into ``OUT/<drive>.georef/`` on the new smoothed
trajectory, and appends the drive's track and images to the catalogue -> the batch writes
``batch.csv``, ``batch.gpkg`` (the same rows with each drive's track, WGS-84), ``batch.json`` (counts and
wall times) and ``report.html`` linking the drives' reports, each atomically.

A drive whose output folder is complete (every file its ``log.json`` lists, at its size) and whose
inputs have the checksums that log recorded (``inputs.sha256``, the same vanpos version) is skipped;
``--force`` reruns it. A failed drive is a row with its error: the others go on. The drive's id is the
project's name (``[project] name``, else the file's stem); two files naming the same drive are an error
before anything runs.
"""

import csv
import glob
import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError

SUMMARY_FIELDS = ("drive", "status", "project", "start_gps_week", "start_gps_tow_s", "end_gps_week", "end_gps_tow_s",
                  "duration_s", "distance_m", "gnss_epochs", "gnss_used", "gnss_rejected", "verdict", "doubtful",
                  "severe", "images", "wall_time_s", "output", "error")
"""Columns of ``batch.csv`` (and of the ``drives`` layer of ``batch.gpkg``)."""


@dataclass
class Drive:
    """A drive of the batch: its id, its project file and the bytes of its IMU file (its share of the work:
    the batch hands the drives out largest first, so that a long drive does not start last and keep one
    worker busy while the others wait)."""

    name: str
    project: Path
    imu_bytes: int = 0


def expand_projects(items):
    """The project files named by ``items`` (files, folders holding ``*.toml``, glob patterns), in order,
    each once; an item matching nothing is an error."""
    out = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.toml"))
        elif path.is_file():
            found = [path]
        else:
            found = [Path(p) for p in sorted(glob.glob(str(item)))]
        if not found:
            raise VanposInputError("no project file here (expected a .toml file, a folder of them or a glob)", item)
        out += [p.resolve() for p in found if p.resolve() not in out]
    return out


def drives_of(projects):
    """A :class:`Drive` per project file; two files naming the same drive are an error naming both."""
    from vanpos.io.toml_table import read_toml

    seen = {}
    for path in projects:
        root = read_toml(path, "project file")
        name = root.table("project").data.get("name", path.stem)
        if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
            raise VanposInputError(f"expected a drive name usable as a folder name, got {name!r}", path,
                                   field="project.name")
        if name in seen:
            raise VanposInputError(f"drive {name!r} is named by two project files: {seen[name].project} and {path}",
                                   path, field="project.name")
        seen[name] = Drive(name, path, _imu_bytes(root))
    return list(seen.values())


def _imu_bytes(root):
    """The size of the IMU file the project file ``root`` names, resolved as the project reader does (0 where
    it names none that exists or names it wrongly: the drive's task reports that)."""
    try:
        path = root.table("imu").file("file", required=False)
        return 0 if path is None else path.stat().st_size
    except (VanposInputError, OSError, TypeError, AttributeError):  # a malformed [imu]: the task's error to say
        return 0


def up_to_date(project_inputs, folder, manifest="log.json"):
    """True when ``folder`` holds a complete run (every file the manifest lists, at its size) made by this
    vanpos version from inputs with the checksums it recorded."""
    import vanpos
    from vanpos.io.outputset import sha256_file

    log = Path(folder) / manifest
    if not log.is_file():
        return False
    try:
        data = json.loads(log.read_text())
    except (OSError, ValueError):
        return False
    recorded = (data.get("inputs") or {}).get("sha256") or data.get("inputs_sha256")
    version = data.get("vanpos_version")
    if not recorded or version != vanpos.__version__:
        return False
    for entry in data.get("outputs", []):
        if not isinstance(entry, dict) or not (Path(folder) / entry["file"]).is_file() or \
                (Path(folder) / entry["file"]).stat().st_size != entry["bytes"]:
            return False
    current = {str(p) for p in project_inputs}
    if current != set(recorded):
        return False
    return all(sha256_file(p) == digest for p, digest in recorded.items())


def _quiet(message):
    pass


def process_drive(name, project_path, out_dir, catalogue=None, force=False, fork_writers=True):
    """The task of one drive (runs on a Dask worker): process it, georeference it when its project has
    cameras or scanners, append it to ``catalogue``; returns its summary row (a dict of
    :data:`SUMMARY_FIELDS` plus ``track`` (K, 3) lon, lat [deg], h [m]). Never raises: a failure is a row.
    ``fork_writers``: the drive's writers in forked processes beside it (:func:`vanpos.process.run_project`)."""
    started = time.perf_counter()
    row = {"drive": name, "project": str(project_path), "status": "failed", "error": ""}
    out = Path(out_dir) / name
    try:
        from vanpos.process import project_inputs, run_project
        from vanpos.project import load_project
        from vanpos.runlog import RunLog

        project = load_project(project_path)
        if not force and up_to_date(project_inputs(project), out):
            log, status = RunLog.read(out / "log.json"), "skipped"
        else:
            log, status = run_project(project, out, progress=_quiet, fork_writers=fork_writers), "done"
        row.update(_log_row(log, out))
        images = _georef(project_path, out, catalogue, force, log)
        row["images"] = images
        if catalogue is not None and images is None:
            _track_to_catalogue(catalogue, name, project_path, row)
        row["status"] = status
    except VanposInputError as exc:
        row["error"] = str(exc)
    except Exception as exc:  # noqa: BLE001 - a drive's failure is its row, the batch goes on
        row["error"] = f"{type(exc).__name__}: {exc} ({traceback.format_exc(limit=-1).strip().splitlines()[-2].strip()})"
    row["wall_time_s"] = round(time.perf_counter() - started, 3)
    return row


def _log_row(log, out):
    """The summary fields of a run from its log and its ``track.geojson``; ``span_gps_s`` and ``track_lla``
    (rad) besides, for the catalogue."""
    from vanpos.catalogue import track_distance_m
    from vanpos.timescale import gps_seconds, week_tow

    imu = log.inputs["imu"]
    start = float(gps_seconds(imu["gps_week"], imu["start_tow_s"]))
    end = start + imu["duration_s"]
    (w0, t0), (w1, t1) = week_tow(start), week_tow(end)
    gnss = log.inputs["gnss"][0]
    primary = log.measurements.get(f"{gnss['name']} position", {})  # the primary antenna's positions
    track = _read_track(out / "track.geojson")
    lla = np.column_stack([np.radians(track[:, 1]), np.radians(track[:, 0]), track[:, 2]])
    return {"start_gps_week": int(w0), "start_gps_tow_s": round(float(t0), 3),
            "end_gps_week": int(w1), "end_gps_tow_s": round(float(t1), 3),
            "duration_s": round(end - start, 3), "distance_m": round(track_distance_m(lla), 1),
            "gnss_epochs": gnss["epochs"], "gnss_used": primary.get("used"), "gnss_rejected": primary.get("rejected"),
            "verdict": {True: "trustworthy", False: "not trustworthy"}.get(log.trustworthy, ""),
            "doubtful": len(log.doubtful), "severe": sum(bool(d.severe) for d in log.doubtful),
            "output": str(out), "track": track, "span_gps_s": (start, end), "track_lla": lla}


def _read_track(path):
    """(K, 3) lon, lat [deg], h [m] of a track.geojson, or (0, 3)."""
    try:
        geometry = json.loads(Path(path).read_text())["features"][0]["geometry"]["coordinates"]
        return np.array(geometry, dtype=float).reshape(-1, 3)
    except (OSError, ValueError, KeyError, IndexError):
        return np.zeros((0, 3))


def _georef(project_path, out, catalogue, force, log):
    """Georeference the drive when its project has cameras or scanners; returns the image count, or None."""
    from vanpos.io.toml_table import read_toml

    root = read_toml(project_path, "project file")
    if not root.has("georef") or not (root.has("camera") or root.has("scanner")):
        return None
    from vanpos.georef.project import georef_inputs, load_georef
    from vanpos.georef.run import run_georef

    folder = out.parent / f"{out.name}.georef"
    geo = load_georef(project_path)
    geo.trajectory = out / "smoothed.csv"
    target = catalogue if catalogue is not None else geo.catalogue
    if not force and up_to_date(georef_inputs(geo), folder, "georef.json"):
        done = json.loads((folder / "georef.json").read_text())["summary"]
        from vanpos.catalogue import catalogue_label

        if target is None or (done.get("catalogue") or {}).get("target") == catalogue_label(target):
            return done.get("images", 0)  # its images went to this catalogue when it ran
    summary = run_georef(project_path, folder, progress=_quiet, catalogue=target, trajectory=geo.trajectory)
    return summary.get("images", 0)


def _track_to_catalogue(catalogue, name, project_path, row):
    """The drive's track (the summary ``row`` of :func:`_log_row`) into the catalogue, without images."""
    from vanpos.catalogue import DriveRecord, open_catalogue

    record = DriveRecord.from_track(name, project_path, row["span_gps_s"], row["track_lla"], row["verdict"],
                                    row["doubtful"])
    with open_catalogue(catalogue) as cat:
        cat.replace_drive(record, [])


def check_workers(workers):
    """A worker count given is at least 1 (a cluster of none would wait for ever)."""
    if workers is not None and workers < 1:
        raise VanposInputError(f"expected at least 1 worker, got {workers}", field="--workers")


def _client(scheduler, workers):
    """(client, cluster or None): the scheduler at ``scheduler``, else a LocalCluster of ``workers`` processes."""
    import logging

    check_workers(workers)

    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise VanposInputError("vanpos batch needs Dask: pip install 'vanpos[batch]'") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise VanposInputError(f"cannot reach the Dask scheduler: {exc}", field="--scheduler") from None
    import os

    # workers may fork (the drive's writers run beside it): not daemonic
    dask.config.set({"distributed.worker.daemon": False})
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_batch(projects, out, workers=None, scheduler=None, catalogue=None, force=False, progress=print):
    """Process the project files ``projects`` into ``out`` (one folder per drive) on Dask; writes
    ``batch.csv``, ``batch.gpkg`` and ``report.html`` there and returns the rows (one per drive)."""
    out = Path(out)
    check_workers(workers)
    if catalogue is not None:
        from vanpos.catalogue import check_target

        catalogue = check_target(catalogue, "--catalogue")
    drives = drives_of(expand_projects(projects))
    if out.exists() and not out.is_dir():
        raise VanposInputError("expected a folder for the batch's output, got a file", out, field="--out")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    client, cluster = _client(scheduler, workers)
    rows = []
    timing = {"cluster_start_s": time.perf_counter() - started}
    try:
        from distributed import as_completed

        timing["workers"] = len(client.scheduler_info()["workers"])
        where = scheduler or f"a local cluster of {timing['workers']} worker process(es)"
        progress(f"{len(drives)} drive(s) on {where} (ready in {timing['cluster_start_s']:.1f} s)")
        tasks_started = time.perf_counter()
        # a drive's writers fork beside it only while there are more cores than local workers to use them
        import os

        fork = scheduler is None and timing["workers"] < (os.cpu_count() or 1)
        # largest first (longest-processing-time order): the batch ends soonest when the long drives do not
        # come last; the rows keep the project files' order
        futures = {client.submit(process_drive, d.name, str(d.project), str(out), catalogue, force, fork, pure=False,
                                 key=f"vanpos-drive-{d.name}-{time.time_ns()}", priority=d.imu_bytes): d
                   for d in sorted(drives, key=lambda d: -d.imu_bytes)}
        for future in as_completed(futures):
            d = futures[future]
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 - the worker died (killed, out of memory): a failed row
                row = {"drive": d.name, "project": str(d.project), "status": "failed",
                       "error": f"{type(exc).__name__}: {exc}"}
            rows.append(row)
            counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed")}
            note = f": {row['error']}" if row["status"] == "failed" else ""
            progress(f"[{len(rows)}/{len(drives)}] {d.name} {row['status']}{note} — done {counts['done']}, skipped "
                     f"{counts['skipped']}, failed {counts['failed']}, running or queued {len(drives) - len(rows)}")
        timing["drives_s"] = time.perf_counter() - tasks_started
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    order = {d.name: i for i, d in enumerate(drives)}
    rows.sort(key=lambda r: order[r["drive"]])
    timing["wall_s"] = time.perf_counter() - started
    write_summary(out, rows, timing)
    return rows


def write_summary(out, rows, timing):
    """``batch.csv``, ``batch.gpkg`` (with pyogrio), ``batch.json`` (the counts and the wall times: the
    cluster's start, the drives, all) and ``report.html`` of the batch in ``out``."""
    from vanpos.io.atomic import atomic_open

    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed")}
    with atomic_open(out / "batch.json") as handle:
        json.dump({"drives": len(rows), **counts, **timing}, handle, indent=1)
    with atomic_open(out / "batch.csv") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(SUMMARY_FIELDS)
        for r in rows:
            writer.writerow(["" if r.get(f) is None else r.get(f) for f in SUMMARY_FIELDS])
    _write_gpkg(out / "batch.gpkg", rows)
    _write_report(out / "report.html", rows, timing["wall_s"])


def _write_gpkg(path, rows):
    import os
    import tempfile

    try:
        from pyogrio.raw import write
    except ImportError:
        return
    from vanpos.catalogue import wkb_linestring_z

    tracks = [r.get("track") if r.get("track") is not None and len(r.get("track")) >= 2 else None for r in rows]
    geoms = np.array([None if t is None else wkb_linestring_z(t) for t in tracks], dtype=object)
    numeric = {"start_gps_week", "end_gps_week", "gnss_epochs", "gnss_used", "gnss_rejected", "doubtful", "severe",
               "images"}
    data = []
    for f in SUMMARY_FIELDS:
        values = [r.get(f) for r in rows]
        if f in numeric:
            data.append(np.array([-1 if v is None else v for v in values], dtype=np.int64))
        elif f in ("start_gps_tow_s", "end_gps_tow_s", "duration_s", "distance_m", "wall_time_s"):
            data.append(np.array([np.nan if v is None else v for v in values], dtype=float))
        else:
            data.append(np.array(["" if v is None else str(v) for v in values], dtype=object))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".gpkg", dir=path.parent)
    os.close(fd)
    os.unlink(tmp)
    try:
        from pyogrio.errors import DataLayerError, DataSourceError

        try:
            write(tmp, geoms, data, list(SUMMARY_FIELDS), layer="drives", driver="GPKG",
                  geometry_type="LineString Z", crs="EPSG:4326")
        except (DataSourceError, DataLayerError) as exc:  # GDAL's (a full disk): an OSError naming the file
            raise OSError(None, f"GDAL could not write it ({str(exc).strip()})", str(path)) from None
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_report(path, rows, wall_s):
    import html
    import os

    from vanpos.report.page import Page, line

    page = Page("vanpos batch")
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed")}
    page.text(f"{len(rows)} drive(s): {counts['done']} processed, {counts['skipped']} up to date (skipped), "
              f"{counts['failed']} failed; {wall_s:.1f} s. Every figure is in batch.csv; times GPS week and seconds "
              "of week.", "bad" if counts["failed"] else None)
    cells = []
    for r in rows:
        report = Path(r.get("output") or "") / "report.html"
        link = (f"<a href='{html.escape(os.path.relpath(report, path.parent))}'>{html.escape(r['drive'])}</a>"
                if r.get("output") and report.is_file() else html.escape(r["drive"]))
        verdict = r.get("verdict") or ""
        colour = "#060" if verdict == "trustworthy" else "#a00" if verdict or r["status"] == "failed" else "#222"
        distance = "" if r.get("distance_m") is None else f"{r['distance_m']:.0f}"
        duration = "" if r.get("duration_s") is None else f"{r['duration_s']:.0f}"
        cells.append(f"<tr><td class=l>{link}</td><td class=l style='color:{colour}'>{html.escape(r['status'])}"
                     f"</td><td class=l style='color:{colour}'>{html.escape(verdict)}</td>"
                     f"<td>{r.get('doubtful', '')}</td><td>{r.get('severe', '')}</td><td>{distance}</td>"
                     f"<td>{duration}</td><td>{r.get('images') or ''}</td><td>{r.get('wall_time_s', 0):.1f}</td>"
                     f"<td class=l>{html.escape(r.get('error') or '')}</td></tr>")
    page.raw("<table><tr><th class=l>drive</th><th class=l>status</th><th class=l>verdict</th><th>doubtful</th>"
             "<th>severe</th><th>distance [m]</th><th>duration [s]</th><th>images</th><th>wall [s]</th>"
             "<th class=l>error</th></tr>" + "".join(cells) + "</table>")
    tracks = [(r["drive"], r["track"]) for r in rows if r.get("track") is not None and len(r["track"])]
    if tracks:
        traces = [line(t[:, 0], t[:, 1], name, line={"width": 2}) for name, t in tracks]
        lat0 = np.radians(np.mean(np.concatenate([t[:, 1] for _, t in tracks])))
        aspect = 1.0 / max(np.cos(lat0), 0.1)  # a degree of longitude is cos(lat) of one of latitude
        page.figure(traces, {"title": "the drives", "xaxis": {"title": "longitude [deg]"},
                             "yaxis": {"title": "latitude [deg]", "scaleanchor": "x", "scaleratio": aspect}},
                    caption="Click a drive's name in the table for its own report.", tall=True)
    page.write(path)
