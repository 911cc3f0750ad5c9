"""``report.html`` of ``vanpos georef``: the exposures, object points and laser returns on the mapping
grid, the exterior orientations' sigmas over time, and the run's figures (:mod:`vanpos.report.page`)."""

import numpy as np

from vanpos.evaluation import seconds_of_week
from vanpos.report.page import Page, line, markers

TRACK_POINTS = 4000
LASER_POINTS = 6000
"""Laser returns plotted (every k-th): the page stays a few MB for any scan."""


def write_georef_report(path, summary, traj, grid, eos, points, laser):
    """Write the page to ``path``.

    ``summary``: the run's summary (``georef.json``); ``traj``: the trajectory used; ``eos``: camera name
    -> :class:`~vanpos.georef.exterior.ExteriorOrientation`; ``points``: [(id, IntersectedPoint)];
    ``laser``: scanner name -> (N, 3) grid coordinates.
    """
    page = Page("vanpos georef")
    page.text(f"Mapping grid EPSG:{grid.epsg} ({grid.name}); heights ellipsoidal; times GPS seconds of week. "
              "Every figure is in georef.json.")
    rows = [(name, len(eo.time), f"{np.sqrt(np.mean(eo.sd_xyz[:, :2] ** 2)):.4f}",
             f"{np.sqrt(np.mean(eo.sd_xyz[:, 2] ** 2)):.4f}", f"{np.degrees(np.sqrt(np.mean(eo.sd_att ** 2))):.4f}")
            for name, eo in eos.items()]
    if rows:
        page.heading("Exposures")
        page.table(("camera", "images", "horizontal sigma RMS [m]", "vertical sigma RMS [m]",
                    "attitude sigma RMS [deg]"), rows)
    if points:
        sd = np.array([np.sqrt(np.diag(p.cov)) for _, p in points])
        page.heading("Object points")
        page.table(("points", "sigma RMS x [m]", "y [m]", "z [m]", "images per point (mean)"),
                   [(len(points), *(f"{v:.4f}" for v in np.sqrt(np.mean(sd ** 2, axis=0))),
                     f"{np.mean([len(p.images) for _, p in points]):.1f}")])
    traces = []
    step = max(1, -(-len(traj) // TRACK_POINTS))
    xy = grid.to_grid(traj.lla[::step])
    x0, y0 = float(np.floor(xy[0, 0] / 100) * 100), float(np.floor(xy[0, 1] / 100) * 100)
    traces.append(line(xy[:, 0] - x0, xy[:, 1] - y0, "trajectory", line={"color": "#888", "width": 1}))
    for name, sc in laser.items():
        s = max(1, -(-len(sc) // LASER_POINTS))
        traces.append(markers(sc[::s, 0] - x0, sc[::s, 1] - y0, f"{name} returns (every {s})",
                              marker={"size": 2, "color": sc[::s, 2].tolist(), "colorscale": "Viridis",
                                      "colorbar": {"title": {"text": "z [m]"}}}))
    for name, eo in eos.items():
        sigma = np.hypot(eo.sd_xyz[:, 0], eo.sd_xyz[:, 1])
        traces.append(markers(eo.xyz[:, 0] - x0, eo.xyz[:, 1] - y0, f"{name} exposures",
                              marker={"size": 6, "symbol": "triangle-up"},
                              text=[f"{n}<br>GPS {seconds_of_week(t):.3f}<br>σ horizontal {s:.4f} m"
                                    for n, t, s in zip(eo.names, eo.time, sigma)],
                              hovertemplate="%{text}<extra></extra>"))
    if points:
        p = np.array([pt.xyz for _, pt in points])
        traces.append(markers(p[:, 0] - x0, p[:, 1] - y0, "object points",
                              marker={"size": 7, "symbol": "diamond", "color": "#d62728"},
                              text=[f"{pid}<br>σ {np.sqrt(pt.cov[0, 0]):.4f}, {np.sqrt(pt.cov[1, 1]):.4f}, "
                                    f"{np.sqrt(pt.cov[2, 2]):.4f} m<br>{len(pt.images)} images" for pid, pt in points],
                              hovertemplate="%{text}<extra></extra>"))
    page.heading("On the grid")
    page.figure(traces, {"title": f"exposures, points and returns (grid EPSG:{grid.epsg}, offset {x0:.0f}, {y0:.0f})",
                         "xaxis": {"title": f"x - {x0:.0f} [m]"}, "yaxis": {"title": f"y - {y0:.0f} [m]",
                                                                            "scaleanchor": "x"}},
                caption="Hover an exposure or a point for its name and sigma; drag to zoom.", tall=True)
    for name, eo in eos.items():
        t = seconds_of_week(eo.time)
        traces = [line(t, eo.sd_xyz[:, i], f"position σ {c} [m]") for i, c in enumerate("xyz")]
        traces += [line(t, np.degrees(eo.sd_att[:, i]), f"attitude σ {c} [deg]", yaxis="y2")
                   for i, c in enumerate(("east", "north", "up"))]
        page.figure(traces, {"title": f"{name}: exterior orientation sigmas",
                             "xaxis": {"title": "GPS time [s of week]", "tickformat": ".0f"},
                             "yaxis": {"title": "position sigma [m]"},
                             "yaxis2": {"title": "attitude sigma [deg]", "overlaying": "y", "side": "right"},
                             "hovermode": "x unified"})
    page.heading("Outputs")
    page.table(("file",), [(f,) for f in summary.get("outputs", [])])
    page.write(path)
