"""`vanpos batch` on this machine: 8 simulated 10-minute drives on 1 worker and on 2, and the same batch
through a separately started `dask scheduler` + `dask worker` processes on localhost (started for its own
runs only, and warm: a local cluster's workers start with each batch, and pay their imports and the loading of
the compiled code on their first drive).

Run: ``python bench/batch.py [--drives 8] [--repeat 2]``. Not a test: it prints figures. Each batch is a
fresh `vanpos batch --force` in a subprocess (cluster start included, as a user times it), repeated and
interleaved (1 worker, 2 workers, scheduler); the process tree's memory is sampled every 0.1 s (psutil,
which distributed brings): the peak RSS of each worker process and of the whole tree.
"""

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TEN_MINUTES = """
[[segment]]
type = "cruise"
duration_s = 40.0
[[segment]]
type = "turn"
angle_deg = 90.0
duration_s = 10.0
[[segment]]
type = "cruise"
duration_s = 40.0
[[segment]]
type = "turn"
angle_deg = -90.0
duration_s = 10.0
""" * 3
"""Segments inserted into short-van's (5 min) before its final stop: about 10 minutes in all."""


def make_drives(folder, n, imu_rate_hz=None):
    from tests.conftest import SHORT_VAN_SCENARIO
    from tests.test_process import ODOMETER, project_text
    from vanpos.sim import parse_scenario, simulate, write_dataset

    stop = SHORT_VAN_SCENARIO.rindex('[[segment]]\ntype = "stop"')
    text = SHORT_VAN_SCENARIO[:stop] + TEN_MINUTES.lstrip("\n") + SHORT_VAN_SCENARIO[stop:]
    scenario = parse_scenario(text + ODOMETER, path="ten-minutes.toml")
    projects = folder / "projects"
    projects.mkdir(parents=True)
    for i in range(n):
        ds = simulate(scenario, np.random.default_rng(500 + i), imu_rate_hz=imu_rate_hz, seed=500 + i)
        data = write_dataset(ds, folder / f"data{i}")
        (projects / f"van{i}.toml").write_text(project_text(data).replace('name = "sim"', f'name = "van{i}"'))
    return projects, float(ds.truth.time[-1] - ds.truth.time[0])


def watch(proc, interval=0.1):
    """Run until ``proc`` ends; returns (peak RSS of the tree, {pid: peak RSS} of its processes) [bytes]."""
    peak_tree, peaks = 0, {}
    root = psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            procs = [root] + root.children(recursive=True)
        except psutil.NoSuchProcess:
            break
        total = 0
        for p in procs:
            try:
                rss = p.memory_info().rss
                name = " ".join(p.cmdline()[-3:]) if p.pid != root.pid else "vanpos batch (client)"
            except psutil.Error:
                continue
            total += rss
            key = (p.pid, name)
            peaks[key] = max(peaks.get(key, 0), rss)
        peak_tree = max(peak_tree, total)
        time.sleep(interval)
    return peak_tree, peaks


def batch(projects, out, extra):
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "vanpos.cli", "batch", str(projects), "--out", str(out), "--force",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tree, peaks = watch(proc)
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"vanpos batch failed:\n{stdout}\n{stderr}")
    import json

    timing = json.loads((out / "batch.json").read_text())
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # every descendant reaped: the workers, their writers
    timing["cores_busy"] = (after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) / wall
    return wall, tree, peaks, timing


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_external(workers):
    """A `dask scheduler` and ``workers`` `dask worker` processes (one thread each) on localhost."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    time.sleep(2.0)
    procs = [scheduler] + [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                             "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
                           for _ in range(workers)]
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(workers, timeout=60)
    return address, procs


SPIN = "s = 0\nfor i in range(25_000_000):\n    s += i * i\n"


def machine_scaling(repeat=3):
    """How much faster two independent CPU-bound processes finish than the two in turn, on this machine: the
    ceiling of any 2-worker speed-up (below 2 on a VM whose cores are shared)."""
    def spin(n):
        start = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - start

    one = statistics.median(spin(1) for _ in range(repeat))
    two = statistics.median(spin(2) for _ in range(repeat))
    return 2.0 * one / two


def worker_peaks(peaks):
    return [rss for (pid, name), rss in peaks.items() if "spawn" in name or "multiprocessing" in name
            or "dask_worker" in name or "worker" in name]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--imu-rate", type=float, default=None, help="IMU rate [Hz] (default the scenario's 50)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        projects, span = make_drives(tmp, args.drives, args.imu_rate)
        print(f"{args.drives} simulated drives of {span / 60:.1f} min (short-van's sensors, IMU at "
              f"{args.imu_rate or 50:g} Hz, 1 Hz GNSS, odometer); machine: {os.cpu_count()} cores")
        results = {"1 worker": [], "2 workers": [], "external scheduler + 2 workers": []}
        batch(projects, tmp / "warm", ["--workers", "1"])  # numba's cache filled once, not counted
        for r in range(args.repeat):
            for label, extra in (("1 worker", ["--workers", "1"]), ("2 workers", ["--workers", "2"])):
                results[label].append(batch(projects, tmp / f"out-{r}-{label.split()[0]}", extra))
            # the external cluster runs only for its own batch: idle, its processes (scheduler, nannies,
            # workers) take ~14 % of a core (heartbeats), which the local runs' workers would lose. Its workers
            # are warm from the second batch on (imports and compiled code loaded): one warm-up batch first,
            # not counted
            address, external = start_external(2)
            try:
                batch(projects, tmp / f"warm-{r}", ["--scheduler", address])
                results["external scheduler + 2 workers"].append(batch(projects, tmp / f"out-{r}-external",
                                                                       ["--scheduler", address]))
            finally:
                for p in external:
                    p.terminate()
                for p in external:
                    p.wait(20)
        walls = {k: statistics.median(r[0] for r in v) for k, v in results.items()}
        drives = {k: statistics.median(r[3]["drives_s"] for r in v) for k, v in results.items()}
        for label, runs in results.items():
            tree = max(r[1] for r in runs)
            per_worker = [max(worker_peaks(r[2]), default=0) for r in runs]
            print(f"  {label:<32} wall median {walls[label]:6.2f} s (runs {', '.join(f'{r[0]:.2f}' for r in runs)}); "
                  f"cluster ready in {statistics.median(r[3]['cluster_start_s'] for r in runs):.2f} s, drives "
                  f"{drives[label]:.2f} s; CPU {statistics.median(r[3]['cores_busy'] for r in runs):.2f} cores busy; "
                  f"peak RSS of the tree {tree / 2**20:.0f} MiB"
                  + (f", largest worker process {max(per_worker) / 2**20:.0f} MiB" if any(per_worker) else
                     " (the external workers are outside this tree)"))
        print(f"  speed-up 2 workers / 1 worker: wall {walls['1 worker'] / walls['2 workers']:.2f}x, drives phase "
              f"{drives['1 worker'] / drives['2 workers']:.2f}x; external scheduler / local, drives phase: "
              f"{drives['external scheduler + 2 workers'] / drives['2 workers']:.2f}")
        print(f"  per drive on 1 worker: {drives['1 worker'] / args.drives:.2f} s")
        print(f"  this machine: two CPU-bound processes at once finish {machine_scaling():.2f}x faster than in turn "
              "(the ceiling of a 2-worker speed-up here)")


if __name__ == "__main__":
    main()
