"""Scoring a trajectory: against the truth of a simulation, and by simulated GNSS outages on real data.

``errors_against_truth`` and ``consistency`` score a simulated run (error, and the share of it inside
3 sigma). Simulated GNSS outages: withhold GNSS in windows, measure how far the van coasted.

The standard evaluation where no independent truth exists (a real drive with an RTK track): remove
the GNSS solution over chosen windows, let the INS coast, and compare the trajectory's antenna with
the withheld fixes. ``parse_outages`` reads the command line's ``S:E[,S:E...]`` and an outage file
(one ``S:E`` or ``S E`` per line, ``#`` comments), both in GPS seconds of week.
"""

from pathlib import Path

import numpy as np

from vanpos.containers import GnssSolution, Trajectory
from vanpos.errors import VanposInputError
from vanpos.geodesy import lla_difference_ned, lla_offset
from vanpos.order_statistics import distinct
from vanpos.rotation import attitude_error, mat_from_rph
from vanpos.timescale import SECONDS_PER_WEEK

FIXED = 1
"""RTKLIB's quality flag of a fixed-ambiguity solution: the only epochs the score trusts."""


def errors_against_truth(traj, truth):
    """Position (NED, m), velocity (NED, m/s) and attitude (roll, pitch, heading, rad) errors (N, 3) of
    ``traj`` against ``truth`` at ``traj``'s time stamps (which are among the truth's)."""
    idx = np.searchsorted(truth.time, traj.time)
    return {"position": lla_difference_ned(traj.lla, truth.lla[idx]), "velocity": traj.v_n - truth.v_n[idx],
            "attitude": attitude_error(traj.rph, truth.rph[idx])}


def consistency(traj, truth, select):
    """Per component of position, velocity and attitude: the fraction of the samples ``select`` (N,)
    with |error| <= 3 sigma, and RMS(error / sigma)."""
    sigmas = {"position": traj.sd_ned, "velocity": traj.sd_v_n, "attitude": traj.sd_rph}
    names = {"position": ("north", "east", "down"), "velocity": ("north", "east", "down"),
             "attitude": ("roll", "pitch", "heading")}
    out = {}
    for key, err in errors_against_truth(traj, truth).items():
        sd = sigmas[key][select]
        e = err[select]
        out[key] = {n: {"inside_3sd": float(np.mean(np.abs(e[:, i]) <= 3 * sd[:, i])),
                        "rms_normalised": float(np.sqrt(np.mean((e[:, i] / sd[:, i]) ** 2)))}
                    for i, n in enumerate(names[key])}
    return out


def _parse_window(text, where):
    parts = text.replace(":", " ").split()
    try:
        start, end = (float(p) for p in parts)
    except ValueError:
        raise VanposInputError(f"expected START:END in GPS seconds of week, got {text.strip()!r}", *where) from None
    if not end > start:
        raise VanposInputError(f"an outage must end after it starts, got {text.strip()!r}", *where)
    if not 0 <= start < SECONDS_PER_WEEK:
        raise VanposInputError(f"expected seconds of week in [0, {SECONDS_PER_WEEK}), got {start}", *where)
    return start, end


def parse_outages(text=None, path=None):
    """(start, end) windows in GPS seconds of week, from ``S:E[,S:E...]`` and / or a file; sorted,
    overlaps are an error (naming the two windows)."""
    windows = []
    if text:
        for item in text.split(","):
            windows.append(_parse_window(item, (None, None, "--outages")))
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise VanposInputError("no such file", path, field="--outage-file")
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            line = line.split("#", 1)[0].strip()
            if line:
                windows.append(_parse_window(line, (path, number, None)))
    windows.sort()
    for a, b in zip(windows, windows[1:]):
        if b[0] < a[1]:
            raise VanposInputError(f"outages {a[0]}:{a[1]} and {b[0]}:{b[1]} overlap", field="outages")
    return windows


WINDOW_TOLERANCE_S = 1e-6
"""Window ends are inclusive to a microsecond: a stamp read from a file as seconds of week, turned into GPS
seconds since 1980 and back, comes out some 1e-7 s off (a float's resolution there), and a fix stamped
exactly at a window's end must fall inside it."""


def in_windows(tow, windows):
    """(N,) True where seconds of week ``tow`` fall in any [start, end] window (ends inclusive, to
    :data:`WINDOW_TOLERANCE_S`)."""
    inside = np.zeros(len(tow), bool)
    for start, end in windows:
        inside |= (tow >= start - WINDOW_TOLERANCE_S) & (tow <= end + WINDOW_TOLERANCE_S)
    return inside


def seconds_of_week(time):
    """GPS seconds since the GPS epoch -> seconds of the GPS week."""
    return np.mod(np.asarray(time, dtype=float), SECONDS_PER_WEEK)


def withhold(gnss: GnssSolution, windows) -> GnssSolution:
    """The solution without its epochs inside the outage windows (seconds of week)."""
    keep = ~in_windows(seconds_of_week(gnss.time), windows)
    return GnssSolution(gnss.time[keep], gnss.lla[keep], gnss.cov_ned[keep],
                        None if gnss.v_n is None else gnss.v_n[keep],
                        None if gnss.cov_v_ned is None else gnss.cov_v_ned[keep],
                        gnss.quality[keep], gnss.n_sat[keep], gnss.sigma_source, gnss.device_clock)


def antenna_at(traj: Trajectory, time, lever_arm_m):
    """(M, 3) lla of the antenna at ``lever_arm_m`` (IMU to antenna, b [m]) at GPS ``time`` (M,), the
    trajectory interpolated linearly (position) and at the nearest earlier sample (attitude)."""
    i0 = np.clip(np.searchsorted(traj.time, time, side="right") - 1, 0, len(traj) - 2)
    w = ((time - traj.time[i0]) / (traj.time[i0 + 1] - traj.time[i0]))[:, None]
    lla = traj.lla[i0] * (1 - w) + traj.lla[i0 + 1] * w
    return lla_offset(lla, mat_from_rph(traj.rph[i0]) @ np.asarray(lever_arm_m, dtype=float))


def reference_qualities(reference: GnssSolution):
    """The quality flags a score trusts: RTK fixes where the reference has them, else every epoch."""
    return (FIXED,) if np.any(reference.quality == FIXED) else tuple(distinct(reference.quality).tolist())


def horizontal_errors(traj: Trajectory, reference: GnssSolution, lever_arm_m, windows=None, qualities=None):
    """Time (M,) and horizontal distance [m] (M,) of the antenna from the reference's epochs of
    ``qualities`` (default :func:`reference_qualities`; inside ``windows`` only, when given) that the
    trajectory spans."""
    qualities = reference_qualities(reference) if qualities is None else qualities
    sel = np.isin(reference.quality, qualities) & (reference.time > traj.time[0]) & (reference.time < traj.time[-1])
    if windows is not None:
        sel &= in_windows(seconds_of_week(reference.time), windows)
    t = reference.time[sel]
    d = lla_difference_ned(antenna_at(traj, t, lever_arm_m), reference.lla[sel])
    return t, np.hypot(d[:, 0], d[:, 1])


def outage_score(traj: Trajectory, reference: GnssSolution, lever_arm_m, windows, qualities=None):
    """Per window: the largest and RMS horizontal error at the withheld reference epochs (fixed, see
    :func:`reference_qualities`); and over all windows the mean of the maxima, the worst window and
    the overall RMS."""
    t, err = horizontal_errors(traj, reference, lever_arm_m, windows, qualities)
    tow = seconds_of_week(t)
    per = []
    for start, end in windows:
        sel = in_windows(tow, [(start, end)])
        if np.any(sel):
            per.append({"start": start, "end": end, "epochs": int(sel.sum()), "max_m": float(err[sel].max()),
                        "rms_m": float(np.sqrt(np.mean(err[sel] ** 2)))})
        else:
            per.append({"start": start, "end": end, "epochs": 0, "max_m": None, "rms_m": None})
    maxima = [w["max_m"] for w in per if w["max_m"] is not None]
    worst = max((w for w in per if w["max_m"] is not None), key=lambda w: w["max_m"], default=None)
    return {"windows": per, "mean_of_max_m": float(np.mean(maxima)) if maxima else None,
            "worst": worst, "rms_m": float(np.sqrt(np.mean(err ** 2))) if err.size else None}
