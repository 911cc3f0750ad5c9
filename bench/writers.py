"""Throughput of the trajectory writers: one hour of 200 Hz samples (720 000) as the trajectory CSV, the SBET and
its smrmsg, the KF-GINS navigation file and (with pyarrow) Parquet.

Run: ``python bench/writers.py [--samples N]``. Not a test: it prints the best of three warm runs per writer (the
first call loads the compiled formatter). Synthetic values of a car's magnitudes; the files go to a temporary
folder.
"""

import argparse
import importlib.util
import tempfile
import time
from pathlib import Path

import numpy as np

from vanpos.containers import Trajectory
from vanpos.io.kfgins import write_kfgins_nav
from vanpos.io.sbet import write_sbet, write_smrmsg
from vanpos.io.trajectory_csv import write_trajectory_csv


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=720_000)
    args = parser.parse_args()
    n = args.samples
    rng = np.random.default_rng(0)
    lla = np.column_stack([np.radians(36.0 + rng.normal(0, 0.01, n)), np.radians(127.0 + rng.normal(0, 0.01, n)),
                           rng.normal(70.0, 5.0, n)])
    traj = Trajectory(2374 * 604800.0 + 243000.0 + np.arange(n) * 0.005, lla, rng.normal(0, 10, (n, 3)),
                      rng.uniform(-3, 3, (n, 3)), rng.uniform(0, 1, (n, 3)), rng.uniform(0, 1, (n, 3)),
                      rng.uniform(0, 0.01, (n, 3)))
    accel, rate = rng.normal(0, 1, (n, 3)), rng.normal(0, 0.1, (n, 3))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        jobs = {"trajectory CSV": lambda: write_trajectory_csv(out / "t.csv", traj),
                "SBET": lambda: write_sbet(out / "t.sbet", traj, accel, rate),
                "smrmsg": lambda: write_smrmsg(out / "t_smrmsg.out", traj),
                "KF-GINS nav": lambda: write_kfgins_nav(out / "t.nav", traj)}
        if importlib.util.find_spec("pyarrow") is not None:
            from vanpos.io.trajectory_csv import TrajectoryParquetWriter

            def parquet():
                with TrajectoryParquetWriter(out / "t.parquet") as writer:
                    writer.write(traj)

            jobs["Parquet"] = parquet
        print(f"{n} samples:")
        for name, job in jobs.items():
            job()
            best = min(_timed(job) for _ in range(3))
            print(f"  {name:15s} {best:6.2f} s")


def _timed(job):
    start = time.perf_counter()
    job()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
