"""Plots of trajectories against truth. matplotlib is imported here, where it is used."""

import numpy as np

from vanpos import geodesy
from vanpos.errors import VanposInputError
from vanpos.evaluation import errors_against_truth


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise VanposInputError("plots need matplotlib: pip install 'vanpos[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_against_truth(truth, runs, path, title=""):
    """Track on a local north-east grid and attitude error over time, as the paper's figures 4-7.

    Parameters
    ----------
    truth : Trajectory.
    runs : dict label -> Trajectory at the same time stamps as ``truth`` (or a subset of them).
    path : PNG file to write (atomically).
    """
    plt = _pyplot()
    from vanpos.io.atomic import atomic_open

    origin = truth.lla[0]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    ned = geodesy.lla2ned(truth.lla, origin)
    ax = axes[0, 0]
    ax.plot(ned[:, 1], ned[:, 0], "k-", lw=2, label="truth")
    for label, traj in runs.items():
        xy = geodesy.lla2ned(traj.lla, origin)
        ax.plot(xy[:, 1], xy[:, 0], "-", lw=1, label=label)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("track")
    ax.axis("equal")
    ax.legend()
    t0 = truth.time[0]
    for (label, traj) in runs.items():
        errors = errors_against_truth(traj, truth)
        err, pos = np.degrees(errors["attitude"]), errors["position"]
        for i, name in enumerate(("roll", "pitch", "heading")):
            axes[0, 1].plot(traj.time - t0, err[:, i], lw=1, label=f"{label} {name}")
        axes[1, 0].plot(traj.time - t0, np.hypot(pos[:, 0], pos[:, 1]), lw=1, label=f"{label} horizontal")
        axes[1, 0].plot(traj.time - t0, np.abs(pos[:, 2]), lw=1, ls="--", label=f"{label} |down|")
    axes[0, 1].set_title("attitude error [deg]")
    axes[0, 1].set_xlabel("time from start [s]")
    axes[0, 1].legend()
    axes[1, 0].set_title("position error [m]")
    axes[1, 0].set_xlabel("time from start [s]")
    axes[1, 0].set_yscale("log")
    axes[1, 0].legend()
    axes[1, 1].plot(truth.time - t0, np.degrees(np.unwrap(truth.rph[:, 2])), "k-", lw=2, label="truth heading")
    for label, traj in runs.items():
        axes[1, 1].plot(traj.time - t0, np.degrees(np.unwrap(traj.rph[:, 2])), lw=1, label=f"{label} heading")
    axes[1, 1].set_title("heading, unwrapped [deg]")
    axes[1, 1].set_xlabel("time from start [s]")
    axes[1, 1].legend()
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=90)
    plt.close(fig)
