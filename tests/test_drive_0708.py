"""The filter on the real car drive (../shared/data/drive_0708): with GNSS kept, the integrated antenna
track must stay at centimetres from the RTK fixes. A smoke test of the filter on real MEMS data; the
readers, the mounting and noise from a project file and the time-offset state are the next issue's, so
the few numbers here (axes, IMU delay, noise) are those of the data's README, stated in place."""

import numpy as np

from vanpos import units
from vanpos.containers import ImuData
from vanpos.filter import NoiseModel
from vanpos.filter.integration import Antenna, integrate
from vanpos.filter.noise import TriadModel
from vanpos.geodesy import lla_difference_ned, lla_offset
from vanpos.io.rtklib_pos import read_pos
from vanpos.rotation import mat_from_rph
from vanpos.timescale import gps_seconds

IMU_DELAY_S = 0.1  # README: the IMU stamps run 0.07-0.125 s late


def test_real_drive_stays_at_centimetres_from_rtk(drive_0708):
    raw = np.loadtxt(drive_0708 / "imu_gpst.csv", delimiter=",", skiprows=1)
    week = raw[0, 0]
    t = gps_seconds(raw[:, 0], raw[:, 1]) - IMU_DELAY_S
    # README: sensor -> body = rph (180, 0, 180) deg, then the residual (0, -6.79, 5.35) deg
    C_bs = mat_from_rph(np.radians([0.0, -6.79, 5.35])) @ mat_from_rph(np.radians([180.0, 0.0, 180.0]))
    imu = ImuData.from_rates(t, np.radians(raw[:, 6:9]) @ C_bs.T, raw[:, 3:6] * units.G0 @ C_bs.T)
    gnss = read_pos(drive_0708 / "original" / "gnss_1934_sf.pos")
    lever = np.array([0.0, -0.05, 0.0])
    parked = [(gps_seconds(week, 243262.0), gps_seconds(week, 243295.5)),
              (gps_seconds(week, 243458.5), gps_seconds(week, 243466.5)),
              (gnss.time[-1] - 18.0, min(gnss.time[-1], t[-1]))]
    # Noise as measured at rest (vibration included), not the README's much smaller figures.
    noise = NoiseModel(TriadModel(0.05 * units.DEG, np.radians(0.5), 3.8e-4 * units.DEG, 0.01),
                       TriadModel(0.01, 0.05 * units.G0, 7e-5 * units.G0, 0.01))
    result = integrate(imu, [Antenna("rover", gnss, lever)], parked, noise, "full21", None, misalignment=False)
    assert result.alignment.heading_source == "GNSS course"
    for traj, limit in ((result.forward.trajectory, 0.10), (result.smoothed, 0.08)):
        i0 = np.clip(np.searchsorted(traj.time, gnss.time) - 1, 0, len(traj) - 2)
        inside = (gnss.time > traj.time[0]) & (gnss.time < traj.time[-1])
        i0, fixes = i0[inside], gnss.lla[inside]
        w = (gnss.time[inside] - traj.time[i0]) / (traj.time[i0 + 1] - traj.time[i0])
        lla = traj.lla[i0] * (1 - w)[:, None] + traj.lla[i0 + 1] * w[:, None]
        antenna = lla_offset(lla, mat_from_rph(traj.rph[i0]) @ lever)
        d = lla_difference_ned(antenna, fixes)
        rms = np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))
        print(f"horizontal RMS against the RTK fixes: {rms:.3f} m")
        assert rms < limit
