"""Throughput of the compiled strapdown mechanization: IMU samples per second (warm), peak memory.

Run: ``python bench/mechanization.py [--hours 1] [--rate 200]``. Not a test: it prints figures.
"""

import argparse
import resource
import time

import numpy as np

from vanpos import earth
from vanpos.containers import ImuData
from vanpos.ins import mechanize
from vanpos.ins.strapdown import initial_state, integrate_states


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    n = int(args.hours * 3600 * args.rate) + 1
    dt = 1.0 / args.rate
    rng = np.random.default_rng(0)
    lla0 = np.array([0.7, -1.8, 1600.0])
    # A level van near rest with noisy increments: the work per sample does not depend on the values.
    dtheta = earth.rate_n(lla0[0]) * dt + rng.normal(0, 1e-4, (n, 3))
    dv = np.array([0.0, 0.0, -earth.gravity(lla0[0], lla0[2]) * dt]) + rng.normal(0, 1e-3, (n, 3))
    imu = ImuData(1e9 + np.arange(n) * dt, dtheta, dv)
    state0 = initial_state(lla0, np.zeros(3), np.zeros(3))

    start = time.perf_counter()
    integrate_states(imu.time[:100], imu.dtheta_b[:100], imu.dv_b[:100], state0)
    first_call = time.perf_counter() - start

    kernel = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        integrate_states(imu.time, imu.dtheta_b, imu.dv_b, state0)
        kernel.append(time.perf_counter() - start)
    start = time.perf_counter()
    mechanize(imu, lla0, np.zeros(3), np.zeros(3))
    full = time.perf_counter() - start
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    best = min(kernel)
    print(f"samples: {n} ({args.hours:g} h at {args.rate:g} Hz)")
    print(f"first call (load from cache or compile): {first_call:.2f} s")
    print(f"kernel, warm: best {best:.3f} s of {args.repeat} -> {n / best / 1e6:.2f} million samples/s (one core)")
    print(f"mechanize() incl. Euler angles and containers: {full:.3f} s -> {n / full / 1e6:.2f} million samples/s")
    print(f"peak memory (max RSS): {peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
