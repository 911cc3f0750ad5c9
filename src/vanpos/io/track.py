"""Tracks for a map: KML (Google Earth) and GeoJSON (QGIS, web maps), WGS84 longitude / latitude.

Both hold the IMU point's track as one line, thinned to one vertex per ``every_s`` seconds, with the
ellipsoidal height as the third coordinate (KML: ``altitudeMode`` absolute is over the geoid, so the
line is clamped to the ground instead and the height kept only as a number).
"""

import html
import json

import numpy as np

from vanpos.containers import Trajectory
from vanpos.io.atomic import atomic_open


def thin_index(time, every_s):
    """Indices of the samples at ``time`` a track keeps: the first of every ``every_s`` seconds, and the last."""
    if every_s <= 0 or len(time) < 2:
        return np.arange(len(time))
    slot = np.floor((time - time[0]) / every_s)
    keep = np.flatnonzero(np.diff(slot, prepend=-1) > 0)
    if keep[-1] != len(time) - 1:
        keep = np.append(keep, len(time) - 1)
    return keep


def write_kml(path, traj: Trajectory, name="vanpos trajectory", every_s=1.0):
    """The trajectory as a KML line string, one vertex every ``every_s`` seconds."""
    idx = thin_index(traj.time, every_s)
    lat, lon = np.degrees(traj.lla[idx, 0]), np.degrees(traj.lla[idx, 1])
    coords = "\n".join(f"{x:.9f},{y:.9f},{h:.3f}" for x, y, h in zip(lon, lat, traj.lla[idx, 2]))
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2">
<Document>
<name>{html.escape(name, quote=False)}</name>
<Style id="track"><LineStyle><color>ff0000ff</color><width>3</width></LineStyle></Style>
<Placemark>
<name>{html.escape(name, quote=False)}</name>
<styleUrl>#track</styleUrl>
<LineString>
<tessellate>1</tessellate>
<altitudeMode>clampToGround</altitudeMode>
<coordinates>
{coords}
</coordinates>
</LineString>
</Placemark>
</Document>
</kml>
"""
    with atomic_open(path) as handle:
        handle.write(text)


def write_geojson(path, traj: Trajectory, name="vanpos trajectory", every_s=1.0):
    """The trajectory as a GeoJSON LineString feature, one vertex every ``every_s`` seconds, with its
    time span as every vanpos output writes GPS time: ``gps_week`` and ``start_tow_s`` / ``end_tow_s``
    (seconds of that week; past 604800 after a rollover)."""
    from vanpos.timescale import SECONDS_PER_WEEK, week_tow

    idx = thin_index(traj.time, every_s)
    lon, lat = np.degrees(traj.lla[idx, 1]).tolist(), np.degrees(traj.lla[idx, 0]).tolist()
    coords = [[round(x, 9), round(y, 9), round(h, 3)] for x, y, h in zip(lon, lat, traj.lla[idx, 2].tolist())]
    week = int(week_tow(traj.time[0])[0])
    props = {"name": name, "gps_week": week, "start_tow_s": float(traj.time[0] - week * SECONDS_PER_WEEK),
             "end_tow_s": float(traj.time[-1] - week * SECONDS_PER_WEEK)}
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props, "geometry": {"type": "LineString", "coordinates": coords}}]}
    text = json.dumps(doc)  # json's C encoder: json.dump streams through its Python one (10x slower), same text
    with atomic_open(path) as handle:
        handle.write(text)
