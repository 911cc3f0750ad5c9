"""Where one ``vanpos process`` of the shared real drive spends its time: stamps around its phases.

Run: ``python bench/drive_phases.py [--report] [--runs 3]``. Not a test: it prints figures. Each run is
``vanpos.process.process_file`` in a fresh interpreter (as the CLI runs it, forks included), with the
functions below wrapped to stamp their start and end, milliseconds from the interpreter's start: the
reading (in a forked process beside numba's start where numba must start, here where the ahead-of-time
module serves the filter), the compiled code's start, the alignment and every forward pass (the compiled
kernel's time apart from the Python between its chunks), the smoothers (with the wait for the gains made
during the pass, ``GainsAhead.settle``), the files, and each compiled function's first call and who served
it (the ahead-of-time module, :mod:`vanpos.aot`, or numba: loading it from its cache, or compiling it on a
first run). ``VANPOS_AOT=0`` in the environment runs numba only. The wrapping itself costs a few
milliseconds; compare runs of this bench with each other, and whole runs with ``bench/process_drive.py``.
"""

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from shared_drive import drive_project

CHILD = r"""
import sys, threading, time
T0 = time.perf_counter()
import vanpos.process as vp

events = []  # (start s, duration s, label)


def wrap(owner, name, label):
    real = getattr(owner, name)

    def stamped(*args, **kwargs):
        start = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            events.append((start - T0, time.perf_counter() - start, label))

    setattr(owner, name, stamped)


kernel_time = []


def compiled_started():
    import vanpos.filter.alignment as fa
    import vanpos.filter.forward as ff
    import vanpos.filter.integration as fi
    import vanpos.filter.smoother as fs
    from vanpos import numba_cache

    real_kernel = ff.kernel.run_forward

    def kernel(*args):
        start = time.perf_counter()
        try:
            return real_kernel(*args)
        finally:
            kernel_time[-1] += time.perf_counter() - start

    ff.kernel.run_forward = kernel
    for owner in (fi, fa):
        real_pass = owner.run_forward

        def one_pass(*args, _real=real_pass, **kwargs):
            kernel_time.append(0.0)
            start = time.perf_counter()
            try:
                return _real(*args, **kwargs)
            finally:
                events.append((start - T0, time.perf_counter() - start,
                               f"forward pass (compiled kernel {kernel_time[-1] * 1e3:.0f} ms)"))

        owner.run_forward = one_pass
    wrap(fs, "smooth_epoch_parts", "smoother")
    wrap(fs.GainsAhead, "settle", "  waiting for the pass's gains (settle)")
    wrap(ff.WholeSource, "__init__", "a trajectory made whole")
    real_call = numba_cache.Compiled.__call__
    seen = set()

    def first_call(self, *args, **kwargs):
        if self.qualified in seen:
            return real_call(self, *args, **kwargs)
        seen.add(self.qualified)
        start = time.perf_counter()
        try:
            return real_call(self, *args, **kwargs)
        finally:
            where = threading.current_thread().name
            served = "numba" if self._dispatcher is not None else "ahead of time"
            events.append((start - T0, time.perf_counter() - start,
                           f"  compiled {self.__name__}: first call, {served}"
                           + ("" if where == "MainThread" else f" ({where})")))

    numba_cache.Compiled.__call__ = first_call


events.append((time.perf_counter() - T0, 0.0, "vanpos.process imported"))
wrap(vp, "_read_beside", "inputs read here, or their reader forked")
real_start = vp._start_compiled


def start_compiled():
    events.append((time.perf_counter() - T0, 0.0, "the filter's modules imported"))
    compiled_started()
    start = time.perf_counter()
    real_start()
    events.append((start - T0, time.perf_counter() - start,
                   "compiled code's start (numba's import and registries, or the ahead-of-time module)"))


vp._start_compiled = start_compiled
wrap(vp, "detect_stops", "stops found")
wrap(vp, "doubtful_periods", "doubtful periods")
wrap(vp, "write_products", "final trajectory's files")
vp.process_file(sys.argv[1], sys.argv[2], progress=lambda line: events.append((time.perf_counter() - T0, 0.0, line)))
events.append((time.perf_counter() - T0, 0.0, "done"))
for start, length, label in sorted(events):
    print(f"{start * 1e3:8.1f} {length * 1e3:8.1f}  {label}")
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", action="store_true", help="with the report (default: output.report = false)")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        config = drive_project(tmp / "drive.toml", report=args.report)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        for k in range(args.runs + 1):  # the first run warms the caches and is not shown
            done = subprocess.run([sys.executable, "-c", CHILD, str(config), str(tmp / f"out{k}")], env=env,
                                  capture_output=True, text=True)
            if done.returncode:
                sys.exit(done.stderr)
            if k:
                print(f"run {k} ({'every output' if args.report else 'no report'}): start ms, length ms, what")
                print(done.stdout)


if __name__ == "__main__":
    main()
