"""Long missions: wall time and peak memory of ``vanpos process`` on simulated 1, 2, 4 and 8 h drives.

Run: ``python bench/long_mission.py [--hours 1 2 4 8] [--work DIR] [--rate 200]``. Not a test: it prints
figures. Each mission is a simulated drive (IMU at ``--rate`` Hz, ``vg600ca`` grade, 1 Hz DGPS, one
antenna: parked 120 s, then rectangles at 15 m/s with a 30 s stop each loop) processed with the
``full21`` layout, the smoother and every output (forward and smoothed CSV, SBET + smrmsg, KML, GeoJSON,
report). The data sets are simulated once into ``--work`` (default ``bench-long-missions/``) and kept.

Peak memory is that of the whole process tree (the CLI and any writer it starts), sampled from
``/proc`` every 20 ms as the sum of the processes' proportional set sizes (a page a forked writer shares
with its parent counted once, not in each); the largest single process of the run's tree (``ru_maxrss`` from
``wait4``) is printed beside it. The phase times are the run's own (``log.json`` -> ``wall_time_s``).
"""

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

LOOP_SEGMENTS = [("cruise", 80.0), ("turn", 8.0), ("cruise", 50.0), ("turn", 8.0), ("cruise", 80.0), ("turn", 8.0),
                 ("cruise", 50.0), ("turn", 8.0), ("stop", 8.0), ("static", 30.0), ("accelerate", 8.0)]
"""One loop of the mission: a rectangle at 15 m/s (right turns of 90 deg), then a 30 s stop."""
LOOP = "".join(f'\n[[segment]]\ntype = "{kind}"\n' + ("angle_deg = 90.0\n" if kind == "turn" else "")
               + ("speed_mps = 15.0\n" if kind == "accelerate" else "") + f"duration_s = {seconds}\n"
               for kind, seconds in LOOP_SEGMENTS)
LOOP_S = sum(seconds for _, seconds in LOOP_SEGMENTS)


def scenario_text(hours, rate_hz):
    loops = max(1, round((hours * 3600.0 - 128.0) / LOOP_S))
    return f"""
name = "long-{hours:g}h"
[start]
gps_week = 2374
gps_tow_s = 100000.0
lat_deg = 36.385
lon_deg = 127.362
h_m = 70.0
heading_deg = 0.0
[imu]
rate_hz = {rate_hz}
grade = "vg600ca"
[gnss]
rate_hz = 1.0
quality = 4
n_sat = 8
sd_white_ned_m = [0.25, 0.25, 0.5]
sd_correlated_ned_m = [0.1, 0.1, 0.2]
correlation_time_s = 60.0
sd_velocity_ned_mps = [0.03, 0.03, 0.05]
[[gnss.antenna]]
name = "primary"
lever_arm_m = [0.0, 0.0, -1.6]
[[segment]]
type = "static"
duration_s = 120.0
[[segment]]
type = "accelerate"
speed_mps = 15.0
duration_s = 8.0
""" + LOOP * loops


def project_text(folder):
    return f"""
[project]
name = "{folder.name}"
[imu]
file = "{folder / 'imu.csv'}"
format = "vanpos"
estimate_time_offset = false
[imu.noise]
preset = "vg600ca"
[[gnss]]
name = "primary"
file = "{folder / 'gnss_primary.pos'}"
lever_arm_m = [0.0, 0.0, -1.6]
[aiding]
nonholonomic = true
[filter]
layout = "full21"
smoother = true
[output]
dir = "{folder / 'out'}"
forward_csv = true
smoothed_csv = true
sbet = true
kml = true
geojson = true
report = true
"""


def make_dataset(work, hours, rate_hz):
    """The mission's folder, simulated first where it is not there: in a process of its own, because the
    simulation's memory (3 GB for 8 h) would stay this one's, and each ``vanpos process`` is forked from this
    process before it runs (its ``ru_maxrss`` would report this process's size as its own)."""
    folder = work / f"long_{hours:g}h_{rate_hz:g}hz"
    if not (folder / "dataset.json").is_file():
        subprocess.run([sys.executable, __file__, "--simulate", "--hours", f"{hours:g}", "--rate", f"{rate_hz:g}",
                        "--work", str(work)], check=True)
    return folder


def simulate_dataset(work, hours, rate_hz):
    folder = work / f"long_{hours:g}h_{rate_hz:g}hz"
    import numpy as np

    from vanpos.sim import parse_scenario, simulate, write_dataset

    start = time.perf_counter()
    scenario = parse_scenario(scenario_text(hours, rate_hz), path=f"long-{hours:g}h.toml")
    write_dataset(simulate(scenario, np.random.default_rng(1), seed=1), folder)
    print(f"  simulated {hours:g} h into {folder} in {time.perf_counter() - start:.0f} s", flush=True)
    return folder


PER_HOUR_BYTES = {"data set": 250e6, "outputs": 460e6, "records": 420e6}
"""[bytes per hour at 200 Hz] a mission's simulated data set and its outputs (their sizes at 8 h here; the outputs
held twice while the new set replaces a previous one), and the filter's records of a long run in temporary files
(``TMPDIR``; from their row sizes: ~10 KB per 10 Hz epoch and 80 B per sample)."""


def disk_shortfall(work, hours, rate_hz):
    """Why a mission of ``hours`` cannot run for want of disk (the folders' free space against
    :data:`PER_HOUR_BYTES`), or None: a full disk would end it part-way (8 h: ~4 GB of outputs)."""
    import shutil
    import tempfile

    scale = hours * rate_hz / 200.0
    folder = work / f"long_{hours:g}h_{rate_hz:g}hz"
    need = {work: (0.0 if (folder / "dataset.json").is_file() else PER_HOUR_BYTES["data set"])
            + 2 * PER_HOUR_BYTES["outputs"]}
    tmp = Path(tempfile.gettempdir())
    same = os.stat(tmp).st_dev == os.stat(work).st_dev
    need[work if same else tmp] = need.get(work if same else tmp, 0.0) + PER_HOUR_BYTES["records"]
    for where, per_hour in need.items():
        free = shutil.disk_usage(where).free
        if free < per_hour * scale:
            return f"needs about {per_hour * scale / 1e9:.1f} GB free in {where}, has {free / 1e9:.1f} GB"
    return None


def _tree_rss(root):
    """Resident memory [bytes] of ``root`` and all its descendants, from /proc."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    fields = handle.read().rsplit(")", 1)[1].split()
                parents[int(entry)] = int(fields[1])  # ppid
            except (OSError, IndexError, ValueError):
                continue
    tree, frontier = {root}, [root]
    while frontier:
        pid = frontier.pop()
        for child, ppid in parents.items():
            if ppid == pid and child not in tree:
                tree.add(child)
                frontier.append(child)
    total = 0
    for pid in tree:
        try:  # proportional set size: pages a forked writer shares with its parent are counted once
            with open(f"/proc/{pid}/smaps_rollup") as handle:
                total += next(int(line.split()[1]) for line in handle if line.startswith("Pss:")) * 1024
        except (OSError, StopIteration, ValueError):
            pass  # a process ending as it is read: its RSS would count the pages it shares twice
    return total


def run(config):
    """(wall [s], peak tree RSS [MiB], max single RSS [MiB], log) of one ``vanpos process``. The single RSS is
    that of the run's own process tree (``wait4``'s usage of it and the writers it waited for), not this
    process's ``RUSAGE_CHILDREN``, which keeps the largest child ever (a mission's simulation, 3 GB for 8 h)."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "vanpos.cli", "process", str(config)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = [0]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _tree_rss(proc.pid))
            done.wait(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    err = []
    reader = threading.Thread(target=lambda: err.append(proc.stderr.read()), daemon=True)
    reader.start()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    done.set()
    sampler.join()
    reader.join()
    if proc.returncode:
        sys.exit(err[0])
    single = usage.ru_maxrss / 1024.0
    log = json.loads((Path(config).parent / "out" / "log.json").read_text())
    return wall, peak[0] / 2**20, single, log


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--rate", type=float, default=200.0, help="IMU rate [Hz]")
    parser.add_argument("--work", type=Path, default=Path("bench-long-missions"))
    parser.add_argument("--simulate", action="store_true", help="only simulate the missions' data sets")
    args = parser.parse_args()
    args.work = args.work.resolve()  # the project file names its data absolutely
    args.work.mkdir(parents=True, exist_ok=True)
    if args.simulate:
        for hours in args.hours:
            simulate_dataset(args.work, hours, args.rate)
        return
    print(f"vanpos process on simulated missions, IMU {args.rate:g} Hz, 1 Hz GNSS, full21, smoother, every output")
    print(f"{'hours':>6} {'wall s':>8} {'read':>7} {'filter':>7} {'write':>7} {'tree MiB':>9} {'max proc':>9} "
          f"{'outputs MB':>10}")
    for hours in args.hours:
        short = disk_shortfall(args.work, hours, args.rate)
        if short:
            print(f"{hours:6g}  skipped: {short}", flush=True)
            continue
        folder = make_dataset(args.work, hours, args.rate)
        config = folder / "project.toml"
        config.write_text(project_text(folder))
        wall, tree, single, log = run(config)
        phases = log["wall_time_s"]
        size = sum(f.stat().st_size for f in (folder / "out").iterdir() if f.is_file()) / 1e6
        print(f"{hours:6g} {wall:8.1f} {phases['read']:7.1f} {phases['filter_and_smoother']:7.1f} "
              f"{phases['write']:7.1f} {tree:9.0f} {single:9.0f} {size:10.0f}", flush=True)


if __name__ == "__main__":
    main()
