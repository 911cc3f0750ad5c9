"""``vanpos demo``: the paper's experiment (its section 4.1) on built-in simulated data, no input files.

Steps: simulate the ``4s-van`` scenario with the paper's own sensor model (its eqs. 2-3: bias, scale
factor, noise, and the output resolution, with its table 1 figures: grade ``vg600ca_paper``); align
while parked (levelling, twin-antenna heading, fine alignment on zero velocity — the paper's table 3);
pure INS from the alignment (figures 6-7); the forward filter with the paper's 19 states, with 21
(vertical channel in the filter) and with 21 + 3 (the correlated GNSS error the scenario declares:
without it the filter is overconfident); the RTS smoother over the 24-state run. Table 2 is compared
with these. A second, labelled run simulates the same drive with 1 mrad sensor-axis misalignment
(grade ``vg600ca``) and filters it with 36 states (24 + 12 misalignments): the accelerometers' common
rotation looks to the GNSS like an attitude offset, and the table says how much of it the run shows.
It writes to ``out``: the simulated data set (``imu.csv``, ``gnss_*.pos``, ``odometer.csv``,
``truth.csv``, ``dataset.json``), ``pure_ins.csv``, ``forward_paper19.csv``, ``forward_full21.csv``
(24 states), ``smoothed_full21.csv``, ``misaligned_smoothed.csv``, PNG plots, ``report.html`` (and
``georef/report.html``) and ``summary.json`` holding every figure printed.

Statistics are over the navigation period (from the end of the alignment to the end of the data) and,
separately, after the first 90 deg turn: before it the tilt cannot be told from the horizontal
accelerometer bias (see :mod:`vanpos.filter.alignment`).
"""

import json
import time
from pathlib import Path

import numpy as np

from vanpos import units
from vanpos.errors import VanposInputError
from vanpos.evaluation import consistency
from vanpos.filter.integration import AidingOptions, IntegrationOptions, integrate
from vanpos.filter.layout import BLOCK, estimate_slice
from vanpos.filter.options import FilterOptions
from vanpos.filter.smoother import smooth
from vanpos.ins import mechanize
from vanpos.io.atomic import atomic_open
from vanpos.io.trajectory_csv import write_trajectory_csv
from vanpos.evaluation import errors_against_truth
from vanpos.rotation import attitude_error, wrap_pi
from vanpos.sim import load_scenario, simulate, write_dataset
from vanpos.simulated import dataset_inputs

PAPER_TABLE_2 = {"roll": (0.0128, 0.0580), "pitch": (0.0292, 0.0583), "yaw": (0.1682, 0.3471)}
"""The paper's integrated attitude error, mean and sigma [deg]."""
PAPER_TABLE_3 = {"roll": 0.12, "pitch": -4.14, "heading": 132.27, "sd": 0.02}
"""The paper's van alignment (real data): roll, pitch, heading [deg] and the sigma of roll/pitch."""
STEPS = 8


def error_statistics(traj, truth, select=None):
    """Attitude error mean / sigma / RMS [deg] per axis and position RMS [m] of ``traj`` against ``truth``.

    ``select``: a boolean mask over ``traj``'s samples (default all).
    """
    select = np.ones(len(traj), bool) if select is None else select
    errors = errors_against_truth(traj, truth)
    att = np.degrees(errors["attitude"][select])
    pos = errors["position"][select]
    stats = {}
    for i, name in enumerate(("roll", "pitch", "yaw")):
        stats[name] = {"mean_deg": float(att[:, i].mean()), "sd_deg": float(att[:, i].std()),
                       "rms_deg": float(np.sqrt(np.mean(att[:, i] ** 2)))}
    stats["position_rms_m"] = {"horizontal": float(np.sqrt(np.mean(pos[:, 0] ** 2 + pos[:, 1] ** 2))),
                               "down": float(np.sqrt(np.mean(pos[:, 2] ** 2)))}
    return stats


def first_turn_time(truth, after):
    """GPS time at which the vehicle has turned by 90 deg from its heading at ``after``.

    Until then the tilt and the horizontal accelerometer bias are one observable quantity; the
    statistics "after the first turn" start here.
    """
    i0 = int(np.searchsorted(truth.time, after))
    turned = np.abs(wrap_pi(truth.rph[i0:, 2] - truth.rph[i0, 2])) >= np.radians(89.9)
    return float(truth.time[i0 + int(np.argmax(turned))]) if np.any(turned) else float(truth.time[-1])


PAPER_GRADE = "vg600ca_paper"
"""The paper's own sensor model (bias, scale factor, noise, resolution) with its table 1 figures."""
MISALIGNED_GRADE = "vg600ca"
"""The same with 1 mrad sensor-axis misalignment (the second, labelled run)."""


def run_label(kind, layout):
    """A run's label with its state count: ``forward 24 states``."""
    return f"{kind} {layout.n} states"


def common_rotation(misalignment):
    """The rotation [rad] (about x, y, z) common to a sensor triad whose axis misalignment matrix is
    ``misalignment`` (measured = (I + S + M) x): minus the vector of M's antisymmetric part. For the
    accelerometers it is an attitude offset no filter can tell from the attitude itself."""
    a = 0.5 * (misalignment - misalignment.T)
    return -np.array([a[2, 1], a[0, 2], a[1, 0]])


def run_demo(out="vanpos-demo", seed=1, progress=print, twin_antenna="alignment"):
    """Run the demo into folder ``out``; returns the summary dict (also written as summary.json).

    ``twin_antenna``: use the two antennas' baseline in the alignment only (``"alignment"``, as the
    paper does) or over the whole run for the 21-state filter (``"always"``).
    """
    out = Path(out)
    started = time.perf_counter()
    scenario = load_scenario("4s-van")
    progress(f"1/{STEPS} simulating '4s-van' (seed {seed}) with the paper's sensor model ({PAPER_GRADE})")
    ds = simulate(scenario, np.random.default_rng(seed), imu_grade=PAPER_GRADE, seed=seed)
    write_dataset(ds, out)
    truth = ds.truth
    imu = ds.imu
    inputs = dataset_inputs(ds, scenario, PAPER_GRADE)
    noise, antennas, windows = inputs.noise, inputs.antennas, inputs.static_windows

    progress(f"2/{STEPS} alignment and forward filter: full21 + correlated GNSS error")
    full = integrate(imu, antennas, windows, noise, IntegrationOptions(
        FilterOptions("full21", inputs.gnss_error, misalignment=False), AidingOptions(twin_antenna=twin_antenna),
        smoother=False))
    alignment = full.alignment
    nav_start = alignment.time
    turn = first_turn_time(truth, nav_start)
    progress(f"3/{STEPS} RTS smoother over it")
    smoothed = smooth(full.forward)
    progress(f"4/{STEPS} forward filters: the paper's 19 states, and the plain 21")
    # the paper's method: zero velocity while parked, not the zero angular rate vanpos adds there
    paper = integrate(imu, antennas, windows, noise,
                      IntegrationOptions(FilterOptions("paper19", misalignment=False), AidingOptions(zero_rate=False),
                                         smoother=False))
    plain = integrate(imu, antennas, windows, noise,
                      IntegrationOptions(FilterOptions("full21", misalignment=False), smoother=False))
    progress(f"5/{STEPS} pure INS from the fine alignment; the misaligned IMU ({MISALIGNED_GRADE}) with 36 states")
    start = int(np.searchsorted(imu.time, nav_start))
    pure = mechanize(imu, alignment.lla, np.zeros(3), alignment.rph, start=start)
    ds_m = simulate(scenario, np.random.default_rng(seed), imu_grade=MISALIGNED_GRADE, seed=seed)
    inputs_m = dataset_inputs(ds_m, scenario, MISALIGNED_GRADE)
    mis = integrate(ds_m.imu, inputs_m.antennas, inputs_m.static_windows, inputs_m.noise, IntegrationOptions(
        FilterOptions("full21", inputs_m.gnss_error, misalignment=True), AidingOptions(twin_antenna=twin_antenna),
        smoother=False))
    mis_smoothed = smooth(mis.forward)

    progress(f"6/{STEPS} statistics and trajectory files")
    lf, lp, ll = (run_label("forward", r.forward.layout) for r in (full, paper, plain))
    ls = run_label("smoothed", full.forward.layout)
    lmf, lms = (f"misaligned IMU, {run_label(k, mis.forward.layout)}" for k in ("forward", "smoothed"))
    runs = {"pure INS": pure, f"{lp} (paper)": paper.forward.trajectory, lf: full.forward.trajectory,
            ls: smoothed, ll: plain.forward.trajectory}
    files = {"pure INS": "pure_ins.csv", f"{lp} (paper)": "forward_paper19.csv", lf: "forward_full21.csv",
             ls: "smoothed_full21.csv"}
    for label, name in files.items():
        write_trajectory_csv(out / name, runs[label])
    write_trajectory_csv(out / "misaligned_smoothed.csv", mis_smoothed)
    files[lms] = "misaligned_smoothed.csv"
    summary = {
        "scenario": "4s-van", "seed": seed, "imu_grade": PAPER_GRADE,
        "twin_antenna_baseline": twin_antenna,
        "navigation_period_gps_s": [nav_start, float(truth.time[-1])], "first_turn_gps_s": turn,
        "paper_table_2_integrated": {k: {"mean_deg": m, "sd_deg": s} for k, (m, s) in PAPER_TABLE_2.items()},
        "paper_table_3": PAPER_TABLE_3,
        "alignment": alignment_summary(alignment, smoothed, truth, ds.imu_errors),
        "runs": {}, "files": files,
        "labels": {"paper": f"{lp} (paper)", "forward": lf, "smoothed": ls, "plain": ll,
                   "misaligned_forward": lmf, "misaligned_smoothed": lms},
        "states": {f"{lp} (paper)": paper.forward.layout.description, lf: full.forward.layout.description,
                   ll: plain.forward.layout.description, lmf: mis.forward.layout.description},
    }
    truths = {label: truth for label in runs}
    runs[lmf], runs[lms] = mis.forward.trajectory, mis_smoothed
    truths[lmf] = truths[lms] = ds_m.truth
    for label, traj in runs.items():
        nav = traj.time >= nav_start
        entry = {"navigation_period": error_statistics(traj, truths[label], nav),
                 "from_first_turn": error_statistics(traj, truths[label], traj.time >= turn)}
        if traj.sd_ned is not None:
            entry["consistency_from_first_turn"] = consistency(traj, truths[label], traj.time >= turn)
            entry["consistency_navigation_period"] = consistency(traj, truths[label], nav)
        summary["runs"][label] = entry
    for label, result in ((f"{lp} (paper)", paper), (lf, full), (ll, plain), (lmf, mis)):
        summary["runs"][label]["measurements"] = result.forward.measurement_summary()
        summary["runs"][label]["rejected"] = result.forward.rejected()
    summary["sensor_errors"] = sensor_error_table(smoothed, full.forward.trajectory, ds.imu_errors, truth)
    rotation = np.degrees(common_rotation(ds_m.imu_errors.accel.misalignment))
    summary["misalignment"] = {
        "grade": MISALIGNED_GRADE, "states": mis.forward.layout.description,
        "accel_common_rotation_deg": dict(zip(("roll", "pitch", "yaw"), rotation.tolist())),
        "smoothed_mean_error_deg": {k: summary["runs"][lms]["from_first_turn"][k]["mean_deg"]
                                    for k in ("roll", "pitch", "yaw")}}

    progress(f"7/{STEPS} georeferencing a camera and a scanner on the 'mapping-van' scenario")
    from vanpos.georef.demo import run_georef_demo

    summary["georef"] = run_georef_demo(out, seed, progress)

    progress(f"8/{STEPS} plots and report")
    plot_runs = {k: v for k, v in runs.items() if k not in (lmf, lms)}
    try:
        from vanpos.report import demo_report

        summary["plots"] = demo_report.plots(out, truth, plot_runs, ds.imu_errors, windows, summary["labels"])
    except VanposInputError as exc:  # matplotlib missing: keep the numbers, say why there is no plot
        summary["plot_error"] = str(exc)
        summary["plots"] = []
        progress(f"no plots: {exc}")
    summary["wall_time_s"] = time.perf_counter() - started
    from vanpos.report.demo_report import write_html

    write_html(out / "report.html", summary, format_table(summary), truth, plot_runs, ds.imu_errors)
    with atomic_open(out / "summary.json") as handle:
        json.dump(summary, handle, indent=2)
    return summary


def alignment_summary(alignment, smoothed, truth, imu_errors):
    """The alignment's figures (degrees, datasheet units) with its errors against the truth, and the
    smoothed attitude error over the same parked window."""
    rph = ("roll", "pitch", "heading")
    k = int(np.searchsorted(truth.time, alignment.time))
    parked = smoothed.time <= alignment.time
    idx = np.searchsorted(truth.time, smoothed.time[parked])
    smoothed_err = np.degrees(attitude_error(smoothed.rph[parked], truth.rph[idx]))
    return {**alignment.as_dict(),
            "error_deg": dict(zip(rph, np.degrees(attitude_error(alignment.rph, truth.rph[k])).tolist())),
            "true_deg": dict(zip(rph, np.degrees(truth.rph[k]).tolist())),
            "smoothed_error_rms_deg": dict(zip(rph, np.sqrt(np.mean(smoothed_err ** 2, axis=0)).tolist())),
            "true_accel_bias_mg": (imu_errors.accel.bias_history[k] / units.MG).tolist(),
            "true_gyro_bias_deg_per_h": (imu_errors.gyro.bias_history[k] / units.DEG_PER_H).tolist()}


def sensor_error_table(smoothed, forward, imu_errors, truth):
    """Estimated (forward and smoothed, at the end) against true sensor errors, datasheet units."""
    k = len(smoothed) - 1
    true = {"bg": imu_errors.gyro.bias_history[k], "ba": imu_errors.accel.bias_history[k],
            "sg": imu_errors.gyro.scale_factor, "sa": imu_errors.accel.scale_factor}
    out = {}
    for name, value in true.items():
        b = BLOCK[name]
        out[b.datasheet_key] = {
            "true_at_end": b.to_datasheet(value).tolist(),
            "forward_at_end": b.to_datasheet(forward.estimates[name].last[0]).tolist(),
            "smoothed_at_end": b.to_datasheet(smoothed.extra["sensor"][-1, estimate_slice(name)]).tolist(),
            "smoothed_sd": b.to_datasheet(smoothed.estimates[name].last[1]).tolist()}
    return out


def _wrapped_deg(angle):
    """An angle [deg] in [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def format_table(summary):
    """The printed tables: alignment (like the paper's table 3) and attitude errors beside table 2."""
    al = summary["alignment"]
    lines = [f"fine alignment over {al['duration_s']:.0f} s parked (heading: {al['heading_source']}); "
             "the simulated van is level and faces north",
             f"{'':<10}{'truth':>9}{'coarse':>9}{'fine':>9}{'sigma':>9}{'error':>9}{'err/sigma':>10}"
             f"{'smoothed error RMS':>20}   [deg]"]
    for axis in ("roll", "pitch", "heading"):
        err, sd = al["error_deg"][axis], al["sd_deg"][axis]
        true, coarse, fine = (_wrapped_deg(al[k][axis]) for k in ("true_deg", "coarse_deg", "fine_deg"))
        lines.append(f"{axis:<10}{true:>9.4f}{coarse:>9.4f}{fine:>9.4f}"
                     f"{sd:>9.4f}{err:>9.4f}{err / sd:>10.2f}{al['smoothed_error_rms_deg'][axis]:>20.4f}")
    for label, key, true_key in (("gyro bias [deg/h]", "gyro_bias_deg_per_h", "true_gyro_bias_deg_per_h"),
                                 ("accel bias [mg]", "accel_bias_mg", "true_accel_bias_mg")):
        est, sd, true = al[key], al["sd_" + key], al[true_key]
        lines.append(f"{label:<24}" + "".join(f"{e:>8.2f} ±{s:<6.2f}" for e, s in zip(est, sd)) + "  (x, y, z)")
        lines.append(f"{'  true':<24}" + "".join(f"{t:>8.2f}{'':8}" for t in true))
    p3 = summary["paper_table_3"]
    lines.append(f"(the paper's table 3 is its real van's alignment, another geometry: roll {p3['roll']}, pitch "
                 f"{p3['pitch']}, heading {p3['heading']} deg, sigma {p3['sd']} deg; not an error to compare)")
    lines.append("")
    lines.append(f"attitude error [deg] and position RMS [m], IMU '{summary['imu_grade']}' (the paper's sensor model: "
                 "bias, scale factor, noise, resolution); navigation period, then (rms) after the first turn")
    lines.append("states: " + "; ".join(f"{label}: {desc}" for label, desc in summary["states"].items()))
    w = max(len(label) for label in summary["runs"]) + 1
    lines.append(f"{'run':<{w}}{'':>5}{'roll':>10}{'pitch':>10}{'yaw':>10}{'horiz. RMS':>12}{'down RMS':>10}")
    paper = summary["paper_table_2_integrated"]
    for stat in ("mean_deg", "sd_deg"):
        lines.append(f"{'paper table 2':<{w}}{stat.split('_')[0]:>5}" + "".join(
            f"{paper[k][stat]:>10.4f}" for k in ("roll", "pitch", "yaw")))
    rms = {k: np.hypot(*paper[k].values()) for k in ("roll", "pitch", "yaw")}
    lines.append(f"{'paper table 2':<{w}}{'rms':>5}" + "".join(f"{rms[k]:>10.4f}" for k in ("roll", "pitch", "yaw")))
    misaligned = summary["labels"]["misaligned_forward"]
    for label, entry in summary["runs"].items():
        if label == misaligned:
            mis = summary["misalignment"]
            lines += ["", f"the same drive with IMU '{mis['grade']}' (1 mrad sensor-axis misalignment; {mis['states']}):"]
        run = entry["navigation_period"]
        late = entry["from_first_turn"]
        for stat in ("mean_deg", "sd_deg", "rms_deg"):
            line = f"{label:<{w}}{stat.split('_')[0]:>5}" + "".join(
                f"{run[k][stat]:>10.4f}" for k in ("roll", "pitch", "yaw"))
            if stat == "rms_deg":
                pos = run["position_rms_m"]
                line += f"{pos['horizontal']:>12.3f}{pos['down']:>10.3f}"
            lines.append(line)
        lines.append(f"{'':<{w}}{'(rms)':>5}" + "".join(f"{late[k]['rms_deg']:>10.4f}" for k in ("roll", "pitch", "yaw"))
                     + f"{late['position_rms_m']['horizontal']:>12.3f}{late['position_rms_m']['down']:>10.3f}")
    mis = summary["misalignment"]
    rot, err = mis["accel_common_rotation_deg"], mis["smoothed_mean_error_deg"]
    lines.append(f"misalignment: the accelerometer triad's common rotation (roll, pitch) {rot['roll']:.4f}, "
                 f"{rot['pitch']:.4f} deg looks to the GNSS like an attitude offset (only the gyros tell it")
    lines.append(f"apart, in the turns); the smoothed mean roll / pitch error after the first turn is {err['roll']:.4f}, "
                 f"{err['pitch']:.4f} deg")
    if "georef" in summary:
        from vanpos.georef.demo import format_georef

        lines += ["", format_georef(summary["georef"])]
    return "\n".join(lines)
