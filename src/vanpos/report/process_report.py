"""``report.html`` of ``vanpos process``: the run log as tables, and the plots a mapping engineer checks.

Plots: the track on a local east / north grid (fixes used, withheld, outages), sigmas over time,
the estimated sensor errors, normalised innovations against the gate, and the forward-minus-
smoothed separation. matplotlib is optional: without it the report holds the tables only.
"""

import html
import json

import numpy as np

from vanpos import geodesy, units
from vanpos.errors import VanposInputError
from vanpos.evaluation import in_windows, seconds_of_week
from vanpos.filter.measurements import REJECTED
from vanpos.io.atomic import atomic_open
from vanpos.report.demo_report import _save, _thin, measurement_table

POINTS = 2000
"""Points per plotted curve: the figures are ~1000 px wide; more only costs rendering time."""


def _every(n):
    return slice(None, None, max(1, n // POINTS))
from vanpos.rotation import wrap_pi


def _finish(fig, axes, ylabels, path, plt):
    """Label the stacked time axes, add their legends, save; returns the file name."""
    for a, label in zip(axes, ylabels):
        a.set_ylabel(label)
        a.legend(ncol=3, fontsize=7)
    axes[-1].set_xlabel("time from start [s]")
    _save(fig, path, plt)
    return path.name


def _plots(out, ref, used, fwd, smo, forward, windows):
    from vanpos.report.plots import _pyplot

    plt = _pyplot()
    names = []
    final = smo if smo is not None else fwd
    origin = final.lla[0]
    t0 = final.time[0]
    f_thin, s_thin = _thin(fwd, POINTS), (None if smo is None else _thin(smo, POINTS))

    fig, ax = plt.subplots(figsize=(10, 8))
    e = geodesy.lla2enu(final.lla[:: max(1, len(final) // 5000)], origin)
    ax.plot(e[:, 0], e[:, 1], "-", lw=0.8, label="smoothed" if smo is not None else "forward")
    u = geodesy.lla2enu(used.lla, origin)
    ax.plot(u[:, 0], u[:, 1], ".", ms=2, color="grey", label="GNSS used")
    if windows:
        withheld = in_windows(seconds_of_week(ref.time), windows)
        w = geodesy.lla2enu(ref.lla[withheld], origin)
        ax.plot(w[:, 0], w[:, 1], "x", ms=3, color="red", label="GNSS withheld (outages)")
        inside = in_windows(seconds_of_week(fwd.time), windows)
        fe = geodesy.lla2enu(fwd.lla[inside], origin)
        ax.plot(fe[:, 0], fe[:, 1], ".", ms=1, color="orange", label="forward, coasting")
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.legend()
    ax.set_title("track on a local grid (origin at the start)")
    _save(fig, out / "track.png", plt, bottom=0.08)
    names.append("track.png")

    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for traj, label, style in ((f_thin, "forward", "-"), (s_thin, "smoothed", "--")):
        if traj is None:
            continue
        for i, c in enumerate("NED"):
            axes[0].semilogy(traj.time - t0, traj.sd_ned[:, i], style, lw=0.8, label=f"{label} {c}")
        for i, c in enumerate(("roll", "pitch", "heading")):
            axes[1].semilogy(traj.time - t0, np.degrees(traj.sd_rph[:, i]), style, lw=0.8, label=f"{label} {c}")
    names.append(_finish(fig, axes, ("position sigma [m]", "attitude sigma [deg]"), out / "sigma.png", plt))

    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for traj, label, style in ((fwd, "forward", "-"), (smo, "smoothed", "--")):
        if traj is None:
            continue
        gyro, accel = traj.estimates["bg"], traj.estimates["ba"]
        ev = _every(len(gyro))
        te = gyro.time[ev] - t0
        for i, c in enumerate("xyz"):
            for ax, series, scale in ((axes[0], gyro, 1 / units.DEG_PER_S), (axes[1], accel, 1 / units.MG)):
                value, sd = series.value[ev, i] * scale, series.sd[ev, i] * scale
                ax.plot(te, value, style, lw=0.8, label=f"{label} {c}")
                if label == "smoothed":
                    ax.fill_between(te, value - sd, value + sd, alpha=0.15)
    names.append(_finish(fig, axes, ("gyro bias [deg/s]", "accelerometer bias [mg]"), out / "sensor_errors.png",
                         plt))

    m = forward.measurements
    fig, ax = plt.subplots(figsize=(12, 5))
    for s, name in enumerate(m.sources):
        sel = np.flatnonzero((m.source == s) & np.isfinite(forward.nis))
        if not sel.size:
            continue
        sel = sel[_every(sel.size)]
        dof = np.maximum(m.used_rows[sel], 1)
        ax.semilogy(m.time[sel] - t0, forward.nis[sel] / dof, ".", ms=2, label=name)
    rejected = forward.status == REJECTED
    if np.any(rejected):
        dof = np.maximum(m.used_rows[rejected], 1)
        ax.semilogy(m.time[rejected] - t0, forward.nis[rejected] / dof, "o", mfc="none", color="red", ms=4,
                    label="rejected")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_ylabel("NIS / dof")
    ax.set_xlabel("time from start [s]")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("normalised innovations (1 = as the covariance predicts)")
    _save(fig, out / "innovations.png", plt, bottom=0.11)
    names.append("innovations.png")

    if smo is not None:
        fig, axes = plt.subplots(2, 1, figsize=(12, 6), sharex=True)
        k = np.arange(0, len(smo), max(1, len(smo) // POINTS))
        lla_f = np.column_stack([np.interp(smo.time[k], fwd.time, fwd.lla[:, i]) for i in range(3)])
        d = geodesy.lla_difference_ned(lla_f, smo.lla[k])
        axes[0].plot(smo.time[k] - t0, np.hypot(d[:, 0], d[:, 1]), lw=0.8, label="horizontal")
        axes[0].plot(smo.time[k] - t0, np.abs(d[:, 2]), lw=0.8, label="vertical")
        axes[0].set_ylabel("forward - smoothed [m]")
        axes[0].legend()
        h_f = np.interp(smo.time[k], fwd.time, np.unwrap(fwd.rph[:, 2]))
        axes[1].plot(smo.time[k] - t0, np.degrees(wrap_pi(h_f - smo.rph[k, 2])), lw=0.8)
        axes[1].set_ylabel("heading, forward - smoothed [deg]")
        axes[1].set_xlabel("time from start [s]")
        _save(fig, out / "separation.png", plt)
        names.append("separation.png")
    return names


def _verdict_line(log):
    if log.trustworthy is None:
        return ""
    if log.trustworthy:
        return ("<p style='font-size:120%;color:#060'><b>Trustworthy</b>: no severe doubt, every source's "
                "innovations consistent with its sigmas.</p>")
    reasons = "".join(f"<li>{html.escape(r)}</li>" for r in log.reasons)
    return f"<div style='font-size:120%;color:#a00'><b>Not trustworthy</b> until checked:<ul>{reasons}</ul></div>"


def write_report(out, log, ref, used, fwd, smo, forward, windows):
    """Write the plots and ``report.html`` into ``out``; returns the file names written."""
    try:
        names = _plots(out, ref, used, fwd, smo, forward, windows)
        plot_error = None
    except (ImportError, VanposInputError) as exc:  # no matplotlib: the tables alone
        names, plot_error = [], str(exc)
    parts = ["<!doctype html><html><head><meta charset='utf-8'>",
             f"<title>vanpos: {html.escape(log.project)}</title>",
             "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}pre{background:#f4f4f4;"
             "padding:8px}img{max-width:100%}td,th{padding:2px 8px;text-align:right}</style></head><body>",
             f"<h1>vanpos process: {html.escape(log.project)}</h1>",
             _verdict_line(log),
             f"<p>{html.escape(log.state)}. Every figure is in <code>log.json</code>.</p>"]
    if log.doubtful:
        parts.append("<h2>Doubtful periods</h2><table><tr><th>kind</th><th>from [s of week]</th><th>to</th>"
                     "<th></th></tr>")
        for d in log.doubtful:
            parts.append(f"<tr><td>{html.escape(d.kind)}</td><td>{d.start_tow_s:.1f}</td><td>{d.end_tow_s:.1f}</td>"
                         f"<td style='text-align:left'>{html.escape(d.message)}</td></tr>")
        parts.append("</table>")
    if log.evaluation.scores():
        parts.append("<h2>Against the GNSS fixes</h2><table><tr><th></th><th>RMS at the fixes not withheld [m]</th>"
                     "<th>outages: mean of max [m]</th><th>worst window [m]</th></tr>")
        for label, e in log.evaluation.scores():
            mom, worst = e.mean_of_max_m, (e.worst or {}).get("max_m")
            rms = float("nan") if e.rms_not_withheld_m is None else e.rms_not_withheld_m
            parts.append(f"<tr><td>{label}</td><td>{rms:.4f}</td>"
                         f"<td>{'' if mom is None else f'{mom:.3f}'}</td><td>{'' if worst is None else f'{worst:.3f}'}"
                         "</td></tr>")
        parts.append("</table>")
    data = log.as_dict()
    if log.time_offset is not None:
        parts.append(f"<h2>IMU time offset</h2><pre>{html.escape(json.dumps(data['time_offset'], indent=1))}</pre>")
    parts.append("<h2>Measurements</h2>" + measurement_table(log.measurements))
    for key, title in (("alignment", "Alignment"), ("sensor_errors_smoothed_end", "Sensor errors (smoothed)"),
                       ("inputs", "Inputs and repairs"), ("stops", "Stops (zero-velocity windows)")):
        if data.get(key) is not None:
            parts.append(f"<h2>{title}</h2><pre>{html.escape(json.dumps(data[key], indent=1, default=str))}</pre>")
    if plot_error:
        parts.append(f"<p>No plots: {html.escape(plot_error)}</p>")
    for name in names:
        parts.append(f"<h2>{html.escape(name[:-4].replace('_', ' '))}</h2><img src='{html.escape(name)}'>")
    parts.append("</body></html>")
    with atomic_open(out / "report.html") as handle:
        handle.write("\n".join(parts))
    return names + ["report.html"]
