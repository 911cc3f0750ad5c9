"""Wall time and peak memory of ``vanpos process examples/drive_0708.toml`` on the shared real drive.

Run: ``python bench/process_drive.py [--runs 5]``. Not a test: it prints figures. Each run is a fresh
``vanpos process`` in a subprocess (imports included, as a user would time it), warm (a first run
fills numba's cache and is not counted); once with every output, once with ``output.report = false``
(no plots), once with the 11 outage windows of the issue. Peak memory is the child's max RSS.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from shared_drive import EXAMPLE, drive_project
OUTAGES = ",".join(f"{243298.499 + 45 * i:.3f}:{243313.249 + 45 * i:.3f}" for i in range(11))


def one(config, out, extra=()):
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "vanpos.cli", "process", str(config), "--out", str(out), *extra],
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode:
        sys.exit(done.stderr)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    log = json.loads((Path(out) / "log.json").read_text())
    return wall, max(peak, before) / 1024.0, log


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        no_report = drive_project(tmp / "no_report.toml", report=False)
        one(EXAMPLE, tmp / "warm")
        print(f"vanpos process examples/drive_0708.toml, {args.runs} warm runs each (fresh process, the three kinds "
              "in turn, so that the machine's drift from minute to minute falls on each alike):")
        kinds = (("every output", EXAMPLE, ()), ("no report (output.report = false)", no_report, ()),
                 ("every output, 11 outages", EXAMPLE, ("--outages", OUTAGES)))
        runs = {label: [] for label, _, _ in kinds}
        for k in range(args.runs):
            for label, config, extra in kinds:
                runs[label].append(one(config, tmp / f"run{k}", extra))
        for label, _, _ in kinds:
            walls = [wall for wall, _, _ in runs[label]]
            inner = [log["wall_time_s"] for _, _, log in runs[label]]
            peak = runs[label][-1][1]
            med = {key: statistics.median(x[key] for x in inner) for key in inner[0]}
            print(f"  {label}: wall min {min(walls):.2f} s, median {statistics.median(walls):.2f} s; inside: read "
                  f"(beside numba's start) {med['read']:.2f} s, filter + smoother {med['filter_and_smoother']:.2f} s, "
                  f"write {med['write']:.2f} s; peak RSS {peak:.0f} MiB (largest child so far)")
    print(f"machine: {os.cpu_count()} cores; {bytecode()}")


def bytecode():
    """Whether the runs import vanpos from cached bytecode: an editable install under PYTHONDONTWRITEBYTECODE
    compiles every vanpos module from source in every run (0.13 s of the drive's here: 1.97 -> 1.84 s, median of
    8 interleaved runs), which ``pip install .`` (its .pyc written at install) does not."""
    import importlib.util

    spec = importlib.util.find_spec("vanpos.filter.kernel")
    where = Path(spec.origin).parents[2]
    if spec.cached and Path(spec.cached).is_file():
        return f"vanpos from {where}, its bytecode cached"
    return (f"vanpos from {where} WITHOUT cached bytecode: every run compiled vanpos's sources"
            + (" (PYTHONDONTWRITEBYTECODE is set)" if sys.flags.dont_write_bytecode else ""))


if __name__ == "__main__":
    main()
