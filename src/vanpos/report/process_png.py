"""PNG copies of ``vanpos process``'s report plots (matplotlib), written when ``[output] png`` asks.

The track on a local east / north grid, sigmas over time, the estimated sensor errors, normalised
innovations and the forward-minus-smoothed separation (time from the first sample).
"""

import numpy as np

from vanpos import geodesy, units
from vanpos.evaluation import in_windows, seconds_of_week
from vanpos.filter.measurements import REJECTED
from vanpos.report.demo_report import _save, _thin
from vanpos.rotation import wrap_pi

POINTS = 2000
"""Points per plotted curve: the figures are ~1000 px wide; more only costs rendering time."""


def _every(n):
    return slice(None, None, max(1, n // POINTS))


def _finish(fig, axes, ylabels, path, plt):
    """Label the stacked time axes, add their legends, save; returns the file name."""
    for a, label in zip(axes, ylabels):
        a.set_ylabel(label)
        a.legend(ncol=3, fontsize=7)
    axes[-1].set_xlabel("time from start [s]")
    _save(fig, path, plt)
    return path.name


def write_png_plots(out, ref, used, fwd, smo, forward, windows):
    """The PNG copies of the report's plots (matplotlib) in ``out``; returns their file names."""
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
