"""The demo's plots (the paper's figures 4-9 and more) and its HTML report.

matplotlib is imported where it is used (:func:`vanpos.report.plots._pyplot`); the HTML report is
written without it and shows whichever plots exist.
"""

import html

import numpy as np

from vanpos import geodesy, units
from vanpos.io.atomic import atomic_open
from vanpos.evaluation import errors_against_truth
from vanpos.filter.layout import estimate_slice
from vanpos.report.plots import _pyplot


def _save(fig, path, plt, bottom=0.07):
    # fixed margins: tight_layout measures every tick label and costs seconds on these grids
    fig.subplots_adjust(left=0.07, right=0.98, bottom=bottom, top=0.92, wspace=0.25, hspace=0.35)
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=80)
    plt.close(fig)


MAX_POINTS = 8000
"""Plotted curves are thinned to about this many points (the figures are 1000 px wide)."""


def _thin(traj, points=MAX_POINTS):
    from vanpos.containers import Trajectory

    step = max(1, len(traj) // points)
    if step == 1:
        return traj
    sel = slice(None, None, step)
    out = Trajectory(traj.time[sel], traj.lla[sel], traj.v_n[sel], traj.rph[sel],
                     None if traj.sd_ned is None else traj.sd_ned[sel],
                     None if traj.sd_v_n is None else traj.sd_v_n[sel],
                     None if traj.sd_rph is None else traj.sd_rph[sel])
    out.extra = {k: (v[sel] if len(v) == len(traj) else v) for k, v in traj.extra.items()
                 if isinstance(v, np.ndarray)}
    out.estimates = traj.estimates
    return out


def plots(out, truth, runs, imu_errors, windows):
    """Write the PNG plots into ``out``; returns their file names."""
    plt = _pyplot()
    plt.rcParams["legend.loc"] = "upper right"  # "best" costs seconds per figure
    step = max(1, len(truth) // MAX_POINTS)
    bias_g = imu_errors.gyro.bias_history[::step]
    bias_a = imu_errors.accel.bias_history[::step]
    truth = _thin(truth)
    runs = {label: _thin(traj) for label, traj in runs.items()}
    names = []
    t0 = truth.time[0]
    origin = truth.lla[0]
    # Figures 4-5 (track, truth and runs) and 6-9 (attitude: truth, pure INS, integrated).
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2))
    ned = geodesy.lla2ned(truth.lla, origin)
    colours = {label: f"C{i}" for i, label in enumerate(runs)}  # one colour per run in every panel
    span = np.ptp(ned[:, :2], axis=0).max()
    for ax, zoom in zip(axes, (False, True)):
        ax.plot(ned[:, 1], ned[:, 0], "k-", lw=2.5, label="truth")
        for label, traj in runs.items():
            if zoom and label == "pure INS":
                continue
            xy = geodesy.lla2ned(traj.lla, origin)
            ax.plot(xy[:, 1], xy[:, 0], "-", lw=0.8, color=colours[label], label=label)
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_aspect("equal", adjustable="datalim")
    # the left panel keeps the drive in view: pure INS leaves it (its drift is in the table and sigma plots)
    margin = 0.6 * span
    axes[0].set_xlim(ned[:, 1].min() - margin, ned[:, 1].max() + margin)
    axes[0].set_ylim(ned[:, 0].min() - margin, ned[:, 0].max() + margin)
    axes[0].set_aspect("equal", adjustable="box")  # its limits fixed: the box takes the aspect
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=len(labels), fontsize=8, frameon=False)
    axes[0].set_title("track (paper figs. 4-5): truth, pure INS (leaves the frame), integrated")
    axes[1].set_title("integrated only")
    _save(fig, out / "track.png", plt, bottom=0.16)  # the axis labels above the legend
    names.append("track.png")

    fig, axes = plt.subplots(3, 1, figsize=(12, 9), sharex=True)

    def angle(rph, i):  # heading in [0, 360), broken where it wraps so that 359.9 -> 0.1 draws no line
        if i < 2:
            return np.degrees(rph[:, i])
        h = np.degrees(np.mod(rph[:, i], 2.0 * np.pi))
        h[1:][np.abs(np.diff(h)) > 180.0] = np.nan
        return h

    for i, name in enumerate(("roll", "pitch", "heading")):
        ax = axes[i]
        ax.plot(truth.time - t0, angle(truth.rph, i), "k-", lw=2, label="truth")
        for label, traj in runs.items():
            if label in ("pure INS", "forward 36 states", "smoothed 36 states"):
                ax.plot(traj.time - t0, angle(traj.rph, i), lw=0.8, color=colours[label], label=label)
        ax.set_ylabel(f"{name} [deg]")
        ax.legend(fontsize=8, loc="upper right")
    axes[2].set_ylim(0.0, 360.0)
    axes[0].set_title("attitude (paper figs. 6-9): truth, pure INS, integrated")
    axes[-1].set_xlabel("time from start [s]")
    _save(fig, out / "attitude.png", plt)
    names.append("attitude.png")

    for label in ("forward paper19", "forward 36 states", "smoothed 36 states"):
        traj = runs[label]
        errors = errors_against_truth(traj, truth)
        err = [errors["position"], errors["velocity"], np.degrees(errors["attitude"])]
        sds = [traj.sd_ned, traj.sd_v_n, np.degrees(traj.sd_rph)]
        rows = [("north [m]", "east [m]", "down [m]"), ("v north [m/s]", "v east [m/s]", "v down [m/s]"),
                ("roll [deg]", "pitch [deg]", "heading [deg]")]
        fig, axes = plt.subplots(3, 3, figsize=(15, 9), sharex=True)
        t = traj.time - t0
        for r in range(3):
            for c in range(3):
                ax = axes[r, c]
                ax.fill_between(t, -3 * sds[r][:, c], 3 * sds[r][:, c], color="0.85", label="±3σ")
                ax.plot(t, err[r][:, c], lw=0.6, label="error")
                ax.set_title(rows[r][c], fontsize=9)
                lim = 4 * np.nanpercentile(np.abs(sds[r][t > windows[0][1] - t0 + 60, c]), 95)
                if np.isfinite(lim) and lim > 0:
                    ax.set_ylim(-lim, lim)
        axes[0, 0].legend(fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time from start [s]")
        fig.suptitle(f"{label}: error against truth with ±3σ")
        name = f"errors_{label.replace(' ', '_')}.png"
        _save(fig, out / name, plt)
        names.append(name)

    smoothed, forward = runs["smoothed 36 states"], runs["forward 36 states"]
    n = len(smoothed)
    true = {"gyro bias [deg/h]": (bias_g[:n], 1 / units.DEG_PER_H, "bg"),
            "accel bias [mg]": (bias_a[:n], 1 / units.MG, "ba"),
            "gyro scale factor [ppm]": (np.broadcast_to(imu_errors.gyro.scale_factor, (n, 3)), 1e6, "sg"),
            "accel scale factor [ppm]": (np.broadcast_to(imu_errors.accel.scale_factor, (n, 3)), 1e6, "sa")}
    fig, axes = plt.subplots(4, 3, figsize=(15, 11), sharex=True)
    t = smoothed.time - t0
    for r, (title, (values, scale, block)) in enumerate(true.items()):
        for c, axis in enumerate("xyz"):
            ax = axes[r, c]
            est = smoothed.extra["sensor"][:, estimate_slice(block)][:, c] * scale
            sm, fw = smoothed.estimates[block], forward.estimates[block]
            sd = np.interp(smoothed.time, sm.time, sm.sd[:, c]) * scale
            ax.fill_between(t, est - 3 * sd, est + 3 * sd, color="0.85", label="smoothed ±3σ")
            ax.plot(t, values[:, c] * scale, "k-", lw=1.5, label="true")
            ax.step(fw.time - t0, fw.value[:, c] * scale, where="post", lw=0.7, label="forward")
            ax.plot(t, est, lw=0.9, label="smoothed")
            ax.set_title(f"{title} {axis}", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time from start [s]")
    fig.suptitle("estimated against true sensor errors (36 states)")
    _save(fig, out / "sensor_errors.png", plt)
    names.append("sensor_errors.png")
    return names


def measurement_table(measurements):
    """HTML table of ``ForwardResult.measurement_summary()``: counts and mean NIS per source."""
    rows = ["<table><tr><th>source</th><th>used</th><th>rejected</th><th>forced</th><th>reset</th><th>re-aligned</th>"
            "<th>outside data</th><th>mean NIS / dof</th></tr>"]
    for src, m in measurements.items():
        nis = "" if m["mean_nis_per_dof"] is None else f"{m['mean_nis_per_dof']:.3f}"
        rows.append(f"<tr><td>{html.escape(src)}</td><td>{m['used']}</td><td>{m['rejected']}</td>"
                    f"<td>{m['forced']}</td><td>{m.get('reset', 0)}</td><td>{m.get('realign', 0)}</td>"
                    f"<td>{m['outside_data']}</td><td>{nis}</td></tr>")
    return "".join(rows) + "</table>"


def write_html(path, summary, table):
    """``report.html``: the printed tables, measurement counts, rejected epochs and the plots."""
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>vanpos demo</title>",
             "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}pre{background:#f4f4f4;"
             "padding:8px}img{max-width:100%}td,th{padding:2px 8px;text-align:right}</style></head><body>",
             f"<h1>vanpos demo: {html.escape(summary['scenario'])}, seed {summary['seed']}</h1>",
             f"<p>IMU grade {html.escape(summary['imu_grade'])}; wall time {summary.get('wall_time_s', 0):.1f} s. "
             "Every figure is in <code>summary.json</code>.</p>",
             "<h2>Alignment and attitude errors (the paper's tables 3 and 2)</h2>",
             f"<pre>{html.escape(table)}</pre>", "<h2>Measurements</h2>"]
    for label, entry in summary["runs"].items():
        if "measurements" not in entry:
            continue
        parts.append(f"<h3>{html.escape(label)}</h3>" + measurement_table(entry["measurements"]))
        rejected = entry.get("rejected", [])
        if rejected:
            parts.append("<p>rejected: " + ", ".join(
                f"{html.escape(r['source'])} at {r['time']:.2f} (NIS {r['nis']:.1f})" for r in rejected) + "</p>")
    parts.append("<h2>Consistency after the first turn (fraction inside ±3σ)</h2><table>")
    for label, entry in summary["runs"].items():
        cons = entry.get("consistency_from_first_turn")
        if cons:
            cells = "".join(f"<td>{k[:3]} {c}: {v['inside_3sd']:.3f}</td>" for k, comp in cons.items()
                            for c, v in comp.items())
            parts.append(f"<tr><th>{html.escape(label)}</th>{cells}</tr>")
    parts.append("</table>")
    if summary.get("plot_error"):
        parts.append(f"<p>No plots: {html.escape(summary['plot_error'])}</p>")
    for name in summary.get("plots", []):
        parts.append(f"<h2>{html.escape(name[:-4].replace('_', ' '))}</h2><img src='{html.escape(name)}'>")
    parts.append("</body></html>")
    with atomic_open(path) as handle:
        handle.write("\n".join(parts))
