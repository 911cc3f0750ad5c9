"""``vanpos demo``: the paper's experiment on built-in simulated data, with no input files.

So far it runs the simulation and the pure-INS leg of the paper's section 4.1 (figures 6-7); the
alignment, the integrated filters and the smoother join it as they are built. It writes to ``out``:
the simulated data set (``imu.csv``, ``gnss_*.pos``, ``odometer.csv``, ``truth.csv``, ``dataset.json``),
``pure_ins.csv``, ``pure_ins.png`` and ``summary.json`` holding every figure printed.
"""

import json
import time
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.geodesy import lla_difference_ned
from vanpos.ins import mechanize
from vanpos.io.atomic import atomic_open
from vanpos.io.trajectory_csv import write_trajectory_csv
from vanpos.rotation import attitude_error
from vanpos.sim import load_scenario, simulate, write_dataset

PAPER_TABLE_2 = {"roll": (0.0128, 0.0580), "pitch": (0.0292, 0.0583), "yaw": (0.1682, 0.3471)}
"""The paper's integrated attitude error, mean and sigma [deg]."""


def error_statistics(traj, truth):
    """Attitude error mean / sigma / RMS [deg] per axis and position RMS [m] of ``traj`` against ``truth``."""
    idx = np.searchsorted(truth.time, traj.time)
    att = np.degrees(attitude_error(traj.rph, truth.rph[idx]))
    pos = lla_difference_ned(traj.lla, truth.lla[idx])
    stats = {}
    for i, name in enumerate(("roll", "pitch", "yaw")):
        stats[name] = {"mean_deg": float(att[:, i].mean()), "sd_deg": float(att[:, i].std()),
                       "rms_deg": float(np.sqrt(np.mean(att[:, i] ** 2)))}
    stats["position_rms_m"] = {"horizontal": float(np.sqrt(np.mean(pos[:, 0] ** 2 + pos[:, 1] ** 2))),
                               "down": float(np.sqrt(np.mean(pos[:, 2] ** 2)))}
    return stats


def run_demo(out="vanpos-demo", seed=1, progress=print):
    """Run the demo into folder ``out``; returns the summary dict (also written as summary.json)."""
    out = Path(out)
    started = time.perf_counter()
    scenario = load_scenario("4s-van")
    progress(f"1/3 simulating '4s-van' (seed {seed})")
    ds = simulate(scenario, np.random.default_rng(seed), seed=seed)
    write_dataset(ds, out)
    truth = ds.truth
    progress("2/3 pure INS from the true initial state")
    drive = truth.time >= truth.time[0] + 230.0  # the paper's figures start when the van moves
    start = int(np.argmax(drive))
    nav = mechanize(ds.imu, truth.lla[start], truth.v_n[start], truth.rph[start], start=start)
    write_trajectory_csv(out / "pure_ins.csv", nav)
    summary = {
        "scenario": "4s-van", "seed": seed,
        "paper_table_2_integrated": {k: {"mean_deg": m, "sd_deg": s} for k, (m, s) in PAPER_TABLE_2.items()},
        "pure_ins": error_statistics(nav, truth),
    }
    progress("3/3 plots and summary")
    try:
        from vanpos.report.plots import plot_against_truth

        plot_against_truth(truth, {"pure INS": nav}, out / "pure_ins.png", title="4s-van: pure INS (paper figs. 6-7)")
    except VanposInputError as exc:  # matplotlib missing: keep the numbers, say why there is no plot
        summary["plot_error"] = str(exc)
        progress(f"no plot: {exc}")
    summary["wall_time_s"] = time.perf_counter() - started
    with atomic_open(out / "summary.json") as handle:
        json.dump(summary, handle, indent=2)
    return summary


def format_table(summary):
    """The printed table: attitude error mean / sigma / RMS per run, beside the paper's table 2."""
    lines = [f"{'run':<22}{'':>4}{'roll [deg]':>12}{'pitch [deg]':>13}{'yaw [deg]':>12}{'horiz. RMS [m]':>16}"]
    paper = summary["paper_table_2_integrated"]
    for stat in ("mean_deg", "sd_deg"):
        lines.append(f"{'paper table 2':<22}{stat.split('_')[0]:>4}" + "".join(
            f"{paper[k][stat]:>{w}.4f}" for k, w in (("roll", 12), ("pitch", 13), ("yaw", 12))))
    run = summary["pure_ins"]
    for stat in ("mean_deg", "sd_deg", "rms_deg"):
        line = f"{'pure INS':<22}{stat.split('_')[0]:>4}" + "".join(
            f"{run[k][stat]:>{w}.4f}" for k, w in (("roll", 12), ("pitch", 13), ("yaw", 12)))
        if stat == "rms_deg":
            line += f"{run['position_rms_m']['horizontal']:>16.1f}"
        lines.append(line)
    return "\n".join(lines)
