"""``report.html`` of ``vanpos process``: one self-contained page a mapping engineer reads first.

At the top the verdict, the doubtful periods and the scores; then interactive plots (zoom, hover;
:mod:`vanpos.report.page`) of the track on a local east / north grid coloured by what aided it (RTK
fixed, float, other GNSS, coasting on the IMU, GNSS withheld in an outage), the position and attitude
sigmas, every estimated sensor error with its sigma, the innovations against their gates and the
forward-minus-smoothed separation; then the run's figures as tables. Times are GPS seconds of week,
as in ``log.json``. PNG copies of the plots (matplotlib) are written only when ``[output] png`` asks.
"""

import numpy as np

from vanpos import geodesy
from vanpos.errors import VanposInputError
from vanpos.evaluation import in_windows, seconds_of_week
from vanpos.filter.layout import BLOCK
from vanpos.filter.measurements import FORCED, POSITION, REJECTED, RESET, USED
from vanpos.report.page import Page, band, line, markers, shade

POINTS = 2000
"""Points per plotted time curve: a plot is ~1300 px wide; more only costs the page size."""
TRACK_POINTS = 6000
"""Points of the plotted track."""
COASTING_FACTOR = 2.5
"""A sample is 'coasting' when the last GNSS position the filter took is older than this many nominal
GNSS intervals (and at least one second)."""

TRACK_STATES = (("fixed", "RTK fixed", "#1a9850"), ("float", "RTK float", "#fdae61"),
                ("other", "other GNSS (DGPS, SBAS, single, PPP)", "#4575b4"),
                ("coasting", "coasting (no GNSS position taken)", "#d73027"),
                ("withheld", "GNSS withheld (outage window)", "#7b3294"))

RUN_NAMES = (("forward", "the causal filter: each epoch from the data up to it (what a real-time system has)"),
             ("smoothed", "the RTS smoother over the forward run: each epoch from all the data (the product)"),
             ("forward − smoothed", "their separation: large where the forward run was unsure or wrong"),
             ("NIS", "normalised innovation squared of a measurement: its mean is the measurement's degrees of "
                     "freedom when the filter's covariance is honest; above the gate it is rejected"))


def _every(n, points=POINTS):
    return slice(None, None, max(1, -(-n // points)))


def _tow(t):
    return seconds_of_week(np.asarray(t, dtype=float))


def track_states(times, used, forward, windows, antenna=None):
    """Index into :data:`TRACK_STATES` of each time ``times`` (GPS s): what aided the trajectory there.
    ``used``: the primary antenna's solution as the filter had it; ``antenna``: its name (its position
    measurements are ``"<antenna> position"``; default: the source of the first position measurement)."""
    m = forward.measurements
    accepted = (m.kind == POSITION) & np.isin(forward.status, (USED, FORCED, RESET))
    if antenna is not None and f"{antenna} position" in m.sources:
        primary = m.sources.index(f"{antenna} position")
    else:
        primary = int(m.source[np.flatnonzero(m.kind == POSITION)[0]]) if np.any(m.kind == POSITION) else -1
    accepted &= m.source == primary
    fix_t = m.time[accepted]
    state = np.full(len(times), 3)  # coasting unless a recent fix says otherwise
    if fix_t.size:
        interval = float(np.median(np.diff(used.time))) if len(used) > 1 else 1.0
        j = np.searchsorted(fix_t, times, side="right") - 1
        recent = (j >= 0) & (times - fix_t[np.maximum(j, 0)] <= max(COASTING_FACTOR * interval, 1.0))
        k = np.clip(np.searchsorted(used.time, fix_t[np.maximum(j, 0)]), 0, len(used) - 1)
        q = used.quality[k]
        state[recent] = np.where(q[recent] == 1, 0, np.where(q[recent] == 2, 1, 2))
    if windows:
        state[in_windows(_tow(times), windows)] = 4
    return state


def _track_figure(page, final, used, forward, windows, ref, label, antenna):
    sel = _every(len(final), TRACK_POINTS)
    t = final.time[sel]
    origin = final.lla[0]
    enu = geodesy.lla2enu(final.lla[sel], origin)
    state = track_states(t, used, forward, windows, antenna)
    traces = []
    for s, (_, name, colour) in enumerate(TRACK_STATES):
        on = state == s
        if not np.any(on):
            continue
        # one trace per state; samples of another state in between are gaps, except that each run is
        # drawn to the next sample so the track stays continuous
        mask = on | np.concatenate([[False], on[:-1]])
        x, y = np.where(mask, enu[:, 0], np.nan), np.where(mask, enu[:, 1], np.nan)
        traces.append(line(x, y, f"{name} ({100 * on.mean():.1f} %)", line={"color": colour, "width": 2},
                           text=[f"{v:.2f}" for v in _tow(t)], hovertemplate="E %{x:.1f} m, N %{y:.1f} m<br>"
                           "GPS %{text} s of week<extra></extra>"))
    if windows:  # under the track
        withheld = in_windows(_tow(ref.time), windows)
        if np.any(withheld):
            w = geodesy.lla2enu(ref.lla[withheld], origin)
            traces.insert(0, markers(w[:, 0], w[:, 1], "withheld GNSS fixes (the outage score's reference)",
                                     marker={"symbol": "x-thin-open", "size": 6, "color": "#999",
                                             "line": {"width": 1, "color": "#999"}}))
    page.figure(traces, {"title": f"{label} track on a local grid (origin at its first sample)",
                         "xaxis": {"title": "east [m]"}, "yaxis": {"title": "north [m]", "scaleanchor": "x"}},
                caption="Colour: what aided the trajectory at each sample. Hover for the GPS time; drag to zoom, "
                        "double-click to see it all.", tall=True)


def _time_layout(title, ytitle, doubts, log_y=False):
    layout = {"title": title, "xaxis": {"title": "GPS time [s of week]", "tickformat": ".0f", "hoverformat": ".2f"},
              "yaxis": {"title": ytitle, "exponentformat": "none"},
              "hovermode": "x unified", "shapes": shade(doubts)}
    if log_y:
        layout["yaxis"]["type"] = "log"
    return layout


def _sigma_figures(page, fwd, smo, doubts):
    for title, ytitle, field, scale, names in (
            ("position sigma", "sigma [m]", "sd_ned", 1.0, ("north", "east", "down")),
            ("attitude sigma", "sigma [deg]", "sd_rph", np.degrees(1.0), ("roll", "pitch", "heading"))):
        traces = []
        for traj, label, dash in ((fwd, "forward", "solid"), (smo, "smoothed", "dot")):
            if traj is None:
                continue
            sel = _every(len(traj))
            t = _tow(traj.time[sel])
            values = getattr(traj, field)[sel] * scale
            for i, (c, colour) in enumerate(zip(names, ("#1f77b4", "#ff7f0e", "#2ca02c"))):
                traces.append(line(t, values[:, i], f"{label} {c}", line={"color": colour, "dash": dash}))
        page.figure(traces, _time_layout(title, ytitle, doubts, log_y=True),
                    caption="Shaded: the doubtful periods listed above (but those over most of the run).")


def _estimate_figures(page, fwd, smo, doubts):
    for name, series in fwd.estimates.items():
        b = BLOCK[name]
        unit = b.datasheet[0].replace("_per_", "/").replace("_", " ") if b.datasheet else b.unit
        scale = np.degrees(1.0) if unit == "rad" else 1.0  # angles in degrees, as everywhere at the edge
        unit = "deg" if unit == "rad" else unit
        traces = []
        for traj, label, dash in ((fwd, "forward", "solid"), (smo, "smoothed", "dot")):
            if traj is None or name not in traj.estimates:
                continue
            s = traj.estimates[name]
            sel = _every(len(s.time))
            t = _tow(s.time[sel])
            value, sd = b.to_datasheet(s.value[sel]) * scale, b.to_datasheet(s.sd[sel]) * scale
            for i, axis in enumerate(s.axes):
                colour = f"hsl({(i * 360) // max(len(s.axes), 1)},65%,45%)"
                if label == "smoothed":
                    traces += band(t, value[:, i] - sd[:, i], value[:, i] + sd[:, i], f"smoothed {axis} ±1σ",
                                   colour=f"hsla({(i * 360) // max(len(s.axes), 1)},65%,45%,0.15)")
                traces.append(line(t, value[:, i], f"{label} {axis}", line={"color": colour, "dash": dash}))
        page.figure(traces, _time_layout(f"{b.report_key.replace('_', ' ')} — {b.meaning}", f"[{unit}]", doubts))


def _innovation_figure(page, forward, gate_probability, doubts):
    from vanpos.filter.forward import gate_thresholds

    m = forward.measurements
    traces = []
    for s, name in enumerate(m.sources):
        sel = np.flatnonzero((m.source == s) & np.isfinite(forward.nis) & (forward.status != REJECTED))
        colour = f"hsl({(s * 137) % 360},60%,45%)"
        if sel.size:
            sel = sel[_every(sel.size, 3 * POINTS)]
            traces.append(markers(_tow(m.time[sel]), np.maximum(forward.nis[sel], 1e-6), name,
                                  marker={"size": 3, "color": colour}))
            dof = int(np.median(np.maximum(m.used_rows[sel], 1)))
            gate = float(gate_thresholds(np.array([dof]), gate_probability)[0])
            if np.isfinite(gate):
                traces.append(line(_tow(m.time[[sel[0], sel[-1]]]), [gate, gate], f"{name} gate ({dof} dof)",
                                   line={"color": colour, "dash": "dash", "width": 1}))
    rejected = np.flatnonzero(forward.status == REJECTED)
    if rejected.size:
        traces.append(markers(_tow(m.time[rejected]), forward.nis[rejected], "rejected",
                              marker={"symbol": "circle-open", "size": 7, "color": "#d00"},
                              text=[m.sources[i] for i in m.source[rejected]]))
    page.figure(traces, {**_time_layout("innovations against their gates", "NIS", doubts, log_y=True),
                         "hovermode": "closest"},
                caption="Each point one measurement's NIS; dashed: its source's gate. Points well above the "
                        "dof (1 for a heading, 2-3 for positions) or rejections in runs mean the covariance "
                        "the filter holds is too small or the measurement is wrong.")


def _separation_figure(page, fwd, smo, doubts):
    from vanpos.rotation import wrap_pi

    k = np.arange(0, len(smo), max(1, -(-len(smo) // POINTS)))
    lla_f = np.column_stack([np.interp(smo.time[k], fwd.time, fwd.lla[:, i]) for i in range(3)])
    d = geodesy.lla_difference_ned(lla_f, smo.lla[k])
    h_f = np.interp(smo.time[k], fwd.time, np.unwrap(fwd.rph[:, 2]))
    t = _tow(smo.time[k])
    traces = [line(t, np.hypot(d[:, 0], d[:, 1]), "horizontal [m]"), line(t, np.abs(d[:, 2]), "vertical [m]"),
              line(t, np.degrees(wrap_pi(h_f - smo.rph[k, 2])), "heading [deg]", yaxis="y2")]
    layout = _time_layout("forward − smoothed", "position [m]", doubts)
    layout["yaxis2"] = {"title": "heading [deg]", "overlaying": "y", "side": "right"}
    page.figure(traces, layout)


def _verdict(page, log):
    if log.trustworthy is None:
        return
    if log.trustworthy:
        page.raw("<p class='good'><b>Trustworthy</b>: no severe doubt, every source's innovations consistent "
                 "with its sigmas.</p>")
    else:
        import html

        reasons = "".join(f"<li>{html.escape(r)}</li>" for r in log.reasons)
        page.raw(f"<div class='bad'><b>Not trustworthy</b> until checked:<ul>{reasons}</ul></div>")


def _flat(value, prefix=""):
    """(key, text) rows of a nested dict / list of numbers / list of dicts (one row group per item,
    ``key[i].field``), for a two-column table."""
    if isinstance(value, dict):
        rows = []
        for k, v in value.items():
            rows += _flat(v, f"{prefix}{k}" if not prefix else f"{prefix}.{k}")
        return rows
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, dict) for v in value):
        rows = []
        for i, v in enumerate(value):
            rows += _flat(v, f"{prefix}[{i}]")
        return rows
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, (int, float)) or v is None for v in value):
        return [(prefix, ", ".join("" if v is None else f"{v:.6g}" if isinstance(v, float) else str(v)
                                   for v in value))]
    if isinstance(value, float):
        return [(prefix, f"{value:.6g}")]
    return [(prefix, "" if value is None else str(value))]


def measurement_rows(measurements):
    """Table rows of ``ForwardResult.measurement_summary()``: counts and mean NIS per source."""
    header = ("source", "used", "rejected", "forced", "reset", "re-aligned", "outside data", "mean NIS / dof")
    rows = [(src, m["used"], m["rejected"], m["forced"], m.get("reset", 0), m.get("realign", 0), m["outside_data"],
             "" if m["mean_nis_per_dof"] is None else f"{m['mean_nis_per_dof']:.3f}")
            for src, m in measurements.items()]
    return header, rows


def write_report(out, log, ref, used, fwd, smo, forward, windows, gate_probability=None, png=False):
    """Write ``report.html`` (and with ``png`` the PNG plots) into ``out``; returns the file names written."""
    names = []
    png_error = None
    if png:
        try:
            from vanpos.report.process_png import write_png_plots

            names = write_png_plots(out, ref, used, fwd, smo, forward, windows)
        except (ImportError, VanposInputError) as exc:
            png_error = str(exc)
    page = Page(f"vanpos process: {log.project}")
    _verdict(page, log)
    page.text(f"Filter state: {log.state}. Every figure is in log.json; times are GPS seconds of week.")
    span = fwd.time[-1] - fwd.time[0]
    # shaded on the time plots: the doubtful periods, but not those over most of the run (an estimate
    # outside its prior is flagged over the whole run: it would shade everything)
    doubts = [(d.start_tow_s, d.end_tow_s) for d in log.doubtful if d.end_tow_s - d.start_tow_s < 0.5 * span]
    if log.doubtful:
        page.heading("Doubtful periods")
        page.table(("kind", "from [s of week]", "to [s of week]", "severe", "why"),
                   [(d.kind, f"{d.start_tow_s:.2f}", f"{d.end_tow_s:.2f}", "yes" if d.severe else "", d.message)
                    for d in log.doubtful])
    if log.evaluation.scores():
        page.heading("Against the GNSS fixes")
        rows = []
        for label, e in log.evaluation.scores():
            worst = (e.worst or {}).get("max_m")
            rows.append((label, "" if e.rms_not_withheld_m is None else f"{e.rms_not_withheld_m:.4f}",
                         "" if e.mean_of_max_m is None else f"{e.mean_of_max_m:.3f}",
                         "" if worst is None else f"{worst:.3f}"))
        page.table(("run", "RMS at the fixes not withheld [m]", "outages: mean of max [m]", "worst window [m]"), rows)
    page.heading("What the names mean")
    page.definitions(RUN_NAMES)
    final = smo if smo is not None else fwd
    page.heading("Track")
    antenna = (log.inputs.get("gnss") or [{}])[0].get("name")
    _track_figure(page, final, used, forward, windows, ref, "smoothed" if smo is not None else "forward", antenna)
    page.heading("Sigmas")
    _sigma_figures(page, fwd, smo, doubts)
    page.heading("Estimated sensor and model errors")
    _estimate_figures(page, fwd, smo, doubts)
    page.heading("Innovations")
    _innovation_figure(page, forward, gate_probability, doubts)
    if smo is not None:
        page.heading("Forward − smoothed")
        _separation_figure(page, fwd, smo, doubts)
    page.heading("Measurements")
    page.table(*measurement_rows(log.measurements))
    data = log.as_dict()
    for key, title in (("time_offset", "IMU time offset"), ("alignment", "Alignment"),
                       ("sensor_errors_smoothed_end", "Sensor errors at the end (smoothed)"),
                       ("sensor_errors_forward_end", "Sensor errors at the end (forward)"),
                       ("gnss_model", "GNSS error model"), ("inputs", "Inputs and repairs")):
        if data.get(key):
            page.heading(title)
            page.table(("", "value"), _flat(data[key]))
    if log.stops:
        page.heading("Stops (zero-velocity windows)")
        page.table(("from [s of week]", "to [s of week]"),
                   [(f"{s['start_tow_s']:.2f}", f"{s['end_tow_s']:.2f}") for s in log.stops], left=0)
    if png_error:
        page.text(f"No PNG plots: {png_error}", "note")
    page.write(out / "report.html")
    return names + ["report.html"]
