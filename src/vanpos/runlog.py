"""What one ``vanpos process`` run did: the :class:`RunLog`, written as ``log.json``.

Every figure the command line prints, the report shows and the tests check is a field here; the JSON
file is :meth:`RunLog.as_dict` (non-finite numbers as ``null``) and :meth:`RunLog.read` gives the
object back. Times are GPS seconds of week (``*_tow_s``) with the GPS week alongside, as the project
file's windows are.
"""

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from vanpos.io.atomic import atomic_open


@dataclass
class Score:
    """One trajectory against the GNSS fixes (the reference antenna's, of the trusted quality)."""

    rms_not_withheld_m: float | None = None
    """RMS horizontal distance from the fixes that entered the filter [m]."""
    mean_of_max_m: float | None = None
    """Mean over the outage windows of each window's largest horizontal error [m]."""
    worst: dict | None = None
    """The outage window with the largest error: start, end, epochs, max_m, rms_m."""
    windows: list = field(default_factory=list)
    """Per outage window: start, end (GPS s of week), epochs, max_m, rms_m."""
    rms_m: float | None = None
    """RMS over every withheld fix [m]."""


@dataclass
class Evaluation:
    """The forward and smoothed runs scored against the reference antenna's GNSS fixes."""

    forward: Score | None = None
    smoothed: Score | None = None
    reference: dict = field(default_factory=dict)
    """antenna, quality_flags and the lever_arm_m (estimated where the filter had a lever-arm state)."""

    def scores(self):
        """(label, Score) of the runs that were scored."""
        return [(label, s) for label, s in (("forward", self.forward), ("smoothed", self.smoothed)) if s is not None]


@dataclass
class OffsetEstimate:
    """The IMU time offset (given + estimated) at the reference time, with its drift where estimated."""

    offset_s: float
    sd_s: float
    drift_ppm: float | None = None
    drift_sd_ppm: float | None = None
    at_end_s: float | None = None


@dataclass
class TimeOffset:
    """The IMU time offset: the one given in the project file and the estimated ones at the start."""

    given_s: float
    reference_time_tow_s: float
    forward_final: OffsetEstimate | None = None
    smoothed: OffsetEstimate | None = None

    @property
    def best(self):
        """(label, estimate): the smoothed one where there is one."""
        return ("smoothed", self.smoothed) if self.smoothed is not None else ("forward_final", self.forward_final)


@dataclass
class DoubtfulPeriod:
    """A span of the run that is less trustworthy than its neighbours, and why."""

    kind: str
    """``imu_gap``, ``gnss_jump``, ``rejected``, ``forced``, ``realignment``, ``estimate_outside_prior``, …"""
    start_tow_s: float
    end_tow_s: float
    message: str
    source: str | None = None
    severe: bool = False
    """True when it makes the run untrustworthy until checked."""


@dataclass
class RunLog:
    """Everything a ``vanpos process`` run did and found; ``log.json`` is :meth:`as_dict`."""

    project: str
    config: str
    vanpos_version: str
    inputs: dict
    """imu / gnss / odometer: file, counts, spans; repairs made while reading."""
    outages: list
    """Outage windows withheld: start_tow_s, end_tow_s."""
    stops: list
    """Zero-velocity windows used: start_tow_s, end_tow_s."""
    state: str
    """The filter's state layout in words."""
    alignment: dict
    measurements: dict
    """Per source: used, rejected, forced, outside the data, mean NIS."""
    innovations: dict
    """Per source: RMS per row and NIS percentiles."""
    rejected: list
    """Measurements the gate rejected (at most 500): tow_s, source, NIS."""
    forced: list
    """Measurements forced in after consecutive rejections: tow_s, source, NIS."""
    sensor_errors_forward_end: dict
    sensor_errors_smoothed_end: dict | None = None
    time_offset: TimeOffset | None = None
    evaluation: Evaluation = field(default_factory=Evaluation)
    doubtful: list = field(default_factory=list)
    """:class:`DoubtfulPeriod` list, in time order."""
    gnss_model: dict = field(default_factory=dict)
    """The correlated GNSS error carried (``correlated_sd_ned_m``, ``correlation_time_s``) and the variance
    factors the innovations put on the stated covariances per source and fix class."""
    trustworthy: bool | None = None
    """The verdict (:func:`vanpos.filter.integrity.verdict`); ``reasons`` says why not."""
    reasons: list = field(default_factory=list)
    outputs: list = field(default_factory=list)
    outputs_dir: str = ""
    compiled: dict = field(default_factory=dict)
    """The compiled functions the run called (in this process), by who served them: ``ahead_of_time`` (the
    module :mod:`vanpos.aot` builds) or ``numba``."""
    wall_time_s: dict = field(default_factory=dict)
    """read, filter_and_smoother, write, total [s]; ``read`` ends when the inputs are read and the compiled loops
    have started (a small run's inputs are read beside that start, :func:`vanpos.process._read_beside`)."""

    def as_dict(self):
        """The JSON-ready dictionary of ``log.json`` (non-finite numbers as None)."""
        return jsonable(asdict(self))

    def write(self, path):
        """Write ``log.json`` at ``path`` atomically."""
        with atomic_open(Path(path)) as handle:
            json.dump(self.as_dict(), handle, indent=1)

    @classmethod
    def from_dict(cls, data):
        """A RunLog from :meth:`as_dict`'s dictionary."""
        values = {f.name: data.get(f.name) for f in fields(cls) if f.name in data}
        ev = data.get("evaluation") or {}
        values["evaluation"] = Evaluation(
            *(None if ev.get(k) is None else Score(**ev[k]) for k in ("forward", "smoothed")), ev.get("reference", {}))
        to = data.get("time_offset")
        if to is not None:
            values["time_offset"] = TimeOffset(
                to["given_s"], to["reference_time_tow_s"],
                *(None if to.get(k) is None else OffsetEstimate(**to[k]) for k in ("forward_final", "smoothed")))
        values["doubtful"] = [DoubtfulPeriod(**d) for d in data.get("doubtful", [])]
        return cls(**values)

    @classmethod
    def read(cls, path):
        """The RunLog of a ``log.json`` file."""
        return cls.from_dict(json.loads(Path(path).read_text()))


def jsonable(x):
    """``x`` with numpy scalars and arrays as Python numbers and lists, paths as strings, non-finite
    floats as None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x
