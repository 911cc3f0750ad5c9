"""``vanpos montecarlo SCENARIO --runs N``: the filter's honesty checked statistically, on the batch's engine.

N seeds of a simulated scenario go through the whole chain (simulate -> align -> forward filter ->
smoother), one Dask task each (:func:`vanpos.batch._client`). Each run's position and attitude errors
against the truth are normalised by the run's own sigmas on a 1 Hz grid from the end of the alignment.
Over the N runs, per epoch:

* the NEES of position (north, east, down) and of attitude (roll, pitch, heading), each the sum of the
  three squared normalised errors — from the per-axis sigmas the trajectory carries (its
  cross-covariances are not kept, so this is the NEES of the diagonal). For an honest filter its mean
  over N runs is chi-square with 3N degrees of freedom over N: inside the two-sided 95 % band on about
  95 % of the epochs (neighbouring epochs are correlated, so the fraction scatters more than 5 % would);
* per component the fraction of (run, epoch) samples with |error| <= 3 sigma (0.997 if Gaussian and honest).

Written to ``out``: ``montecarlo.json`` (every figure), ``nees.csv`` (the NEES over time and the band),
``report.html`` (the NEES plots) and, with matplotlib, ``nees.png``.
"""

import json
import time
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError

GRID_S = 1.0
"""Spacing of the epochs the errors are taken at [s]."""
BAND = 0.95
"""Probability of the NEES band."""


def one_run(scenario_source, seed, imu_grade=None):
    """One seed through the chain; returns (time from the alignment's end (T,), normalised errors (T, 6) forward,
    (T, 6) smoothed), the columns north, east, down, roll, pitch, heading."""
    from vanpos.evaluation import errors_against_truth
    from vanpos.filter.integration import AidingOptions, IntegrationOptions, integrate
    from vanpos.filter.options import FilterOptions
    from vanpos.grades import PRESETS
    from vanpos.sim import load_scenario, simulate
    from vanpos.simulated import dataset_inputs

    scenario = load_scenario(scenario_source)
    grade = imu_grade or scenario.imu.grade
    ds = simulate(scenario, np.random.default_rng(seed), imu_grade=grade, seed=seed)
    inputs = dataset_inputs(ds, scenario, grade)
    misaligned = PRESETS[grade].gyro.misalignment > 0 or PRESETS[grade].accel.misalignment > 0
    result = integrate(ds.imu, inputs.antennas, inputs.static_windows, inputs.noise, IntegrationOptions(
        FilterOptions("full21", inputs.gnss_error, misalignment=misaligned), AidingOptions()))
    truth = ds.truth
    start = result.alignment.time
    out = []
    for traj in (result.forward.trajectory, result.smoothed):
        grid = np.arange(np.ceil(start), traj.time[-1], GRID_S)
        k = np.clip(np.searchsorted(traj.time, grid), 0, len(traj) - 1)
        sub = traj.take(k)
        e = errors_against_truth(sub, truth)
        z = np.column_stack([e["position"] / sub.sd_ned, e["attitude"] / sub.sd_rph])
        out.append((traj.time[k] - start, z))
    (t, z_f), (_, z_s) = out
    return t, z_f, z_s


def nees_band(runs, dof=3, probability=BAND):
    """(low, high) of the mean over ``runs`` runs of a ``dof``-dof NEES, two-sided ``probability``."""
    from scipy.stats import chi2

    tail = (1.0 - probability) / 2.0
    return chi2.ppf(tail, dof * runs) / runs, chi2.ppf(1.0 - tail, dof * runs) / runs


def summarise(results):
    """The statistics of the runs ``results`` [(t, z_forward, z_smoothed)]: a dict (see the module doc)
    and the per-epoch table (t, mean NEES per block and run kind)."""
    n = min(len(t) for t, _, _ in results)
    t = results[0][0][:n]
    low, high = nees_band(len(results))
    stats, table = {"runs": len(results), "epochs": int(n), "band": [low, high], "band_probability": BAND}, {"t": t}
    components = ("north", "east", "down", "roll", "pitch", "heading")
    for kind, j in (("forward", 1), ("smoothed", 2)):
        z = np.stack([r[j][:n] for r in results])  # (N, T, 6)
        entry = {}
        for block, cols in (("position", slice(0, 3)), ("attitude", slice(3, 6))):
            nees = np.mean(np.sum(z[:, :, cols] ** 2, axis=2), axis=0)  # (T,)
            table[f"{kind}_{block}"] = nees
            entry[block] = {"mean_nees": float(np.mean(nees)), "inside_band": float(np.mean((nees >= low) & (nees <= high))),
                            "above_band": float(np.mean(nees > high)), "below_band": float(np.mean(nees < low))}
        entry["inside_3sd"] = {c: float(np.mean(np.abs(z[:, :, i]) <= 3.0)) for i, c in enumerate(components)}
        stats[kind] = entry
    return stats, table


def run_montecarlo(scenario, runs, out, workers=None, scheduler=None, seed=1, imu_grade=None, progress=print):
    """``runs`` seeds (``seed``, ``seed`` + 1, …) of ``scenario`` on Dask; writes ``out`` and returns the statistics."""
    from vanpos.batch import _client, check_workers
    from vanpos.sim import load_scenario

    check_workers(workers)
    if runs < 2:
        raise VanposInputError(f"expected at least 2 runs, got {runs}", field="--runs")
    load_scenario(scenario)  # a bad scenario is an error before any worker starts
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise VanposInputError("expected a folder for the output, got a file", out, field="--out")
    started = time.perf_counter()
    client, cluster = _client(scheduler, workers)
    results, failed = [], []
    try:
        from distributed import as_completed

        futures = {client.submit(one_run, str(scenario), seed + i, imu_grade, pure=False): seed + i for i in range(runs)}
        for future in as_completed(futures):
            try:
                results.append(future.result())
            except Exception as exc:  # noqa: BLE001 - a run that failed is counted and said
                failed.append({"seed": futures[future], "error": f"{type(exc).__name__}: {exc}"})
            progress(f"[{len(results) + len(failed)}/{runs}] runs done ({len(failed)} failed)")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if len(results) < 2:
        raise VanposInputError(f"fewer than 2 runs succeeded: {failed[:3]}")
    results.sort(key=lambda r: len(r[0]))
    stats, table = summarise(results)
    stats.update({"scenario": str(scenario), "imu_grade": imu_grade, "first_seed": seed, "failed": failed,
                  "wall_time_s": time.perf_counter() - started})
    write_outputs(out, stats, table)
    return stats


def write_outputs(out, stats, table):
    """``montecarlo.json``, ``nees.csv``, ``report.html`` and (with matplotlib) ``nees.png`` in ``out``."""
    from vanpos.io.atomic import atomic_open

    out.mkdir(parents=True, exist_ok=True)
    with atomic_open(out / "montecarlo.json") as handle:
        json.dump(stats, handle, indent=1)
    keys = ["t", "forward_position", "forward_attitude", "smoothed_position", "smoothed_attitude"]
    with atomic_open(out / "nees.csv") as handle:
        handle.write("t_s," + ",".join(f"nees_{k}" for k in keys[1:]) + ",band_low,band_high\n")
        low, high = stats["band"]
        for row in zip(*(table[k] for k in keys)):
            handle.write(",".join(f"{v:.4f}" for v in row) + f",{low:.4f},{high:.4f}\n")
    _report(out / "report.html", stats, table)
    try:
        _png(out / "nees.png", stats, table)
    except VanposInputError:
        pass


def format_summary(stats):
    """The printed lines."""
    low, high = stats["band"]
    lines = [f"{stats['runs']} runs of {stats['scenario']}, {stats['epochs']} epochs each; the mean NEES of an "
             f"honest filter lies in [{low:.2f}, {high:.2f}] ({BAND:.0%}) with mean 3"]
    for kind in ("forward", "smoothed"):
        for block in ("position", "attitude"):
            e = stats[kind][block]
            lines.append(f"  {kind:<9}{block:<9} mean NEES {e['mean_nees']:5.2f}; inside the band {e['inside_band']:.1%} "
                         f"of the epochs (above {e['above_band']:.1%}, below {e['below_band']:.1%})")
        lines.append(f"  {kind:<9}inside ±3σ: " + ", ".join(f"{c} {v:.3f}" for c, v in stats[kind]["inside_3sd"].items()))
    return "\n".join(lines)


def _report(path, stats, table):
    from vanpos.report.page import Page, line

    page = Page(f"vanpos montecarlo: {stats['scenario']}")
    page.pre(format_summary(stats))
    low, high = stats["band"]
    for kind in ("forward", "smoothed"):
        traces = [line(table["t"], table[f"{kind}_{b}"], f"{b} NEES") for b in ("position", "attitude")]
        traces += [line(table["t"][[0, -1]], [v, v], name, line={"dash": "dash", "color": "#888"})
                   for v, name in ((low, f"{BAND:.0%} band"), (high, f"{BAND:.0%} band "))]
        page.figure(traces, {"title": f"{kind}: mean NEES over {stats['runs']} runs",
                             "xaxis": {"title": "time from the end of the alignment [s]"},
                             "yaxis": {"title": "NEES (3 dof)"}, "hovermode": "x unified"})
    page.write(path)


def _png(path, stats, table):
    from vanpos.io.atomic import atomic_open
    from vanpos.report.plots import _pyplot

    plt = _pyplot()
    low, high = stats["band"]
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for ax, kind in zip(axes, ("forward", "smoothed")):
        for block in ("position", "attitude"):
            ax.plot(table["t"], table[f"{kind}_{block}"], lw=0.8, label=f"{block} NEES")
        ax.axhspan(low, high, color="0.85", label=f"{BAND:.0%} band, {stats['runs']} runs")
        ax.axhline(3.0, color="k", lw=0.5)
        ax.set_ylabel(f"{kind}: mean NEES")
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time from the end of the alignment [s]")
    fig.suptitle(f"{stats['scenario']}: mean NEES of {stats['runs']} runs (3 if honest)")
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.92, hspace=0.15)
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=80)
    plt.close(fig)
