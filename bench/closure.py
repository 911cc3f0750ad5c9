"""Noiseless closure of the mechanization on a scenario: the ideal IMU integrated from the true initial
state, largest position and attitude error against the continuous-time truth, per IMU rate.

Run: ``python bench/closure.py [--scenario 4s-van] [--rates 50 100 200]``. Not a test: it prints figures
(the test suite asserts the bounds).
"""

import argparse

import numpy as np

from vanpos.geodesy import lla_difference_ned
from vanpos.ins import mechanize
from vanpos.rotation import attitude_error
from vanpos.sim import load_scenario
from vanpos.sim.dataset import imu_sample_times


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4s-van")
    parser.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0, 200.0])
    args = parser.parse_args()
    motion = load_scenario(args.scenario).motion()
    print(f"scenario {args.scenario}: {motion.duration:.0f} s")
    for rate in args.rates:
        t = imu_sample_times(motion.duration, rate)
        truth = motion.trajectory(t)
        nav = mechanize(motion.ideal_imu(t), truth.lla[0], truth.v_n[0], truth.rph[0])
        pos = np.linalg.norm(lla_difference_ned(nav.lla, truth.lla), axis=1)
        att = np.abs(np.degrees(attitude_error(nav.rph, truth.rph)))
        print(f"{rate:6.0f} Hz: largest position error {pos.max() * 1e3:.4f} mm (end {pos[-1] * 1e3:.4f} mm), "
              f"largest attitude error roll/pitch/heading {att.max(axis=0)[0]:.1e} / {att.max(axis=0)[1]:.1e} / "
              f"{att.max(axis=0)[2]:.1e} deg")


if __name__ == "__main__":
    main()
