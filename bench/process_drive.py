"""Wall time and peak memory of ``vanpos process examples/drive_0708.toml`` on the shared real drive.

Run: ``python bench/process_drive.py [--runs 5] [--numba | --both]``. Not a test: it prints figures. Each
run is a fresh ``vanpos process`` in a subprocess (imports included, as a user would time it), warm (a first
run fills numba's cache and asks for the ahead-of-time module, whose build is waited for, and a second loads
it; neither is counted); once with every output, once with ``output.report = false`` (no plots), once with
the 11 outage windows of the issue. By default the runs are served by the ahead-of-time module
(:mod:`vanpos.aot`) as a user's runs are once it is built; ``--numba`` runs them with ``VANPOS_AOT=0`` (numba
only, as every run was before it), ``--both`` interleaves the two. Each line says who served the run's
compiled calls (its log's ``compiled``). Peak memory is the child's max RSS. ``--kfgins PATH``: a KF-GINS binary
run on the same drive in the same rotation (:mod:`kfgins_reference`), the reference program the target was set
against; its median and the per-round ratio tell how fast the machine was while vanpos was timed.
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


def one(config, out, extra=(), numba_only=False):
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    env = {**os.environ, "VANPOS_AOT": "0" if numba_only else "1"}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "vanpos.cli", "process", str(config), "--out", str(out), *extra],
                          capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode:
        sys.exit(done.stderr)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    log = json.loads((Path(out) / "log.json").read_text())
    return wall, max(peak, before) / 1024.0, log


def wait_for_build():
    """Wait while a build of the ahead-of-time module runs (:func:`vanpos.aot.request_build`); a lock its
    builder left behind when killed does not hold the bench up."""
    from vanpos import aot

    while aot.build_under_way():
        time.sleep(0.5)


def served(log):
    compiled = log.get("compiled") or {}
    aot, numba = len(compiled.get("ahead_of_time", [])), len(compiled.get("numba", []))
    return "ahead of time" if aot and not numba else "numba" if numba and not aot else f"{aot} ahead of time, {numba} numba"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--kfgins", type=Path, help="a KF-GINS binary, timed in the same rotation (see kfgins_reference)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--numba", action="store_true", help="numba only (VANPOS_AOT=0)")
    group.add_argument("--both", action="store_true", help="the ahead-of-time module and numba only, interleaved")
    args = parser.parse_args()
    modes = (False, True) if args.both else (args.numba,)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        no_report = drive_project(tmp / "no_report.toml", report=False)
        one(EXAMPLE, tmp / "warm")
        wait_for_build()
        one(EXAMPLE, tmp / "warm2")
        kfgins = None
        if args.kfgins:
            import kfgins_reference

            kfgins = kfgins_reference.write_inputs(EXAMPLE, tmp / "warm2", tmp / "kfgins")
            kfgins_reference.run(args.kfgins, kfgins)  # warm: its inputs in the page cache
        reference = []
        print(f"vanpos process examples/drive_0708.toml, {args.runs} warm runs each (fresh process, the kinds "
              "in turn, so that the machine's drift from minute to minute falls on each alike):")
        kinds = [(f"{label}{', numba only' if numba_only else ''}", config, extra, numba_only)
                 for label, config, extra in (("every output", EXAMPLE, ()),
                                              ("no report (output.report = false)", no_report, ()),
                                              ("every output, 11 outages", EXAMPLE, ("--outages", OUTAGES)))
                 for numba_only in modes]
        runs = {label: [] for label, _, _, _ in kinds}
        for k in range(args.runs):
            for label, config, extra, numba_only in kinds:
                runs[label].append(one(config, tmp / f"run{k}", extra, numba_only))
            if kfgins:
                start = time.perf_counter()
                kfgins_reference.run(args.kfgins, kfgins)
                reference.append(time.perf_counter() - start)
        for label, _, _, _ in kinds:
            walls = [wall for wall, _, _ in runs[label]]
            inner = [log["wall_time_s"] for _, _, log in runs[label]]
            peak = runs[label][-1][1]
            med = {key: statistics.median(x[key] for x in inner) for key in inner[0]}
            by = sorted({served(log) for _, _, log in runs[label]})
            print(f"  {label}: wall min {min(walls):.2f} s, median {statistics.median(walls):.2f} s; inside: read "
                  f"{med['read']:.2f} s, filter + smoother {med['filter_and_smoother']:.2f} s, "
                  f"write {med['write']:.2f} s; peak RSS {peak:.0f} MiB (largest child so far); compiled code: "
                  f"{' / '.join(by)}")
        if reference:
            label = next(label for label, config, _, _ in kinds if config == no_report)  # with --both: served ahead of time
            ratio = [wall / ref for (wall, _, _), ref in zip(runs[label], reference)]
            print(f"  KF-GINS ({args.kfgins.name}, forward only, its three output files), in the same rotation: wall "
                  f"min {min(reference):.2f} s, median {statistics.median(reference):.2f} s; vanpos with no report "
                  f"against it, round by round: median {statistics.median(ratio):.2f}x "
                  f"({min(ratio):.2f}-{max(ratio):.2f})")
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
