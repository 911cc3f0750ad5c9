"""A whole simulated data set: truth, ideal and corrupted IMU, GNSS antennas, odometer; files in, files out.

``write_dataset`` lays out the files a user's real data would come in::

    DIR/imu.csv              IMU increments (vanpos.io.imu_csv)
    DIR/gnss_<antenna>.pos   one RTKLIB .pos per antenna, with sigmas and velocity
    DIR/odometer.csv         distance increments (vanpos.io.odometer_csv)
    DIR/truth.csv            true trajectory at the IMU rate (vanpos.io.trajectory_csv)
    DIR/dataset.json         what the files are: rates, lever arms, IMU grade, seed, true sensor errors
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vanpos.containers import ImuData, OdometerData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.io.atomic import atomic_open
from vanpos.io.imu_csv import read_imu_csv, write_imu_csv
from vanpos.io.odometer_csv import read_odometer_csv, write_odometer_csv
from vanpos.io.rtklib_pos import read_pos, write_pos
from vanpos.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv
from vanpos.sim.gnss import simulate_gnss
from vanpos.sim.imu_errors import ImuErrors, ImuGrade, grade
from vanpos.sim.odometer import simulate_odometer
from vanpos.sim.scenario import Scenario
from vanpos.timescale import week_tow


@dataclass
class SimulatedDataset:
    scenario: Scenario
    truth: Trajectory
    imu_ideal: ImuData
    imu: ImuData
    imu_errors: ImuErrors
    gnss: dict
    odometer: OdometerData | None
    seed: int | None = None


def imu_sample_times(duration, rate_hz):
    """IMU sample times [s from start] ``k / rate_hz`` covering [0, duration]."""
    return np.arange(int(np.floor(duration * rate_hz + 1e-9)) + 1) / rate_hz


def simulate(scenario: Scenario, rng: np.random.Generator, imu_rate_hz=None, imu_grade=None,
             seed=None) -> SimulatedDataset:
    """Simulate ``scenario``; ``imu_rate_hz`` and ``imu_grade`` (a preset name or an
    :class:`~vanpos.sim.imu_errors.ImuGrade`) override the file's."""
    rate = scenario.imu.rate_hz if imu_rate_hz is None else float(imu_rate_hz)
    if not rate > 0:
        raise VanposInputError(f"expected a positive IMU rate, got {imu_rate_hz}", field="imu rate")
    if not isinstance(imu_grade, ImuGrade):
        imu_grade = grade(scenario.imu.grade if imu_grade is None else imu_grade)
    motion = scenario.motion()
    t = imu_sample_times(motion.duration, rate)
    gps_time0 = scenario.gps_time0
    truth = motion.trajectory(t, gps_time0)
    imu_ideal = motion.ideal_imu(t, gps_time0)
    errors = ImuErrors.draw(imu_grade, rng)
    imu = errors.apply(imu_ideal, rng)
    gnss = simulate_gnss(motion, scenario.gnss, scenario.outages, rng, gps_time0)
    odometer = None if scenario.odometer is None else simulate_odometer(motion, scenario.odometer, gps_time0)
    return SimulatedDataset(scenario, truth, imu_ideal, imu, errors, gnss, odometer, seed)


def write_dataset(ds: SimulatedDataset, out_dir):
    """Write every file of ``ds`` into ``out_dir`` (created); each file is written atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_imu_csv(out / "imu.csv", ds.imu)
    for name, solution in ds.gnss.items():
        write_pos(out / f"gnss_{name}.pos", solution)
    if ds.odometer is not None:
        write_odometer_csv(out / "odometer.csv", ds.odometer)
    week = write_trajectory_csv(out / "truth.csv", ds.truth)
    sc = ds.scenario
    e = ds.imu_errors
    manifest = {
        "scenario": sc.name,
        "seed": ds.seed,
        "gps_week": int(week),
        "start_gps_tow_s": float(week_tow(ds.truth.time[0])[1]),
        "imu": {"file": "imu.csv", "rate_hz": float(ds.imu.rate_hz), "grade": e.grade.name,
                "grade_source": e.grade.source},
        "gnss": [{"file": f"gnss_{a.name}.pos", "antenna": a.name,
                  "lever_imu_to_antenna_b_m": a.lever_imu_to_antenna_b.tolist()} for a in sc.gnss.antennas],
        "odometer": None if ds.odometer is None else {
            "file": "odometer.csv", "lever_imu_to_odometer_b_m": sc.odometer.lever_imu_to_odometer_b.tolist(),
            "true_scale_factor_error_ppm": sc.odometer.scale_factor_error_ppm},
        "truth": {"file": "truth.csv"},
        "outages_gps_tow_s": [[float(week_tow(sc.gps_time0 + start)[1]), float(week_tow(sc.gps_time0 + end)[1])]
                              for start, end in sc.outages],
        "true_imu_errors": {
            "gyro_turn_on_bias_rad_per_s": e.gyro.bias.tolist(),
            "gyro_scale_factor": e.gyro.scale_factor.tolist(),
            "gyro_misalignment_rad": e.gyro.misalignment.tolist(),
            "accel_turn_on_bias_mps2": e.accel.bias.tolist(),
            "accel_scale_factor": e.accel.scale_factor.tolist(),
            "accel_misalignment_rad": e.accel.misalignment.tolist(),
        },
    }
    with atomic_open(out / "dataset.json") as handle:
        json.dump(manifest, handle, indent=2)
    return out


def read_dataset(directory):
    """Read what :func:`write_dataset` wrote: dict with ``imu``, ``gnss`` (name -> solution),
    ``odometer``, ``truth`` and ``manifest``."""
    directory = Path(directory)
    manifest_path = directory / "dataset.json"
    if not manifest_path.is_file():
        raise VanposInputError("not a simulated data set (no dataset.json; make one with 'vanpos simulate')",
                               directory)
    manifest = json.loads(manifest_path.read_text())
    return {
        "manifest": manifest,
        "imu": read_imu_csv(directory / manifest["imu"]["file"]),
        "gnss": {g["antenna"]: read_pos(directory / g["file"]) for g in manifest["gnss"]},
        "odometer": None if manifest["odometer"] is None else read_odometer_csv(
            directory / manifest["odometer"]["file"]),
        "truth": read_trajectory_csv(directory / manifest["truth"]["file"], manifest["gps_week"]),
    }
