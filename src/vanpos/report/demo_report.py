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
    step = max(1, len(traj) // points)
    return traj if step == 1 else traj.take(slice(None, None, step))


def plots(out, truth, runs, imu_errors, windows, labels):
    """Write the PNG plots into ``out``; returns their file names. ``labels``: the runs' labels by role
    (``paper``, ``forward``, ``smoothed``; :func:`vanpos.demo.run_demo`)."""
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
    handles, names_ = axes[0].get_legend_handles_labels()
    fig.legend(handles, names_, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=len(names_), fontsize=8, frameon=False)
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
            if label in ("pure INS", labels["forward"], labels["smoothed"]):
                ax.plot(traj.time - t0, angle(traj.rph, i), lw=0.8, color=colours[label], label=label)
        ax.set_ylabel(f"{name} [deg]")
        ax.legend(fontsize=8, loc="upper right")
    axes[2].set_ylim(0.0, 360.0)
    axes[0].set_title("attitude (paper figs. 6-9): truth, pure INS, integrated")
    axes[-1].set_xlabel("time from start [s]")
    _save(fig, out / "attitude.png", plt)
    names.append("attitude.png")

    for label in (labels["paper"], labels["forward"], labels["smoothed"]):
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
                    off = np.abs(err[r][:, c]) > lim
                    if np.any(off):  # marked at the edge and said, not silently cut
                        ax.plot(t[off], np.clip(err[r][off, c], -lim, lim), "|", color="red", ms=6,
                                label="off scale")
                        k = int(np.nanargmax(np.abs(err[r][:, c])))
                        ax.text(0.01, 0.03, f"off scale: {100 * off.mean():.1f} % of samples, max "
                                f"{err[r][k, c]:.3g} at t={t[k]:.0f} s", transform=ax.transAxes, ha="left",
                                va="bottom", fontsize=7, color="red",
                                bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1})
        axes[0, 0].legend(fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time from start [s]")
        fig.suptitle(f"{label}: error against truth with ±3σ")
        name = f"errors_{label.split(' (')[0].replace(' ', '_')}.png"
        _save(fig, out / name, plt)
        names.append(name)

    smoothed, forward = runs[labels["smoothed"]], runs[labels["forward"]]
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
    fig.suptitle(f"estimated against true sensor errors ({labels['smoothed']})")
    _save(fig, out / "sensor_errors.png", plt)
    names.append("sensor_errors.png")
    return names


def _stacked(titles, xtitle, title):
    """A plotly layout of ``len(titles)`` plots stacked over one shared x axis (y, y2, y3 ...)."""
    n = len(titles)
    gap = 0.06
    height = (1.0 - gap * (n - 1)) / n
    layout = {"title": title, "xaxis": {"title": xtitle, "anchor": f"y{n if n > 1 else ''}"},
              "hovermode": "x unified", "height": 260 * n}
    for i, t in enumerate(titles):
        top = 1.0 - i * (height + gap)
        layout[f"yaxis{i + 1 if i else ''}"] = {"title": t, "domain": [top - height, top], "anchor": "x"}
    return layout


def _error_figure(page, label, traj, truth, t0):
    from vanpos.report.page import band, line

    errors = errors_against_truth(traj, truth)
    sel = slice(None, None, max(1, len(traj) // 2000))
    t = traj.time[sel] - t0
    traces = []
    for i, name in enumerate(("roll", "pitch", "heading")):
        axis = f"y{i + 1 if i else ''}"
        sd = 3 * np.degrees(traj.sd_rph[sel, i])
        for b in band(t, -sd, sd, "±3σ" if i == 0 else f"±3σ {name}"):
            traces.append({**b, "yaxis": axis, "showlegend": i == 0 and b.get("fill") is not None,
                           "legendgroup": "sigma"})
        traces.append(line(t, np.degrees(errors["attitude"][sel, i]), f"{name} error", yaxis=axis,
                           line={"width": 1, "color": "#1f77b4"}, showlegend=i == 0, legendgroup="error"))
    page.figure(traces, _stacked(("roll [deg]", "pitch [deg]", "heading [deg]"), "time from start [s]",
                                 f"{label}: attitude error against truth with ±3σ"), tall=True)


def write_html(path, summary, table, truth=None, runs=None, imu_errors=None):
    """``report.html``: the printed tables, the runs explained, interactive plots against the truth,
    consistency, measurement counts, rejected epochs; links to the georeferencing page and the PNGs."""
    from vanpos.report.page import Page, band, line
    from vanpos.report.process_report import measurement_rows

    page = Page(f"vanpos demo: {summary['scenario']}, seed {summary['seed']}")
    page.text(f"IMU grade {summary['imu_grade']} (the paper's sensor model); wall time "
              f"{summary.get('wall_time_s', 0):.1f} s. Every figure is in summary.json; times are seconds from "
              "the start of the simulation.")
    page.heading("Alignment and attitude errors (the paper's tables 3 and 2)")
    page.pre(table)
    page.heading("The runs")
    page.definitions([("pure INS", "the strapdown mechanisation from the fine alignment, no aiding (the paper's "
                                   "figures 6-7: it diverges)")]
                     + [(label, desc) for label, desc in summary["states"].items()]
                     + [(summary["labels"]["smoothed"], "the RTS smoother over " + summary["labels"]["forward"]),
                        (summary["labels"]["misaligned_smoothed"], "the RTS smoother over "
                         + summary["labels"]["misaligned_forward"])])
    if truth is not None and runs:
        t0 = truth.time[0]
        origin = truth.lla[0]
        thin = _thin(truth, 4000)
        ned = geodesy.lla2ned(thin.lla, origin)
        traces = [line(ned[:, 1], ned[:, 0], "truth", line={"color": "black", "width": 4})]
        for i, (label, traj) in enumerate(runs.items()):
            tr = _thin(traj, 4000)
            xy = geodesy.lla2ned(tr.lla, origin)
            traces.append(line(xy[:, 1], xy[:, 0], label, line={"width": 1.5},
                               **({"visible": "legendonly"} if label == "pure INS" else {})))
        page.heading("Track")
        page.figure(traces, {"title": "track (the paper's figures 4-5)", "xaxis": {"title": "east [m]"},
                             "yaxis": {"title": "north [m]", "scaleanchor": "x"}},
                    caption="pure INS is hidden (it leaves the drive by kilometres): click its legend entry to show "
                            "it.", tall=True)
        page.heading("Attitude errors against the truth")
        labels = summary["labels"]
        for label in (labels["paper"], labels["forward"], labels["smoothed"]):
            _error_figure(page, label, runs[label], truth, t0)
        traces = []
        for label, traj in runs.items():
            if label == "pure INS":
                continue
            e = errors_against_truth(traj, truth)["position"]
            sel = slice(None, None, max(1, len(traj) // 2000))
            traces.append(line(traj.time[sel] - t0, np.hypot(e[sel, 0], e[sel, 1]), f"{label} horizontal"))
        page.figure(traces, {"title": "horizontal position error", "xaxis": {"title": "time from start [s]"},
                             "yaxis": {"title": "[m]", "type": "log"}, "hovermode": "x unified"})
        if imu_errors is not None:
            smoothed = runs[labels["smoothed"]]
            n = len(smoothed)
            step = max(1, n // 2000)
            true = {"bg": (imu_errors.gyro.bias_history[:n], 1 / units.DEG_PER_H, "gyro bias [deg/h]"),
                    "ba": (imu_errors.accel.bias_history[:n], 1 / units.MG, "accelerometer bias [mg]"),
                    "sg": (np.broadcast_to(imu_errors.gyro.scale_factor, (n, 3)), 1e6, "gyro scale factor [ppm]"),
                    "sa": (np.broadcast_to(imu_errors.accel.scale_factor, (n, 3)), 1e6,
                           "accelerometer scale factor [ppm]")}
            page.heading(f"Sensor errors: {labels['smoothed']} against the truth")
            t = smoothed.time[::step] - t0
            for block, (values, scale, title) in true.items():
                est = smoothed.extra["sensor"][::step, estimate_slice(block)] * scale
                series = smoothed.estimates[block]
                traces = []
                for c, axis in enumerate("xyz"):
                    yaxis = f"y{c + 1 if c else ''}"
                    sd = 3 * np.interp(smoothed.time[::step], series.time, series.sd[:, c]) * scale
                    for b in band(t, est[:, c] - sd, est[:, c] + sd, "smoothed ±3σ"):
                        traces.append({**b, "yaxis": yaxis, "showlegend": c == 0 and b.get("fill") is not None})
                    traces.append(line(t, values[::step, c] * scale, "true", yaxis=yaxis, showlegend=c == 0,
                                       line={"color": "black", "width": 2}))
                    traces.append(line(t, est[:, c], "smoothed", yaxis=yaxis, showlegend=c == 0,
                                       line={"color": "#d62728", "width": 1}))
                page.figure(traces, _stacked(tuple(f"{axis} " for axis in "xyz"), "time from start [s]", title),
                            tall=True)
    page.heading("Consistency after the first turn (fraction of errors inside ±3σ; 0.997 if honest)")
    rows = []
    for label, entry in summary["runs"].items():
        cons = entry.get("consistency_from_first_turn")
        if cons:
            rows.append((label, *(f"{v['inside_3sd']:.3f}" for comp in cons.values() for v in comp.values())))
    first = next((e["consistency_from_first_turn"] for e in summary["runs"].values()
                  if e.get("consistency_from_first_turn")), {})
    page.table(("run", *(f"{k[:3]} {c}" for k, comp in first.items() for c in comp)), rows)
    page.heading("Measurements")
    for label, entry in summary["runs"].items():
        if "measurements" not in entry:
            continue
        page.heading(label, 3)
        page.table(*measurement_rows(entry["measurements"]))
        rejected = entry.get("rejected", [])
        if rejected:
            page.text("rejected: " + ", ".join(f"{r['source']} at {r['time']:.2f} (NIS {r['nis']:.1f})"
                                               for r in rejected))
    page.heading("Georeferencing")
    page.raw("<p><a href='georef/report.html'>The georeferencing page</a>: exposures, object points and laser "
             "returns of the mapping van.</p>")
    if summary.get("plot_error"):
        page.text(f"No PNG plots: {summary['plot_error']}", "note")
    if summary.get("plots"):
        page.heading("PNG copies")
        page.raw("<ul>" + "".join(f"<li><a href='{html.escape(n)}'>{html.escape(n)}</a></li>"
                                  for n in summary["plots"]) + "</ul>")
    page.write(path)
