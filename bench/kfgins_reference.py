"""The shared drive as a KF-GINS run (i2Nav's C++ GNSS/INS filter, forward only), the reference program whose wall
time the issue's target for ``vanpos process`` was set against. Timed beside vanpos, in the same minutes, it
tells how fast the machine was while vanpos was timed: this machine's speed drifts by up to 2x from one minute
to the next, so an absolute figure alone says little.

KF-GINS is not part of vanpos and nothing of it is in this repository: build it yourself
(https://github.com/i2Nav-WHU/KF-GINS, ``cmake -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build``) and
give the binary to ``bench/process_drive.py --kfgins PATH``. Its inputs are written here from the drive:

* the IMU as KF-GINS increments in body axes, stamps as vanpos reads them (the project's IMU time offset taken
  off), from :func:`vanpos.process.read_imu`;
* the GNSS fixes of the qualities the project accepts, with their N/E/D sigmas, from the RTKLIB ``.pos``;
* a configuration starting at the end of vanpos's parked alignment, from vanpos's smoothed state there (KF-GINS
  does no alignment of its own), with the project's IMU noise model and lever arm in KF-GINS's units. KF-GINS
  models the biases as first-order Gauss-Markov processes: its default correlation time, 1 h, is kept.
"""

import json
import math
import subprocess
from pathlib import Path

import numpy as np

from vanpos.io.kfgins import write_kfgins_gnss, write_kfgins_imu
from vanpos.io.rtklib_pos import read_pos
from vanpos.io.table import Repairs
from vanpos.process import read_imu
from vanpos.project import load_project


def write_inputs(project_file, vanpos_out, folder):
    """KF-GINS's imu.txt, gnss.txt and kf-gins.yaml in ``folder`` for the drive of ``project_file``, started from the
    smoothed state of the vanpos run whose output folder is ``vanpos_out``; returns the configuration's path."""
    folder = Path(folder)
    (folder / "result").mkdir(parents=True, exist_ok=True)
    project = load_project(project_file)
    imu = read_imu(project, Repairs())
    write_kfgins_imu(folder / "imu.txt", imu)
    gnss = project.gnss[0]
    sol = read_pos(Path(gnss.file))
    write_kfgins_gnss(folder / "gnss.txt", sol, np.isin(sol.quality, gnss.accept_quality))
    vanpos_out = Path(vanpos_out)
    start = json.loads((vanpos_out / "log.json").read_text())["alignment"]["tow_s"]
    smoothed = np.genfromtxt(vanpos_out / "smoothed.csv", delimiter=",", names=True)
    row = smoothed[min(int(np.searchsorted(smoothed["time"], start)), len(smoothed) - 1)]
    g, a = project.imu.noise.gyro, project.imu.noise.accel

    def triple(value):
        return f"[{value:.6g}, {value:.6g}, {value:.6g}]"

    config = folder / "kf-gins.yaml"
    config.write_text(f"""imupath: "{folder / 'imu.txt'}"
gnsspath: "{folder / 'gnss.txt'}"
outputpath: "{folder / 'result'}"
imudatalen: 7
imudatarate: {round(imu.rate_hz)}
starttime: {row['time']:.6f}
endtime: -1
initpos: [{row['lat_deg']:.11f}, {row['lon_deg']:.11f}, {row['h_m']:.5f}]
initvel: [{row['vn_mps']:.6f}, {row['ve_mps']:.6f}, {row['vd_mps']:.6f}]
initatt: [{row['roll_deg']:.8f}, {row['pitch_deg']:.8f}, {row['heading_deg']:.8f}]
initgyrbias: [0, 0, 0]
initaccbias: [0, 0, 0]
initgyrscale: [0, 0, 0]
initaccscale: [0, 0, 0]
initposstd: [{row['sd_north_m']:.6f}, {row['sd_east_m']:.6f}, {row['sd_down_m']:.6f}]
initvelstd: [{row['sd_vn_mps']:.6f}, {row['sd_ve_mps']:.6f}, {row['sd_vd_mps']:.6f}]
initattstd: [{row['sd_roll_deg']:.6f}, {row['sd_pitch_deg']:.6f}, {row['sd_heading_deg']:.6f}]
imunoise:
  arw: {triple(math.degrees(g.noise_density) * 60.0)}
  vrw: {triple(a.noise_density * 60.0)}
  gbstd: {triple(math.degrees(g.bias_sd) * 3600.0)}
  abstd: {triple(a.bias_sd * 1e5)}
  gsstd: {triple(g.scale_factor_sd * 1e6)}
  asstd: {triple(a.scale_factor_sd * 1e6)}
  corrtime: 1.0
antlever: [{gnss.lever_arm_m[0]:.6f}, {gnss.lever_arm_m[1]:.6f}, {gnss.lever_arm_m[2]:.6f}]
""")
    return config


def run(binary, config):
    """One KF-GINS run of ``config`` in a fresh process; exits with its output if it failed or did not finish."""
    done = subprocess.run([str(binary), str(config)], capture_output=True, text=True, cwd=Path(config).parent)
    if done.returncode or "Finish" not in done.stdout:
        raise SystemExit(f"KF-GINS failed ({done.returncode}): {(done.stdout + done.stderr)[-2000:]}")
