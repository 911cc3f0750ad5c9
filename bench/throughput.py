"""Throughput of the whole integration: one hour of 200 Hz IMU, 1 Hz GNSS position + velocity.

Run: ``python bench/throughput.py [--hours 1] [--rate 200]``. Not a test: it prints figures.

The data are the 4s-van scenario lengthened to the requested duration (more laps of the rectangle),
simulated once and cached as ``.npz`` in the temp folder; the processing is then timed in a fresh
process so that its peak memory is the processing's own: alignment + forward ``full21`` (+ GNSS
error + misalignment blocks, as ``vanpos demo`` runs it) + RTS smoother, warm (a first short run
fills numba's cache), then the same with the plain 21 states and with the paper's 19.
"""

import argparse
import hashlib
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LAP = """
[[segment]]
type = "cruise"
duration_s = 50.0
[[segment]]
type = "turn"
angle_deg = 90.0
duration_s = 10.0
[[segment]]
type = "cruise"
duration_s = 30.0
[[segment]]
type = "turn"
angle_deg = 90.0
duration_s = 10.0
"""


def scenario_text(hours):
    from importlib.resources import files

    text = (files("vanpos.sim") / "scenarios" / "4s-van.toml").read_text()
    head = text[:text.index("[[segment]]")]
    laps = max(1, int(round((hours * 3600.0 - 430.0) / 200.0)))
    final = hours * 3600.0 - 250.0 - laps * 200.0
    segments = ('[[segment]]\ntype = "static"\nduration_s = 230.0\n[[segment]]\ntype = "accelerate"\n'
                'speed_mps = 10.0\nduration_s = 10.0\n' + LAP * (2 * laps) +
                f'[[segment]]\ntype = "stop"\nduration_s = 10.0\n[[segment]]\ntype = "static"\n'
                f'duration_s = {max(final, 20.0)}\n')
    return head + segments


def make_data(hours, rate, path):
    from vanpos.sim import parse_scenario, simulate

    scenario = parse_scenario(scenario_text(hours), path="bench.toml")
    started = time.perf_counter()
    ds = simulate(scenario, np.random.default_rng(1), imu_rate_hz=rate)
    g = {name: ds.gnss[name] for name in ("primary", "secondary")}
    fields = ("time", "lla", "cov_ned", "v_n", "cov_v_ned")
    np.savez(path, time=ds.imu.time, dtheta=ds.imu.dtheta_b, dv=ds.imu.dv_b,
             **{f"{n}_{k}": getattr(s, k) for n, s in g.items() for k in fields})
    print(f"simulated {len(ds.imu)} IMU samples in {time.perf_counter() - started:.1f} s -> {path}")


def process(path):
    from vanpos.containers import GnssSolution, ImuData
    from vanpos.filter.integration import IntegrationOptions, integrate
    from vanpos.filter.noise import GnssErrorModel
    from vanpos.filter.options import FilterOptions
    from vanpos.sim import parse_scenario
    from vanpos.simulated import filter_inputs

    data = np.load(path)
    imu = ImuData(data["time"], data["dtheta"], data["dv"])
    scenario = parse_scenario(scenario_text(float(os.environ["BENCH_HOURS"])), path="bench.toml")
    gnss = {a.name: GnssSolution(*(data[f"{a.name}_{k}"] for k in ("time", "lla", "cov_ned", "v_n", "cov_v_ned")))
            for a in scenario.gnss.antennas}
    inputs = filter_inputs(scenario, gnss, imu.time[0], imu.rate_hz, imu_grade="vg600ca")
    antennas, noise, windows = inputs.antennas, inputs.noise, inputs.static_windows
    gnss_error = GnssErrorModel((0.1, 0.1, 0.2), 60.0)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    # warm-up on the first minutes (fills / loads numba's cache)
    short = ImuData(imu.time[:int(300 * imu.rate_hz)], imu.dtheta_b[:int(300 * imu.rate_hz)],
                    imu.dv_b[:int(300 * imu.rate_hz)])
    started = time.perf_counter()
    integrate(short, antennas, windows[:1], noise, IntegrationOptions(FilterOptions("full21", gnss_error, True)))
    print(f"  first call (numba cache load or compile) on 300 s: {time.perf_counter() - started:.2f} s")

    from vanpos.filter.smoother import smooth

    configs = {"full": ("full21 + gnss + misalignment (36 states)", "full21", gnss_error, True),
               "plain": ("full21 (21 states)", "full21", None, False),
               "paper": ("paper19 (19 states)", "paper19", None, False)}
    for label, layout, gerr, mis in [configs[os.environ["BENCH_CONFIG"]]]:
        started = time.perf_counter()
        result = integrate(imu, antennas, windows, noise,
                           IntegrationOptions(FilterOptions(layout, gerr, misalignment=mis), smoother=False))
        forward = time.perf_counter() - started
        started = time.perf_counter()
        smooth(result.forward)
        smoother = time.perf_counter() - started
        total = forward + smoother
        print(f"{label}: alignment + forward {forward:.2f} s, smoother {smoother:.2f} s, total {total:.2f} s "
              f"= {len(imu) / total / 1e6:.2f} M IMU samples/s ({len(result.forward.epoch_k)} epochs)")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"  peak RSS {peak:.0f} MiB (after loading the data: {rss0:.0f} MiB)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--process", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.process:
        process(args.process)
        return
    key = hashlib.sha1(f"{args.hours}-{args.rate}-{scenario_text(args.hours)}".encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"vanpos-bench-{key}.npz"
    if not path.exists():
        make_data(args.hours, args.rate, path)
    print(f"{args.hours:g} h at {args.rate:g} Hz IMU, 1 Hz GNSS position + velocity (data: {path})")
    for config in ("full", "plain", "paper"):  # one fresh process each: its peak memory is its own
        env = dict(os.environ, BENCH_HOURS=str(args.hours), BENCH_CONFIG=config)
        subprocess.run([sys.executable, __file__, "--process", str(path)], check=True, env=env)


if __name__ == "__main__":
    main()
