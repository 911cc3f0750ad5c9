"""Errors of a trajectory against the truth, as every report and statistic reads them."""

import numpy as np

from vanpos.geodesy import lla_difference_ned
from vanpos.rotation import attitude_error


def errors_against_truth(traj, truth):
    """Position (NED, m), velocity (NED, m/s) and attitude (roll, pitch, heading, rad) errors (N, 3) of
    ``traj`` against ``truth`` at ``traj``'s time stamps (which are among the truth's)."""
    idx = np.searchsorted(truth.time, traj.time)
    return {"position": lla_difference_ned(traj.lla, truth.lla[idx]), "velocity": traj.v_n - truth.v_n[idx],
            "attitude": attitude_error(traj.rph, truth.rph[idx])}
